/**
 * @file registrar.h
 * @brief The registration state (ROS-free): the set of registered pairs (edges) with the frames behind each, and
 * the tag poses recomputed from them after every accepted pair (Eq. 4 chain, then a pose-graph least squares when
 * the edges contain loops). A failed addPair() changes nothing.
 */
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

#include "tagloc_localisation/tag_map.h"
#include "tagloc_registration/pair_estimator.h"
#include "tagloc_registration/pose_graph.h"

namespace tagloc
{
struct RegistrarParams
{
  std::string family = "tag36h11";
  std::string world_frame = "map";
  int reference_tag = 0;
  double tag_size = 0.224;  ///< metres, every tag
  bool use_pose_graph = true;
  /// Floors of the per-edge standard deviations used to weight the pose graph (metres, radians).
  double min_edge_translation_std = 0.0005;
  double min_edge_rotation_std = 0.0005;
  /// A repeat of a pair fails when its new frames differ from the stored edge by more than this many standard
  /// deviations (Mahalanobis distance over the 6 DoF, covariances = the bounds scaled by the measured spread).
  double repeat_max_mahalanobis = 6.0;
  /// Frames one edge keeps over all its calls (memory and estimation time stay bounded); a call that would store more
  /// fails and says so.
  unsigned max_edge_frames = 2000;
  PairEstimatorParams estimator;
  GravityEstimatorParams gravity;  ///< gravity and depth from the frames' FrameAiding (pair_estimator.h)
};

/// Bound and error bookkeeping of one tag relative to the reference.
struct TagBound
{
  Matrix6d covariance = Matrix6d::Zero();  ///< Cramer-Rao style covariance of T_world_tag (right perturbation)
  double translation = 0.0;                ///< sqrt(trace) of the translation block, metres
  double rotation = 0.0;                   ///< sqrt(trace) of the rotation block, radians
};

struct AddPairResult
{
  bool ok = false;
  std::string message;    ///< for the operator: what happened, or what to do
  PairEstimate estimate;  ///< of the combined frames of the edge
  MapEdge edge;           ///< as requested (parent, child), combined over all its calls
  bool repeat = false;    ///< the pair (either order) was registered before
  bool inverted_repeat = false;
  unsigned edge_frames = 0;             ///< frames averaged into the edge after this call
  unsigned frames_used = 0;             ///< frames of this call averaged (inliers of the new frames)
  bool closes_loop = false;             ///< parent and child were already connected before this pair
  double loop_translation_error = 0.0;  ///< |t| of the new measurement against the previous graph, metres
  double loop_rotation_error = 0.0;     ///< radians
  double loop_translation_bound = 0.0;  ///< expected (1-sigma, Cramer-Rao) size of that error, metres
  double loop_rotation_bound = 0.0;     ///< radians
};

class Registrar
{
public:
  explicit Registrar(const RegistrarParams& params);

  const RegistrarParams& params() const
  {
    return params_;
  }

  /**
   * @brief Registers (or refines) the pair from new frames (oriented parent, child). On success the edge is stored
   * (merged with earlier calls of the same pair in either order) and the tag poses recomputed; on failure nothing
   * changes.
   */
  AddPairResult addPair(int parent, int child, const std::vector<PairFrame>& frames);

  /// Forget every registration.
  void reset();

  /// The map: tags connected to the reference (reference included) and every edge.
  const TagMap& map() const
  {
    return map_;
  }

  /// Tags in some edge but not connected to the reference.
  const std::set<int>& unreachable() const
  {
    return unreachable_;
  }

  /// Cramer-Rao style bounds of the tags' poses for the views used (reference excluded).
  const std::map<int, TagBound>& bounds() const
  {
    return bounds_;
  }

  /// Per-edge estimates (same order as map().edges).
  const std::vector<PairEstimate>& estimates() const
  {
    return estimates_;
  }

  /**
   * @brief Gravity (and the reference tag's depth) from the inlier frames of every edge that carried a gravity
   * measurement (PairFrame::aiding), recomputed with the tag poses; ok = false without any. When ok, map() carries it
   * (TagMap::gravity, and TagMap::reference_depth when depths were given).
   */
  const GravityEstimate& gravity() const
  {
    return gravity_;
  }

  /// Last pose-graph summary (empty error when not run).
  const PoseGraphResult& lastPoseGraph() const
  {
    return last_graph_;
  }

private:
  struct StoredEdge
  {
    int parent;
    int child;
    std::vector<PairFrame> frames;  ///< oriented parent -> child
    PairEstimate estimate;
  };

  /// Recomputes map_, unreachable_, bounds_ from edges.
  void recompute(const std::vector<StoredEdge>& edges, TagMap* map, std::set<int>* unreachable,
                 std::map<int, TagBound>* bounds, PoseGraphResult* graph, GravityEstimate* gravity) const;
  /// Gravity from the edges' inlier frames with the tags' poses and bounds.
  GravityEstimate estimateGravity(const std::vector<StoredEdge>& edges, const std::map<int, MapTag>& tags,
                                  const std::map<int, TagBound>& bounds) const;
  std::vector<GraphEdge> graphEdges(const std::vector<StoredEdge>& edges, bool bound) const;

  RegistrarParams params_;
  std::vector<StoredEdge> edges_;
  TagMap map_;
  std::set<int> unreachable_;
  std::map<int, TagBound> bounds_;
  std::vector<PairEstimate> estimates_;
  PoseGraphResult last_graph_;
  GravityEstimate gravity_;
};

}  // namespace tagloc
