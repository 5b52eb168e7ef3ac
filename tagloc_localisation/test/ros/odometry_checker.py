#!/usr/bin/env python3
"""rostest checker of the localisation nodelet's ~odometry (nav_msgs/Odometry at the IMU rate) on a synthetic bag.

Reads the bag itself: the ground truth /ground_truth/base_pose (T_world_base at the image stamps; interpolated at
each odometry stamp between its two neighbours, position linearly, rotation by slerp), the IMU stamps, the
camera_info, and the ground-truth map; with ~imu_mount set, the rotation and angular velocity come from the exact
/ground_truth/imu (IMU rate, its gravity-aligned frame tied to the world by the truth poses) instead, which follows
fast turns that 10 Hz slerp cannot; and decides per image from the truth alone whether a map tag is fully visible
(localisation_checker's rule). An image "with a tag" is one with a fully visible map tag that the nodelet receives
(not left out by an image gap relay). A blind stretch is the time between two consecutive images with a tag more than
~blind_min apart (no pose to correct the filter): a stretch of the bag without tags, or the relay's gap. Messages
inside a blind stretch are "in the gap"; the others, after the first image with a tag, are "with tags". With
~blind_until_pose, an image with a tag counts only when a ~pose of its stamp arrived, and a stretch ends when that
pose arrived (the clock when the checker received it; the odometry published before it could not have it): images
whose tags no estimator can detect (blurred by a turn into or out of a stretch without tags) do not end the stretch.

Errors in the convention of ~pose: dp = p_true - p_est (world axes, m), dtheta = Log(R_true R_est^T) (about the
world's fixed axes, rad); position NEES = dp^T P_pp^-1 dp (3 dof, mean 3 when consistent); the rotation NEES (3 dof)
and the twist errors (against the truth's finite differences) are reported.

Parameters (private), tolerances with a negative value skip their check:
  ~bag, ~truth_map, ~camera_mount ("x y z yaw pitch roll" of the camera in base_link)
  ~odometry_topic (/tagloc_localisation/odometry), ~pose_topic (/tagloc_localisation/pose),
  ~world_frame (map), ~base_frame (base_link): header.frame_id and child_frame_id of every message
  ~imu_bag_topic (/imu/data): the IMU in the bag; every odometry stamp must be one of its stamps
  ~imu_mount ("x y z yaw pitch roll" of imu_link in base_link; default "": /ground_truth/imu not used)
  ~image_bag_topic (/camera/image_raw), ~gap_start, ~gap_length (s; gap_length <= 0 = no relay gap): the image gap
      of topic_gap_relay (the same window: origin = the first image's stamp in the bag)
  ~min_rate_fraction: odometry messages per second while the filter is up (runs of messages no more than
      ~max_pause s apart, default 0.25) >= this fraction of the bag's IMU rate
  ~max_rms, ~max_error (m), ~max_rotation_rms (deg): position RMS, max and rotation RMS with tags, leaving out the
      first ~settle_time s (default 0) of each run of messages (the filter starts from one pose, whose error it
      carries until the next poses are in; reported as "with tags, from the starts")
  ~blind_until_pose (bool, default false): see above
  ~probe_after (s, default 2.0), ~max_gap_error (m): in every blind stretch at least probe_after long, the position
      error of the message nearest to (last image with a tag + probe_after) (within ~max_pause), and
  ~min_gap_coverage (s, default probe_after): how long odometry kept publishing into each such stretch
  ~nees_min, ~nees_max: mean position NEES over all messages and over the messages in the gap
  ~max_step (m), ~step_sigmas (default 3.0): between consecutive messages (<= max_pause apart), the position step
      <= max_step + speed * dt + step_sigmas * sigma_p (speed: the larger twist of the two; sigma_p: sqrt of the
      trace of the earlier message's position covariance; a Kalman correction is of the size of the prior sigma)
  ~max_velocity_rms (m/s), ~max_angular_velocity_rms (deg/s): twist against the truth's finite differences
  ~imu_cut, ~pressure_cut (s after the first message of ~imu_bag_topic / ~pressure_bag_topic (/pressure) in the
      bag; negative = none; the relays' definition): after an IMU cut no odometry is stamped after the cut, there
      was odometry in the second before it, and >= ~min_poses_after_cut (default 5) ~pose follow it; after a
      pressure cut odometry keeps publishing for >= ~min_pressure_cut_coverage s (default 2.0) without a jump
      (the step rule above) and >= ~min_poses_after_cut ~pose follow it
  ~min_messages (default 100), ~timeout (s, wall, default 240), ~idle_timeout (s, wall, no new odometry or pose
  once the bag ended, default 8), ~report (JSON file of the figures; empty = none), ~label
"""
import json
import math
import sys
import threading
import time
import unittest

