#!/usr/bin/env python3
"""rostest checker: hostile images, camera_info, stamps and map files into localisation.launch.

The checker publishes frames of the lab bag (~bag) itself on /camera/image_raw + /camera/camera_info, one pair per
stamp. Each hostile pair is followed by a good frame with a later stamp; images are processed in order, so the pose of
the good frame says that the hostile one was handled, and that the nodelet still localises:
  - no pose is published with the stamp of a hostile pair;
  - the good frame's pose is within ~tolerance (m) and ~angle_tolerance (rad) of the ground truth (in the map in use);
  - at the end the manager process is the one that started (same pid, still running), its diagnostics count every
    pair sent ("frames in"), and a good frame still gives a pose within the tolerance of the ground truth.
Map files go to ~reload_map: first the ground truth shifted by ~offset (m, accepted), then each hostile file (refused,
naming it), after each of which the poses must still follow the shifted map (a hostile map taken even partly would
move them back by the offset); at the end the ground-truth map is reloaded and the pose must be the ground truth.
Stamps: a good image 100.5 s back in time gets its pose (a restart, as when a bag loops); the same image with the
same stamp again gets none (one pose per instant), also right after the first (test_repeated_stamp).
Every hostile input and what became of it is logged (one line each). Every wait is bounded by ~timeout (s, wall).
"""
import math
import os
import sys
import tempfile
import time
import unittest
import xmlrpc.client

import numpy as np
import rosbag
import rosgraph
import rosnode
import rospy
import rostest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger
from test_images import convert

# Encodings of sensor_msgs/image_encodings.h the nodelet does not accept (supported: mono8 mono16 bgr8 rgb8 bgra8
# rgba8), with their bytes per pixel.
UNSUPPORTED = [('rgb16', 6), ('rgba16', 8), ('bgr16', 6), ('bgra16', 8), ('8UC1', 1), ('8UC3', 3), ('8SC1', 1),
               ('16UC1', 2), ('16SC1', 2), ('32SC1', 4), ('32FC1', 4), ('64FC1', 8), ('8UC4', 4),
               ('bayer_rggb8', 1), ('bayer_bggr8', 1), ('bayer_gbrg16', 2), ('yuv422', 2), ('nv21', 1),
               ('MONO8', 1), ('mono 8', 1), ('', 1), ('\u00e9\u00e8' * 100, 1)]
SUPPORTED = ['mono8', 'mono16', 'bgr8', 'rgb8', 'bgra8', 'rgba8']


def image(width, height, encoding='mono8', step=None, data=None):
    return Image(height=height, width=width, encoding=encoding, is_bigendian=0,
                 step=width if step is None else step, data=bytes(width * height) if data is None else data)


def info_of(info, **changes):
    """A copy of the camera_info `info` with fields changed."""
    out = CameraInfo(height=info.height, width=info.width, distortion_model=info.distortion_model, D=list(info.D),
                     K=list(info.K), R=list(info.R), P=list(info.P))
    for k, v in changes.items():
        setattr(out, k, v)
    return out


def angle_between(q1, q2):
    c = abs(float(np.dot(q1, q2))) / (np.linalg.norm(q1) * np.linalg.norm(q2))
    return 2.0 * math.acos(min(1.0, c))


