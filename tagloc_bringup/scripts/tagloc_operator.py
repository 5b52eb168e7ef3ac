#!/usr/bin/python3
"""tagloc operator: plays the person who registers tag pairs.

Watches /sim/pair_in_view (tagloc_msgs/PairInView, published by the synthetic camera with every registration frame)
and calls /tagloc_registration/register_pair once for every dwell of the camera on a pair, as soon as the view has
settled. When no new pair has come for ~idle_save seconds (ROS time) after at least one call, it saves the map
(/tagloc_registration/save_map with ~map_path, empty = the nodelet's ~map_path) and exits.

Parameters (private):
  ~registration_ns  string  /tagloc_registration   namespace of the registration services
  ~min_frames       int     0                      request field (0 = the nodelet's ~min_frames)
  ~timeout          double  0.0                    request field, s (0 = the dwell time left + 0.3 s, as announced
                                                   by /sim/pair_in_view, or the nodelet's ~timeout without one)
  ~idle_save        double  4.0                    s of ROS time without a new pair before saving (0 = never save)
  ~map_path         string  ''                     where to save ('' = the nodelet's ~map_path)
"""
import queue
import threading

import rospy
from tagloc_msgs.msg import PairInView
from tagloc_msgs.srv import RegisterPair, RegisterPairRequest, SaveMap


class Operator:
    """Calls register_pair for every settled dwell seen on /sim/pair_in_view, one call at a time."""

    def __init__(self, registration_ns="/tagloc_registration", min_frames=0, timeout=0.0, log=rospy.loginfo):
        self.ns = registration_ns.rstrip("/")
        self.min_frames = min_frames
        self.timeout = timeout
        self.log = log
        self.results = []  # (parent, child, response)
        self.skipped = []  # (parent, child) dwells missed because a call was still running
        self._queue = queue.Queue()
        self._last_key = None
        self._busy = threading.Event()
        self.last_activity = None
        rospy.wait_for_service(self.ns + "/register_pair", timeout=60.0)
        self._register = rospy.ServiceProxy(self.ns + "/register_pair", RegisterPair)
        self._save = rospy.ServiceProxy(self.ns + "/save_map", SaveMap)
        self._worker = threading.Thread(target=self._run, daemon=True)
        self._worker.start()
        self._sub = rospy.Subscriber("/sim/pair_in_view", PairInView, self._on_view, queue_size=50)

    def _on_view(self, msg):
        key = (msg.parent_id, msg.child_id) if (msg.settled and msg.parent_id >= 0) else None
        if key is not None and key != self._last_key:
            # A new dwell: one call for it (a call still running for the previous dwell keeps it), bounded by the
            # dwell time left so that a failing call cannot eat the next dwell.
            self._queue.put((key, msg.dwell_remaining))
            self.last_activity = rospy.Time.now()
        self._last_key = key

    def _run(self):
        while not rospy.is_shutdown():
            try:
                (parent, child), dwell_left = self._queue.get(timeout=0.2)
            except queue.Empty:
                continue
            if self._last_key != (parent, child):
                # The camera has moved on while an earlier call was running: a call now would only time out.
                self.log("register_pair %d -> %d: skipped, the pair is no longer in view" % (parent, child))
                self.skipped.append((parent, child))
                continue
            self._busy.set()
            try:
                timeout = self.timeout
                if timeout <= 0.0 and dwell_left > 0.0:
                    timeout = dwell_left + 0.3
                req = RegisterPairRequest(parent_id=parent, child_id=child, min_frames=self.min_frames,
                                          timeout=timeout)
                res = self._register(req)
                self.results.append((parent, child, res))
                t = res.child_in_parent.position
                dist = (t.x ** 2 + t.y ** 2 + t.z ** 2) ** 0.5
                state = "ok" if res.success else "FAILED"
                self.log("register_pair %d -> %d: %s, %d frames, %.4f m: %s"
                         % (parent, child, state, res.frames_used, dist, res.message))
            except rospy.ServiceException as e:
                self.log("register_pair %d -> %d: service error: %s" % (parent, child, e))
            finally:
                self.last_activity = rospy.Time.now()
                self._busy.clear()

    def idle(self):
        return self._queue.empty() and not self._busy.is_set()

    def save(self, path=""):
        res = self._save(path)
        self.log("save_map: %s (%d tags, %s): %s" % ("ok" if res.success else "FAILED", res.num_tags, res.path,
                                                     res.message))
        return res


def main():
    rospy.init_node("tagloc_operator")
    op = Operator(rospy.get_param("~registration_ns", "/tagloc_registration"), int(rospy.get_param("~min_frames", 0)),
                  float(rospy.get_param("~timeout", 0.0)))
    idle_save = float(rospy.get_param("~idle_save", 4.0))
    map_path = rospy.get_param("~map_path", "")
    rate = rospy.Rate(5)
    while not rospy.is_shutdown():
        if (idle_save > 0 and op.results and op.idle() and op.last_activity is not None
                and (rospy.Time.now() - op.last_activity).to_sec() > idle_save):
            op.save(map_path)
            return
        try:
            rate.sleep()
        except rospy.ROSInterruptException:
            return


if __name__ == "__main__":
    main()
