#include "tagloc_registration/registrar.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "tagloc_localisation/tag_graph.h"
#include "tagloc_localisation/text.h"

namespace tagloc
{
namespace
{
using text::kRadToDeg;

/// Covariance of inv(T) from that of T (right perturbations): inv(T * fromVector(d)) = inv(T) * fromVector(-Ad_T d).
Matrix6d invertedCovariance(const Eigen::Isometry3d& T, const Matrix6d& cov)
{
  const Matrix6d G = -adjoint(T);
  return G * cov * G.transpose();
}
}  // namespace

Registrar::Registrar(const RegistrarParams& params) : params_(params)
{
  reset();
}

void Registrar::reset()
{
  edges_.clear();
  estimates_.clear();
  unreachable_.clear();
  bounds_.clear();
  last_graph_ = PoseGraphResult();
  gravity_ = GravityEstimate();
  gravity_.error = "no gravity measurements";
  map_ = TagMap();
  map_.family = params_.family;
  map_.world_frame = params_.world_frame;
  map_.reference_tag = params_.reference_tag;
  map_.tags[params_.reference_tag] = MapTag{params_.reference_tag, params_.tag_size, Eigen::Isometry3d::Identity()};
}

std::vector<GraphEdge> Registrar::graphEdges(const std::vector<StoredEdge>& edges, bool bound) const
{
  std::vector<GraphEdge> out;
  for (const StoredEdge& se : edges)
  {
    GraphEdge ge;
    ge.edge.parent = se.parent;
    ge.edge.child = se.child;
    ge.edge.frames = se.estimate.frames_used;
    ge.edge.T_parent_child = se.estimate.T_parent_child;
    ge.edge.translation_std = se.estimate.spread.translation_std;
    ge.edge.rotation_std = se.estimate.spread.rotation_std;
    if (bound)
    {
      ge.covariance = se.estimate.covariance_bound;
    }
    else
    {
      // Weight by the measured spread: isotropic, per-axis variance std^2 / 3 of the mean of `frames` frames.
      const double n = std::max(1u, se.estimate.frames_used);
      const double st = std::max(se.estimate.spread.translation_std, params_.min_edge_translation_std);
      const double sr = std::max(se.estimate.spread.rotation_std, params_.min_edge_rotation_std);
      ge.covariance = Matrix6d::Zero();
      ge.covariance.diagonal() << st * st / 3, st * st / 3, st * st / 3, sr * sr / 3, sr * sr / 3, sr * sr / 3;
      ge.covariance /= n;
    }
    out.push_back(ge);
  }
  return out;
}

GravityEstimate Registrar::estimateGravity(const std::vector<StoredEdge>& edges, const std::map<int, MapTag>& tags,
                                           const std::map<int, TagBound>& bounds) const
{
  GravityEstimator estimator(params_.gravity);
  for (const StoredEdge& se : edges)
  {
    for (std::size_t i = 0; i < se.frames.size() && i < se.estimate.inlier.size(); ++i)
    {
      const PairFrame& f = se.frames[i];
      if (!se.estimate.inlier[i] || !f.aiding.gravity)
      {
        continue;
      }
      const int solution = i < se.estimate.solution.size() ? se.estimate.solution[i] : 0;
      // Frames are stored oriented parent -> child of the stored edge.
      const TagObservation* views[2] = {&f.parent, &f.child};
      const int ids[2] = {se.parent, se.child};
      const bool alt[2] = {(solution & 1) != 0, (solution & 2) != 0};
      for (int k = 0; k < 2; ++k)
      {
        const TagObservation& obs = *views[k];
        GravityRecord r;
        r.stamp = f.stamp;
        r.tag = ids[k];
        r.T_cam_tag = alt[k] ? obs.T_cam_tag_alt : obs.T_cam_tag;
        r.aiding = f.aiding;
        // Single-image rotation bound of the tag's pose (corner noise of the edge's estimate, at least 0.05 px: an
        // estimate from near-perfect corners must not make one image's tag pose exact).
        const double corner_sigma = std::max(se.estimate.corner_sigma, 0.05);
        const Matrix6d info = tagPoseInformation(r.T_cam_tag, params_.tag_size, f.camera, corner_sigma);
        const Eigen::LDLT<Matrix6d> ldlt(info);
        if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 0.0))
        {
          continue;
        }
        const Matrix6d cov = ldlt.solve(Matrix6d::Identity());
        r.rotation_covariance = 0.5 * (cov.bottomRightCorner<3, 3>() + cov.bottomRightCorner<3, 3>().transpose());
        estimator.add(r);
      }
    }
  }
  std::map<int, Eigen::Isometry3d> poses;
  for (const auto& [id, tag] : tags)
  {
    poses[id] = tag.T_world_tag;
  }
  std::map<int, Eigen::Matrix3d> rotation_cov;
  for (const auto& [id, b] : bounds)
  {
    rotation_cov[id] = b.covariance.bottomRightCorner<3, 3>();
  }
  return estimator.estimate(poses, rotation_cov);
}

