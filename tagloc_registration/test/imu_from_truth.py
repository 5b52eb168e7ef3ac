#!/usr/bin/env python3
"""IMU and pressure sensor made from a bag's ground truth, for the registration's gravity rostest.

Subscribes /ground_truth/base_pose_scene (geometry_msgs/PoseStamped, base_link in the scene frame, z up) and
publishes, stamped with the same time:
  ~imu (sensor_msgs/Imu, default /imu/data): orientation of ~imu_frame in a gravity-aligned frame turned by ~yaw_offset
      about z against the scene frame (the IMU's yaw is arbitrary), the IMU frame = base_link (identity mount), with
      seeded white attitude noise ~attitude_sigma (rad per axis) and a constant tilt ~tilt ([roll, pitch], rad) of the
      gravity-aligned frame; orientation_covariance[0] = ~attitude_sigma^2
  ~pressure (sensor_msgs/FluidPressure, default /pressure): 101325 Pa + 1025 * 9.80665 * (~surface_depth - z), Pa,
      with seeded white noise ~pressure_sigma (Pa)
Both stop after ~stop_after seconds of bag time from the first pose (0 = never), as a sensor that stops does.
"""
import math
import random

import rospy
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import FluidPressure, Imu


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def small_rotation(rx, ry, rz):
    a = math.sqrt(rx * rx + ry * ry + rz * rz)
    if a < 1e-15:
        return (0.0, 0.0, 0.0, 1.0)
    s = math.sin(a / 2) / a
    return (rx * s, ry * s, rz * s, math.cos(a / 2))


def main():
    rospy.init_node("imu_from_truth")
    yaw = float(rospy.get_param("~yaw_offset", 0.7))
    tilt = [float(v) for v in rospy.get_param("~tilt", [0.0, 0.0])]
    sigma = float(rospy.get_param("~attitude_sigma", 0.0))
    p_sigma = float(rospy.get_param("~pressure_sigma", 0.0))
    depth0 = float(rospy.get_param("~surface_depth", 5.0))
    stop_after = float(rospy.get_param("~stop_after", 0.0))
    frame = rospy.get_param("~imu_frame", "imu_link")
    rng = random.Random(int(rospy.get_param("~seed", 1)))
    imu_pub = rospy.Publisher(rospy.get_param("~imu", "/imu/data"), Imu, queue_size=100)
    p_pub = rospy.Publisher(rospy.get_param("~pressure", "/pressure"), FluidPressure, queue_size=100)
    # G = Rz(yaw) * tilt * scene: q_G_imu = q_G_scene * q_scene_base
    q_G_scene = qmul(small_rotation(0.0, 0.0, yaw), small_rotation(tilt[0], tilt[1], 0.0))
    first = [None]

    def on_pose(m):
        t = m.header.stamp.to_sec()
        if first[0] is None:
            first[0] = t
        if stop_after > 0.0 and t - first[0] > stop_after:
            return
        o = m.pose.orientation
        noise = small_rotation(rng.gauss(0, sigma), rng.gauss(0, sigma), rng.gauss(0, sigma))
        q = qmul(qmul(q_G_scene, (o.x, o.y, o.z, o.w)), noise)
        imu = Imu()
        imu.header.stamp = m.header.stamp
        imu.header.frame_id = frame
        imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = q
        imu.orientation_covariance[0] = imu.orientation_covariance[4] = imu.orientation_covariance[8] = sigma ** 2
        imu_pub.publish(imu)
        p = FluidPressure()
        p.header = imu.header
        p.fluid_pressure = 101325.0 + 1025.0 * 9.80665 * (depth0 - m.pose.position.z) + rng.gauss(0, p_sigma)
        p.variance = p_sigma ** 2
        p_pub.publish(p)

    rospy.Subscriber("/ground_truth/base_pose_scene", PoseStamped, on_pose, queue_size=100)
    rospy.spin()


if __name__ == "__main__":
    main()
