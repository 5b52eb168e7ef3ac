#!/usr/bin/env python3
"""rostest checker of ~reload_map and of the missing-map start of the localisation nodelet.

The nodelet starts with ~map_path naming a file that does not exist. The checker
  1. calls ~reload_map: it must fail, naming the file; no pose may have been published;
  2. writes the ground-truth map with every tag shifted by ~offset (m, in the world frame), sets ~map_path to it and
     calls ~reload_map: it must succeed, and the poses that follow must be the ground truth shifted by the offset;
  3. writes a malformed map, points ~map_path at it and calls ~reload_map: it must fail naming the file and the
     previous (shifted) map must stay in use.
Parameters: ~bag, ~truth_map, ~node (the nodelet's namespace), ~offset ("x y z"), ~tolerance (m), ~timeout (s, wall).
Every wait is bounded.
"""
import os
import sys
import tempfile
import time
import unittest

import numpy as np
import rosbag
import rospy
import rostest
import yaml
from geometry_msgs.msg import PoseWithCovarianceStamped
from std_srvs.srv import Trigger


class ReloadChecker(unittest.TestCase):
    def setUp(self):
        self.node = rospy.get_param('~node', '/tagloc_localisation')
        self.poses = []
        rospy.Subscriber(self.node + '/pose', PoseWithCovarianceStamped, self.poses.append, queue_size=10000)
        self.truth = {}
        with rosbag.Bag(rospy.get_param('~bag')) as bag:
            for _, m, _ in bag.read_messages(topics=['/ground_truth/base_pose']):
                p = m.pose.position
                self.truth[(m.header.stamp.secs, m.header.stamp.nsecs)] = np.array([p.x, p.y, p.z])
        self.timeout = rospy.get_param('~timeout', 60.0)
        self.tmp = tempfile.mkdtemp(prefix='tagloc_reload_')

    def wait_for(self, predicate, what):
        start = time.time()
        while not predicate():
            self.assertLess(time.time() - start, self.timeout, 'timed out waiting for ' + what)
            self.assertFalse(rospy.is_shutdown())
            time.sleep(0.05)

    def reload(self, path):
        rospy.set_param(self.node + '/map_path', path)
        return rospy.ServiceProxy(self.node + '/reload_map', Trigger)()

    def errors(self, poses, offset):
        out = []
        for msg in poses:
            k = (msg.header.stamp.secs, msg.header.stamp.nsecs)
            self.assertIn(k, self.truth, 'a pose with the stamp of no image')
            p = msg.pose.pose.position
            out.append(np.linalg.norm(np.array([p.x, p.y, p.z]) - (self.truth[k] + offset)))
        return np.array(out)

    def test_reload(self):
        rospy.wait_for_service(self.node + '/reload_map', timeout=self.timeout)
        # 1. Missing map: images flow (sim time advances) but no pose, and reload fails naming the file.
        missing = rospy.get_param(self.node + '/map_path')
        t0 = rospy.Time.now().to_sec()
        self.wait_for(lambda: rospy.Time.now().to_sec() > max(t0, 1000.0) + 2.0, 'the bag to play 2 s')
        self.assertEqual(len(self.poses), 0, 'poses published without a map')
        res = self.reload(missing)
        self.assertFalse(res.success)
        self.assertIn(missing, res.message)

        # 2. A map shifted by offset: poses follow it.
        offset = np.array([float(v) for v in rospy.get_param('~offset', '1.0 -2.0 0.5').split()])
        with open(rospy.get_param('~truth_map')) as f:
            tag_map = yaml.safe_load(f)
        for t in tag_map['tags']:
            for axis, v in zip('xyz', offset):
                t['position'][axis] = float(t['position'][axis]) + float(v)
        shifted = os.path.join(self.tmp, 'shifted_map.yaml')
        with open(shifted, 'w') as f:
            f.write('# tagloc map (test: ground truth shifted)\n' + yaml.safe_dump(tag_map))
        res = self.reload(shifted)
        self.assertTrue(res.success, res.message)
        self.assertIn(shifted, res.message)
        n0 = len(self.poses)
        self.wait_for(lambda: len(self.poses) >= n0 + 20, '20 poses after the reload')
        tol = rospy.get_param('~tolerance', 0.05)
        e = self.errors(self.poses[n0 + 2:], offset)  # the first ones may come from images queued before the reload
        rospy.loginfo('shifted map: %d poses, median error %.4f m, max %.4f m', len(e), np.median(e), np.max(e))
        self.assertLess(float(np.median(e)), tol)

        # 3. A malformed map: reload fails naming the file; the shifted map stays in use.
        broken = os.path.join(self.tmp, 'broken_map.yaml')
        with open(broken, 'w') as f:
            f.write('format: tagloc_map/1\nfamily: tag36h11\ntags:\n  - {id: zero, size: -1}\n')
        res = self.reload(broken)
        self.assertFalse(res.success)
        self.assertIn(broken, res.message)
        n1 = len(self.poses)
        self.wait_for(lambda: len(self.poses) >= n1 + 10, '10 poses after the failed reload')
        e = self.errors(self.poses[n1 + 2:], offset)
        self.assertLess(float(np.median(e)), tol)


if __name__ == '__main__':
    rospy.init_node('reload_checker')
    rostest.rosrun('tagloc_localisation', 'reload_checker', ReloadChecker, sys.argv)
