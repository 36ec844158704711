# Browser tests of the live map (web/): headless Chromium driven by playwright-core (web/node_modules).
# map_test.mjs exits 77 (SKIP_RETURN_CODE) when Chromium or web/node_modules is missing, so a machine
# without the browser stack reports them as skipped; tools/web-setup.sh installs what they need.
find_program(RTLS_NODE NAMES node nodejs)
find_program(RTLS_SH sh)
set(_web_test ${CMAKE_CURRENT_SOURCE_DIR}/map_test.mjs)
set(_web_out ${CMAKE_CURRENT_BINARY_DIR}/artifacts)

function(rtls_web_test name)
  if(RTLS_NODE)
    add_test(NAME ${name} COMMAND ${RTLS_NODE} ${_web_test} ${ARGN})
  else()
    # No node: report the skip plainly instead of dropping the test.
    add_test(NAME ${name} COMMAND ${RTLS_SH} -c "echo 'skipped: node not found (run tools/web-setup.sh)'; exit 77")
  endif()
  # One Chromium at a time: the machines have few cores.
  set_tests_properties(${name} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300 LABELS web RESOURCE_LOCK chromium)
endfunction()

# The page's pure geometry (ellipse, CDFs, Cramer-Rao heatmap) under node's test runner: needs node only.
if(RTLS_NODE)
  add_test(NAME web_geometry COMMAND ${RTLS_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/geometry_test.mjs)
  set_tests_properties(web_geometry PROPERTIES LABELS web TIMEOUT 60)
endif()

# Against the contract fixture (tests/web/fixture_server.mjs): deterministic, needs no C++ target.
rtls_web_test(web_map_fixture --fixture --out ${_web_out}/fixture)

# Against the real server with its simulator on the demo site.
if(TARGET rtls-server)
  rtls_web_test(web_map_server --server $<TARGET_FILE:rtls-server>
                --site ${CMAKE_SOURCE_DIR}/config/demo-warehouse.json --out ${_web_out}/server)
endif()
