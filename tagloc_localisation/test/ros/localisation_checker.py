#!/usr/bin/env python3
"""rostest checker of the localisation nodelet on a synthetic bag with ground truth.

Reads the bag itself (ground truth /ground_truth/base_pose and /camera/camera_info) and the ground-truth map, and
decides for every frame, from the truth alone, which map tags are fully visible (all four corners in front of the
camera, inside the image, the tag facing the camera). Subscribes ~pose of the nodelet, matches each pose to the
ground truth by stamp (exactly), and asserts against tolerances given as private parameters:

  ~bag, ~truth_map, ~camera_mount ("x y z yaw pitch roll" of the camera in base_link), ~pose_topic
  ~max_rms (m), ~max_error (m), ~max_rotation_rms (deg), ~min_localised (fraction of frames with a fully visible
  map tag that get a pose), ~max_rotation_error (deg; a 180 deg flip shows here), ~nees_min, ~nees_max (mean NEES;
  a negative value skips the check), ~timeout (s, wall), ~idle_timeout (s, wall, no new pose once the bag ended),
  ~report (path of a JSON file with the figures; empty = none), ~label,
  ~max_lockins (lock-ins allowed; negative skips the check): a lock-in is a run of frames with a rotation error
  above 2 deg longer than 3 frames while a second usable map tag (<= 60 deg off its normal, >= 25 px) is fully
  visible, or longer than 10 frames at all (a frame without a pose ends no run: it is not a correct pose).
With ~path_topic set (the nodelet's ~path), also asserts that the last ~path received holds every ~pose, in order
and unchanged, in ~world_frame (default map), and that ~path came at most ~path_max_rate (Hz, default 2) times a
second (counted over the run, plus two).
Also asserts that no pose is published for frames in which no map tag is visible at all. The report gives the
figures per frame class, from the truth alone: one tag (and among them far frontal: >= 2.5 m, <= 10 deg off the
normal), several tags with one grazing (>= 55 deg off its normal), several good tags.
"""
import json
import threading
import math
import sys
import time
import unittest

import cv2
import numpy as np
import rosbag
import rospy
import rostest
import yaml
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Path
from diagnostic_msgs.msg import DiagnosticArray
from tagloc_msgs.msg import TagDetectionArray


def quat_to_rot(x, y, z, w):
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def pose_to_T(p):
    T = np.eye(4)
    T[:3, :3] = quat_to_rot(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
    T[:3, 3] = [p.position.x, p.position.y, p.position.z]
    return T


def ypr_to_T(x, y, z, yaw, pitch, roll):
    def rx(a):
        return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])

    def ry(a):
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    def rz(a):
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    T = np.eye(4)
    T[:3, :3] = rz(yaw) @ ry(pitch) @ rx(roll)
    T[:3, 3] = [x, y, z]
    return T


def rot_log(R):
    """Rotation vector of R."""
    c = max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))
    angle = math.acos(c)
    if angle < 1e-12:
        return np.zeros(3)
    if angle > math.pi - 1e-6:
        w, v = np.linalg.eigh(R + R.T)
        axis = v[:, np.argmax(w)]
        return angle * axis
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2.0 * math.sin(angle))
    return angle * axis


def map_tags(tag_map):
    """The tags of a map file (yaml.safe_load of it): id, size and T_world_tag (4x4)."""
    tags = []
    for t in tag_map['tags']:
        T = np.eye(4)
        o, p = t['orientation'], t['position']
        T[:3, :3] = quat_to_rot(o['x'], o['y'], o['z'], o['w'])
        T[:3, 3] = [p['x'], p['y'], p['z']]
        tags.append({'id': t['id'], 'size': t['size'], 'T': T})
    return tags


def key(stamp):
    return (stamp.secs, stamp.nsecs)


