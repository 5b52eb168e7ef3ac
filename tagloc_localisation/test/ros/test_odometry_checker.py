#!/usr/bin/env python3
"""rostest of odometry_checker's evaluation itself (no nodelet, no playback): odometry made from the lab bag's ground
truth at its IMU stamps, with a seeded error process of known covariance, must pass; the same with an offset beyond
tolerance, a jump, a wrong frame, an overconfident covariance, half the messages, foreign stamps, or messages after
an IMU cut must fail, each for its own reason; odometry that dead-reckons on past the stretch's end because the images
after it gave no pose fails, and passes with ~blind_until_pose.

Parameters (private): ~bag, ~truth_map (the lab bag and its truth map), ~imu_mount, ~gap_start, ~gap_length (s, the
image gap the evaluation assumes, as odometry_checker), ~max_rms, ~max_error, ~max_rotation_rms, ~max_gap_error,
~nees_min, ~nees_max, ~max_step, ~min_rate_fraction (the tolerances given to the evaluation), ~sigma (m, the
stand-in's position error standard deviation per axis where tags are in view, default 0.004), ~sigma_growth (m/s^2,
its growth in a blind stretch: sigma + sigma_growth * s^2 after s seconds, default 0.002), ~seed.
"""
import copy
import math
import sys
import unittest

import numpy as np
import rospy
import rostest
from nav_msgs.msg import Odometry

from odometry_checker import DEFAULTS, BagTruth, evaluate, odometry_record, quat_of


def make_messages(truth, p, rng, offset=None, offset_after=0.0, scale_cov=1.0, frame='map', child='base_link',
                  every=1, stamp_shift=0.0, until=None):
    """nav_msgs/Odometry at the bag's IMU stamps from the first image with a tag on: the truth plus an AR(1) error
    (time constant 0.5 s) of standard deviation sigma (growing in blind stretches) and that covariance times
    scale_cov; optionally a position offset (m, world axes) from offset_after s after the first image on."""
    stamps = sorted((s + 1e-9 * n, rospy.Time(s, n)) for s, n in truth.imu_keys)
    stamps = [(t, k) for t, k in stamps
              if truth.first_tagged <= t <= truth.stamps[-1] and (until is None or t <= until)]
    msgs = []
    err = np.zeros(3)
    last = None
    was_blind = False
    for i, (t, stamp) in enumerate(stamps):
        sigma = p['sigma']
        blind = truth.in_blind(t)
        for a, b in truth.blind:
            if a < t < b:
                sigma += p['sigma_growth'] * (t - a) ** 2
        # AR(1) error; a fresh one at the first pose after a blind stretch (the filter's correction)
        rho = math.exp(-(t - last) / 0.5) if last is not None and blind >= was_blind else 0.0
        was_blind = blind
        err = rho * err + math.sqrt(1 - rho * rho) * sigma * rng.standard_normal(3)
        last = t
        if i % every:
            continue
        T, v, w = truth.at(t)
        pos = T[:3, 3] - err  # dp = p_true - p_est = err
        if offset is not None and t >= truth.image_origin + offset_after:
            pos = pos + np.asarray(offset)
        R = T[:3, :3]
        m = Odometry()
        m.header.stamp = stamp + rospy.Duration.from_sec(stamp_shift)
        m.header.frame_id = frame
        m.child_frame_id = child
        m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = pos
        q = quat_of(R)
        (m.pose.pose.orientation.x, m.pose.pose.orientation.y, m.pose.pose.orientation.z,
         m.pose.pose.orientation.w) = q
        C = np.diag([sigma ** 2] * 3 + [1e-6] * 3) * scale_cov
        m.pose.covariance = list(C.ravel())
        m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z = v
        m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z = w
        m.twist.covariance = list(np.diag([1e-4] * 3 + [1e-4] * 3).ravel())
        msgs.append(m)
    return msgs


class OdometryCheckerSelfTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        p = dict(DEFAULTS)
        for name in ('imu_mount', 'gap_start', 'gap_length', 'max_rms', 'max_error', 'max_rotation_rms',
                     'max_gap_error', 'nees_min', 'nees_max', 'max_step', 'min_rate_fraction'):
            p[name] = rospy.get_param('~' + name, p[name])
        p['bag'] = rospy.get_param('~bag')
        p['truth_map'] = rospy.get_param('~truth_map')
        p['sigma'] = rospy.get_param('~sigma', 0.004)
        p['sigma_growth'] = rospy.get_param('~sigma_growth', 0.002)
        p['seed'] = rospy.get_param('~seed', 7)
        cls.p = p
        cls.truth = BagTruth(p)

    def run_case(self, label, **kwargs):
        rng = np.random.default_rng(self.p['seed'])
        records = [odometry_record(m) for m in make_messages(self.truth, self.p, rng, **kwargs)]
        poses = [float(t) for t in self.truth.stamps]
        report, fails = evaluate(records, poses, self.truth, dict(self.p, label=label))
        print('%s: position RMS with tags %.4f m, NEES mean %.2f (all), failures %s' % (
            label, report['with tags']['rms_m'], report['all']['nees_mean'], fails))
        return report, fails

    def assertFailsWith(self, fails, text):
        self.assertTrue(any(text in f for f in fails), 'expected a failure "%s", got %s' % (text, fails))

    def test_consistent_passes(self):
        report, fails = self.run_case('consistent')
        self.assertEqual(fails, [])
        self.assertTrue(self.truth.blind, 'the bag and gap give no blind stretch')
        self.assertLess(abs(report['all']['nees_mean'] - 3.0), 1.0)  # 3 dof: the stand-in is consistent

    def test_offset_fails(self):
        _, fails = self.run_case('offset', offset=[0.0, 0.03, 0.03])
        self.assertFailsWith(fails, 'rms_m')
        self.assertFailsWith(fails, 'NEES mean')

    def test_jump_fails(self):
        _, fails = self.run_case('jump', offset=[0.08, 0.0, 0.0], offset_after=8.0)
        self.assertFailsWith(fails, 'jumps beyond max_step')

    def test_wrong_frames_fail(self):
        _, fails = self.run_case('wrong frame', frame='odom')
        self.assertFailsWith(fails, 'header.frame_id != map')
        _, fails = self.run_case('wrong child', child='imu_link')
        self.assertFailsWith(fails, 'child_frame_id != base_link')

    def test_overconfident_fails(self):
        _, fails = self.run_case('overconfident', scale_cov=0.04)  # sigma 5 times too small
        self.assertFailsWith(fails, 'NEES mean')

    def test_half_rate_fails(self):
        _, fails = self.run_case('half rate', every=2)
        self.assertFailsWith(fails, 'Hz while up')

    def test_foreign_stamps_fail(self):
        _, fails = self.run_case('foreign stamps', stamp_shift=0.003)
        self.assertFailsWith(fails, 'no IMU stamp')

    def test_imu_cut(self):
        cut = 15.0
        p = dict(self.p, imu_cut=cut, gap_length=0.0)  # the IMU stops: no image gap on top
        truth = BagTruth(p)
        at = truth.imu_origin + cut
        for until, ok in ((at, True), (None, False)):
            rng = np.random.default_rng(self.p['seed'])
            records = [odometry_record(m) for m in make_messages(truth, p, rng, until=until)]
            _, fails = evaluate(records, [float(t) for t in truth.stamps], truth, p)
            if ok:
                self.assertEqual(fails, [])
            else:
                self.assertFailsWith(fails, 'after the IMU cut')
        _, fails = evaluate(records, [t for t in truth.stamps if t <= at], truth, p)
        self.assertFailsWith(fails, '~pose after the IMU cut')

    def test_blind_until_pose(self):
        # the images of the first 0.5 s after the gap give no ~pose (tags blurred): the stand-in dead-reckons on until
        # the first pose arrives, 50 ms after its image
        i = max(range(len(self.truth.blind)), key=lambda k: self.truth.blind[k][1] - self.truth.blind[k][0])
        a, b = self.truth.blind[i]  # the image gap's: the stand-in's error there grows to 0.2 m
        late, latency = 0.5, 0.05
        longer = copy.copy(self.truth)
        longer.blind = list(self.truth.blind)
        longer.blind[i] = (a, b + late + latency)
        rng = np.random.default_rng(self.p['seed'])
        records = [odometry_record(m) for m in make_messages(longer, self.p, rng)]
        poses = [float(t) for t in self.truth.stamps if not (b - 1e-6 <= t < b + late - 1e-6)]
        arrivals = {round(t, 6): t + latency for t in poses}
        _, fails = evaluate(records, poses, copy.copy(self.truth), dict(self.p, label='posed late'), arrivals)
        self.assertFailsWith(fails, 'with tags: max_m')
        truth = copy.copy(self.truth)
        _, fails = evaluate(records, poses, truth, dict(self.p, label='posed late', blind_until_pose=True), arrivals)
        self.assertEqual(fails, [])
        self.assertAlmostEqual(truth.blind[i][1], b + late + latency, places=6)


if __name__ == '__main__':
    rospy.init_node('test_odometry_checker')
    rostest.rosrun('tagloc_localisation', 'test_odometry_checker', OdometryCheckerSelfTest, sys.argv)
