"""Recording a live node's topics into a :class:`~acbb_ros.bag.writer.BagRecorder`.

It uses raw subscriptions. Each callback takes the message it is given and
then drains its queue with direct takes (:data:`~acbb_ros.ros.drain.MAX_DRAIN` at most): an
executor dispatch costs about 100-200 us in rclpy, a take about 10 us, so
one dispatch per burst instead of one per message lets a Python node record
a 5 kHz topic while it also runs its own callbacks. Messages lost before
the callback (a full queue, a reliable publisher's history overrun) show as
gaps in the DDS publication sequence numbers and are counted per topic
(:meth:`BagRecorder.count_lost`).
"""

import importlib
import re
from typing import Iterable, Mapping, Optional

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from acbb_ros.bag.writer import BagRecorder, RecordingError
from acbb_ros.checks import excerpt
from acbb_ros.errors import ConfigError
from acbb_ros.ros.drain import drain

# --------------------------------------------------------------------------
# rclpy edge

#: History depth of the recording subscriptions [messages]: 1 s of a 5 kHz
#: topic (50 s of a 100 Hz one), the longest the node may be starved of CPU
#: (a loaded host, a cold solve, a diagnosis holding the interpreter) without
#: a loss. Samples are allocated as they arrive, so a deep queue costs memory
#: only while the recorder is behind.
SUBSCRIPTION_DEPTH = 5000


def qos_profile_to_dict(profile) -> dict:
    """
    Convert an rclpy ``QoSProfile`` to a rosbag2 v9 offered-QoS dict.

    Enum values become lower-case names (``'keep_last'``, ``'reliable'``),
    durations become ``{'sec', 'nsec'}``.  Duck-typed.
    """

    def duration(value) -> dict:
        nanoseconds = int(value.nanoseconds)
        return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}

    return {
        'history': profile.history.name.lower(),
        'depth': int(profile.depth),
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(),
        'deadline': duration(profile.deadline),
        'lifespan': duration(profile.lifespan),
        'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': duration(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


#: ``pkg/msg/Name`` as ROS names them: a package name (lower case, digits,
#: underscores) and a message name in CamelCase.
_MSGTYPE = re.compile(r'[a-z][a-z0-9_]{0,99}/msg/[A-Z][A-Za-z0-9]{0,99}')
#: Message packages accepted when the ament index cannot be read: the ones
#: this package itself uses (all of ROS 2's common_interfaces ship with it).
KNOWN_MESSAGE_PACKAGES = frozenset(
    {
        'builtin_interfaces',
        'diagnostic_msgs',
        'geometry_msgs',
        'rcl_interfaces',
        'rosgraph_msgs',
        'sensor_msgs',
        'std_msgs',
        'visualization_msgs',
    }
)


def _is_interface_message(package: str, name: str) -> bool:
    """Tell whether ``package`` declares the message ``name`` in the ament index."""
    try:
        from ament_index_python.resources import get_resource
    except ImportError:
        return package in KNOWN_MESSAGE_PACKAGES
    try:
        content, _ = get_resource('rosidl_interfaces', package)
    except (LookupError, OSError, ValueError):
        return package in KNOWN_MESSAGE_PACKAGES
    entries = {line.strip() for line in content.splitlines()}
    return f'msg/{name}.msg' in entries or f'msg/{name}.idl' in entries


def message_class(msgtype: str):
    """
    Import the Python class of ``'pkg/msg/Name'`` (e.g. ``std_msgs.msg.Float64``).

    Only ROS interface packages are imported: the name must have the ROS
    form and the package must list the message in the ament index
    (``rosidl_interfaces``), so a type name seen on the graph cannot make this
    process import an arbitrary module.
    """
    if not isinstance(msgtype, str) or not _MSGTYPE.fullmatch(msgtype):
        raise ConfigError(
            'type', f'expected a ROS message type pkg/msg/Name, got {excerpt(msgtype)}'
        )
    package, _, name = msgtype.split('/')
    if not _is_interface_message(package, name):
        raise ConfigError(
            'type', f'{msgtype} is not a message of an installed ROS interface package'
        )
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError) as exc:
        raise ConfigError('type', f'cannot import message type {msgtype}: {exc}') from exc


def compatible_qos(publishers, depth: int = SUBSCRIPTION_DEPTH):
    """
    Subscription QoS that matches every known publisher (rosbag2's rule).

    Reliable unless some publisher is best effort; transient-local only if
    every publisher is (so latched data is received); volatile and reliable
    when no publisher is known yet.  ``publishers`` is what
    ``node.get_publishers_info_by_topic`` returns.
    """
    reliable = all(
        info.qos_profile.reliability == ReliabilityPolicy.RELIABLE for info in publishers
    )
    latched = bool(publishers) and all(
        info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for info in publishers
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE),
    )


#: How often the graph is looked at for the publishers of the recorded topics
#: [s]: a topic whose first publisher appears is subscribed within this time
#: (rosbag2 polls every 0.1 s); 0.2 s keeps the graph queries of ten topics
#: at 50 per second.
GRAPH_POLL_PERIOD_S = 0.2


def _matches_all(profile, publishers):
    """Return whether a subscription with ``profile`` matches every one of ``publishers``."""
    for info in publishers:
        offered = info.qos_profile
        if (
            profile.reliability == ReliabilityPolicy.RELIABLE
            and offered.reliability != ReliabilityPolicy.RELIABLE
        ):
            return False
        if (
            profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
            and offered.durability != DurabilityPolicy.TRANSIENT_LOCAL
        ):
            return False
    return True