class LocalisationChecker(unittest.TestCase):
    def setUp(self):
        self.lock = threading.Lock()  # subscriber threads vs the test thread
        self.poses = {}
        self.last_pose_wall = 0.0
        self.frozen = False
        self.duplicates = 0
        rospy.Subscriber(rospy.get_param('~pose_topic', '/tagloc_localisation/pose'), PoseWithCovarianceStamped,
                         self.on_pose, queue_size=10000)
        self.detections = {}
        rospy.Subscriber(rospy.get_param('~detections_topic', '/tagloc_localisation/detections'), TagDetectionArray,
                         self.on_detections, queue_size=10000)

        self.frame_times = []
        self.attitude_used = 0.0  # estimates with the IMU's attitude prior in them (the diagnostics' running count)
        self.attitude_used_stamp = 0.0  # stamp of the diagnostics that said it (they lag the poses by up to 2 s)
        rospy.Subscriber('/diagnostics', DiagnosticArray, self.on_diagnostics, queue_size=100)
        self.path = None
        self.path_arrivals = []
        if rospy.get_param('~path_topic', ''):
            rospy.Subscriber(rospy.get_param('~path_topic'), Path, self.on_path, queue_size=100)

    def on_path(self, msg):
        with self.lock:
            if not self.frozen:
                self.path = msg
                self.path_arrivals.append(time.time())

    def check_path(self):
        """The last ~path holds every ~pose in order, in the world frame, and came at most ~path_max_rate."""
        self.assertIsNotNone(self.path, 'no ~path on %s' % rospy.get_param('~path_topic'))
        self.assertEqual(self.path.header.frame_id, rospy.get_param('~world_frame', 'map'))
        stamps = sorted(self.poses)
        got = [key(p.header.stamp) for p in self.path.poses]
        self.assertEqual(len(got), len(stamps), 'the last ~path holds %d poses, ~pose gave %d' %
                         (len(got), len(stamps)))
        self.assertEqual(got, stamps, 'the last ~path is not the ~pose stamps in order')
        for p in self.path.poses:
            q = self.poses[key(p.header.stamp)][0].pose.pose
            self.assertAlmostEqual(p.pose.position.x, q.position.x, places=9)
            self.assertAlmostEqual(p.pose.position.y, q.position.y, places=9)
            self.assertAlmostEqual(p.pose.position.z, q.position.z, places=9)
            self.assertAlmostEqual(p.pose.orientation.w, q.orientation.w, places=9)
        span = self.path_arrivals[-1] - self.path_arrivals[0]
        rate = rospy.get_param('~path_max_rate', 2.0)
        self.assertLessEqual(len(self.path_arrivals), rate * span + 2,
                             '%d ~path messages in %.1f s' % (len(self.path_arrivals), span))

    def on_diagnostics(self, msg):
        for st in msg.status:
            if st.name.endswith('localisation'):
                values = {kv.key: kv.value for kv in st.values}
                with self.lock:
                    count = float(values.get('estimates with the IMU attitude prior', 0))
                    if not self.frozen and count >= self.attitude_used:
                        self.attitude_used = count
                        self.attitude_used_stamp = msg.header.stamp.to_sec()
                if 'per-frame time mean (ms)' in values and float(values.get('frames in', 0)) > 0:
                    with self.lock:
                        if not self.frozen:
                            self.frame_times.append((float(values['per-frame time mean (ms)']),
                                                     float(values['per-frame time max (ms)']),
                                                     float(values.get('detection time mean (ms)', 'nan')),
                                                     float(values.get('tag poses + estimator time mean (ms)', 'nan'))))

    def on_detections(self, msg):
        with self.lock:
            if not self.frozen:
                self.detections[key(msg.header.stamp)] = msg

    def on_pose(self, msg):
        k = key(msg.header.stamp)
        with self.lock:
            if self.frozen:
                return
            if k in self.poses:
                self.duplicates += 1
            self.poses[k] = (msg, time.time())
            self.last_pose_wall = time.time()

    def corner_errors(self, k):
        """{id: (used, max corner error px)} of the nodelet's detections in frame k against the exact corners."""
        out = {}
        msg = self.detections.get(k)
        true = self.true_corners.get(k, {}) if hasattr(self, 'true_corners') else {}
        if msg is None:
            return out
        for d in msg.detections:
            err = None
            if d.id in true:
                err = round(float(np.max(np.linalg.norm(np.array([[c.x, c.y] for c in d.corners]) - true[d.id],
                                                        axis=1))), 3)
            out[d.id] = (d.used, err)
        return out

    def load_truth(self):
        bag_path = rospy.get_param('~bag')
        truth = {}
        info = None
        self.true_corners = {}
        with rosbag.Bag(bag_path) as bag:
            for _, m, _ in bag.read_messages(
                    topics=['/ground_truth/base_pose', '/camera/camera_info', '/ground_truth/detections']):
                if m._type == 'tagloc_msgs/TagDetectionArray':
                    self.true_corners[key(m.header.stamp)] = {
                        d.id: np.array([[c.x, c.y] for c in d.corners]) for d in m.detections}
                elif m._type == 'geometry_msgs/PoseStamped':
                    truth[key(m.header.stamp)] = (m.header.stamp.to_sec(), pose_to_T(m.pose))
                elif info is None:
                    info = m
        with open(rospy.get_param('~truth_map')) as f:
            tag_map = yaml.safe_load(f)
        mount = [float(v) for v in rospy.get_param('~camera_mount', '0 0 0 -1.5708 0 -1.5708').split()]
        return truth, info, tag_map, ypr_to_T(*mount)

    @staticmethod
    def visibility(T_world_base, T_base_cam, info, tags):
        """(fully visible ids, any corner of any map tag visible, {id: (distance m, viewing angle deg, size px)} of
        the fully visible ones) for one frame."""
        T_cam_world = np.linalg.inv(T_world_base @ T_base_cam)
        K = np.array(info.K).reshape(3, 3)
        D = np.array(info.D) if info.distortion_model in ('plumb_bob', 'rational_polynomial') else np.zeros(5)
        full, any_visible, geometry = [], False, {}
        for t in tags:
            s = t['size'] / 2.0
            corners = np.array([[-s, -s, 0, 1], [s, -s, 0, 1], [s, s, 0, 1], [-s, s, 0, 1]]).T
            p = (T_cam_world @ t['T'] @ corners)[:3]
            normal_cam = (T_cam_world @ t['T'])[:3, 2]
            centre = (T_cam_world @ t['T'])[:3, 3]
            if np.any(p[2] <= 0.05) or normal_cam.dot(-centre) <= 0:
                if np.any(p[2] > 0.05) and normal_cam.dot(-centre) > 0:
                    any_visible = True
                continue
            if info.distortion_model == 'equidistant':
                px, _ = cv2.fisheye.projectPoints(p.T.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K,
                                                  np.array(info.D[:4]))
            else:
                px, _ = cv2.projectPoints(p.T.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
            px = px.reshape(-1, 2)
            inside = (px[:, 0] >= 0) & (px[:, 0] <= info.width - 1) & (px[:, 1] >= 0) & (px[:, 1] <= info.height - 1)
            if np.all(inside):
                full.append(t['id'])
                dist = float(np.linalg.norm(centre))
                angle = math.degrees(math.acos(max(-1.0, min(1.0, normal_cam.dot(-centre) / dist))))
                x, y = px[:, 0], px[:, 1]
                area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
                geometry[t['id']] = (dist, angle, math.sqrt(area))
            if np.any(inside):
                any_visible = True
        return full, any_visible, geometry

    def test_trajectory(self):
        label = rospy.get_param('~label', 'localisation')
        truth, info, tag_map, T_base_cam = self.load_truth()
        self.assertTrue(truth, 'no ground truth in the bag')
        self.assertIsNotNone(info, 'no camera_info in the bag')
        tags = map_tags(tag_map)
        frames = {}
        for k, (t, T) in truth.items():
            full, any_visible, geometry = self.visibility(T, T_base_cam, info, tags)
            frames[k] = {'t': t, 'T': T, 'full': full, 'any': any_visible, 'geometry': geometry}
        last_stamp = max(f['t'] for f in frames.values())

        # Wait (bounded) until the bag has played to its end and no new pose arrived for idle_timeout.
        timeout = rospy.get_param('~timeout', 240.0)
        idle = rospy.get_param('~idle_timeout', 8.0)
        start = time.time()
        while time.time() - start < timeout and not rospy.is_shutdown():
            now = rospy.Time.now().to_sec()
            with self.lock:
                newest = self.last_pose_wall
            if now >= last_stamp and time.time() - max(newest, start) > idle:
                break
            time.sleep(0.2)
        with self.lock:  # from here on the callbacks drop their messages: the test thread reads alone
            self.frozen = True
        self.assertGreaterEqual(rospy.Time.now().to_sec(), last_stamp, 'the bag did not play to its end in time')

        # Errors, by number of fully visible tags.
        names = ['one tag', 'far frontal', 'several tags', 'grazing beside near', 'several good', 'all']
        groups = {name: [] for name in names}
        localised = {name: [0, 0] for name in names}
        lock = {'run': 0, 'run_second': 0, 'counted': False, 'count': 0, 'at': []}
        unexpected = []
        worst = []
        per_frame = []  # for ~frames_csv
        unmatched = [k for k in self.poses if k not in frames]
        for k, f in sorted(frames.items()):
            n_full = len(f['full'])
            got = self.poses.get(k)
            if not f['any'] and got is not None:
                unexpected.append(f['t'])
            if n_full == 0:
                continue
            geo = f['geometry'].values()
            if n_full == 1:
                cls = ['one tag'] + (['far frontal'] if all(d >= 2.5 and a <= 10.0 for d, a, _ in geo) else [])
            else:
                cls = ['several tags', 'grazing beside near' if any(a >= 55.0 for _, a, _ in geo) else 'several good']
            cls.append('all')
            second_usable = sum(1 for _, a, px in geo if a <= 60.0 and px >= 25.0) >= 2
            for name in cls:
                localised[name][1] += 1
                localised[name][0] += got is not None
            if got is None:
                continue
            msg = got[0]
            T_est = pose_to_T(msg.pose.pose)
            dp = f['T'][:3, 3] - T_est[:3, 3]
            dth = rot_log(f['T'][:3, :3] @ T_est[:3, :3].T)
            e = np.concatenate([dp, dth])
            C = np.array(msg.pose.covariance).reshape(6, 6)
            try:
                nees = float(e @ np.linalg.solve(C, e))
            except np.linalg.LinAlgError:
                nees = float('inf')
            for name in cls:
                groups[name].append((np.linalg.norm(dp), np.linalg.norm(dth), nees, math.sqrt(np.trace(C[:3, :3])),
                                     math.sqrt(np.trace(C[3:, 3:]))))
            if np.degrees(np.linalg.norm(dth)) > 2.0:
                lock['run'] += 1
                lock['run_second'] = lock['run_second'] + 1 if second_usable else 0
                if not lock['counted'] and (lock['run'] > 10 or lock['run_second'] > 3):
                    lock['count'] += 1
                    lock['counted'] = True
                    lock['at'].append(f['t'])
            else:
                lock.update(run=0, run_second=0, counted=False)
            worst.append((float(np.degrees(np.linalg.norm(dth))), float(np.linalg.norm(dp)), f['t'], f['full'], nees,
                          self.corner_errors(k)))
            per_frame.append((f['t'], n_full, ' '.join(str(i) for i in sorted(f['full'])), float(np.linalg.norm(dp)),
                              float(np.degrees(np.linalg.norm(dth))), nees, math.sqrt(np.trace(C[:3, :3])),
                              msg.header.stamp.to_sec()) + tuple(float(x) for x in f['T'][:3, 3]))

        def stats(rows):
            if not rows:
                return None
            a = np.array(rows)
            return {'n': len(rows), 'rms_m': float(np.sqrt(np.mean(a[:, 0] ** 2))), 'median_m': float(np.median(a[:, 0])),
                    'max_m': float(np.max(a[:, 0])), 'rot_rms_deg': float(np.degrees(np.sqrt(np.mean(a[:, 1] ** 2)))),
                    'rot_max_deg': float(np.degrees(np.max(a[:, 1]))), 'nees_mean': float(np.mean(a[:, 2])),
                    'nees_median': float(np.median(a[:, 2])),
                    'predicted_rms_m': float(np.sqrt(np.mean(a[:, 3] ** 2))),
                    'predicted_rot_rms_deg': float(np.degrees(np.sqrt(np.mean(a[:, 4] ** 2))))}

        report = {'label': label, 'frames': len(frames), 'poses': len(self.poses),
                  'frames_without_any_map_tag': sum(1 for f in frames.values() if not f['any']),
                  'poses_without_any_map_tag': len(unexpected), 'unmatched_poses': len(unmatched),
                  'duplicate_poses': self.duplicates, 'lock_ins': lock['count'], 'lock_in_times': lock['at'][:10]}
        for name in groups:
            report[name] = stats(groups[name])
            n_ok, n = localised[name]
            report[name + ' localised'] = [n_ok, n, (n_ok / n) if n else None]
        busy = [t for t in self.frame_times if t[0] > 0]
        if busy:
            report['per-frame callback ms (diagnostics windows: mean of means, max; detection, poses+estimator)'] = [
                float(np.mean([t[0] for t in busy])), float(np.max([t[1] for t in busy])),
                float(np.mean([t[2] for t in busy])), float(np.mean([t[3] for t in busy]))]
        report['estimates with the IMU attitude prior (diagnostics)'] = self.attitude_used
        report['worst rotation frames (deg, m, t, tags, nees)'] = sorted(worst, reverse=True)[:10]
        # Corner error of the detector against the exact projected corners the bag carries (when it does).
        errs = []
        for k, msg in self.detections.items():
            true = self.true_corners.get(k, {})
            for d in msg.detections:
                if d.id in true:
                    errs.append(np.array([[c.x, c.y] for c in d.corners]) - true[d.id])
        if errs:
            e = np.concatenate(errs)
            report['corner_error_px'] = {'corners': int(e.shape[0]), 'mean_x': float(e[:, 0].mean()),
                                         'mean_y': float(e[:, 1].mean()), 'std_x': float(e[:, 0].std()),
                                         'std_y': float(e[:, 1].std()),
                                         'rms': float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)) / 2.0))}
        text = json.dumps(report, indent=1)
        rospy.loginfo('%s figures:\n%s', label, text)
        print('%s figures:\n%s' % (label, text))
        frames_csv = rospy.get_param('~frames_csv', '')
        if frames_csv:  # one row per localised frame, for a look at where the error is
            with open(frames_csv, 'w') as f:
                f.write('t,tags_full,tag_ids,error_m,rotation_error_deg,nees,position_sigma_m,stamp,true_x,true_y,true_z\n')
                for row in per_frame:
                    f.write('%.3f,%d,%s,%.6f,%.5f,%.3f,%.6f,%.3f,%.5f,%.5f,%.5f\n' % row)
        report_path = rospy.get_param('~report', '')
        if report_path:
            with open(report_path, 'w') as f:
                f.write(text + '\n')

        all_stats = report['all']
        self.assertIsNotNone(all_stats, 'no pose matched a ground-truth frame with a fully visible map tag')
        self.assertEqual(unmatched, [], 'poses with stamps of no image: %s' % unmatched[:5])
        self.assertEqual(unexpected, [], 'poses for frames with no map tag in view: %s' % unexpected[:5])
        n_ok, n, frac = report['all localised']
        self.assertGreaterEqual(frac, rospy.get_param('~min_localised', 0.99),
                                'localised %d of %d frames with a fully visible map tag' % (n_ok, n))
        self.assertLessEqual(all_stats['rms_m'], rospy.get_param('~max_rms', 0.02))
        self.assertLessEqual(all_stats['max_m'], rospy.get_param('~max_error', 0.10))
        self.assertLessEqual(all_stats['rot_rms_deg'], rospy.get_param('~max_rotation_rms', 0.5))
        self.assertLessEqual(all_stats['rot_max_deg'], rospy.get_param('~max_rotation_error', 30.0),
                             'a flipped pose')
        nees_min, nees_max = rospy.get_param('~nees_min', -1.0), rospy.get_param('~nees_max', -1.0)
        if nees_min >= 0:
            self.assertGreaterEqual(all_stats['nees_mean'], nees_min)
        if nees_max >= 0:
            self.assertLessEqual(all_stats['nees_mean'], nees_max)
        min_aided = rospy.get_param('~min_attitude_fraction', -1.0)
        if min_aided >= 0:
            # against the poses published up to the diagnostics that gave the count: the diagnostics are published
            # once a second of ROS time, which stops with the bag, so the last count can miss its last 1-2 s
            poses_then = sum(1 for m, _ in self.poses.values() if m.header.stamp.to_sec() <= self.attitude_used_stamp)
            self.assertGreater(poses_then, 0.9 * len(self.poses), 'diagnostics stopped early: %d of %d poses' %
                               (poses_then, len(self.poses)))
            self.assertGreaterEqual(self.attitude_used, min_aided * poses_then,
                                    'the IMU attitude prior was in %d estimates, %d poses by then'
                                    % (self.attitude_used, poses_then))
        if rospy.get_param('~path_topic', ''):
            self.check_path()
        max_lockins = rospy.get_param('~max_lockins', -1)
        if max_lockins >= 0:
            self.assertLessEqual(lock['count'], max_lockins, 'lock-ins at t = %s' % lock['at'][:10])


if __name__ == '__main__':
    rospy.init_node('localisation_checker')
    rostest.rosrun('tagloc_localisation', 'localisation_checker', LocalisationChecker, sys.argv)
