// Anchor planner (rtls-plan): proposes where the next anchors go. Candidate mounting points are
// generated from the site (its walls, every wall_spacing; its racks' uprights: each rack's corners
// and points along its long sides, every rack_spacing; all at mount height), then a greedy search
// adds, one at a time, the candidate that lowers the predicted error most. The predicted error is
// the zones' Cramer-Rao bound as the Engine predicts it (core/bounds.h over the zone grid; anchors
// in line of sight through the racks and within max_range, the max_links nearest for TOA): the
// objective is the sum over the zones' cells of the cell's CEP95, a cell no fix can be had at
// counting as uncovered_penalty. Line of sight from every candidate to every cell is computed once.
#pragma once

#include <string>
#include <vector>

#include "core/engine.h"
#include "core/site.h"
#include "core/types.h"

namespace rtls::plan {

struct PlanOptions {
  int add = 1;                     // anchors to add at most
  double target_cep95 = 0.0;       // m; > 0: stop once every zone's predicted CEP95 is at most this
  double mount_height = 0.0;       // m; 0: the median height of the site's anchors
  double wall_spacing = 4.0;       // m between candidates along the walls
  double rack_spacing = 8.0;       // m between candidates along a rack's sides
  double wall_inset = 0.5;         // m from the bounds
  double min_separation = 1.0;     // m from an existing (or already proposed) anchor
  double step = 1.0;               // m, the objective's grid (the Engine predicts at 1 m)
  double uncovered_penalty = 2.0;  // m of CEP95 a cell without a fix counts as
  core::PredictionOptions prediction;
  std::string id_prefix = "P";  // ids of the proposed anchors: P01, P02, ...
};

struct Candidate {
  core::Vec3 pos = core::Vec3::Zero();
  std::string where;  // "wall", "rack R03"
};

struct ZoneAccuracy {
  std::string id;
  double cep95 = 0.0;  // m, mean over the covered cells (as ZoneStats::predicted)
  double rmse = 0.0;
  double coverage = 0.0;  // share of the zone's cells with a bound
};

struct PlanResult {
  std::vector<Candidate> candidates;  // every mounting point considered
  std::vector<core::Anchor> added;    // in the order chosen
  std::vector<std::string> added_where;
  std::vector<ZoneAccuracy> before, after;
  double objective_before = 0.0, objective_after = 0.0;
  core::Site site;  // the site with the proposed anchors
};

std::vector<Candidate> CandidateMounts(const core::Site& site, const PlanOptions& options);

// Each zone's predicted accuracy, exactly as the Engine computes ZoneStats::predicted.
std::vector<ZoneAccuracy> PredictZones(const core::Site& site,
                                       const core::PredictionOptions& prediction);

// Fails (message naming the option) on bad options or a site without zones.
core::Status PlanAnchors(const core::Site& site, const PlanOptions& options, PlanResult* out);

}  // namespace rtls::plan
