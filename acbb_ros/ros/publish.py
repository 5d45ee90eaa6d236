"""``acbb replay --publish``: play a bag's input topics into a live ROS graph."""

from __future__ import annotations

import math
import time
import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosgraph_msgs.msg import Clock

from acbb_ros.bag.reader import BagSource, offered_qos_of
from acbb_ros.errors import ReplayError
from acbb_ros.replay.settings import DEFAULT_PUBLISH_WAIT_S, PUBLISH_QOS_DEPTH
from acbb_ros.replay.topics import find_inputs
from acbb_ros.ros.recording import message_class


# --------------------------------------------------------------------------
# --publish: play the inputs into a live ROS graph

#: QoS of /clock: what rclpy's TimeSource subscribes with (best effort, depth 1);
#: rosbag2's player offers the same (rclcpp::ClockQoS).
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)


def publisher_qos(offered):
    """
    QoS to replay a topic with, from its offered QoS in the bag (rosbag2 player's rule).

    Reliable (it matches reliable and best-effort subscriptions alike);
    transient local when every recorded publisher was (latched data stays
    latched), else volatile.
    """
    latched = bool(offered) and all(p.get('durability') == 'transient_local' for p in offered)
    return QoSProfile(
        depth=PUBLISH_QOS_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def publish_bag(
    bag,
    *,
    topics=None,
    namespace=None,
    rate=1.0,
    wait_s=DEFAULT_PUBLISH_WAIT_S,
    subscribers=1,
    clock=False,
    progress=None,
    log=print,
):
    """
    Publish a bag's input topics in real time x ``rate`` (log-time spacing).

    Returns (messages published, damage: what is wrong with a damaged bag
    whose readable part was published, '' when intact).

    Before the first message, waits up to ``wait_s`` for every input
    publisher (and /clock with ``clock``) to be matched by ``subscribers``
    subscriptions (publisher-side matching, so reliable delivery holds from
    the first message). With
    ``clock``, /clock (rosgraph_msgs/Clock) carries the bag time: it is
    published before each message newer than the last one published, so a
    ``use_sim_time`` node's clock (and its timers) follow the bag. Stops
    cleanly on SIGINT/SIGTERM.
    """
    if not (rate > 0 and math.isfinite(rate)):
        raise ReplayError(f'--rate must be a positive number, got {rate}')
    published = 0
    read_error = ''
    with BagSource(bag) as source:
        inputs = find_inputs(source.available(), topics, namespace)
        rclpy.init()
        node = None
        try:
            node = rclpy.create_node('acbb_replay_player')
            publishers = {
                topic: node.create_publisher(
                    message_class(inputs.types[role]),
                    topic,
                    publisher_qos(offered_qos_of(source.reader, topic)),
                )
                for role, topic in inputs.topics.items()
            }
            clock_pub = node.create_publisher(Clock, '/clock', CLOCK_QOS) if clock else None
            clock_ns = None
            # /clock too: a use_sim_time node must have its clock from the first message.
            waited = publishers | ({'/clock': clock_pub} if clock else {})
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and any(
                p.get_subscription_count() < subscribers for p in waited.values()
            ):
                time.sleep(0.02)
            missing = [t for t, p in waited.items() if p.get_subscription_count() < subscribers]
            if missing:
                log(
                    f'acbb replay: no{" " if subscribers == 1 else f" {subscribers} "}'
                    'subscriber(s) after '
                    f'{wait_s:g} s on {", ".join(missing)}; publishing anyway'
                )
            reader = source.reader
            connections = [c for c in reader.connections if c.topic in publishers]
            start, span = reader.start_time, max(reader.end_time - reader.start_time, 1)
            wall0, bag0 = time.monotonic(), None
            try:
                for connection, log_ns, raw in reader.messages(connections=connections):
                    if bag0 is None:
                        bag0 = log_ns
                    due = wall0 + (log_ns - bag0) * 1e-9 / rate
                    delay = due - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    if clock_pub is not None and (clock_ns is None or log_ns > clock_ns):
                        clock_ns = log_ns
                        sec, nanosec = divmod(log_ns, 1_000_000_000)
                        clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
                    publishers[connection.topic].publish(bytes(raw))
                    published += 1
                    if progress is not None and published % 64 == 0:
                        progress((log_ns - start) / span)
            except (AnyReaderError, ReaderError) as exc:
                read_error = f'read error after {published} messages: {exc}'
            # Let the last reliable messages leave before the node goes.
            time.sleep(0.2)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        return published, '; '.join(filter(None, (source.damage, read_error)))