void Registrar::recompute(const std::vector<StoredEdge>& edges, TagMap* map, std::set<int>* unreachable,
                          std::map<int, TagBound>* bounds, PoseGraphResult* graph, GravityEstimate* gravity) const
{
  const std::vector<GraphEdge> weighted = graphEdges(edges, false);
  std::vector<MapEdge> map_edges;
  for (const GraphEdge& ge : weighted)
  {
    map_edges.push_back(ge.edge);
  }
  const ChainResult chain = chainTagPoses(params_.reference_tag, map_edges);
  std::map<int, Eigen::Isometry3d> poses = chain.T_world_tag;
  std::size_t connected_edges = 0;
  for (const MapEdge& e : map_edges)
  {
    connected_edges += poses.count(e.parent) && poses.count(e.child) ? 1 : 0;
  }
  *graph = PoseGraphResult();
  if (params_.use_pose_graph && connected_edges + 1 > poses.size())
  {
    // More edges than a spanning tree: loops; least squares over all of them.
    *graph = optimisePoseGraph(params_.reference_tag, weighted, poses);
    if (graph->ok)
    {
      poses = graph->T_world_tag;
    }
  }
  map->family = params_.family;
  map->world_frame = params_.world_frame;
  map->reference_tag = params_.reference_tag;
  map->tags.clear();
  for (const auto& [id, T] : poses)
  {
    map->tags[id] = MapTag{id, params_.tag_size, T};
  }
  map->edges = map_edges;
  *unreachable = chain.unreachable;
  bounds->clear();
  for (const auto& [id, cov] : tagPoseCovariances(params_.reference_tag, graphEdges(edges, true), poses))
  {
    TagBound b;
    b.covariance = cov;
    b.translation = std::sqrt(std::max(0.0, cov.topLeftCorner<3, 3>().trace()));
    b.rotation = std::sqrt(std::max(0.0, cov.bottomRightCorner<3, 3>().trace()));
    (*bounds)[id] = b;
  }
  *gravity = estimateGravity(edges, map->tags, *bounds);
  map->gravity.reset();
  map->reference_depth.reset();
  if (gravity->ok)
  {
    map->gravity = MapGravity{gravity->down, std::max(gravity->sigma, 1e-6), gravity->frames};
    if (gravity->has_depth)
    {
      map->reference_depth = MapDepth{gravity->depth, std::max(gravity->depth_sigma, 1e-6)};
    }
  }
}