import numpy as np
import rosbag
import rospy
import rostest
import yaml
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry

from localisation_checker import LocalisationChecker, key, map_tags, pose_to_T, quat_to_rot, rot_log, ypr_to_T
from topic_gap_relay import first_stamp, in_window

DEFAULTS = {
    'odometry_topic': '/tagloc_localisation/odometry', 'pose_topic': '/tagloc_localisation/pose',
    'world_frame': 'map', 'base_frame': 'base_link', 'camera_mount': '0 0 0 -1.5708 0 -1.5708',
    'imu_bag_topic': '/imu/data', 'imu_mount': '', 'pressure_bag_topic': '/pressure',
    'image_bag_topic': '/camera/image_raw',
    'gap_start': 0.0, 'gap_length': 0.0, 'imu_cut': -1.0, 'pressure_cut': -1.0,
    'blind_min': 0.25, 'blind_until_pose': False, 'max_pause': 0.25, 'min_rate_fraction': 0.95, 'max_rms': -1.0, 'max_error': -1.0,
    'max_rotation_rms': -1.0, 'probe_after': 2.0, 'max_gap_error': -1.0, 'min_gap_coverage': None,
    'nees_min': -1.0, 'nees_max': -1.0, 'max_step': -1.0, 'step_sigmas': 3.0, 'max_velocity_rms': -1.0,
    'max_angular_velocity_rms': -1.0, 'min_poses_after_cut': 5, 'min_pressure_cut_coverage': 2.0,
    'min_messages': 100, 'settle_time': 0.0, 'timeout': 240.0, 'idle_timeout': 8.0, 'report': '', 'label': 'odometry'}


def read_params():
    """The checker's parameters: the private ones over DEFAULTS; ~bag and ~truth_map are required."""
    p = {name: rospy.get_param('~' + name, value) for name, value in DEFAULTS.items()}
    p['bag'] = rospy.get_param('~bag')
    p['truth_map'] = rospy.get_param('~truth_map')
    return p


