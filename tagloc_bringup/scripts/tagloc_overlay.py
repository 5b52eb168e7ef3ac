#!/usr/bin/python3
"""Draws tagloc detections on the camera image for rviz, and turns ground-truth poses into a path.

Subscribes  image (sensor_msgs/Image, remap to the camera image) and detections (tagloc_msgs/TagDetectionArray,
            remap to /tagloc_localisation/detections or /tagloc_registration/detections), matched by exact stamp;
            /ground_truth/base_pose (geometry_msgs/PoseStamped, published by the synthetic camera), if any.
Publishes   ~image (sensor_msgs/Image bgr8): corners, id, distance; green = used for the pose, yellow = in the map but
            not used, red = not in the map;
            ~truth_path (nav_msgs/Path) of the ground truth, when it is published.
Parameters  ~scale (double, 0.5): output image scale; ~truth_path_length (int, 5000): poses kept;
            ~scene_file (string, ''): a synthetic scene file; when set, the static tf scene -> world_frame (the
            reference tag's pose in the scene) is broadcast, so that rviz can show the scene upright (z up);
            ~world_frame (string, map).
"""
import cv2
import message_filters
import numpy as np
import rospy
import tf2_ros
import yaml
from cv_bridge import CvBridge
from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Path
from sensor_msgs.msg import Image
from tagloc_msgs.msg import TagDetectionArray


def scene_to_world(scene_file, world_frame):
    """Static tf scene -> world_frame: the pose of the scene's reference tag (rpy or quaternion) in the scene."""
    with open(scene_file) as f:
        scene = yaml.safe_load(f)
    ref = scene.get("reference_tag", 0)
    tag = next(t for t in scene["tags"] if t["id"] == ref)
    if "quaternion" in tag:
        qx, qy, qz, qw = tag["quaternion"]
    else:
        r, p, y = tag["rpy"]
        cr, sr, cp, sp, cy, sy = (np.cos(r / 2), np.sin(r / 2), np.cos(p / 2), np.sin(p / 2), np.cos(y / 2),
                                  np.sin(y / 2))
        qw, qx = cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy
        qy, qz = cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy
    t = TransformStamped()
    t.header.stamp = rospy.Time(0)
    t.header.frame_id = "scene"
    t.child_frame_id = world_frame
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = tag["position"]
    t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w = qx, qy, qz, qw
    return t


class Overlay:
    def __init__(self):
        self.scale = float(rospy.get_param("~scale", 0.5))
        self.path_len = int(rospy.get_param("~truth_path_length", 5000))
        self.bridge = CvBridge()
        self.pub = rospy.Publisher("~image", Image, queue_size=2)
        self.path_pub = rospy.Publisher("~truth_path", Path, queue_size=1, latch=True)
        self.path = Path()
        img = message_filters.Subscriber("image", Image, queue_size=5, buff_size=2 ** 24)
        det = message_filters.Subscriber("detections", TagDetectionArray, queue_size=5)
        self.sync = message_filters.TimeSynchronizer([img, det], 20)
        self.sync.registerCallback(self.draw)
        rospy.Subscriber("/ground_truth/base_pose", PoseStamped, self.truth, queue_size=20)
        self.static = None
        scene_file = rospy.get_param("~scene_file", "")
        if scene_file:
            self.static = tf2_ros.StaticTransformBroadcaster()
            self.static.sendTransform(scene_to_world(scene_file, rospy.get_param("~world_frame", "map")))

    def truth(self, msg):
        if self.path.poses and abs((msg.header.stamp - self.path.poses[-1].header.stamp).to_sec()) > 5.0:
            self.path.poses = []  # a new sequence (e.g. the demo's localisation bag after the registration bag)
        self.path.header = msg.header
        self.path.poses.append(msg)
        if len(self.path.poses) > self.path_len:
            self.path.poses = self.path.poses[-self.path_len:]
        self.path_pub.publish(self.path)

    def draw(self, image, detections):
        if self.pub.get_num_connections() == 0:
            return
        frame = self.bridge.imgmsg_to_cv2(image, desired_encoding="bgr8")
        if self.scale != 1.0:
            frame = cv2.resize(frame, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_AREA)
        s = self.scale
        for d in detections.detections:
            colour = (0, 200, 0) if d.used else ((0, 220, 255) if d.in_map else (0, 0, 255))
            pts = np.array([[(c.x + 0.5) * s - 0.5, (c.y + 0.5) * s - 0.5] for c in d.corners], np.float32)
            cv2.polylines(frame, [np.round(pts).astype(np.int32)], True, colour, 2, cv2.LINE_AA)
            cv2.circle(frame, tuple(np.round(pts[0]).astype(int)), 4, colour, -1, cv2.LINE_AA)  # corner 0
            centre = pts.mean(axis=0)
            label = "%d  %.2f m" % (d.id, d.distance)
            cv2.putText(frame, label, (int(centre[0]) - 30, int(pts[:, 1].min()) - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                        colour, 2, cv2.LINE_AA)
        out = self.bridge.cv2_to_imgmsg(frame, encoding="bgr8")
        out.header = image.header
        self.pub.publish(out)


if __name__ == "__main__":
    rospy.init_node("tagloc_overlay")
    Overlay()
    rospy.spin()
