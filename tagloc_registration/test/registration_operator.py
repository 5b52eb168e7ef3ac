#!/usr/bin/env python3
"""rostest operator for the lab registration bag.

Plays the operator of the paper's step 2: watches /sim/pair_in_view and calls ~register_pair once per dwell when a
pair is settled in view, then ~save_map, and compares the saved map with the ground truth (`~truth_map`). Also
checks: a pair not in view fails within its timeout, an unwritable path keeps the previous map, a repeated
(inverted) pair is accepted and refines its edge. Prints the paper's Table 3 for our map, per-tag 6-DoF errors
relative to the reference tag, the loop-closure error and the Cramer-Rao style bounds.

Parameters (private, tolerances as <test> params):
  ~truth_map (str), ~map_path (str, where save_map writes), ~service_ns (str, /tagloc_registration)
  ~distance_tolerance (m, 0.005): every consecutive tag-to-tag distance vs the truth
  ~max_tag_translation_error (m, 0.03), ~max_tag_rotation_error (rad, 0.0175): per-tag 6-DoF error
  ~max_error_over_bound (4.0) and ~bound_floor_translation (m, 0.002), ~bound_floor_rotation (rad, 0.001): every
      tag's error must stay below this many Cramer-Rao sigmas plus the floor (the bound must mean something)
  ~max_registration_bag_time (s, 30.0): first call to the last accepted pair, in bag time
  ~expected_pairs (int, 10): dwells to register (consecutive pairs and the loop)
  ~absent_pair ([int, int], [2, 7]) and ~absent_timeout (s, 0.5): the pair never in view
  ~first_min_frames (int, 10) and ~repeat_min_frames (int, 8): the first pair is registered with fewer frames than
      the default so that its inverted repeat fits in the same dwell (22 frames at the fixture's 10 Hz)
  Every call's timeout is the dwell time left plus ~timeout_margin (s, 0.3), so a failed call cannot eat the next
  dwell.
  ~wall_timeout (s, 180): bound on the whole session in wall time
  ~min_detections_fraction (0.3): ~detections must come for at least this fraction of the bag's images (every
      frame during a call, ~preview_rate between calls)
  ~min_settled_id_match (0.95): fraction of the frames with the camera settled on a pair whose detected ids are
      exactly the fully visible ones of the ground truth (the moving frames are blurred: reported only)
  ~in_map_lag (s, 0.5): in_map is checked on images stamped before the call that connects the tag or this long after
  ~scene_file (str, optional): the scene (tagloc_scene/1, z up) whose reference tag gives the true gravity in the
      world frame; with it the saved map must carry gravity within ~max_gravity_error (rad, 0.0035) and
      ~max_gravity_error_over_sigma (4.0) sigmas, gravity_frames >= ~min_gravity_frames (100), and, with
      ~surface_depth (m, the depth of the scene's z = 0), reference_depth within ~max_depth_error (m, 0.02) and
      4 sigmas. Without it the map must have no gravity and no reference_depth (no IMU: the map as without one).
  ~max_median_corner_error (px, 0.3), ~max_median_position_error (fraction of the distance, 0.005),
      ~max_median_rotation_error (rad, 0.0087): ~detections corners and tag poses against the ground truth
The live ~detections are recorded all along and checked against the images (stamps, frame) and the ground truth
(/ground_truth/detections: the ids of the fully visible tags), and their used / in_map flags against the calls.
"""
import math
import os
import shutil
import sys
import tempfile
import threading
import time
import unittest

import numpy as np
import rospy
import rostest
import yaml
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray
from sensor_msgs.msg import Image
from tagloc_msgs.msg import PairInView, TagDetectionArray
from tagloc_msgs.srv import RegisterPair, RegisterPairRequest, SaveMap, SaveMapRequest

PKG = "tagloc_registration"


def quat_to_matrix(q):
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_matrix(entry):
    T = np.eye(4)
    p, o = entry["position"], entry["orientation"]
    T[:3, :3] = quat_to_matrix((o["x"], o["y"], o["z"], o["w"]))
    T[:3, 3] = (p["x"], p["y"], p["z"])
    return T