def quat_of(R):
    """Unit quaternion [x, y, z, w] of rotation matrix R."""
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def rot_exp(v):
    """Rotation matrix of rotation vector v."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = np.asarray(v) / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


class BagTruth(object):
    """What the checker reads from the bag: truth poses, per-image tag visibility, IMU stamps, topic origins."""

    def __init__(self, p):
        self.stamps, self.T, self.frames = [], [], {}
        info = None
        imu_keys = []
        with rosbag.Bag(p['bag']) as bag:
            for topic, m, _ in bag.read_messages(
                    topics=['/ground_truth/base_pose', '/camera/camera_info', p['imu_bag_topic']]):
                if topic == '/ground_truth/base_pose':
                    self.stamps.append(m.header.stamp.to_sec())
                    self.T.append(pose_to_T(m.pose))
                elif topic == '/camera/camera_info':
                    info = info or m
                else:
                    imu_keys.append(key(m.header.stamp))
        order = np.argsort(self.stamps)
        self.stamps = np.array(self.stamps)[order]
        self.T = [self.T[i] for i in order]
        self.imu_keys = set(imu_keys)
        imu_t = sorted(s + 1e-9 * n for s, n in imu_keys)
        self.imu_rate = (len(imu_t) - 1) / (imu_t[-1] - imu_t[0]) if len(imu_t) > 1 else 0.0
        with open(p['truth_map']) as f:
            tag_map = yaml.safe_load(f)
        tags = map_tags(tag_map)
        T_base_cam = ypr_to_T(*[float(v) for v in p['camera_mount'].split()])
        self.image_origin = first_stamp(p['bag'], p['image_bag_topic'])
        self.imu_origin = first_stamp(p['bag'], p['imu_bag_topic'])
        self.pressure_origin = first_stamp(p['bag'], p['pressure_bag_topic'])
        # Images with a tag that reach the nodelet, and the blind stretches between them.
        tagged = []
        for t, T in zip(self.stamps, self.T):
            full, _, _ = LocalisationChecker.visibility(T, T_base_cam, info, tags)
            left_out = p['gap_length'] > 0 and in_window(t, self.image_origin, p['gap_start'], p['gap_length'])
            if full and not left_out:
                tagged.append(t)
        self.tagged = tagged
        self.set_blind(tagged, p['blind_min'])
        # Truth velocities for the twist: world linear velocity at the samples (central differences), body angular
        # velocity between samples.
        P = np.array([T[:3, 3] for T in self.T])
        self.v_world = np.gradient(P, self.stamps, axis=0) if len(P) > 2 else np.zeros_like(P)
        self.w_body = [rot_log(self.T[i][:3, :3].T @ self.T[i + 1][:3, :3]) / (self.stamps[i + 1] - self.stamps[i])
                       for i in range(len(self.T) - 1)]
        self.imu_truth = None
        self.imu_alignment_spread_deg = None
        if p['imu_mount']:
            self.load_imu_truth(p)

    def load_imu_truth(self, p):
        """R_world_base and w_base at the IMU rate from /ground_truth/imu: R_world_base = A R_g_imu R_base_imu^T with
        A = R_world_g the constant tie of the IMU's gravity-aligned frame to the world (mean over the truth poses)."""
        R_bi = ypr_to_T(*[float(v) for v in p['imu_mount'].split()])[:3, :3]
        t, R, w = [], [], []
        with rosbag.Bag(p['bag']) as bag:
            for _, m, _ in bag.read_messages(topics=['/ground_truth/imu']):
                o, a = m.orientation, m.angular_velocity
                t.append(m.header.stamp.to_sec())
                R.append(quat_to_rot(o.x, o.y, o.z, o.w))
                w.append(R_bi @ np.array([a.x, a.y, a.z]))
        if len(t) < 2:
            return
        t = np.array(t)
        ties = []
        for ts, T in zip(self.stamps, self.T):
            i = int(np.argmin(np.abs(t - ts)))
            if abs(t[i] - ts) < 1e-6:
                ties.append(T[:3, :3] @ R_bi @ R[i].T)
        if not ties:
            return
        U, _, Vt = np.linalg.svd(sum(ties))
        A = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt  # chordal mean
        self.imu_alignment_spread_deg = float(max(np.degrees(np.linalg.norm(rot_log(A.T @ B))) for B in ties))
        self.imu_truth = (t, [A @ Ri @ R_bi.T for Ri in R], np.array(w))

    def at(self, t):
        """(T_world_base 4x4, v_base, w_base) of the truth at stamp t (s), None outside the truth's span."""
        i = int(np.searchsorted(self.stamps, t, side='right')) - 1
        if i < 0 or t > self.stamps[-1]:
            return None
        if i == len(self.stamps) - 1:
            i -= 1
        t0, t1 = self.stamps[i], self.stamps[i + 1]
        a = (t - t0) / (t1 - t0)
        T0, T1 = self.T[i], self.T[i + 1]
        T = np.eye(4)
        T[:3, 3] = (1 - a) * T0[:3, 3] + a * T1[:3, 3]
        T[:3, :3] = T0[:3, :3] @ rot_exp(a * rot_log(T0[:3, :3].T @ T1[:3, :3]))  # slerp
        w_base = self.w_body[i]
        if self.imu_truth is not None:
            ti, Ri, wi = self.imu_truth
            j = int(np.searchsorted(ti, t, side='right')) - 1
            if 0 <= j < len(ti) - 1:
                b = (t - ti[j]) / (ti[j + 1] - ti[j])
                T[:3, :3] = Ri[j] @ rot_exp(b * rot_log(Ri[j].T @ Ri[j + 1]))
                w_base = (1 - b) * wi[j] + b * wi[j + 1]
        v_base = T[:3, :3].T @ ((1 - a) * self.v_world[i] + a * self.v_world[i + 1])
        return T, v_base, w_base

    def set_blind(self, tagged, blind_min):
        """The blind stretches between the images with a tag `tagged` (sorted stamps, s)."""
        self.first_tagged = tagged[0] if tagged else None
        self.blind = [(a, b) for a, b in zip(tagged, tagged[1:]) if b - a > blind_min]
        if tagged and self.stamps[-1] - tagged[-1] > blind_min:
            self.blind.append((tagged[-1], float(self.stamps[-1])))

    def in_blind(self, t):
        return any(a < t < b for a, b in self.blind)


