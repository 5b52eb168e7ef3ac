#!/usr/bin/env python3
"""make bench: duration (wall clock) of one ~register_pair call on the lab registration bag.

Waits until /sim/pair_in_view shows the first pair settled in view, calls
/tagloc_registration/register_pair(parent, child, 0, 0) (parameter defaults: min_frames 15, timeout 5 s) and
appends "registration_call pair=P-C success=.. frames=.. duration_s=.." to ~out. Reports only.
"""
import time

import rospy
from tagloc_msgs.msg import PairInView
from tagloc_msgs.srv import RegisterPair


def main():
    rospy.init_node("registration_call")
    out = rospy.get_param("~out", "")
    rospy.wait_for_service("/tagloc_registration/register_pair", timeout=60.0)
    call = rospy.ServiceProxy("/tagloc_registration/register_pair", RegisterPair)
    msg = None
    deadline = time.time() + 60.0
    while time.time() < deadline and not rospy.is_shutdown():
        msg = rospy.wait_for_message("/sim/pair_in_view", PairInView, timeout=30.0)
        if msg.child_id >= 0 and msg.settled:
            break
    t0 = time.time()
    res = call(msg.parent_id, msg.child_id, 0, 0.0)
    dt = time.time() - t0
    line = "registration_call pair=%d-%d success=%s frames=%d duration_s=%.2f (%s)\n" % (
        msg.parent_id, msg.child_id, res.success, res.frames_used, dt, res.message)
    print(line, end="")
    if out:
        with open(out, "a") as f:
            f.write(line)


if __name__ == "__main__":
    main()
