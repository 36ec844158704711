# rtls-server on Debian 12: build, then a slim runtime that serves the demo warehouse with the
# built-in simulator, so the map at http://localhost:8080/ moves at once.
#   docker build -t rtls-server .
#   docker run --rm -p 8080:8080 -p 8081:8081 -v rtls-data:/data rtls-server
# Ports: 8080 HTTP (REST + the map page), 8081 WebSocket (/ws/live, /ws/ingest).

FROM debian:12 AS build
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      build-essential cmake ninja-build pkg-config \
      libeigen3-dev libceres-dev nlohmann-json3-dev libsqlite3-dev liblz4-dev \
      libcpp-httplib-dev libboost-dev libboost-system-dev libpq-dev libnats-dev \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN rm -rf build* \
 && cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DRTLS_BUILD_TESTS=OFF -DRTLS_BUILD_BENCH=OFF \
 && cmake --build /build --target rtls-server -j"$(nproc)"

# The map page's one runtime npm package (leaflet, pinned in web/package-lock.json).
FROM debian:12 AS web
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends nodejs npm ca-certificates \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /web
COPY web/ ./
# A node_modules from the build context (a developer's checkout) is replaced by the pinned install.
RUN rm -rf node_modules && npm ci --omit=dev --no-audit --no-fund

FROM debian:12-slim
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libceres3 libsqlite3-0 liblz4-1 libcpp-httplib0.11 libpq5 libnats3.4 \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --home /data rtls && mkdir -p /data && chown rtls /data
# web/ next to the binary is where the server looks for the page (server.h DefaultWebRoot).
COPY --from=build /build/server/rtls-server /opt/rtls/bin/rtls-server
COPY --from=web /web /opt/rtls/bin/web
COPY config/ /opt/rtls/config/
USER rtls
WORKDIR /data
VOLUME /data
EXPOSE 8080 8081
STOPSIGNAL SIGTERM
ENTRYPOINT ["/opt/rtls/bin/rtls-server"]
CMD ["--site", "/opt/rtls/config/demo-warehouse.json", "--db", "/data/rtls.db", "--port", "8080", \
     "--ws-port", "8081", "--config", "/opt/rtls/config/server.json", "--simulate"]
