#!/usr/bin/env python3
"""rostest checker: the process layout of localisation.launch and registration.launch.

Each launch starts one process for the nodelet, tagloc_manager: a nodelet manager with the nodelet loaded in it and
the mounts published as static tf. Checks, each wait bounded by ~timeout (s, wall):
  - /tf_static carries every mount of ~mounts ("x y z yaw pitch roll parent child" each, the launch args given to the
    test's include), translation within 1e-9 m and rotation within 1e-6 rad;
  - the node ~manager subscribes to ~image_topic (the launch's camera_ns and image remapped into the nodelet) and
    provides every service of ~services (the nodelet's own under its private namespace, and the manager's
    load_nodelet / unload_nodelet / list, so other nodelets can still be loaded into it);
  - no node of the nodelet's own name (~nodelet) is registered: no separate loader process.
"""
import os
import sys
import time
import unittest

import numpy as np
import rosgraph
import rospy
import rostest
from tf2_msgs.msg import TFMessage

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from localisation_checker import quat_to_rot, ypr_to_T  # noqa: E402


class LaunchLayout(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node('launch_checker')
        cls.timeout = float(rospy.get_param('~timeout', 20.0))
        cls.manager = rospy.get_param('~manager', '/tagloc_manager')
        cls.nodelet = rospy.get_param('~nodelet')
        cls.image_topic = rospy.get_param('~image_topic')
        cls.services = rospy.get_param('~services')
        cls.mounts = rospy.get_param('~mounts')
        cls.master = rosgraph.Master('/launch_checker')

    def wait_for(self, condition, what):
        deadline = time.time() + self.timeout
        while time.time() < deadline and not rospy.is_shutdown():
            if condition():
                return
            time.sleep(0.1)
        self.fail('within %.0f s: %s' % (self.timeout, what))

    def test_mounts(self):
        seen = {}

        def on_tf(msg):
            for t in msg.transforms:
                seen[(t.header.frame_id, t.child_frame_id)] = t.transform

        sub = rospy.Subscriber('/tf_static', TFMessage, on_tf)
        wanted = []
        for m in self.mounts:
            v = m.split()
            self.assertEqual(len(v), 8, 'mount "%s" of the test is not x y z yaw pitch roll parent child' % m)
            wanted.append((v[6], v[7], ypr_to_T(*[float(x) for x in v[:6]])))
        self.wait_for(lambda: all((p, c) in seen for p, c, _ in wanted),
                      '/tf_static carries %s (got %s)' % ([(p, c) for p, c, _ in wanted], sorted(seen)))
        sub.unregister()
        for parent, child, T in wanted:
            tf = seen[(parent, child)]
            t = np.array([tf.translation.x, tf.translation.y, tf.translation.z])
            R = quat_to_rot(tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w)
            self.assertLess(np.abs(t - T[:3, 3]).max(), 1e-9, '%s -> %s translation %s, expected %s' %
                            (parent, child, t, T[:3, 3]))
            self.assertLess(np.abs(R - T[:3, :3]).max(), 1e-6, '%s -> %s rotation\n%s\nexpected\n%s' %
                            (parent, child, R, T[:3, :3]))

    def test_one_process(self):
        def ready():
            _, subscribers, services = self.master.getSystemState()
            subscribers, services = dict(subscribers), dict(services)
            return (self.manager in subscribers.get(self.image_topic, []) and
                    all(self.manager in services.get(s, []) for s in self.services))

        self.wait_for(ready, '%s subscribes to %s and provides %s' % (self.manager, self.image_topic, self.services))
        nodes = set()
        for _, names in sum(self.master.getSystemState(), []):
            nodes.update(names)
        self.assertIn(self.manager, nodes)
        self.assertNotIn(self.nodelet, nodes, 'a node %s of its own: the nodelet is not loaded by the manager itself'
                         % self.nodelet)


if __name__ == '__main__':
    rostest.rosrun('tagloc_localisation', 'launch_checker', LaunchLayout, sys.argv)