def attach_recorder(
    node, recorder: BagRecorder, topics: Optional[Iterable[str]] = None, *, qos=None
) -> list:
    """
    Record topics of a running node into ``recorder``.

    Parameters
    ----------
    node : rclpy.node.Node
        Node on which the raw subscriptions are created.
    recorder : BagRecorder
        Target bag; it must know every topic (by fully qualified name).
    topics : iterable of str, optional
        Topic names, relative ones resolved in the node's namespace;
        default: every topic of the recorder.
    qos : rclpy.qos.QoSProfile, optional
        Subscription QoS for every topic, subscribed at once; default: each
        topic's QoS adapts to its publishers, as rosbag2 does (below).

    Returns
    -------
    list of rclpy.subscription.Subscription
        The subscriptions made so far; keep the list alive for as long as
        recording should go on (it is updated in place).

    Notes
    -----
    QoS follows the publishers (rosbag2's rule, :func:`compatible_qos`): a
    topic with publishers is subscribed at once; one without is subscribed
    when its first publisher appears (a timer looks every
    :data:`GRAPH_POLL_PERIOD_S`), so a best-effort or a transient-local
    publisher that starts after the recorder is matched and its latched
    message received. A publisher that appears later and needs a weaker QoS
    (best effort, volatile) than the subscription has makes it be recreated
    with the QoS that matches them all.
    Log time is the node clock at the callback [ns]; publish time is the
    DDS source timestamp.  The publishers' offered QoS is read from the
    graph when the first message of a topic arrives and written to the bag.
    Messages arriving after ``recorder.close()`` are dropped silently.

    """
    known = recorder.topics
    names = list(known) if topics is None else list(topics)
    subscriptions = []
    watched = []  # [full name, message class, callback, subscription or None, its QoS]
    for name in names:
        full_name = node.resolve_topic_name(name)
        bag_topic = full_name if full_name in known else name
        spec = known.get(bag_topic)
        if spec is None:
            raise RecordingError(f'topic {full_name} is not recorded by {recorder.directory}')
        entry = [
            full_name,
            message_class(spec.type),
            _recording_callback(node, recorder, bag_topic, full_name),
            None,
            None,
        ]
        if qos is not None:
            entry[3] = node.create_subscription(entry[1], full_name, entry[2], qos, raw=True)
            entry[2].subscription = entry[3]  # the drain takes from it
            subscriptions.append(entry[3])
            continue
        watched.append(entry)
    if not watched:
        return subscriptions

    def follow_publishers():
        if recorder.closed:
            timer.cancel()
            return
        for entry in watched:
            full_name, msg_class, callback, subscription, current = entry
            publishers = node.get_publishers_info_by_topic(full_name)
            if not publishers:
                continue  # keep what we have (or wait for the first publisher)
            if subscription is not None and _matches_all(current, publishers):
                continue
            profile = compatible_qos(publishers)
            if subscription is not None:
                subscriptions.remove(subscription)
                node.destroy_subscription(subscription)
            entry[3] = node.create_subscription(msg_class, full_name, callback, profile, raw=True)
            callback.subscription = entry[3]  # the drain takes from it
            entry[4] = profile
            subscriptions.append(entry[3])

    follow_publishers()  # topics that already have publishers: at once
    timer = node.create_timer(GRAPH_POLL_PERIOD_S, follow_publishers)
    return subscriptions


class _DropCounter:
    """
    Counts messages a subscription never got, from publication sequence gaps.

    Each publisher numbers its messages 1, 2, 3, ... but the message info
    names no publisher, so each number is taken as the next of the
    publisher whose last number is the closest below it (one stream per
    publisher; a number below every stream starts a new one, as a
    restarted publisher does). Exact with one publisher; with several, a
    gap near where their numbers cross may be given to the wrong one.
    """

    def __init__(self):
        self.streams = []  # last sequence number of each publisher seen

    def gap(self, info, publishers) -> int:
        """
        Messages missing before this one (``info``: the rmw message info).

        ``publishers()`` gives the topic's publisher count; it is asked only
        when the number does not simply follow a stream.
        """
        seq = info.get('publication_sequence_number') if isinstance(info, Mapping) else None
        if not isinstance(seq, int):
            return 0
        streams = self.streams
        below = [k for k, last in enumerate(streams) if last < seq]
        if below:
            k = max(below, key=lambda i: streams[i])
            missing = seq - streams[k] - 1
            if missing == 0 or len(streams) >= max(publishers(), 1):
                streams[k] = seq
                return missing
        elif len(streams) >= max(publishers(), 1):
            # Below every stream with all publishers known: one restarted.
            streams.pop(min(range(len(streams)), key=lambda i: streams[i]))
        streams.append(seq)  # a publisher not seen yet: a new stream, no gap
        return 0


def _recording_callback(node, recorder: BagRecorder, bag_topic: str, full_name: str):
    clock = node.get_clock()
    state = {'qos_done': recorder.has_messages(bag_topic)}
    drops = _DropCounter()

    def publisher_count():
        subscription = on_message.subscription
        return 1 if subscription is None else subscription.handle.get_publisher_count()

    def record(data, info):
        if not state['qos_done']:
            state['qos_done'] = True
            offered = [
                qos_profile_to_dict(p.qos_profile)
                for p in node.get_publishers_info_by_topic(full_name)
            ]
            if offered and not recorder.has_messages(bag_topic):
                recorder.set_offered_qos(bag_topic, offered)
        lost = drops.gap(info, publisher_count)
        if lost:
            recorder.count_lost(bag_topic, lost)
        sent = info.get('source_timestamp') if isinstance(info, Mapping) else None
        recorder.write(bag_topic, data, clock.now().nanoseconds, sent or None)

    def on_message(data, info):
        if recorder.closed:
            return
        try:
            record(data, info)
            if on_message.subscription is not None:
                drain(on_message.subscription, record)
        except RecordingError:
            if not recorder.closed:
                raise

    on_message.subscription = None
    return on_message
