# All AprilTag detections of one image; header = the image's header (stamp and camera frame).
std_msgs/Header header
TagDetection[] detections
