# rtls_sim: a site's tags moving and the anchors' reports of them, seeded (no I/O, no clock).
add_library(rtls_sim STATIC
  item_scenario.cc
  measurement_model.cc
  simulator.cc
)
rtls_layer(rtls_sim core sim)
target_link_libraries(rtls_sim PUBLIC rtls_core PRIVATE rtls_warnings)
