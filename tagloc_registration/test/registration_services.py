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
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger
from tagloc_msgs.srv import RegisterPair, RegisterPairRequest, SaveMap, SaveMapRequest

NS = "/tagloc_registration"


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
        img_pub = rospy.Publisher("/camera/image_raw", Image, queue_size=2)
        info_pub = rospy.Publisher("/camera/camera_info", CameraInfo, queue_size=2)
        stop = threading.Event()

        def publish():
            while not stop.is_set() and not rospy.is_shutdown():
                stamp = rospy.Time.now()
                img = Image(height=48, width=64, encoding="mono8", step=64, data=bytes(64 * 48))
                img.header.stamp = stamp
                img.header.frame_id = "camera_optical_frame"
                info = CameraInfo(height=48, width=64, distortion_model="plumb_bob", D=[0.0] * 5)
                info.header = img.header
                img_pub.publish(img)
                info_pub.publish(info)
                time.sleep(0.02)

        thread = threading.Thread(target=publish)
        thread.start()
        try:
            deadline = time.monotonic() + 10.0
            while img_pub.get_num_connections() == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            res = self.register(RegisterPairRequest(parent_id=0, child_id=1, min_frames=0, timeout=1.0))
        finally:
            stop.set()
            thread.join(5.0)
        self.assertFalse(res.success)
        self.assertIn("K is all zero (uncalibrated camera)", res.message)

    def test_reset(self):
        res = self.reset()
        self.assertTrue(res.success)
        self.assertIn("reference tag 0", res.message)


if __name__ == "__main__":
    rospy.init_node("registration_services")
    rostest.rosrun("tagloc_registration", "registration_services", Services, sys.argv)