AddPairResult Registrar::addPair(int parent, int child, const std::vector<PairFrame>& frames)
{
  AddPairResult result;
  if (parent == child)
  {
    result.message = "parent_id and child_id are both " + std::to_string(parent) + ": register two different tags";
    return result;
  }
  // An existing edge of the same pair, either way round.
  std::vector<StoredEdge> edges = edges_;
  int existing = -1;
  for (std::size_t i = 0; i < edges.size(); ++i)
  {
    if ((edges[i].parent == parent && edges[i].child == child) ||
        (edges[i].parent == child && edges[i].child == parent))
    {
      existing = static_cast<int>(i);
    }
  }
  StoredEdge candidate;
  if (existing >= 0)
  {
    candidate = edges[existing];
    result.repeat = true;
    result.inverted_repeat = candidate.parent != parent;
    for (const PairFrame& f : frames)
    {
      candidate.frames.push_back(result.inverted_repeat ? swapped(f) : f);
    }
  }
  else
  {
    candidate.parent = parent;
    candidate.child = child;
    candidate.frames = frames;
  }
  if (candidate.frames.size() > params_.max_edge_frames)
  {
    result.message = "pair " + std::to_string(parent) + " -> " + std::to_string(child) + " would hold " +
                     std::to_string(candidate.frames.size()) + " frames, more than the " +
                     std::to_string(params_.max_edge_frames) +
                     " an edge keeps; it is registered well enough (or call reset and register it again)";
    return result;
  }
  const PairEstimate fresh = estimatePair(frames, params_.estimator);
  if (!fresh.ok)
  {
    result.estimate = fresh;
    result.message = fresh.error;
    return result;
  }
  if (existing >= 0)
  {
    // The new frames alone must agree with the stored edge (a moved tag would otherwise blur into the average).
    const PairEstimate& old = edges[existing].estimate;
    const Eigen::Isometry3d T_new = result.inverted_repeat ? invert(fresh.T_parent_child) : fresh.T_parent_child;
    const Matrix6d C_new = result.inverted_repeat ? invertedCovariance(fresh.T_parent_child, fresh.covariance_bound)
                                                  : fresh.covariance_bound;
    const auto inflation = [](const PairEstimate& e)
    {
      const double r = e.frame_bound_translation > 0.0 ? e.spread.translation_std / e.frame_bound_translation : 1.0;
      return std::max(1.0, r * r);
    };
    const Matrix6d C = old.covariance_bound * inflation(old) + C_new * inflation(fresh);
    const Vector6d d = toVector(invert(old.T_parent_child) * T_new);
    const double m = std::sqrt(std::max(0.0, d.dot(C.ldlt().solve(d))));
    if (!(m <= params_.repeat_max_mahalanobis))
    {
      result.estimate = fresh;
      result.message = "the new frames of " + std::to_string(parent) + " -> " + std::to_string(child) +
                       " disagree with its earlier registration by " + text::fixed(d.head<3>().norm() * 100.0, 2) +
                       " cm and " + text::fixed(d.tail<3>().norm() * kRadToDeg, 2) + " deg (" + text::fixed(m, 1) +
                       " standard deviations, limit " + text::fixed(params_.repeat_max_mahalanobis, 1) +
                       "); if a tag moved, call reset and register again, otherwise hold the camera still and retry";
      return result;
    }
  }
  candidate.estimate = estimatePair(candidate.frames, params_.estimator);
  if (!candidate.estimate.ok)
  {
    result.estimate = candidate.estimate;
    result.message = "the new frames of " + std::to_string(parent) + " -> " + std::to_string(child) +
                     " disagree with its earlier registration (" + candidate.estimate.error +
                     "); if a tag moved, call reset and register again";
    return result;
  }

  // Loop: were parent and child already connected (through other edges)?
  std::vector<StoredEdge> others;
  for (std::size_t i = 0; i < edges.size(); ++i)
  {
    if (static_cast<int>(i) != existing)
    {
      others.push_back(edges[i]);
    }
  }
  {
    std::vector<MapEdge> other_edges;
    for (const GraphEdge& ge : graphEdges(others, false))
    {
      other_edges.push_back(ge.edge);
    }
    const ChainResult from_parent = chainTagPoses(parent, other_edges);
    if (from_parent.T_world_tag.count(child))
    {
      // Poses relative to the parent from the previous graph (least squares when it has loops itself).
      std::map<int, Eigen::Isometry3d> poses = from_parent.T_world_tag;
      const std::vector<GraphEdge> weighted = graphEdges(others, false);
      if (params_.use_pose_graph && other_edges.size() + 1 > poses.size())
      {
        const PoseGraphResult g = optimisePoseGraph(parent, weighted, poses);
        if (g.ok)
        {
          poses = g.T_world_tag;
        }
      }
      MapEdge e;
      e.parent = parent;
      e.child = child;
      e.T_parent_child =
          result.inverted_repeat ? invert(candidate.estimate.T_parent_child) : candidate.estimate.T_parent_child;
      const Eigen::Isometry3d E = edgeResidual(e, poses);
      result.closes_loop = true;
      result.loop_translation_error = E.translation().norm();
      result.loop_rotation_error = rotationAngle(E.linear());
      const auto chain_cov = tagPoseCovariances(parent, graphEdges(others, true), poses);
      Matrix6d cov = result.inverted_repeat
                         ? invertedCovariance(candidate.estimate.T_parent_child, candidate.estimate.covariance_bound)
                         : candidate.estimate.covariance_bound;
      if (chain_cov.count(child))
      {
        cov += chain_cov.at(child);
      }
      result.loop_translation_bound = std::sqrt(std::max(0.0, cov.topLeftCorner<3, 3>().trace()));
      result.loop_rotation_bound = std::sqrt(std::max(0.0, cov.bottomRightCorner<3, 3>().trace()));
    }
  }

  if (existing >= 0)
  {
    edges[existing] = candidate;
  }
  else
  {
    edges.push_back(candidate);
  }
  TagMap map;
  std::set<int> unreachable;
  std::map<int, TagBound> bounds;
  PoseGraphResult graph;
  GravityEstimate gravity;
  recompute(edges, &map, &unreachable, &bounds, &graph, &gravity);

  // Commit.
  edges_ = edges;
  map_ = map;
  unreachable_ = unreachable;
  bounds_ = bounds;
  last_graph_ = graph;
  gravity_ = gravity;
  estimates_.clear();
  for (const StoredEdge& se : edges_)
  {
    estimates_.push_back(se.estimate);
  }

  result.ok = true;
  result.estimate = candidate.estimate;
  result.edge.parent = parent;
  result.edge.child = child;
  result.edge.frames = candidate.estimate.frames_used;
  result.edge.T_parent_child =
      result.inverted_repeat ? invert(candidate.estimate.T_parent_child) : candidate.estimate.T_parent_child;
  result.edge.translation_std = candidate.estimate.spread.translation_std;
  result.edge.rotation_std = candidate.estimate.spread.rotation_std;
  if (result.inverted_repeat)
  {
    result.estimate.T_parent_child = result.edge.T_parent_child;
    result.estimate.covariance_bound =
        invertedCovariance(candidate.estimate.T_parent_child, candidate.estimate.covariance_bound);
  }
  result.edge_frames = candidate.estimate.frames_used;
  result.frames_used = fresh.frames_used;

  std::ostringstream m;
  m << "registered " << parent << " -> " << child << " from " << fresh.frames_used << " of " << fresh.frames_total
    << " frames: distance " << text::fixed(result.edge.T_parent_child.translation().norm(), 4) << " m, spread "
    << text::fixed(fresh.spread.translation_std * 100.0, 3) << " cm / "
    << text::fixed(fresh.spread.rotation_std * kRadToDeg, 3) << " deg (bound of the average "
    << text::fixed(fresh.bound_translation * 100.0, 3) << " cm / " << text::fixed(fresh.bound_rotation * kRadToDeg, 3)
    << " deg)";
  if (result.repeat)
  {
    m << "; repeat" << (result.inverted_repeat ? " (inverted)" : "") << ": the edge now averages "
      << candidate.estimate.frames_used << " frames";
  }
  if (result.closes_loop)
  {
    m << "; loop closed: the pair disagrees with the rest of the map by "
      << text::fixed(result.loop_translation_error * 100.0, 3) << " cm and "
      << text::fixed(result.loop_rotation_error * kRadToDeg, 3) << " deg (expected about "
      << text::fixed(result.loop_translation_bound * 100.0, 3) << " cm, "
      << text::fixed(result.loop_rotation_bound * kRadToDeg, 3) << " deg)";
    if (result.loop_translation_error > 3.0 * result.loop_translation_bound + 0.01 ||
        result.loop_rotation_error > 3.0 * result.loop_rotation_bound + 0.0175)
    {
      m << "; that is large: re-register the pairs of the loop with the largest spread";
    }
    if (last_graph_.ok && last_graph_.iterations > 0)
    {
      m << "; pose graph spread it over the loop";
    }
  }
  m << "; " << map_.tags.size() << " tags connected to the reference tag " << params_.reference_tag;
  if (!unreachable_.empty())
  {
    m << " (" << unreachable_.size() << " registered but not connected yet)";
  }
  if (gravity_.ok)
  {
    m << "; gravity from " << gravity_.frames << " images (" << gravity_.rejected << " measurements gated out), "
      << text::fixed(gravity_.sigma * kRadToDeg, 3) << " deg (1 sigma)";
    if (gravity_.has_depth)
    {
      m << ", reference tag " << text::fixed(gravity_.depth, 3) << " m below the surface ("
        << text::fixed(gravity_.depth_sigma * 100.0, 1) << " cm)";
    }
  }
  result.message = m.str();
  return result;
}

}  // namespace tagloc
