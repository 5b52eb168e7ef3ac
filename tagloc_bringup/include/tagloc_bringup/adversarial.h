/**
 * @file adversarial.h
 * @brief Seeded camera paths that provoke the failures a per-image tag localiser is prone to (ROS-free).
 *
 * Each seed makes one episode of three parts, each checked against the scene's exact geometry before it is kept:
 *  1. a single-tag streak: one far tag (2.5-4 m) seen within 10 deg of its normal, no other tag fully visible,
 *     drifting slowly for `streak` seconds (the planar pose of such a tag is ambiguous);
 *  2. a second tag entering the view: a move to a pose where that tag and a second usable one (<= 60 deg, >= 25 px)
 *     are fully visible, then a short dwell;
 *  3. a grazing far tag beside a near one: a near tag at 1.5-2 m, 15-30 deg off its normal, and a far tag 55-75 deg
 *     off its normal and 20-40 px large, both fully visible, with a slow drift.
 * The episodes of seeds first .. first + count - 1 are joined by moves into one localisation path (waypoints of the
 * scene's C1 spline, no sway). Camera positions stay inside the scene's registration reach box.
 */
#pragma once

#include <string>
#include <vector>

#include "tagloc_bringup/scene.h"

namespace tagloc
{
namespace sim
{
struct AdversarialOptions
{
  unsigned first_seed = 1;
  unsigned count = 20;
  double streak = 3.0;      ///< s of the single-tag streak
  double enter = 2.0;       ///< s of the move that brings the second tag in
  double dwell = 1.0;       ///< s on the two-tag view
  double move = 1.5;        ///< s of the move to the grazing view (and between episodes)
  double grazing = 1.5;     ///< s on the grazing view
  double margin_px = 12.0;  ///< image border kept free for "fully visible"
};

/// The parts of one episode as planned (scene frame), for reports.
struct AdversarialEpisode
{
  unsigned seed = 0;
  double t_start = 0.0;  ///< s from the path's start
  int streak_tag = -1;
  double streak_distance = 0.0;  ///< m
  double streak_angle = 0.0;     ///< rad
  int second_tag = -1;
  int near_tag = -1;
  int grazing_tag = -1;
  double grazing_angle = 0.0;    ///< rad
  double grazing_size_px = 0.0;  ///< px
};

/**
 * @brief Replaces the scene's localisation path with the adversarial episodes of the given seeds.
 * @param episodes the plan, one per seed whose episode was found (a seed without a valid plan is skipped)
 * @param error set when no episode at all could be planned (the scene has no tag that allows one)
 * @return false on error
 */
bool makeAdversarialPath(Scene* scene, const AdversarialOptions& options, std::vector<AdversarialEpisode>* episodes,
                         std::string* error);

}  // namespace sim
}  // namespace tagloc