def rotation_angle(R):
    return math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))


def invert(T):
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def detection_geometry(d):
    """Corners (4x2 pixels), the tag's position in the camera (m) and its quaternion, of a TagDetection."""
    o = d.pose.orientation
    return (np.array([[c.x, c.y] for c in d.corners]), np.array([d.pose.position.x, d.pose.position.y,
                                                                   d.pose.position.z]), (o.x, o.y, o.z, o.w))


def load_map(path):
    with open(path) as f:
        data = yaml.safe_load(f)
    tags = {int(t["id"]): pose_matrix(t) for t in data["tags"]}
    edges = [(int(e["parent"]), int(e["child"]), int(e.get("frames", 0)), pose_matrix(e)) for e in data["edges"]]
    return data, tags, edges


class Session:
    """Runs the operator once (bag playback is one-shot) and keeps what the tests check."""

    def __init__(self):
        self.ns = rospy.get_param("~service_ns", "/tagloc_registration")
        self.map_path = rospy.get_param("~map_path")
        self.expected_pairs = int(rospy.get_param("~expected_pairs", 10))
        self.absent_pair = [int(i) for i in rospy.get_param("~absent_pair", [2, 7])]
        self.absent_timeout = float(rospy.get_param("~absent_timeout", 0.5))
        self.repeat_min_frames = int(rospy.get_param("~repeat_min_frames", 6))
        self.first_min_frames = int(rospy.get_param("~first_min_frames", 10))
        self.timeout_margin = float(rospy.get_param("~timeout_margin", 0.3))
        self.last_pair_wall = None
        self.wall_timeout = float(rospy.get_param("~wall_timeout", 180.0))
        self.lock = threading.Lock()
        self.latest = None
        self.clock = None
        self.report = None
        self.calls = []  # (pair, response, bag start, bag end)
        self.all_calls = []  # every register_pair call: (parent, child, min_frames asked, response, bag start, end)
        self.absent = None
        self.repeat = None
        self.unwritable = None
        self.first_save = None
        self.final_save = None
        self.errors = []
        # Live view: ~detections, the images and the ground truth, keyed by stamp (ns).
        self.detections = []  # (stamp ns, frame_id, [(id, used, in_map)], {id: detection_geometry})
        self.image_stamps = {}  # stamp ns -> frame_id
        self.truth_ids = {}  # stamp ns -> {fully visible id: detection_geometry}
        self.pair_at = {}  # stamp ns -> (parent, child, settled)
        rospy.Subscriber(self.ns + "/detections", TagDetectionArray, self.on_detections, queue_size=1000)
        rospy.Subscriber("/camera/image_raw", Image, self.on_image, queue_size=1000, buff_size=2 ** 26)
        rospy.Subscriber("/ground_truth/detections", TagDetectionArray, self.on_truth, queue_size=1000)
        rospy.Subscriber("/sim/pair_in_view", PairInView, self.on_pair, queue_size=10)
        rospy.Subscriber("/clock", Clock, self.on_clock, queue_size=10)
        rospy.Subscriber(self.ns + "/report", String, self.on_report, queue_size=1)

    def on_pair(self, msg):
        with self.lock:
            self.latest = msg
            self.last_pair_wall = time.monotonic()
            self.pair_at[msg.header.stamp.to_nsec()] = (msg.parent_id, msg.child_id, msg.settled)

    def on_detections(self, msg):
        with self.lock:
            self.detections.append((msg.header.stamp.to_nsec(), msg.header.frame_id,
                                    [(d.id, d.used, d.in_map) for d in msg.detections],
                                    {d.id: detection_geometry(d) for d in msg.detections}))

    def on_image(self, msg):
        with self.lock:
            self.image_stamps[msg.header.stamp.to_nsec()] = msg.header.frame_id

    def on_truth(self, msg):
        with self.lock:
            self.truth_ids[msg.header.stamp.to_nsec()] = {d.id: detection_geometry(d) for d in msg.detections}

    def on_clock(self, msg):
        with self.lock:
            self.clock = msg.clock.to_sec()

    def on_report(self, msg):
        with self.lock:
            self.report = msg.data

    def now(self):
        with self.lock:
            return self.clock

    def wait(self, predicate, deadline, what):
        while time.monotonic() < deadline and not rospy.is_shutdown():
            if predicate():
                return True
            time.sleep(0.005)
        self.errors.append("timed out (wall) waiting for " + what)
        return False

    def call_register(self, parent, child, min_frames=0, timeout=0.0):
        t0 = self.now()
        res = self.register(RegisterPairRequest(parent_id=parent, child_id=child, min_frames=min_frames,
                                                timeout=timeout))
        t1 = self.now()
        self.all_calls.append((parent, child, min_frames, res, t0, t1))
        return res, t0, t1

    def run(self):
        deadline = time.monotonic() + self.wall_timeout
        try:
            rospy.wait_for_service(self.ns + "/register_pair", timeout=30.0)
            rospy.wait_for_service(self.ns + "/save_map", timeout=30.0)
        except rospy.ROSException as ex:
            self.errors.append(str(ex))
            return
        self.register = rospy.ServiceProxy(self.ns + "/register_pair", RegisterPair)
        self.save = rospy.ServiceProxy(self.ns + "/save_map", SaveMap)
        if not self.wait(lambda: self.now() is not None and self.latest is not None, deadline, "the bag (/clock)"):
            return

        done_dwells = set()
        current = None
        registered = set()
        while len(self.calls) < self.expected_pairs and time.monotonic() < deadline and not rospy.is_shutdown():
            with self.lock:
                msg = self.latest
                quiet = time.monotonic() - self.last_pair_wall
            if quiet > 3.0:
                break  # the bag has ended
            if msg is None or msg.child_id < 0 or not msg.settled:
                current = None
                time.sleep(0.002)
                continue
            dwell = (msg.parent_id, msg.child_id, round(msg.header.stamp.to_sec() + msg.dwell_remaining, 1))
            key = (msg.parent_id, msg.child_id)
            if current == key or dwell in done_dwells:
                time.sleep(0.002)
                continue
            current = key
            done_dwells.add(dwell)
            first = not self.calls
            res, t0, t1 = self.call_register(msg.parent_id, msg.child_id,
                                             min_frames=self.first_min_frames if first else 0,
                                             timeout=msg.dwell_remaining + self.timeout_margin)
            self.calls.append((key, res, t0, t1))
            rospy.loginfo("register_pair %d -> %d: %s %s", key[0], key[1], res.success, res.message)
            if res.success:
                registered.add(key)
            if len(self.calls) == 1 and res.success:
                # Register the first pair again, inverted, in the same dwell: accepted, refines the edge.
                self.first_save = self.save(SaveMapRequest(path=self.map_path))
                with open(self.map_path) as f:
                    self.first_map_text = f.read()
                with self.lock:
                    left = self.latest.dwell_remaining if self.latest.settled else 0.0
                rres, r0, r1 = self.call_register(key[1], key[0], min_frames=self.repeat_min_frames,
                                                  timeout=left + self.timeout_margin)
                self.repeat = (rres, r1 - r0)
                rospy.loginfo("repeat %d -> %d: %s %s", key[1], key[0], rres.success, rres.message)
            if len(self.calls) == 1:
                # A pair never in view fails within its timeout (while the camera moves to the next pair).
                ares, a0, a1 = self.call_register(self.absent_pair[0], self.absent_pair[1],
                                                  timeout=self.absent_timeout)
                self.absent = (ares, a1 - a0)
                rospy.loginfo("absent pair %s: %s %s", self.absent_pair, ares.success, ares.message)
        if len(self.calls) < self.expected_pairs:
            self.errors.append("only %d of %d pairs were in view before the bag ended" %
                               (len(self.calls), self.expected_pairs))

        # An unwritable path: the save fails, says why, the previous map stays.
        if os.geteuid() == 0:
            bad = "/proc/tagloc_unwritable/map.yaml"  # root ignores permissions: /proc refuses new files
        else:
            self.readonly = tempfile.mkdtemp(prefix="tagloc_ro_")
            os.chmod(self.readonly, 0o555)
            bad = os.path.join(self.readonly, "map.yaml")
        self.unwritable = self.save(SaveMapRequest(path=bad))
        self.unwritable_path = bad
        with open(self.map_path) as f:
            self.after_unwritable_text = f.read()
        self.final_save = self.save(SaveMapRequest(path=self.map_path))
        self.wait(lambda: self.report is not None and "tags:" in self.report, time.monotonic() + 5.0, "~report")
        # The live view, as a late subscriber sees it (both latched).
        self.tf_static = None
        self.markers = None
        received = []  # /tf_static has several latched publishers (the camera mount too): keep every message
        sub = rospy.Subscriber("/tf_static", TFMessage, lambda m: received.append(m), queue_size=10)
        self.wait(lambda: any(t.child_frame_id.startswith("tag_") for m in list(received) for t in m.transforms),
                  time.monotonic() + 5.0, "tag frames on /tf_static")
        sub.unregister()
        self.tf_static = [m for m in received if any(t.child_frame_id.startswith("tag_") for t in m.transforms)]
        try:
            self.markers = rospy.wait_for_message(self.ns + "/markers", MarkerArray, timeout=5.0)
        except rospy.ROSException as ex:
            self.errors.append("live view: " + str(ex))