def odometry_record(msg):
    """The figures of one nav_msgs/Odometry the checker uses."""
    o = msg.pose.pose.orientation
    p = msg.pose.pose.position
    tw = msg.twist.twist
    return {'t': msg.header.stamp.to_sec(), 'key': key(msg.header.stamp), 'frame': msg.header.frame_id,
            'child': msg.child_frame_id, 'p': np.array([p.x, p.y, p.z]), 'R': quat_to_rot(o.x, o.y, o.z, o.w),
            'q_norm': math.sqrt(o.x ** 2 + o.y ** 2 + o.z ** 2 + o.w ** 2),
            'C': np.array(msg.pose.covariance).reshape(6, 6),
            'v': np.array([tw.linear.x, tw.linear.y, tw.linear.z]),
            'w': np.array([tw.angular.x, tw.angular.y, tw.angular.z]),
            'Ct': np.array(msg.twist.covariance).reshape(6, 6)}


def runs(times, max_pause):
    """[(first, last, count)] of the runs of sorted stamps no more than max_pause apart."""
    out = []
    for t in times:
        if out and t - out[-1][1] <= max_pause:
            out[-1] = (out[-1][0], t, out[-1][2] + 1)
        else:
            out.append((t, t, 1))
    return out


def evaluate(records, pose_stamps, truth, p, pose_arrivals=None):
    """(report dict, [failure messages]) of the odometry records (odometry_record) and the ~pose stamps (s);
    pose_arrivals: {stamp rounded to 1e-6: clock when that ~pose arrived (s)}, for ~blind_until_pose."""
    fails = []

    def check(ok, text):
        if not ok:
            fails.append(text)

    def limit(name):
        value = p[name]
        return None if value is None or value < 0 else value

    recs = sorted(records, key=lambda r: r['t'])
    if p['blind_until_pose']:
        arrivals = pose_arrivals or {}
        posed = {round(t, 6) for t in pose_stamps}
        truth.set_blind([t for t in truth.tagged if round(float(t), 6) in posed], p['blind_min'])
        truth.blind = [(a, max(b, arrivals.get(round(float(b), 6), b))) for a, b in truth.blind]
    report = {'label': p['label'], 'messages': len(recs), 'imu_rate_hz': truth.imu_rate,
              'truth_rotation': 'ground_truth/imu' if truth.imu_truth is not None else 'slerp of the image-rate poses',
              'truth_imu_tie_spread_deg': truth.imu_alignment_spread_deg,
              'blind_stretches': [[round(a - truth.image_origin, 3), round(b - truth.image_origin, 3)]
                                  for a, b in truth.blind]}
    keys = [r['key'] for r in recs]
    report['duplicate_stamps'] = len(keys) - len(set(keys))
    seen = set()
    report['duplicate_stamp_times'] = []  # s from the first image
    for r in recs:
        if r['key'] in seen and len(report['duplicate_stamp_times']) < 10:
            report['duplicate_stamp_times'].append(round(r['t'] - truth.image_origin, 3))
        seen.add(r['key'])
    report['stamps_not_imu'] = sum(1 for k in keys if k not in truth.imu_keys)
    report['wrong_frame'] = sum(1 for r in recs if r['frame'] != p['world_frame'])
    report['wrong_child_frame'] = sum(1 for r in recs if r['child'] != p['base_frame'])
    bad = [r['t'] for r in recs if not (np.all(np.isfinite(r['p'])) and np.all(np.isfinite(r['C'])) and
                                        np.all(np.isfinite(r['v'])) and abs(r['q_norm'] - 1.0) < 1e-3)]
    report['not_finite_or_bad_quaternion'] = len(bad)
    check(len(recs) >= p['min_messages'], 'only %d odometry messages' % len(recs))
    check(report['duplicate_stamps'] == 0, '%d odometry messages repeat a stamp' % report['duplicate_stamps'])
    check(report['stamps_not_imu'] == 0, '%d odometry stamps are no IMU stamp' % report['stamps_not_imu'])
    check(report['wrong_frame'] == 0, '%d messages with header.frame_id != %s (e.g. %s)' % (
        report['wrong_frame'], p['world_frame'], next((r['frame'] for r in recs if r['frame'] != p['world_frame']),
                                                      '')))
    check(report['wrong_child_frame'] == 0, '%d messages with child_frame_id != %s' % (report['wrong_child_frame'],
                                                                                    p['base_frame']))
    check(not bad, 'non-finite values or a non-unit quaternion at t = %s' % bad[:5])

    # Rate while the filter is up.
    up = runs([r['t'] for r in recs], p['max_pause'])
    up_time = sum(b - a for a, b, _ in up)
    rate = sum(n - 1 for _, _, n in up) / up_time if up_time > 0 else 0.0
    report['up_runs'] = [[round(a - truth.image_origin, 3), round(b - truth.image_origin, 3), n] for a, b, n in up]
    report['up_time_s'] = up_time
    report['rate_hz'] = rate
    check(rate >= p['min_rate_fraction'] * truth.imu_rate,
          'odometry at %.1f Hz while up, IMU at %.1f Hz' % (rate, truth.imu_rate))

    # Errors against the truth.
    rows = []  # (t, |dp|, |dtheta|, position nees, in gap, |dv|, |dw|, sigma_p, rotation nees)
    for r in recs:
        tr = truth.at(r['t'])
        if tr is None or not np.all(np.isfinite(r['p'])):
            continue
        T, v_true, w_true = tr
        dp = T[:3, 3] - r['p']
        dth = rot_log(T[:3, :3] @ r['R'].T)
        try:
            nees = float(dp @ np.linalg.solve(r['C'][:3, :3], dp))
            rot_nees = float(dth @ np.linalg.solve(r['C'][3:, 3:], dth))
        except np.linalg.LinAlgError:
            nees = rot_nees = float('inf')
        rows.append((r['t'], float(np.linalg.norm(dp)), float(np.linalg.norm(dth)), nees, truth.in_blind(r['t']),
                     float(np.linalg.norm(r['v'] - v_true)), float(np.linalg.norm(r['w'] - w_true)),
                     math.sqrt(max(0.0, np.trace(r['C'][:3, :3]))), rot_nees))

    def stats(sel):
        if not sel:
            return None
        a = np.array([s[1:4] + s[5:9] for s in sel])
        return {'n': len(sel), 'rms_m': float(np.sqrt(np.mean(a[:, 0] ** 2))), 'max_m': float(np.max(a[:, 0])),
                'rot_rms_deg': float(np.degrees(np.sqrt(np.mean(a[:, 1] ** 2)))),
                'rot_max_deg': float(np.degrees(np.max(a[:, 1]))), 'nees_mean': float(np.mean(a[:, 2])),
                'nees_median': float(np.median(a[:, 2])), 'velocity_rms_mps': float(np.sqrt(np.mean(a[:, 3] ** 2))),
                'angular_velocity_rms_degps': float(np.degrees(np.sqrt(np.mean(a[:, 4] ** 2)))),
                'predicted_rms_m': float(np.sqrt(np.mean(a[:, 5] ** 2))),
                'rotation_nees_mean': float(np.mean(a[:, 6]))}

    first = truth.first_tagged if truth.first_tagged is not None else float('inf')
    report['all'] = stats(rows)
    starts = [a for a, _, _ in up]

    def settling(t):
        return any(a <= t < a + p['settle_time'] for a in starts)

    report['with tags, from the starts'] = stats([s for s in rows if not s[4] and s[0] >= first])
    report['with tags'] = stats([s for s in rows if not s[4] and s[0] >= first and not settling(s[0])])
    report['in gap'] = stats([s for s in rows if s[4]])
    tagged = report['with tags']
    check(tagged is not None, 'no odometry where tags are in view')
    if tagged:
        for name, figure in (('max_rms', 'rms_m'), ('max_error', 'max_m'), ('max_rotation_rms', 'rot_rms_deg'),
                             ('max_velocity_rms', 'velocity_rms_mps'),
                             ('max_angular_velocity_rms', 'angular_velocity_rms_degps')):
            if limit(name) is not None:
                check(tagged[figure] <= p[name], 'with tags: %s %.4f > %s %.4f' % (figure, tagged[figure], name,
                                                                                    p[name]))
    for group in ('all', 'in gap'):
        s = report[group]
        if s is None:
            continue
        if limit('nees_min') is not None:
            check(s['nees_mean'] >= p['nees_min'], '%s: position NEES mean %.3f < %.3f' % (group, s['nees_mean'],
                                                                                          p['nees_min']))
        if limit('nees_max') is not None:
            check(s['nees_mean'] <= p['nees_max'], '%s: position NEES mean %.3f > %.3f' % (group, s['nees_mean'],
                                                                                          p['nees_max']))

    # Blind stretches: error at probe_after, how long odometry kept publishing into them.
    coverage_min = p['min_gap_coverage'] if p['min_gap_coverage'] is not None else p['probe_after']
    report['gaps'] = []
    for a, b in truth.blind:
        inside = [s for s in rows if a < s[0] < b]
        covered = 0.0
        last = a
        for s in inside:
            if s[0] - last > p['max_pause']:
                break
            covered, last = s[0] - a, s[0]
        g = {'start': round(a - truth.image_origin, 3), 'length_s': round(b - a, 3), 'published_into_s': covered,
             'messages': len(inside)}
        if b - a >= p['probe_after']:
            probe = a + p['probe_after']
            near = min(inside, key=lambda s: abs(s[0] - probe), default=None)
            if near is not None and abs(near[0] - probe) <= p['max_pause']:
                g['error_at_probe_m'] = near[1]
                g['sigma_at_probe_m'] = near[7]
                if limit('max_gap_error') is not None:
                    check(near[1] <= p['max_gap_error'], 'gap at %.2f s: error %.4f m at %.1f s > %.4f' % (
                        g['start'], near[1], p['probe_after'], p['max_gap_error']))
            else:
                g['error_at_probe_m'] = None
                check(limit('max_gap_error') is None, 'gap at %.2f s: no odometry %.1f s into it' % (
                    g['start'], p['probe_after']))
            if coverage_min is not None and coverage_min >= 0:
                check(covered >= coverage_min, 'gap at %.2f s: odometry published %.2f s into it < %.2f' % (
                    g['start'], covered, coverage_min))
        inside_err = [s[1] for s in inside]
        g['max_error_m'] = max(inside_err) if inside_err else None
        report['gaps'].append(g)

    # Continuity.
    steps = []
    for r0, r1 in zip(recs, recs[1:]):
        dt = r1['t'] - r0['t']
        if dt > p['max_pause'] or not (np.all(np.isfinite(r0['p'])) and np.all(np.isfinite(r1['p']))):
            continue
        step = float(np.linalg.norm(r1['p'] - r0['p']))
        speed = max(np.linalg.norm(r0['v']), np.linalg.norm(r1['v']))
        sigma = math.sqrt(max(0.0, np.trace(r0['C'][:3, :3])))
        steps.append((step - speed * dt - p['step_sigmas'] * sigma, step, r1['t']))
    worst = max(steps, default=None)
    report['largest_unexplained_step_m'] = [worst[0], worst[1], round(worst[2] - truth.image_origin, 3)] \
        if worst else None
    if limit('max_step') is not None:
        jumps = [(round(t - truth.image_origin, 3), round(s, 4)) for u, s, t in steps if u > p['max_step']]
        check(not jumps, '%d jumps beyond max_step %.3f m (t from the first image, step m): %s' % (
            len(jumps), p['max_step'], jumps[:5]))

    # Sensor cuts.
    times = [r['t'] for r in recs]
    if p['imu_cut'] >= 0:
        cut = truth.imu_origin + p['imu_cut']
        after = [t for t in times if t > cut]
        before = [t for t in times if cut - 1.0 <= t <= cut]
        poses_after = sum(1 for t in pose_stamps if t > cut)
        report['imu_cut'] = {'at': p['imu_cut'], 'odometry_after': len(after), 'odometry_in_last_second': len(before),
                             'last_odometry_before_cut_s': (max(before) - cut) if before else None,
                             'poses_after': poses_after}
        check(not after, '%d odometry messages stamped after the IMU cut' % len(after))
        check(before, 'no odometry in the second before the IMU cut')
        check(poses_after >= p['min_poses_after_cut'], 'only %d ~pose after the IMU cut' % poses_after)
    if p['pressure_cut'] >= 0:
        cut = truth.pressure_origin + p['pressure_cut']
        covered = 0.0
        for a, b, _ in up:
            if a <= cut + p['max_pause'] and b > cut:
                covered = b - cut
        near = [s for s in steps if abs(s[2] - cut) <= 1.0]
        poses_after = sum(1 for t in pose_stamps if t > cut)
        report['pressure_cut'] = {'at': p['pressure_cut'], 'published_after_s': covered, 'poses_after': poses_after,
                                  'largest_unexplained_step_near_m': max(near)[0] if near else None}
        check(covered >= p['min_pressure_cut_coverage'], 'odometry published %.2f s after the pressure cut < %.2f' % (
            covered, p['min_pressure_cut_coverage']))
        check(poses_after >= p['min_poses_after_cut'], 'only %d ~pose after the pressure cut' % poses_after)
    return report, fails


