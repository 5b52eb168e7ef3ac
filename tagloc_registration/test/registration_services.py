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
from std_srvs.srv import Trigger
from tagloc_msgs.srv import RegisterPair, RegisterPairRequest, SaveMap, SaveMapRequest

NS = "/tagloc_registration"


class ImagePublisher:
    """Publishes blank 64x48 mono8 images with a camera_info (K given) at about 50 Hz of wall time until stopped."""

    def __init__(self, frame_id="camera_optical_frame", K=None):
        self.img_pub = rospy.Publisher("/camera/image_raw", Image, queue_size=2)
        self.info_pub = rospy.Publisher("/camera/camera_info", CameraInfo, queue_size=2)
        self.frame_id = frame_id
        self.K = K or [0.0] * 9
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run)

    def run(self):
        while not self.stop.is_set() and not rospy.is_shutdown():
            img = Image(height=48, width=64, encoding="mono8", step=64, data=bytes(64 * 48))
            img.header.stamp = rospy.Time.now()
            img.header.frame_id = self.frame_id
            info = CameraInfo(height=48, width=64, distortion_model="plumb_bob", D=[0.0] * 5, K=self.K)
            info.header = img.header
            self.img_pub.publish(img)
            self.info_pub.publish(info)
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

    def test_reset(self):
        res = self.reset()
        self.assertTrue(res.success)
        self.assertIn("reference tag 0", res.message)


if __name__ == "__main__":
    rospy.init_node("registration_services")
    rostest.rosrun("tagloc_registration", "registration_services", Services, sys.argv)
