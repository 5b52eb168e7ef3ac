#!/usr/bin/python3
"""Pipeline test: registration then localisation from the lab bags, through save_map and the saved file.

Plays the registration bag while the operator registers every pair in view, saves the map, checks it against the
ground-truth map, loads it into the localisation nodelet (~reload_map), plays the localisation bag and checks the
end-to-end trajectory error. Tolerances are <param>s of the test (see pipeline.test).
"""
import math
import os
import sys
import unittest

import numpy as np
import rospy
import rostest
import yaml

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
import tagloc_demo  # noqa: E402
import tagloc_evaluate as ev  # noqa: E402


def pose_matrix(p):
    T = np.eye(4)
    T[:3, :3] = ev.quat_to_rot(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
    T[:3, 3] = [p.position.x, p.position.y, p.position.z]
    return T


class PipelineTest(unittest.TestCase):
    def test_pipeline(self):
        fixtures = rospy.get_param("~fixtures")
        out = rospy.get_param("~out_dir")
        os.makedirs(out, exist_ok=True)
        map_path = os.path.join(out, "pipeline_map.yaml")
        if os.path.exists(map_path):
            os.remove(map_path)
        rate = float(rospy.get_param("~rate", 1.0))

        op, saved = tagloc_demo.run_registration(os.path.join(fixtures, "lab_registration.bag"), rate, map_path)
        self.assertTrue(saved.success, saved.message)
        self.assertTrue(os.path.exists(map_path))
        _, est, edges = ev.load_map(map_path)
        truth_meta, truth, _ = ev.load_map(os.path.join(fixtures, "lab_truth_map.yaml"))
        self.assertGreaterEqual(len(est), int(rospy.get_param("~min_tags")),
                                "registered tags %s; calls: %s" % (sorted(est), [(p, c, r.message) for p, c, r in op.results]))
        worst = ev.table3(est, truth, sorted(set(tuple(sorted(e)) for e in edges)))
        self.assertLessEqual(worst, float(rospy.get_param("~max_pair_distance_error")))

        res, rec = tagloc_demo.run_localisation(os.path.join(fixtures, "lab_localisation.bag"), rate, map_path)
        self.assertTrue(res.success, res.message)
        ids = set(est)
        n_view, n_pose, errs, rots, stray = 0, 0, [], [], []
        with rec.lock:
            for stamp, tp in rec.truth.items():
                in_view = sum(1 for i in rec.visible.get(stamp, []) if i in ids)
                e = rec.est.get(stamp)
                if in_view == 0:
                    if e is not None:  # a pose without a fully visible map tag: how far off is it?
                        stray.append(np.linalg.norm(pose_matrix(e.pose)[:3, 3] - pose_matrix(tp)[:3, 3]))
                    continue
                n_view += 1
                if e is None:
                    continue
                n_pose += 1
                Tt, Te = pose_matrix(tp), pose_matrix(e.pose)
                errs.append(np.linalg.norm(Te[:3, 3] - Tt[:3, 3]))
                rots.append(ev.rot_angle(Tt[:3, :3].T @ Te[:3, :3]))
        self.assertGreater(n_view, 100, "the bag has too few frames with a map tag")
        errs, rots = np.array(errs), np.array(rots)
        rms = math.sqrt(np.mean(errs ** 2)) if len(errs) else float("inf")
        rot_rms = math.sqrt(np.mean(rots ** 2)) if len(rots) else float("inf")
        localised = n_pose / float(n_view)
        print("pipeline: %d frames with a map tag, %d poses (%.1f %%), RMS %.2f cm, max %.2f cm, rotation RMS %.3f deg, "
              "%d poses without a fully visible map tag (largest error %.2f cm)"
              % (n_view, n_pose, 100 * localised, 100 * rms, 100 * errs.max(), rot_rms, len(stray),
                 100 * max(stray, default=0.0)))
        self.assertGreaterEqual(localised, float(rospy.get_param("~min_localised")))
        self.assertLessEqual(rms, float(rospy.get_param("~max_rms")))
        self.assertLessEqual(errs.max(), float(rospy.get_param("~max_error")))
        self.assertLessEqual(rot_rms, float(rospy.get_param("~max_rotation_rms_deg")))
        self.assertEqual(int(np.sum(rots > 90.0)), 0, "180-degree flips")
        # Without a fully visible map tag there is nothing to localise from: a pose there is an error, unless a tag
        # at the image border was still detected, and then it must be as good as the others.
        self.assertLessEqual(len(stray), int(rospy.get_param("~max_stray_poses", 0)),
                             "%d poses without a fully visible map tag" % len(stray))
        self.assertLessEqual(max(stray, default=0.0), float(rospy.get_param("~max_error")), "stray pose errors")


if __name__ == "__main__":
    rospy.init_node("tagloc_pipeline_check")
    rostest.rosrun("tagloc_bringup", "pipeline", PipelineTest)
