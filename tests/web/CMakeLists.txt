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
  set_tests_properties(${name} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 480 LABELS web RESOURCE_LOCK chromium)
endfunction()

# The page's pure modules (geometry, formatting, liveness, search, zone ranking, tracks, labels, colours)
# under node's test runner, one ctest per tests/web/<name>_test.mjs (web_<name>): needs node only.
if(RTLS_NODE)
  file(GLOB _web_units CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.mjs)
  list(REMOVE_ITEM _web_units ${_web_test})  # the browser test, below
  foreach(_unit ${_web_units})
    get_filename_component(_name ${_unit} NAME_WE)
    string(REGEX REPLACE "_test$" "" _name ${_name})
    add_test(NAME web_${_name} COMMAND ${RTLS_NODE} --test ${_unit})
    set_tests_properties(web_${_name} PROPERTIES LABELS web TIMEOUT 60)
  endforeach()
endif()

# Against the contract fixture (tests/web/fixture_server.mjs): deterministic, needs no C++ target.
rtls_web_test(web_map_fixture --fixture --out ${_web_out}/fixture)

# Against the real server with its simulator on the demo site.
if(TARGET rtls-server)
  rtls_web_test(web_map_server --server $<TARGET_FILE:rtls-server>
                --site ${CMAKE_SOURCE_DIR}/config/demo-warehouse.json --out ${_web_out}/server)
endif()
