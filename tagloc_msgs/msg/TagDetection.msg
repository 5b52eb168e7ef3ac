# One AprilTag detection in one image.
# Frames: the tag frame has its origin at the tag centre, x right and y up as the tag is seen
# upright, z out of the tag face; the camera frame is the image's optical frame (REP-103).
int32 id
float64 size                      # outer edge of the black border, metres (from the map, or the default size)
geometry_msgs/Point[4] corners    # pixel coordinates (x, y; z = 0), pixel centres at integers,
                                  # tag-frame corners (-s/2,-s/2), (s/2,-s/2), (s/2,s/2), (-s/2,s/2)
float64 decision_margin           # AprilTag decoder's margin (higher is better)
int32 hamming                     # bits corrected by the decoder
geometry_msgs/Pose pose           # H_tag^camera: pose of the tag frame in the camera frame, metres
float64 reprojection_error        # RMS corner reprojection error of pose, pixels
float64 ambiguity_ratio           # error of the chosen planar solution / error of the other one (0..1; near 1 = ambiguous)
float64 distance                  # camera-to-tag-centre distance, metres
float64 viewing_angle             # angle between the tag normal and the ray to the camera, radians
bool in_map                       # the id is in the loaded map
bool used                         # the detection contributed to the vehicle pose of this image
