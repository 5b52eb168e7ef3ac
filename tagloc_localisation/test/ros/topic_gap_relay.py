#!/usr/bin/env python3
"""Relay of stamped topics that leaves out a time window: a stretch without images, or a sensor that stops.

Republishes every message of each input topic on its output topic unchanged (raw bytes, no deserialisation), except
the messages whose header stamp t falls in the window

    origin + gap_start <= t <= origin + gap_start + gap_length        (gap_length >= 0)
    origin + gap_start <= t                                           (gap_length < 0: the topic stops for good)

Parameters (private):
  ~topics      string, "in:out in:out ...": the input topics and the topics they are republished on, e.g.
               "/camera/image_raw:/gapped/image_raw /camera/camera_info:/gapped/camera_info" (an image and its
               camera_info keep their pairing: both lose the same stamps). Every type must start with a
               std_msgs/Header (the stamp is read from the raw message).
  ~gap_start   double, s (default 0.0): start of the window after the origin, on the messages' clock.
  ~gap_length  double, s (default -1.0): length of the window; negative = until the end.
  ~bag         string (default ""): the bag being played. When set, the message types are read from it (the
               outputs are advertised at once, before the bag plays) and the origin is the stamp of the first
               message of the first input topic in the bag, so that a checker reading the same bag finds the same
               window (first_stamp()). Empty: the types are taken from the master when the inputs are advertised
               and the origin is the stamp of the first message received on any input.
Logs the window and, at each edge, the first dropped and the first passed-again stamp.
"""
import struct
import sys
import threading

import rosbag
import rospy
from roslib.message import get_message_class


def first_stamp(bag_path, topic):
    """Header stamp (s) of the first message on topic in the bag, None when the topic has none."""
    with rosbag.Bag(bag_path) as bag:
        for _, msg, _ in bag.read_messages(topics=[topic]):
            return msg.header.stamp.to_sec()
    return None


def in_window(t, origin, gap_start, gap_length):
    """True when stamp t (s) lies in the relay's window (the definition used by the relay and the checkers)."""
    start = origin + gap_start
    return t >= start and (gap_length < 0 or t <= start + gap_length)


def parse_topics(text):
    """[(input, output)] from "in:out in:out"."""
    pairs = []
    for item in text.split():
        parts = item.split(':')
        if len(parts) != 2 or not parts[0] or not parts[1]:
            raise ValueError('~topics: "%s" is not in:out' % item)
        pairs.append((parts[0], parts[1]))
    if not pairs:
        raise ValueError('~topics is empty')
    return pairs


class TopicGapRelay(object):
    def __init__(self):
        self.pairs = parse_topics(rospy.get_param('~topics', ''))
        self.gap_start = float(rospy.get_param('~gap_start', 0.0))
        self.gap_length = float(rospy.get_param('~gap_length', -1.0))
        bag_path = rospy.get_param('~bag', '')
        self.lock = threading.Lock()
        self.origin = None
        self.dropping = False
        types = {}
        if bag_path:
            self.origin = first_stamp(bag_path, self.pairs[0][0])
            if self.origin is None:
                raise ValueError('~bag %s has no message on %s' % (bag_path, self.pairs[0][0]))
            with rosbag.Bag(bag_path) as bag:
                info = bag.get_type_and_topic_info().topics
            types = {name: info[name].msg_type for name, _ in self.pairs if name in info}
            self.log_window()
        self.pubs = {}
        for name, out in self.pairs:
            if name in types:
                cls = get_message_class(types[name])
            else:
                import rostopic
                cls, _, _ = rostopic.get_topic_class(name, blocking=True)
            self.pubs[name] = rospy.Publisher(out, cls, queue_size=1000)
        for name, _ in self.pairs:
            rospy.Subscriber(name, rospy.AnyMsg, self.on_message, callback_args=name, queue_size=1000)

    def log_window(self):
        end = 'the end' if self.gap_length < 0 else '%.3f' % (self.origin + self.gap_start + self.gap_length)
        rospy.loginfo('topic_gap_relay: %s: stamps in [%.3f, %s] are left out', ' '.join(n for n, _ in self.pairs),
                      self.origin + self.gap_start, end)

    def on_message(self, msg, name):
        secs, nsecs = struct.unpack_from('<II', msg._buff, 4)  # Header: uint32 seq, time stamp
        t = secs + 1e-9 * nsecs
        with self.lock:
            if self.origin is None:
                self.origin = t
                self.log_window()
            drop = in_window(t, self.origin, self.gap_start, self.gap_length)
            if drop != self.dropping:
                rospy.loginfo('topic_gap_relay: %s from %.3f', 'leaving out' if drop else 'passing again', t)
                self.dropping = drop
        if not drop:
            self.pubs[name].publish(msg)


if __name__ == '__main__':
    rospy.init_node('topic_gap_relay')
    try:
        TopicGapRelay()
    except ValueError as e:
        rospy.logfatal('topic_gap_relay: %s', e)
        sys.exit(1)
    rospy.spin()
