#!/usr/bin/python3
"""tagloc demo sequencer: runs registration then localisation from the synthetic bags, in one ROS graph.

Phase 1 plays the registration bag (rosbag play --clock) while tagloc_operator registers every pair in view, then
saves the map. Phase 2 points the localisation nodelet at that map (rosparam + ~reload_map), plays the localisation
bag and records the estimated poses beside the ground truth. Results go to ~out_dir:
  registration.csv   one row per register_pair call
  trajectory.csv     one row per image: stamp, true pose, estimated pose (if any), its covariance diagonal,
                     the number of map tags fully in view (from the ground truth)
Then it exits, which ends demo.launch (required="true").

Parameters (private): ~registration_bag, ~localisation_bag, ~map_path, ~out_dir (strings), ~rate (bag play rate,
default 1.0), ~localisation_ns (/tagloc_localisation).
"""
import csv
import os
import subprocess
import sys
import threading
import time

import rospy
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from std_srvs.srv import Trigger
from tagloc_msgs.msg import TagDetectionArray

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tagloc_operator import Operator  # noqa: E402


def play(bag, rate, label):
    """Plays a bag with --clock and shows progress until it ends; returns rosbag's exit code."""
    cmd = ["rosbag", "play", "--clock", "-q", "-r", str(rate), bag]
    rospy.loginfo("%s: %s", label, " ".join(cmd))
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
    start = time.time()
    while proc.poll() is None and not rospy.is_shutdown():
        time.sleep(0.5)
    if proc.poll() is None:
        proc.terminate()
        proc.wait()
    rospy.loginfo("%s: bag done in %.1f s (wall)", label, time.time() - start)
    return proc.returncode


class Recorder:
    def __init__(self, ns):
        self.lock = threading.Lock()
        self.truth, self.est, self.visible = {}, {}, {}
        self.subs = [
            rospy.Subscriber("/ground_truth/base_pose", PoseStamped, self._truth, queue_size=100),
            rospy.Subscriber(ns + "/pose", PoseWithCovarianceStamped, self._est, queue_size=100),
            rospy.Subscriber("/ground_truth/detections", TagDetectionArray, self._visible, queue_size=100),
        ]

    def _truth(self, m):
        with self.lock:
            self.truth[m.header.stamp.to_nsec()] = m.pose

    def _est(self, m):
        with self.lock:
            self.est[m.header.stamp.to_nsec()] = m.pose

    def _visible(self, m):
        with self.lock:
            self.visible[m.header.stamp.to_nsec()] = [d.id for d in m.detections]

    def write(self, path, map_ids):
        def pose_cols(p):
            return [p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y, p.orientation.z,
                    p.orientation.w]

        with self.lock, open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["stamp", "tx", "ty", "tz", "tqx", "tqy", "tqz", "tqw", "has_pose", "ex", "ey", "ez", "eqx",
                        "eqy", "eqz", "eqw", "var_x", "var_y", "var_z", "var_rx", "var_ry", "var_rz",
                        "map_tags_in_view"])
            for stamp in sorted(self.truth):
                row = ["%.9f" % (stamp * 1e-9)] + pose_cols(self.truth[stamp])
                e = self.est.get(stamp)
                if e is not None:
                    row += [1] + pose_cols(e.pose) + [e.covariance[i * 7] for i in range(6)]
                else:
                    row += [0] + [""] * 13
                row.append(sum(1 for i in self.visible.get(stamp, []) if i in map_ids))
                w.writerow(row)
        return len(self.truth), len(self.est)


def run_registration(reg_bag, rate, map_path, out_dir=None):
    """Phase 1: plays the registration bag while the operator registers every pair in view, then saves the map.

    Returns (operator, save_map response)."""
    op = Operator()
    play(reg_bag, rate, "registration")
    deadline = time.time() + 30.0
    while not op.idle() and time.time() < deadline and not rospy.is_shutdown():
        time.sleep(0.2)
    if out_dir:
        with open(os.path.join(out_dir, "registration.csv"), "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["parent", "child", "success", "frames", "x", "y", "z", "qx", "qy", "qz", "qw",
                        "translation_std", "rotation_std", "message"])
            for parent, child, r in op.results:
                p, q = r.child_in_parent.position, r.child_in_parent.orientation
                w.writerow([parent, child, int(r.success), r.frames_used, p.x, p.y, p.z, q.x, q.y, q.z, q.w,
                            r.translation_std, r.rotation_std, r.message])
    return op, op.save(map_path)


def run_localisation(loc_bag, rate, map_path, loc_ns="/tagloc_localisation"):
    """Phase 2: loads map_path into the localisation nodelet (rosparam + ~reload_map), plays the localisation bag.

    Returns (reload_map response, Recorder or None when the map did not load)."""
    loc_ns = loc_ns.rstrip("/")
    rospy.set_param(loc_ns + "/map_path", map_path)
    rospy.wait_for_service(loc_ns + "/reload_map", timeout=30.0)
    res = rospy.ServiceProxy(loc_ns + "/reload_map", Trigger)()
    rospy.loginfo("reload_map: %s", res.message)
    if not res.success:
        return res, None
    rec = Recorder(loc_ns)
    play(loc_bag, rate, "localisation")
    time.sleep(1.0)  # the last poses are still on their way
    return res, rec


def map_ids(map_path):
    import yaml

    with open(map_path) as f:
        return {t["id"] for t in yaml.safe_load(f)["tags"]}


def main():
    rospy.init_node("tagloc_demo")
    reg_bag = rospy.get_param("~registration_bag")
    loc_bag = rospy.get_param("~localisation_bag")
    map_path = rospy.get_param("~map_path")
    out_dir = rospy.get_param("~out_dir")
    rate = float(rospy.get_param("~rate", 1.0))
    loc_ns = rospy.get_param("~localisation_ns", "/tagloc_localisation")
    os.makedirs(out_dir, exist_ok=True)

    rospy.loginfo("phase 1/2: registration from %s", reg_bag)
    _, saved = run_registration(reg_bag, rate, map_path, out_dir)
    if not saved.success:
        rospy.logfatal("the map was not saved: %s", saved.message)
        sys.exit(1)
    rospy.loginfo("phase 2/2: localisation from %s with %s", loc_bag, map_path)
    res, rec = run_localisation(loc_bag, rate, map_path, loc_ns)
    if rec is None:
        rospy.logfatal("localisation could not load the map: %s", res.message)
        sys.exit(1)
    n_truth, n_est = rec.write(os.path.join(out_dir, "trajectory.csv"), map_ids(map_path))
    rospy.loginfo("localisation: %d poses for %d images; results in %s", n_est, n_truth, out_dir)
    rospy.signal_shutdown("demo done")


if __name__ == "__main__":
    main()