class OdometryChecker(unittest.TestCase):
    def setUp(self):
        self.p = read_params()
        self.lock = threading.Lock()  # subscriber threads vs the test thread
        self.records, self.pose_stamps, self.pose_arrivals = [], [], {}
        self.last_wall = 0.0
        self.frozen = False
        rospy.Subscriber(self.p['odometry_topic'], Odometry, self.on_odometry, queue_size=100000)
        rospy.Subscriber(self.p['pose_topic'], PoseWithCovarianceStamped, self.on_pose, queue_size=10000)

    def on_odometry(self, msg):
        rec = odometry_record(msg)
        with self.lock:
            if not self.frozen:
                self.records.append(rec)
                self.last_wall = time.time()

    def on_pose(self, msg):
        with self.lock:
            if not self.frozen:
                self.pose_stamps.append(msg.header.stamp.to_sec())
                self.pose_arrivals.setdefault(round(msg.header.stamp.to_sec(), 6), rospy.Time.now().to_sec())
                self.last_wall = time.time()

    def test_odometry(self):
        truth = BagTruth(self.p)
        self.assertGreater(len(truth.stamps), 2, 'no ground truth in the bag')
        last_stamp = float(truth.stamps[-1])
        start = time.time()
        while time.time() - start < self.p['timeout'] and not rospy.is_shutdown():
            with self.lock:
                newest = self.last_wall
            if rospy.Time.now().to_sec() >= last_stamp and time.time() - max(newest, start) > self.p['idle_timeout']:
                break
            time.sleep(0.2)
        with self.lock:  # from here on the callbacks drop their messages: the test thread reads alone
            self.frozen = True
        self.assertGreaterEqual(rospy.Time.now().to_sec(), last_stamp, 'the bag did not play to its end in time')
        report, fails = evaluate(self.records, self.pose_stamps, truth, self.p, self.pose_arrivals)
        text = json.dumps(report, indent=1)
        print('%s figures:\n%s' % (self.p['label'], text))
        if self.p['report']:
            with open(self.p['report'], 'w') as f:
                f.write(text + '\n')
        self.assertEqual(fails, [], '\n'.join(fails))


if __name__ == '__main__':
    rospy.init_node('odometry_checker')
    rostest.rosrun('tagloc_localisation', 'odometry_checker', OdometryChecker, sys.argv)
