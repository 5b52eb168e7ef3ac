# Published by the synthetic camera (tagloc_bringup sim) with every registration frame: which tag pair the camera
# is looking at, so that an operator script knows when to call register_pair. parent_id = child_id = -1 while the
# camera moves between pairs.
std_msgs/Header header
int32 parent_id
int32 child_id
bool settled             # the camera dwells on the pair (hand-held jitter only, no transit blur)
float64 dwell_remaining  # seconds left in the dwell, 0 while moving
