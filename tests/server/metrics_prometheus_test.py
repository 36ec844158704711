#!/usr/bin/env python3
"""/metrics as Prometheus reads it: the real rtls-server on the demo warehouse with the simulator,
scraped twice, parsed by Debian's python3-prometheus-client (the reference parser).

Asserts: the text parses; no two families share a name (a counter's base name clashing with a
gauge's was a bug: rtls_http_connections); every histogram has cumulative buckets ending in +Inf
equal to its _count; the latency histograms the issue asks for exist and have samples once the
simulator has run; counters never go down between the two scrapes.
Usage: metrics_prometheus_test.py RTLS_SERVER SOURCE_DIR. Exit 77 (skip) without the module."""
import os
import re
import subprocess
import sys
import tempfile
import time
import urllib.request

try:
    from prometheus_client.parser import text_string_to_metric_families
except ImportError:
    print("SKIP: python3-prometheus-client is not installed (tools/setup.sh installs it)")
    sys.exit(77)

server, source = sys.argv[1], sys.argv[2]
REQUIRED_HISTOGRAMS = [
    "rtls_report_to_fix_seconds",
    "rtls_http_request_duration_seconds",
    "rtls_db_write_duration_seconds",
]


def scrape(port):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10) as r:
        return r.read().decode()


def parse(text):
    families = {}
    for fam in text_string_to_metric_families(text):
        assert fam.name not in families, f"two metric families named {fam.name}"
        families[fam.name] = fam
    return families


def check_histogram(fam):
    buckets = [(s.labels["le"], s.value) for s in fam.samples if s.name.endswith("_bucket")]
    count = [s.value for s in fam.samples if s.name.endswith("_count")]
    assert buckets and buckets[-1][0] == "+Inf", f"{fam.name}: no +Inf bucket"
    values = [v for _, v in buckets]
    assert values == sorted(values), f"{fam.name}: buckets not cumulative: {values}"
    assert count and count[0] == values[-1], f"{fam.name}: _count {count} != +Inf bucket {values[-1]}"
    return values[-1]


with tempfile.TemporaryDirectory() as tmp:
    proc = subprocess.Popen(
        [server, "--site", os.path.join(source, "config/demo-warehouse.json"),
         "--db", os.path.join(tmp, "m.db"), "--port", "0", "--ws-port", "0", "--simulate"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        port = None
        deadline = time.monotonic() + 60
        while port is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            m = re.search(r"HTTP on port (\d+)", line)
            if m:
                port = int(m.group(1))
        assert port, "the server did not print its port"
        first = parse(scrape(port))
        # Wait (not a timing assertion: the bound is only how long we are willing to wait) until the
        # simulator's fixes have gone through every histogram.
        deadline = time.monotonic() + 60
        while True:
            second = parse(scrape(port))
            counts = {n: check_histogram(second[n]) for n in REQUIRED_HISTOGRAMS if n in second}
            if len(counts) == len(REQUIRED_HISTOGRAMS) and all(c > 0 for c in counts.values()):
                break
            assert time.monotonic() < deadline, f"histograms missing or empty after 60 s: {counts}"
            time.sleep(0.5)
        for name, fam in second.items():
            if fam.type == "histogram":
                check_histogram(fam)
            if fam.type == "counter" and name in first:
                a = {s.name: s.value for s in first[name].samples}
                b = {s.name: s.value for s in fam.samples}
                for k, v in a.items():
                    assert b.get(k, v) >= v, f"counter {k} went down: {v} -> {b.get(k)}"
        print(f"ok: {len(second)} metric families, histograms {counts}")
    finally:
        proc.terminate()
        proc.wait(timeout=30)
