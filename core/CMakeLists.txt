# rtls_core: estimation, no I/O; it includes only core/ (rtls_layer).
add_library(rtls_core STATIC
  anchor_health.cc
  bounds.cc
  engine.cc
  fix.cc
  fix_json.cc
  height_solver.cc
  item_estimator.cc
  kmeans.cc
  lane_constraint.cc
  online_calibration.cc
  proximity.cc
  range_offset.cc
  ranging.cc
  robust_estimator.cc
  site.cc
  site_geometry.cc
  smoother.cc
  solution.cc
  stats.cc
  tdoa_solver.cc
  toa_solver.cc
  tracker.cc
  batch/anchor_calibration.cc
  batch/anchor_survey.cc
  batch/static_batch.cc
  batch/toa_ceres.cc
)
rtls_layer(rtls_core core)
# Eigen and nlohmann-json are in public headers; Ceres only in core/batch/*.cc, so it stays PRIVATE
# and the hot path's translation units never parse its headers.
target_link_libraries(rtls_core PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
                      PRIVATE Ceres::ceres rtls_warnings)
