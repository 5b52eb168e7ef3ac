#!/usr/bin/env python3
"""rostest of the registration services without a camera: failures are clear and change nothing; save/reset work."""
import os
import sys
import time
import unittest

import threading

import rospy
import rostest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tagloc_msgs.srv import RegisterPair, RegisterPairRequest, SaveMap, SaveMapRequest

NS = "/tagloc_registration"


class ImagePublisher:
    """Publishes an image with its camera_info at about 50 Hz of wall time until stopped, stamped now.

    By default a blank 64x48 mono8 image whose camera_info has the given K; or the given image and camera_info.
    """

    def __init__(self, frame_id="camera_optical_frame", K=None, image=None, info=None):
        self.img_pub = rospy.Publisher("/camera/image_raw", Image, queue_size=2)
        self.info_pub = rospy.Publisher("/camera/camera_info", CameraInfo, queue_size=2)
        if image is None:
            image = Image(height=48, width=64, encoding="mono8", step=64, data=bytes(64 * 48))
            info = CameraInfo(height=48, width=64, distortion_model="plumb_bob", D=[0.0] * 5, K=K or [0.0] * 9)
        self.image, self.info = image, info
        self.frame_id = frame_id
        self.sent = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run)

    def run(self):
        while not self.stop.is_set() and not rospy.is_shutdown():
            self.image.header.stamp = rospy.Time.now()
            self.image.header.frame_id = self.frame_id
            self.info.header = self.image.header
            self.img_pub.publish(self.image)
            self.info_pub.publish(self.info)
            self.sent += 1
            time.sleep(0.02)

    def __enter__(self):
        self.thread.start()
        deadline = time.monotonic() + 10.0
        while self.img_pub.get_num_connections() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        return self

    def __exit__(self, *args):
        self.stop.set()
        self.thread.join(5.0)


def rosservice_names():
    import rosservice
    return rosservice.get_service_list()


def settled_view(bag_path):
    """(parent, child, image, camera_info) of the first frame of the lab bag that dwells on a pair."""
    import rosbag
    pair, images, infos = None, {}, {}
    with rosbag.Bag(bag_path) as bag:
        for topic, msg, _ in bag.read_messages(topics=["/sim/pair_in_view", "/camera/image_raw",
                                                       "/camera/camera_info"]):
            stamp = msg.header.stamp
            if topic == "/sim/pair_in_view":
                if pair is None and msg.settled:
                    pair = (msg.parent_id, msg.child_id, stamp)
            else:
                store = images if topic == "/camera/image_raw" else infos
                store[stamp] = msg
                for old in [t for t in store if t < stamp - rospy.Duration(1.0)]:
                    del store[old]  # keep the last second only
            if pair is not None and pair[2] in images and pair[2] in infos:
                return pair[0], pair[1], images[pair[2]], infos[pair[2]]
    return None


