#!/usr/bin/env python3
"""rostest checker of the localisation nodelet's input handling (it publishes the images itself).

With frames of the lab bag (~bag) re-published on /camera/image_raw + /camera/camera_info:
  - a camera_info with K all zero gives no pose (and does not stop the nodelet);
  - mono8, mono16, bgr8, rgb8, bgra8, rgba8 images of the same frame give the same pose, stamped with the image;
  - with ~odom_frame set, the tf world -> odom makes world -> base equal to the published pose (REP-105);
  - a second nodelet in the same manager with a bad parameter loads, subscribes nothing, and the manager keeps
    localising.
Images are processed in order, so "no pose for frame A" is decided when the pose of a later good frame B arrives.
Every wait is bounded by ~timeout (s, wall).
"""
import sys
import time
import unittest

import numpy as np
import rosbag
import rosgraph
import rospy
import rostest
import rosservice
import tf2_ros
from geometry_msgs.msg import PoseWithCovarianceStamped
from sensor_msgs.msg import CameraInfo, Image
from test_images import convert


class InputsChecker(unittest.TestCase):
    def setUp(self):
        self.node = rospy.get_param('~node', '/tagloc_localisation')
        self.timeout = rospy.get_param('~timeout', 30.0)
        self.poses = {}
        rospy.Subscriber(self.node + '/pose', PoseWithCovarianceStamped, self.on_pose, queue_size=100)
        self.image_pub = rospy.Publisher('/camera/image_raw', Image, queue_size=100)
        self.info_pub = rospy.Publisher('/camera/camera_info', CameraInfo, queue_size=100)
        self.tf_buffer = tf2_ros.Buffer()
        self.tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        # Three frames of the bag in which at least two tags are in view.
        self.frames = []
        with rosbag.Bag(rospy.get_param('~bag')) as bag:
            images, infos = {}, {}
            for _, m, _ in bag.read_messages(
                    topics=['/camera/image_raw', '/camera/camera_info', '/ground_truth/detections']):
                k = m.header.stamp
                if m._type == 'sensor_msgs/Image':
                    images[k] = m
                elif m._type == 'sensor_msgs/CameraInfo':
                    infos[k] = m
                elif len(m.detections) >= 2 and k in images and k in infos:
                    self.frames.append((images[k], infos[k]))
                if len(self.frames) >= 3:
                    break
        self.stamp = 5000.0

    def on_pose(self, msg):
        self.poses[msg.header.stamp.to_sec()] = msg

    def wait_for(self, predicate, what):
        start = time.time()
        while not predicate():
            self.assertLess(time.time() - start, self.timeout, 'timed out waiting for ' + what)
            self.assertFalse(rospy.is_shutdown())
            time.sleep(0.02)

    def publish(self, image, info, encoding='mono8', zero_k=False):
        self.stamp += 1.0
        stamp = rospy.Time.from_sec(self.stamp)
        img = convert(image, encoding)
        img.header.stamp = stamp
        inf = CameraInfo()
        inf.header, inf.height, inf.width = img.header, info.height, info.width
        inf.distortion_model, inf.D, inf.R, inf.P = info.distortion_model, info.D, info.R, info.P
        inf.K = [0.0] * 9 if zero_k else info.K
        self.info_pub.publish(inf)
        self.image_pub.publish(img)
        return self.stamp

    def test_inputs(self):
        self.assertEqual(len(self.frames), 3, 'the bag has no frames with two tags in view')
        self.wait_for(lambda: self.image_pub.get_num_connections() > 0 and self.info_pub.get_num_connections() > 0,
                      'the nodelet to subscribe')
        image, info = self.frames[0]
        # Warm-up: one frame every 0.5 s until one gets a pose (subscriptions connected both ways).
        published = []
        start = time.time()
        while not any(p in self.poses for p in published):
            self.assertLess(time.time() - start, self.timeout, 'no pose for a good frame')
            published.append(self.publish(image, info))
            t = time.time()
            while time.time() - t < 0.5 and not any(p in self.poses for p in published):
                time.sleep(0.02)
        reference = self.poses[[p for p in published if p in self.poses][0]]

        # K all zero: no pose; the next good frame still gets one.
        bad = [self.publish(image, info, zero_k=True) for _ in range(3)]
        good = self.publish(image, info)
        self.wait_for(lambda: good in self.poses, 'a pose after frames with K = 0')
        for s in bad:
            self.assertNotIn(s, self.poses, 'a pose from a camera_info with K all zero')

        # Every encoding: the same pose, stamped with its image.
        p0 = reference.pose.pose.position
        for encoding in ('mono8', 'mono16', 'bgr8', 'rgb8', 'bgra8', 'rgba8'):
            s = self.publish(image, info, encoding)
            self.wait_for(lambda: s in self.poses, 'a pose for a %s image' % encoding)
            p = self.poses[s].pose.pose.position
            self.assertAlmostEqual(p.x, p0.x, places=6, msg=encoding)
            self.assertAlmostEqual(p.y, p0.y, places=6, msg=encoding)
            self.assertAlmostEqual(p.z, p0.z, places=6, msg=encoding)
            self.assertEqual(self.poses[s].header.frame_id, 'map')

        # REP-105: world -> odom such that world -> base (through odom -> base) is the pose.
        s = self.publish(*self.frames[1])
        self.wait_for(lambda: s in self.poses, 'a pose for frame 2')
        stamp = rospy.Time.from_sec(s)
        self.wait_for(lambda: self.tf_buffer.can_transform('map', 'odom', stamp), 'tf map -> odom')
        t = self.tf_buffer.lookup_transform('map', 'base_link', stamp).transform.translation
        p = self.poses[s].pose.pose.position
        self.assertAlmostEqual(t.x, p.x, places=6)
        self.assertAlmostEqual(t.y, p.y, places=6)
        self.assertAlmostEqual(t.z, p.z, places=6)

        # A nodelet with a bad parameter in the same manager: loaded, no service, the manager still localises.
        # (Debian ships no Python module for nodelet's list service: the loader's registration stands for the load.)
        master = rosgraph.Master('/inputs_checker')
        self.wait_for(lambda: any('/tagloc_bad' in nodes for _, nodes in master.getSystemState()[0]),
                      'the bad nodelet loader')
        self.assertNotIn('/tagloc_bad/reload_map', rosservice.get_service_list())
        s = self.publish(*self.frames[2])
        self.wait_for(lambda: s in self.poses, 'a pose after the bad nodelet loaded')


if __name__ == '__main__':
    rospy.init_node('inputs_checker')
    rostest.rosrun('tagloc_localisation', 'inputs_checker', InputsChecker, sys.argv)