SESSION = None


def session():
    global SESSION
    if SESSION is None:
        SESSION = Session()
        SESSION.run()
    return SESSION


class LabRegistration(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.s = session()
        cls.truth_path = rospy.get_param("~truth_map")
        _, cls.truth, _ = load_map(cls.truth_path)

    def test_0_session(self):
        self.assertEqual(self.s.errors, [])

    def test_1_absent_pair_fails_within_timeout(self):
        self.assertIsNotNone(self.s.absent, "the session did not get that far")
        res, elapsed = self.s.absent
        self.assertFalse(res.success, res.message)
        self.assertIn("not seen", res.message)
        self.assertGreaterEqual(elapsed, self.s.absent_timeout - 0.15)
        self.assertLess(elapsed, self.s.absent_timeout + 0.5)  # bag time, one frame period or so after it

    def test_2_all_pairs_registered(self):
        failed = [(k, r.message) for k, r, _, _ in self.s.calls if not r.success]
        self.assertEqual(failed, [])
        self.assertEqual(len(self.s.calls), self.s.expected_pairs)
        for _, r, _, _ in self.s.calls:
            self.assertGreaterEqual(r.frames_used, 5)
        # The last pair closes the loop and says by how much it disagrees.
        self.assertIn("loop closed", self.s.calls[-1][1].message)

    def test_3_repeat_refines_the_edge(self):
        self.assertIsNotNone(self.s.repeat, "the first pair was not registered")
        res, _ = self.s.repeat
        self.assertTrue(res.success, res.message)
        self.assertIn("repeat (inverted)", res.message)
        first = self.s.calls[0]
        _, _, edges = load_map(self.s.map_path)
        e = [e for e in edges if {e[0], e[1]} == set(first[0])]
        self.assertEqual(len(e), 1, "the repeat must not add an edge")
        self.assertGreater(e[0][2], first[1].frames_used)  # more frames averaged

    def test_4_unwritable_path_keeps_the_old_map(self):
        self.assertTrue(self.s.first_save.success, self.s.first_save.message)
        self.assertFalse(self.s.unwritable.success)
        self.assertIn(self.s.unwritable_path, self.s.unwritable.message)
        self.assertFalse(os.path.exists(self.s.unwritable_path))
        # The file saved before is untouched by the failed save.
        self.assertEqual(self.s.after_unwritable_text, self.s.first_map_text)

    def test_5_registration_time(self):
        ok = [c for c in self.s.calls if c[1].success]
        self.assertTrue(ok)
        limit = float(rospy.get_param("~max_registration_bag_time", 30.0))
        span = ok[-1][3] - self.s.calls[0][2]
        print("\nwhole registration (first call to last accepted pair): %.2f s of bag time" % span)
        self.assertLess(span, limit)

    def test_7_live_view(self):
        _, tags, edges = load_map(self.s.map_path)
        # One message (one broadcaster, one vector) carries every tag.
        self.assertEqual(len(self.s.tf_static), 1)
        mine = [t for t in self.s.tf_static[0].transforms if t.child_frame_id.startswith("tag_")]
        self.assertEqual(sorted(t.child_frame_id for t in mine), sorted("tag_%d" % i for i in tags))
        for t in mine:
            self.assertEqual(t.header.frame_id, "map")
            T = tags[int(t.child_frame_id[4:])]
            p = t.transform.translation
            self.assertAlmostEqual(p.x, T[0, 3], places=6)
            self.assertAlmostEqual(p.y, T[1, 3], places=6)
            self.assertAlmostEqual(p.z, T[2, 3], places=6)
        self.assertIsNotNone(self.s.markers)
        kinds = [m.type for m in self.s.markers.markers if m.action == Marker.ADD]
        self.assertEqual(kinds.count(Marker.CUBE), len(tags))
        self.assertEqual(kinds.count(Marker.TEXT_VIEW_FACING), len(tags))
        self.assertEqual(kinds.count(Marker.LINE_LIST), len(edges))

    def test_8_live_detections(self):
        s = self.s
        with s.lock:
            detections = list(s.detections)
            images = dict(s.image_stamps)
            truth = dict(s.truth_ids)
            pair_at = dict(s.pair_at)
        self.assertTrue(images, "no images received by the test")
        # Every message is the image of the same stamp, in its frame, and there are enough of them. (The test may
        # connect to the bag after the nodelet: messages before its first image are left out.)
        detections = [d for d in detections if min(images) <= d[0] <= max(images)]
        stamps = [d[0] for d in detections]
        self.assertEqual(sorted(set(stamps)), sorted(stamps), "one ~detections per image")
        unknown = [st for st in stamps if st not in images]
        self.assertEqual(unknown, [], "~detections stamps that are no image's stamp")
        self.assertEqual([d for d in detections if d[1] != images.get(d[0], d[1])], [])
        min_fraction = float(rospy.get_param("~min_detections_fraction", 0.3))
        print("\n~detections: %d messages for %d images" % (len(detections), len(images)))
        self.assertGreaterEqual(len(detections), min_fraction * len(images))

        # Detected ids against the fully visible ones of the ground truth; the geometry of each against the truth.
        stats = {"settled": [0, 0], "moving": [0, 0]}
        mismatches = []
        corner_err, position_err, rotation_err = [], [], []
        for st, _, dets, geometry in detections:
            if st not in truth:
                continue
            ids = set(d[0] for d in dets)
            p = pair_at.get(st)
            kind = "settled" if p and p[2] else "moving"
            stats[kind][1] += 1
            if ids == set(truth[st]):
                stats[kind][0] += 1
            else:
                mismatches.append("%s %.1f s: detected %s, fully visible %s" % (kind, st * 1e-9, sorted(ids),
                                                                                sorted(truth[st])))
            if kind != "settled":
                continue
            for i in ids & set(truth[st]):
                c, t, q = geometry[i]
                tc, tt, tq = truth[st][i]
                corner_err.append(np.max(np.linalg.norm(c - tc, axis=1)))
                position_err.append(np.linalg.norm(t - tt) / np.linalg.norm(tt))
                rotation_err.append(rotation_angle(quat_to_matrix(q).T @ quat_to_matrix(tq)))
        print("ids == the fully visible ones of the ground truth: settled %d of %d frames, moving %d of %d" % (
            stats["settled"][0], stats["settled"][1], stats["moving"][0], stats["moving"][1]))
        for m in mismatches:
            print("  " + m)
        min_settled = float(rospy.get_param("~min_settled_id_match", 0.95))
        self.assertGreater(stats["settled"][1], 0)
        self.assertGreaterEqual(stats["settled"][0], min_settled * stats["settled"][1])
        self.assertTrue(corner_err)
        print("settled frames, %d detections: corner error median %.3f / max %.3f px, position error median %.2f / max "
              "%.2f %% of the distance, rotation median %.2f / max %.2f deg" % (
                  len(corner_err), np.median(corner_err), np.max(corner_err), 100 * np.median(position_err),
                  100 * np.max(position_err), math.degrees(np.median(rotation_err)),
                  math.degrees(np.max(rotation_err))))
        self.assertLess(np.median(corner_err), float(rospy.get_param("~max_median_corner_error", 0.3)))
        self.assertLess(np.median(position_err), float(rospy.get_param("~max_median_position_error", 0.005)))
        self.assertLess(np.median(rotation_err), float(rospy.get_param("~max_median_rotation_error", 0.0087)))
        # Between calls: the preview rate (bag time; the bag is played at its own speed).
        windows = [(t0, t1) for _, _, _, _, t0, t1 in s.all_calls]
        idle = [d for d in detections if not any(t0 <= d[0] * 1e-9 <= t1 for t0, t1 in windows)]
        idle_images = [st for st in images if not any(t0 <= st * 1e-9 <= t1 for t0, t1 in windows)]
        period = float(np.median(np.diff(sorted(images)))) * 1e-9 if len(images) > 1 else 0.0
        if idle_images and period > 0.0:
            print("between calls: %d ~detections for %d images (%.1f Hz over %.1f s of bag time)" % (
                len(idle), len(idle_images), len(idle) / (len(idle_images) * period), len(idle_images) * period))

        # used: exactly the two tags of a call, in as many frames as the calls collected.
        min_frames_default = int(rospy.get_param(s.ns + "/min_frames", 15))
        used_frames = {}
        for st, _, dets, _ in detections:
            used = frozenset(d[0] for d in dets if d[1])
            if used:
                used_frames[used] = used_frames.get(used, 0) + 1
        expected, at_most = {}, {}
        for parent, child, min_frames, res, _, _ in s.all_calls:
            key = frozenset((parent, child))
            n = min_frames if min_frames > 0 else min_frames_default
            if res.success:
                expected[key] = expected.get(key, 0) + n
            else:
                at_most[key] = at_most.get(key, 0) + n - 1  # a failed call may have collected a few frames
        print("frames with the pair used: %s; the calls collected %s (+ at most %s from failed calls)" % (
            {tuple(sorted(k)): v for k, v in used_frames.items()}, {tuple(sorted(k)): v for k, v in expected.items()},
            {tuple(sorted(k)): v for k, v in at_most.items()}))
        for key, n in used_frames.items():
            self.assertEqual(len(key), 2, "used tags %s: not a pair" % sorted(key))
            self.assertIn(key, set(expected) | set(at_most), "used tags %s: no call for them" % sorted(key))
            self.assertGreaterEqual(n, expected.get(key, 0), "pair %s" % sorted(key))
            self.assertLessEqual(n, expected.get(key, 0) + at_most.get(key, 0), "pair %s" % sorted(key))
        for key, n in expected.items():
            self.assertIn(key, used_frames, "pair %s: no frame flagged used" % sorted(key))

        # in_map: a tag is in the map from the end of the call that connected it to the reference tag. The flag is
        # computed when the image is processed, shortly after its stamp: images stamped during the call or less than
        # ~in_map_lag (s of bag time) after it are not checked.
        lag = float(rospy.get_param("~in_map_lag", 0.5))
        ref = int(rospy.get_param(s.ns + "/reference_tag", 0))
        connected, connected_by = {ref}, {}
        for parent, child, _, res, t0, t1 in s.all_calls:
            if res.success and (parent in connected) != (child in connected):
                new = child if parent in connected else parent
                connected.add(new)
                connected_by[new] = (t0, t1)
        wrong = []
        for st, _, dets, _ in detections:
            t = st * 1e-9
            for i, _, in_map in dets:
                if i == ref:
                    should = True
                elif i not in connected_by:
                    should = False
                elif t < connected_by[i][0]:
                    should = False
                elif t > connected_by[i][1] + lag:
                    should = True
                else:
                    continue  # stamped during the call that connects it
                if in_map != should:
                    wrong.append("tag %d at %.1f s: in_map %s" % (i, t, in_map))
        self.assertEqual(wrong, [])

    def test_6_map_matches_truth(self):
        self.assertTrue(self.s.final_save.success, self.s.final_save.message)
        data, tags, edges = load_map(self.s.map_path)
        ref = int(data["reference_tag"])
        truth = self.truth
        report = yaml.safe_load(self.s.report) if self.s.report else {}
        bounds = {int(t["id"]): t for t in report.get("tags", [])}
        ebounds = {(int(e["parent"]), int(e["child"])): e for e in report.get("edges", [])}
        dist_tol = float(rospy.get_param("~distance_tolerance", 0.005))
        max_t = float(rospy.get_param("~max_tag_translation_error", 0.03))
        max_r = float(rospy.get_param("~max_tag_rotation_error", 0.0175))
        k_bound = float(rospy.get_param("~max_error_over_bound", 4.0))
        floor_t = float(rospy.get_param("~bound_floor_translation", 0.002))
        floor_r = float(rospy.get_param("~bound_floor_rotation", 0.001))

        lines = ["", "Table 3 (tagloc, bundled lab scene): relative position between consecutive registered tags",
                 "%-12s %12s %12s %14s %8s %7s %5s %11s %12s %12s" % (
                     "IDs", "truth [m]", "ours [m]", "|diff| [cm]", "e [%]", "frames", "alt", "bound [cm]",
                     "spread [cm]", "1-frame CRB")]
        failures = []
        for key, res, _, _ in self.s.calls:
            i, j = key
            if i not in tags or j not in tags:
                failures.append("pair %d-%d not in the map" % key)
                continue
            lam_true = np.linalg.norm(truth[j][:3, 3] - truth[i][:3, 3])
            lam = np.linalg.norm(tags[j][:3, 3] - tags[i][:3, 3])
            eb = ebounds.get((i, j)) or ebounds.get((j, i)) or {}
            lines.append("%-12s %12.5f %12.5f %14.5f %8.2f %7s %5s %11.3f %12.3f %12.3f" % (
                "%d to %d" % (i, j), lam_true, lam, abs(lam - lam_true) * 100, abs(lam - lam_true) / lam_true * 100,
                eb.get("frames", "?"), eb.get("alternative_solutions", "?"),
                eb.get("bound_translation", float("nan")) * 100, eb.get("translation_std", float("nan")) * 100,
                eb.get("frame_bound_translation", float("nan")) * 100))
            if abs(lam - lam_true) > dist_tol:
                failures.append("distance %d-%d off by %.2f cm" % (i, j, abs(lam - lam_true) * 100))
        lines += ["", "Per-tag 6-DoF error relative to the reference tag %d (after the loop and the pose graph)" % ref,
                  "%-5s %14s %14s %18s %16s" % ("tag", "transl. [cm]", "rot. [deg]", "bound transl [cm]",
                                               "bound rot [deg]")]
        for tid in sorted(truth):
            if tid not in tags:
                failures.append("tag %d missing from the map" % tid)
                continue
            E = invert(truth[tid]) @ tags[tid]
            et = np.linalg.norm(tags[tid][:3, 3] - truth[tid][:3, 3])
            er = rotation_angle(E[:3, :3])
            b = bounds.get(tid, {})
            lines.append("%-5d %14.3f %14.3f %18.3f %16.3f" % (
                tid, et * 100, math.degrees(er), b.get("bound_translation", 0.0) * 100,
                math.degrees(b.get("bound_rotation", 0.0))))
            if et > max_t or er > max_r:
                failures.append("tag %d off by %.2f cm / %.2f deg" % (tid, et * 100, math.degrees(er)))
            if tid != ref and (et > k_bound * b.get("bound_translation", 0.0) + floor_t or
                               er > k_bound * b.get("bound_rotation", 0.0) + floor_r):
                failures.append("tag %d error %.2f cm / %.3f deg beyond %.0f x its bound %.2f cm / %.3f deg" % (
                    tid, et * 100, math.degrees(er), k_bound, b.get("bound_translation", 0.0) * 100,
                    math.degrees(b.get("bound_rotation", 0.0))))
        # Loop closure: the loop edge against the product of the other edges around the cycle.
        loop = report.get("loop_closure")
        if loop:
            lines += ["", "Loop closure %d -> %d: %.3f cm, %.3f deg (expected about %.3f cm, %.3f deg)" % (
                loop["parent"], loop["child"], loop["translation_error"] * 100, math.degrees(loop["rotation_error"]),
                loop["translation_bound"] * 100, math.degrees(loop["rotation_bound"]))]
        else:
            failures.append("no loop closure reported")
        sig = [e.get("corner_sigma", 0.0) for e in report.get("edges", [])]
        if sig:
            lines.append("corner noise estimated from the residuals: %.3f .. %.3f px" % (min(sig), max(sig)))
        print("\n".join(lines))
        sys.stdout.flush()
        self.assertEqual(failures, [])

    def test_9_gravity(self):
        self.assertTrue(self.s.final_save.success, self.s.final_save.message)
        data, _, _ = load_map(self.s.map_path)
        scene_file = rospy.get_param("~scene_file", "")
        if not scene_file:
            self.assertNotIn("gravity", data)
            self.assertNotIn("reference_depth", data)
            return
        with open(scene_file) as f:
            scene = yaml.safe_load(f)
        ref = int(scene.get("reference_tag", 0))
        tag = [t for t in scene["tags"] if int(t["id"]) == ref][0]
        if "quaternion" in tag:
            x, y, z, w = [float(v) for v in tag["quaternion"]]
            R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        else:
            r, p, yw = [float(v) for v in tag["rpy"]]
            Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
            Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
            Rz = np.array([[math.cos(yw), -math.sin(yw), 0], [math.sin(yw), math.cos(yw), 0], [0, 0, 1]])
            R = Rz @ Ry @ Rx
        truth = R.T @ np.array([0.0, 0.0, -1.0])
        self.assertIn("gravity", data, "the map has no gravity although an IMU was given")
        g = np.array([float(data["gravity"][k]) for k in ("x", "y", "z")])
        err = math.atan2(np.linalg.norm(np.cross(g, truth)), float(g @ truth))
        sigma = float(data["gravity_sigma"])
        frames = int(data["gravity_frames"])
        lines = ["", "gravity in the map: %.4f deg from the truth, sigma %.4f deg, %d images" % (
            math.degrees(err), math.degrees(sigma), frames)]
        self.assertLess(err, float(rospy.get_param("~max_gravity_error", 0.0035)))
        self.assertLess(err, float(rospy.get_param("~max_gravity_error_over_sigma", 4.0)) * sigma)
        self.assertGreaterEqual(frames, int(rospy.get_param("~min_gravity_frames", 100)))
        if rospy.has_param("~surface_depth"):
            depth_truth = float(rospy.get_param("~surface_depth")) - float(tag["position"][2])
            self.assertIn("reference_depth", data)
            derr = float(data["reference_depth"]) - depth_truth
            lines.append("reference depth: %.4f m (truth %.4f m), sigma %.4f m" % (
                float(data["reference_depth"]), depth_truth, float(data["reference_depth_sigma"])))
            self.assertLess(abs(derr), float(rospy.get_param("~max_depth_error", 0.02)))
            self.assertLess(abs(derr), 4.0 * float(data["reference_depth_sigma"]))
        print("\n".join(lines))
        sys.stdout.flush()


if __name__ == "__main__":
    rospy.init_node("registration_operator")
    rostest.rosrun(PKG, "registration_lab", LabRegistration, sys.argv)