class Services(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        for s in ("register_pair", "save_map", "reset"):
            rospy.wait_for_service(NS + "/" + s, timeout=30.0)
        cls.register = rospy.ServiceProxy(NS + "/register_pair", RegisterPair)
        cls.save = rospy.ServiceProxy(NS + "/save_map", SaveMap)
        cls.reset = rospy.ServiceProxy(NS + "/reset", Trigger)
        cls.path = rospy.get_param("~map_path")

    def test_no_images_fails_within_timeout(self):
        t0 = time.monotonic()
        res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=0.5))
        elapsed = time.monotonic() - t0
        self.assertFalse(res.success)
        self.assertIn("no images on /camera/image_raw in 0.5 s", res.message)
        self.assertIn("0 of 15 frames", res.message)
        self.assertLess(elapsed, 5.0)

    def test_same_id_twice_fails(self):
        res = self.register(RegisterPairRequest(parent_id=4, child_id=4))
        self.assertFalse(res.success)
        self.assertIn("both 4", res.message)

    def test_id_outside_the_family_fails(self):
        res = self.register(RegisterPairRequest(parent_id=0, child_id=587))
        self.assertFalse(res.success)
        self.assertIn("587 is not a tag36h11 id (0..586)", res.message)
        res = self.register(RegisterPairRequest(parent_id=-1, child_id=3))
        self.assertFalse(res.success)

    def test_save_default_path_then_unwritable_keeps_it(self):
        res = self.save(SaveMapRequest(path=""))
        self.assertTrue(res.success, res.message)
        self.assertEqual(res.path, self.path)
        self.assertEqual(res.num_tags, 1)
        with open(self.path) as f:
            text = f.read()
        data = yaml.safe_load(text)
        self.assertEqual(data["format"], "tagloc_map/1")
        self.assertEqual([t["id"] for t in data["tags"]], [0])
        bad = "/proc/tagloc_unwritable/map.yaml" if os.geteuid() == 0 else "/nonexistent_dir/map.yaml"
        res = self.save(SaveMapRequest(path=bad))
        self.assertFalse(res.success)
        self.assertIn(bad, res.message)
        with open(self.path) as f:
            self.assertEqual(f.read(), text)

    def test_uncalibrated_camera_is_a_clear_error(self):
        # Images with a camera_info whose K is all zero: the call fails and says the camera is uncalibrated.
        with ImagePublisher(K=[0.0] * 9):
            res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=1.0))
        self.assertFalse(res.success)
        self.assertIn("K is all zero (uncalibrated camera)", res.message)

    def test_camera_frame_mismatch_reported_once(self):
        # Images in another frame than ~camera_frame: one clear WARN naming both frames, and the diagnostics say it.
        frame = "tagloc_test_other_frame"
        logs, diagnostics = [], []
        log_sub = rospy.Subscriber("/rosout", Log, lambda m: logs.append(m) if frame in m.msg else None,
                                   queue_size=100)
        diag_sub = rospy.Subscriber("/diagnostics", DiagnosticArray, lambda m: diagnostics.extend(
            s for s in m.status if frame in s.message), queue_size=10)
        K = [100.0, 0.0, 32.0, 0.0, 100.0, 24.0, 0.0, 0.0, 1.0]
        with ImagePublisher(frame_id=frame, K=K):
            deadline = time.monotonic() + 10.0
            while not (logs and diagnostics) and time.monotonic() < deadline:
                time.sleep(0.05)
            # Many more images in that frame are processed by a call (it fails: no tags in a blank image).
            res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=1.0))
        log_sub.unregister()
        diag_sub.unregister()
        self.assertFalse(res.success)
        self.assertIn("not seen", res.message)
        self.assertEqual(len(logs), 1, [m.msg for m in logs])
        self.assertEqual(logs[0].level, Log.WARN)
        self.assertIn("'camera_optical_frame'", logs[0].msg)
        self.assertIn("camera_frame", logs[0].msg)
        self.assertTrue(diagnostics, "no diagnostics mention the frame")
        self.assertEqual(diagnostics[0].level, DiagnosticStatus.WARN)

    def report(self, predicate, timeout=10.0):
        """The latest ~report (latched) once predicate(report dict) holds, or the last one seen."""
        latest = []
        sub = rospy.Subscriber(NS + "/report", String, lambda m: latest.append(yaml.safe_load(m.data)), queue_size=10)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not (latest and predicate(latest[-1])):
            time.sleep(0.05)
        sub.unregister()
        return latest[-1] if latest else None

    def test_reset(self):
        # Register a real pair (a settled view of the lab bag, sent again and again), then reset: the pair is gone
        # from the report and from a saved map, and the same pair registers as new afterwards.
        fixtures = rospy.get_param("~fixtures", "")
        view = settled_view(os.path.join(fixtures, "lab_registration.bag")) if fixtures else None
        self.assertIsNotNone(view, "no settled pair view in the lab bag of %r" % fixtures)
        parent, child, image, info = view
        with ImagePublisher(frame_id=image.header.frame_id, image=image, info=info):
            res = self.register(RegisterPairRequest(parent_id=parent, child_id=child, min_frames=5, timeout=10.0))
        self.assertTrue(res.success, res.message)
        self.assertEqual(res.frames_used, 5)
        before = self.report(lambda r: len(r["edges"] or []) == 1)
        self.assertEqual([(e["parent"], e["child"]) for e in before["edges"] or []], [(parent, child)])
        res = self.reset()
        self.assertTrue(res.success)
        self.assertIn("reference tag 0", res.message)
        after = self.report(lambda r: not r["edges"])
        self.assertFalse(after["edges"], after)
        self.assertEqual([t["id"] for t in after["tags"]], [0])
        path = self.path + ".after_reset.yaml"
        saved = self.save(SaveMapRequest(path=path))
        self.assertTrue(saved.success, saved.message)
        self.assertEqual(saved.num_tags, 1)
        with open(path) as f:
            data = yaml.safe_load(f)
        self.assertEqual([t["id"] for t in data["tags"]], [0])
        self.assertFalse(data.get("edges"))
        # Registered again, the pair is new (not a repeat averaging the frames from before the reset).
        with ImagePublisher(frame_id=image.header.frame_id, image=image, info=info):
            res = self.register(RegisterPairRequest(parent_id=parent, child_id=child, min_frames=5, timeout=10.0))
        self.assertTrue(res.success, res.message)
        again = self.report(lambda r: len(r["edges"] or []) == 1)
        self.assertEqual(again["edges"][0]["frames_given"], 5)
        self.reset()

    def test_wrong_type_parameter_is_fatal(self):
        # ~tag_size: "big" (a string for a number): that nodelet stops at its parameters (FATAL naming ~tag_size, on
        # the manager's output) and offers no service, while the well-configured one does.
        time.sleep(2.0)  # both were loaded before the first test ran; give the bad one time to (wrongly) advertise
        services = rosservice_names()
        self.assertIn(NS + "/register_pair", services)
        for name in ("register_pair", "save_map", "reset"):
            self.assertIn(NS + "/" + name, services)
            self.assertNotIn(NS + "_bad/" + name, services)

    def test_request_limits_are_clear_errors(self):
        for min_frames in (1, 2, 1001, 1000000):
            res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=min_frames, timeout=0.5))
            self.assertFalse(res.success)
            self.assertIn("min_frames %d is outside 3..1000" % min_frames, res.message)
        for timeout in (-1.0, float("nan"), float("inf")):
            res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=timeout))
            self.assertFalse(res.success)
            self.assertIn("timeout must be a finite number of seconds >= 0", res.message)
        res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=1e9))
        self.assertFalse(res.success)
        self.assertIn("above the limit of 600 s", res.message)

    def test_long_call_blocks_neither_save_nor_reset(self):
        # A call waiting for a pair not in view: save_map answers meanwhile, and reset ends the call.
        outcome = {}

        def call():
            outcome["res"] = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=60.0))
            outcome["end"] = time.monotonic()

        caller = threading.Thread(target=call)
        caller.start()
        time.sleep(0.5)
        t0 = time.monotonic()
        saved = self.save(SaveMapRequest(path=self.path + ".during_call.yaml"))
        self.assertLess(time.monotonic() - t0, 2.0)
        self.assertTrue(saved.success, saved.message)
        self.assertTrue(caller.is_alive(), "the call ended before reset")
        t0 = time.monotonic()
        res = self.reset()
        self.assertTrue(res.success)
        caller.join(10.0)
        self.assertFalse(caller.is_alive(), "reset did not end the running call")
        self.assertLess(outcome["end"] - t0, 2.0)
        self.assertFalse(outcome["res"].success)
        self.assertIn("aborted: ~reset was called during the call", outcome["res"].message)

    def test_camera_info_with_nan_is_reported_once(self):
        logs = []
        sub = rospy.Subscriber("/rosout", Log, lambda m: logs.append(m) if m.level == Log.ERROR and "camera_info rejected" in m.msg else None,
                               queue_size=100)
        time.sleep(1.0)  # until the subscription to every node's /rosout is connected
        K = [100.0, 0.0, float("nan"), 0.0, 100.0, 24.0, 0.0, 0.0, 1.0]
        with ImagePublisher(K=K) as pub:
            res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=2.0))
            sent = pub.sent
        time.sleep(1.0)
        sub.unregister()
        self.assertGreater(sent, 20)
        self.assertFalse(res.success)
        self.assertIn("camera_info rejected", res.message)
        self.assertEqual(len(logs), 1, [m.msg for m in logs])

    def test_hostile_images_are_dropped_and_the_nodelet_keeps_working(self):
        # mono8 1280x720 whose step makes height x step wrap 32 bits to the data's real size, then other bad images:
        # each call fails saying why, and a later call still answers.
        K = [500.0, 0.0, 640.0, 0.0, 500.0, 360.0, 0.0, 0.0, 1.0]
        info = CameraInfo(height=720, width=1280, distortion_model="plumb_bob", D=[0.0] * 5, K=K)
        cases = [
            (Image(height=720, width=1280, encoding="mono8", step=268436736, data=bytes(921600)),
             "height x step needs 193274449920"),
            (Image(height=720, width=1280, encoding="mono8", step=1000, data=bytes(720000)), "step 1000 is smaller"),
            (Image(height=720, width=1280, encoding="bgr8", step=3840, data=bytes(100)), "data has 100 bytes"),
            (Image(height=720, width=1280, encoding="32FC1", step=5120, data=bytes(720 * 5120)), "not supported"),
            (Image(height=0, width=0, encoding="mono8", step=0, data=b""), "the image is 0x0 but camera_info"),
        ]
        for image, expected in cases:
            with ImagePublisher(image=image, info=info):
                res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=1.0))
            self.assertFalse(res.success)
            self.assertIn(expected, res.message)
        res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=0.5))
        self.assertIn("no images on /camera/image_raw", res.message)


if __name__ == "__main__":
    rospy.init_node("registration_services")
    rostest.rosrun("tagloc_registration", "registration_services", Services, sys.argv)