class HostileChecker(unittest.TestCase):
    def setUp(self):
        self.node = rospy.get_param('~node', '/tagloc_localisation')
        self.manager = rospy.get_param('~manager', '/tagloc_manager')
        self.timeout = rospy.get_param('~timeout', 30.0)
        self.tolerance = rospy.get_param('~tolerance', 0.05)
        self.angle_tolerance = rospy.get_param('~angle_tolerance', 0.02)
        self.offset = np.array([float(v) for v in rospy.get_param('~offset', '1.0 -2.0 0.5').split()])
        self.poses = {}
        self.diagnostics = None
        self.diagnostics_time = 0.0
        rospy.Subscriber(self.node + '/pose', PoseWithCovarianceStamped, self.on_pose, queue_size=1000)
        rospy.Subscriber('/diagnostics', DiagnosticArray, self.on_diagnostics, queue_size=100)
        self.image_pub = rospy.Publisher('/camera/image_raw', Image, queue_size=10)
        self.info_pub = rospy.Publisher('/camera/camera_info', CameraInfo, queue_size=10)
        # Frames of the bag in which at least two tags are in view, with their ground truth (position, quaternion).
        self.frames = []
        with rosbag.Bag(rospy.get_param('~bag')) as bag:
            images, infos, truth = {}, {}, {}
            for _, m, _ in bag.read_messages(topics=['/camera/image_raw', '/camera/camera_info',
                                                     '/ground_truth/base_pose', '/ground_truth/detections']):
                k = m.header.stamp
                if m._type == 'sensor_msgs/Image':
                    images[k] = m
                elif m._type == 'sensor_msgs/CameraInfo':
                    infos[k] = m
                elif m._type == 'geometry_msgs/PoseStamped':
                    p, q = m.pose.position, m.pose.orientation
                    truth[k] = (np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]))
                elif len(m.detections) >= 2 and k in images and k in infos and k in truth:
                    self.frames.append((images[k], infos[k], truth[k]))
                if len(self.frames) >= 3:
                    break
        self.truth_map = rospy.get_param('~truth_map')
        self.tmp = tempfile.mkdtemp(prefix='tagloc_hostile_')
        self.stamp = 7000.0
        self.sent = 0
        self.shift = np.zeros(3)  # the offset of the map in use from the ground truth
        self.good_index = 0
        self.report = []

    def on_pose(self, msg):
        self.poses.setdefault(msg.header.stamp.to_sec(), []).append(msg)

    def on_diagnostics(self, msg):
        for s in msg.status:
            if s.name.endswith('localisation') and 'tagloc_localisation' in s.hardware_id:
                self.diagnostics = {kv.key: kv.value for kv in s.values}
                self.diagnostics_time = time.time()

    def frames_in(self):
        """The diagnostics' "frames in" once a diagnostics message newer than now has arrived."""
        now = time.time()
        self.wait_for(lambda: self.diagnostics is not None and self.diagnostics_time > now + 0.05, 'diagnostics')
        return int(self.diagnostics['frames in'])

    def wait_for(self, predicate, what, timeout=None):
        start = time.time()
        while not predicate():
            self.assertLess(time.time() - start, timeout or self.timeout, 'timed out waiting for ' + what)
            self.assertFalse(rospy.is_shutdown())
            time.sleep(0.01)

    def manager_pid(self):
        uri = rosnode.get_api_uri(rosgraph.Master('/hostile_checker'), self.manager)
        code, _, pid = xmlrpc.client.ServerProxy(uri).getPid('/hostile_checker')
        self.assertEqual(code, 1)
        return pid

    def publish(self, img, info, stamp=None):
        """Publishes the pair with a new stamp (or `stamp`); returns the stamp (s)."""
        if stamp is None:
            self.stamp += 1.0
            stamp = self.stamp
        img.header.stamp = info.header.stamp = rospy.Time.from_sec(stamp)
        img.header.frame_id = info.header.frame_id = 'camera_optical_frame'
        self.info_pub.publish(info)
        self.image_pub.publish(img)
        self.sent += 1
        return stamp

    def good(self, what, stamp=None, encoding='mono8', timeout=None):
        """A good frame: waits for its pose and checks it against the ground truth in the map in use."""
        bag_image, bag_info, (position, quaternion) = self.frames[self.good_index % len(self.frames)]
        self.good_index += 1
        s = self.publish(convert(bag_image, encoding), info_of(bag_info), stamp)
        self.wait_for(lambda: s in self.poses, 'the pose of a good frame after ' + what, timeout)
        p = self.poses[s][-1].pose.pose
        e = np.linalg.norm(np.array([p.position.x, p.position.y, p.position.z]) - (position + self.shift))
        a = angle_between(np.array([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]), quaternion)
        self.assertLess(e, self.tolerance, 'position error of a good frame after ' + what)
        self.assertLess(a, self.angle_tolerance, 'orientation error of a good frame after ' + what)
        return s, e, a

    def hostile(self, what, img, info):
        """A hostile pair, then a good frame: no pose for the hostile one, the right pose for the good one."""
        t = time.time()
        s = self.publish(img, info)
        _, e, a = self.good(what)
        self.assertNotIn(s, self.poses, 'a pose for ' + what)
        self.report.append('%-58s no pose; next good frame %.1f mm, %.2f mrad (%.2f s)' %
                           (what, e * 1e3, a * 1e3, time.time() - t))

    def reload(self, path):
        rospy.set_param(self.node + '/map_path', path)
        t = time.time()
        res = rospy.ServiceProxy(self.node + '/reload_map', Trigger)()
        return res, time.time() - t

    def write_map(self, name, text):
        path = os.path.join(self.tmp, name)
        with open(path, 'w') as f:
            f.write(text)
        return path

    def warm_up(self):
        """A good frame every 0.5 s until one gets a pose (subscriptions connected both ways), then one checked."""
        self.wait_for(lambda: self.image_pub.get_num_connections() > 0 and self.info_pub.get_num_connections() > 0,
                      'the nodelet to subscribe')
        start = time.time()
        while not self.poses:
            self.assertLess(time.time() - start, self.timeout, 'no pose for a good frame')
            self.publish(convert(self.frames[0][0], 'mono8'), info_of(self.frames[0][1]))
            t = time.time()
            while time.time() - t < 0.5 and not self.poses:
                time.sleep(0.01)
        self.good('the start')

    def test_repeated_stamp(self):
        """A good image sent twice with one stamp, with no other image between: one pose for that stamp."""
        self.stamp = 90000.0
        self.warm_up()
        self.good_index -= 1
        s, _, _ = self.good('a stamp given once')
        self.good_index -= 1
        self.good('the same image and stamp again', s)  # returns at once: the stamp has a pose already
        self.good('the next stamp')
        self.assertEqual(len(self.poses[s]), 1, 'poses with one stamp')

    def test_hostile(self):
        self.assertEqual(len(self.frames), 3, 'the bag has no frames with two tags in view')
        pid = self.manager_pid()
        rospy.wait_for_service(self.node + '/reload_map', timeout=self.timeout)
        self.warm_up()
        # The frames sent from here on must all reach the callback (before, the subscriptions were connecting).
        frames_in0, sent0 = self.frames_in(), self.sent
        bag_image, info = self.frames[0][0], self.frames[0][1]
        w, h = bag_image.width, bag_image.height
        real = bytes(bag_image.data)

        # Images.
        for enc, bpp in UNSUPPORTED:
            self.hostile('encoding %r' % enc[:12], image(w, h, enc, w * bpp, bytes(w * h * bpp)), info_of(info))
        for enc in SUPPORTED:  # accepted: the right pose (checked by good())
            self.good('a %s image' % enc, encoding=enc)
        self.hostile('0x0 image, 0x0 camera_info', image(0, 0), info_of(info, width=0, height=0))
        self.hostile('0x0 image', image(0, 0), info_of(info))
        self.hostile('%dx0 image' % w, image(w, 0), info_of(info))
        self.hostile('data one byte short of height x step', image(w, h, data=real[:-1]), info_of(info))
        self.hostile('no data', image(w, h, data=b''), info_of(info))
        self.hostile('step smaller than the width', image(w, h, step=w - 280, data=real[:(w - 280) * h]),
                     info_of(info))
        self.hostile('bgr8, step = 3 x width - 1', image(w, h, 'bgr8', 3 * w - 1, bytes((3 * w - 1) * h)),
                     info_of(info))
        self.hostile('step 268436736 (height x step wraps to the data size)', image(w, h, step=268436736, data=real),
                     info_of(info))
        self.hostile('step 2^32 - 1', image(w, h, step=2**32 - 1, data=real), info_of(info))
        huge = 8000
        k = list(info.K)
        k[2], k[5] = huge / 2.0, huge / 2.0
        self.hostile('8000x8000 black image, its camera_info', image(huge, huge), info_of(info, width=huge, height=huge,
                                                                                          K=k))
        self.hostile('8000x8000 image, camera_info 1280x720', image(huge, huge), info_of(info))
        self.hostile('20000x1 image (wider than 16384)', image(20000, 1), info_of(info, width=20000, height=1, K=k))

        # camera_info (with the good image).
        def with_info(what, **changes):
            self.hostile(what, convert(bag_image, 'mono8'), info_of(info, **changes))

        def k_with(i, v):
            kk = list(info.K)
            kk[i] = v
            return kk
        with_info('camera_info fx NaN', K=k_with(0, float('nan')))
        with_info('camera_info cx NaN', K=k_with(2, float('nan')))
        with_info('camera_info fy inf', K=k_with(4, float('inf')))
        with_info('camera_info fx negative', K=k_with(0, -k[0]))
        with_info('camera_info K all zero', K=[0.0] * 9)
        with_info('camera_info fy zero', K=k_with(4, 0.0))
        with_info('camera_info 640x480 (image 1280x720)', width=640, height=480)
        with_info('camera_info 1280x721', height=h + 1)
        with_info('camera_info 0x0', width=0, height=0)
        with_info('camera_info 100000x100000', width=100000, height=100000)
        with_info('camera_info D with NaN', D=[0.01, float('nan'), 0.0, 0.0, 0.0])
        with_info('distortion model "kannala_brandt" (unknown)', distortion_model='kannala_brandt', D=[0.01] * 4)
        with_info('distortion model "" with D non-zero', distortion_model='', D=[0.01] * 5)
        with_info('plumb_bob with 3 coefficients', D=[0.01] * 3)
        with_info('plumb_bob with 6 coefficients', D=[0.01] * 6)
        with_info('plumb_bob with 100 coefficients', D=[0.001] * 100)
        with_info('equidistant with 5 coefficients', distortion_model='equidistant', D=[0.01] * 5)

        # Stamps going backwards and repeated (good images): handled, and the nodelet goes on localising.
        last = self.stamp
        back, e, a = self.good('a stamp 100 s back', last - 100.5)  # .5: a stamp no frame had
        time.sleep(0.5)  # any later pose for it (from a search) comes meanwhile
        self.report.append('%-58s %d pose(s), %.1f mm, %.2f mrad' % ('good frame, stamp 100 s back',
                                                                    len(self.poses[back]), e * 1e3, a * 1e3))
        # The same image and stamp again: refused (one pose per instant).
        self.good_index -= 1
        self.good('the same image and stamp again', back)  # returns at once: the stamp has a pose already
        self.good('stamps forward again')
        n = len(self.poses[back])
        self.report.append('%-58s %d pose(s) with that stamp in all' % ('good frame again, the same stamp', n))
        self.assertEqual(n, 1, 'poses with the stamp of a repeated image')

        # Map files: the shifted ground truth is accepted; no hostile file replaces it.
        with open(self.truth_map) as f:
            truth_text = f.read()
        tag_map = yaml.safe_load(truth_text)
        shifted = yaml.safe_load(truth_text)
        for t in shifted['tags']:
            for axis, v in zip('xyz', self.offset):
                t['position'][axis] = float(t['position'][axis]) + float(v)
        res, _ = self.reload(self.write_map('shifted.yaml', yaml.safe_dump(shifted)))
        self.assertTrue(res.success, res.message)
        self.shift = self.offset
        self.good('the shifted map')
        self.good('the shifted map')

        def variant(change):
            m = yaml.safe_load(truth_text)
            change(m)
            return yaml.safe_dump(m)

        def set_tag(field, value, index=3):
            return lambda m: m['tags'][index].__setitem__(field, value)

        def tag_block(i, j):
            return ('  - {id: %d, size: 0.224, position: {x: %d.0, y: %d.0, z: 0.0}, '
                    'orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}}\n' % (i, i % 97, j))
        header = 'format: tagloc_map/1\nfamily: tag36h11\nworld_frame: map\nreference_tag: 0\ntags:\n'
        big = header + ''.join(tag_block(i, 0) for i in range(587)) + tag_block(5, 1)
        filler = '# ' + 'x' * 1020 + '\n'
        big += filler * (50 * 1024 * 1024 // len(filler))
        maps = [
            ('empty file', ''),
            ('not YAML', 'format: tagloc_map/1\ntags: [{id: 0, size: 0.224\n  :: ]]] }\x00\x01'),
            ('a YAML list, not a map', '- 1\n- 2\n'),
            ('nested 10,000 deep', '[' * 10000 + ']' * 10000),
            ('nested 10,000 deep (mappings)', '{a: ' * 10000 + '}' * 10000),
            ('50 MB (a duplicate id after 587 tags)', big),
            ('NaN in a position', variant(lambda m: m['tags'][3]['position'].__setitem__('x', float('nan')))),
            ('NaN in a quaternion', variant(lambda m: m['tags'][3]['orientation'].__setitem__('w', float('nan')))),
            ('zero quaternion', variant(set_tag('orientation', {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 0.0}))),
            ('non-unit quaternion (norm 2)', variant(set_tag('orientation', {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 2.0}))),
            ('duplicate id', variant(lambda m: m['tags'].append(dict(m['tags'][2], id=4)))),
            ('id 587 (tag36h11 has 0..586)', variant(lambda m: m['tags'].append(dict(m['tags'][2], id=587)))),
            ('id -1', variant(set_tag('id', -1))),
            ('size 0', variant(set_tag('size', 0.0))),
            ('size -0.224', variant(set_tag('size', -0.224))),
            ('size NaN', variant(set_tag('size', float('nan')))),
            ('no tags', variant(lambda m: m.__setitem__('tags', []))),
            ('family of another map (tag16h5)', variant(lambda m: m.__setitem__('family', 'tag16h5'))),
        ]
        self.assertEqual(tag_map['family'], 'tag36h11')
        for what, text in maps:
            path = self.write_map('hostile_%d.yaml' % len(self.report), text)
            rss0 = self.manager_rss_kb(pid)
            res, seconds = self.reload(path)
            self.assertFalse(res.success, 'map file %s was accepted' % what)
            self.assertIn(path, res.message, 'the error does not name the file: ' + res.message)
            self.assertIn('still using', res.message)
            _, e, a = self.good('the map file ' + what)
            _, e2, _ = self.good('the map file ' + what)
            rss1 = self.manager_rss_kb(pid)
            # A map file is at most 1 MiB of text: a refused file may not leave the manager much bigger.
            self.assertLess(rss1 - rss0, 64 * 1024, 'the manager grew by %d kB after the map file %s' %
                            (rss1 - rss0, what))
            self.report.append('%-58s refused in %.2f s, old map kept (%.1f mm, %.1f mm), RSS %+d kB: %s' %
                               ('map file: ' + what, seconds, e * 1e3, e2 * 1e3, rss1 - rss0, res.message[:150]))

        # The ground-truth map again, and the end state.
        res, _ = self.reload(self.truth_map)
        self.assertTrue(res.success, res.message)
        self.shift = np.zeros(3)
        s, e, a = self.good('the ground-truth map reloaded')
        self.report.append('%-58s pose %.1f mm, %.2f mrad from the ground truth' % ('end: a good frame', e * 1e3, a * 1e3))
        self.assertEqual(self.manager_pid(), pid, 'the manager was restarted')
        self.assertTrue(os.path.exists('/proc/%d' % pid), 'the manager process is gone')
        # Diagnostics count every pair sent since the warm-up (the images were processed, not dropped on the way).
        self.wait_for(lambda: self.frames_in() - frames_in0 >= self.sent - sent0, 'the diagnostics to count %d frames'
                      % (self.sent - sent0))
        self.assertEqual(self.frames_in() - frames_in0, self.sent - sent0, 'frames counted by the diagnostics')
        self.report.append('diagnostics: %s frames in, %s with a pose, %s dropped by an exception; last problem: %s' %
                           (self.diagnostics['frames in'], self.diagnostics['frames with pose'],
                            self.diagnostics['frames dropped (exception)'], self.diagnostics['last problem'][:120]))
        rospy.loginfo('hostile inputs:\n  ' + '\n  '.join(self.report))
        print('hostile inputs:\n  ' + '\n  '.join(self.report))

    @staticmethod
    def manager_rss_kb(pid):
        with open('/proc/%d/status' % pid) as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
        raise AssertionError('no VmRSS for pid %d' % pid)


if __name__ == '__main__':
    rospy.init_node('hostile_checker')
    rostest.rosrun('tagloc_localisation', 'hostile_checker', HostileChecker, sys.argv)
