"""The host's fast paths: raw loads read by the project's decoder, the EventsExecutor batcher.

Real nodes in this process. The raw-load test compares a node fed CDR bytes
(what DDS hands a raw subscription) with a twin fed the same loads as
message objects: the same checks, rejections and states. The executor test
sends loads over DDS from peer nodes to monitors spun by rclpy's
EventsExecutor, as ``bearing_monitor_host`` runs them (the host as a real
process is tested in test_monitor_host.py).
"""

import time
import uuid

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64

from acbb_ros.bag.cdr import decode_wrench_stamped, typestore
from acbb_ros.units import RPM
from ros_harness import DISCOVERY_TIMEOUT_S, Peer

pytestmark = pytest.mark.ros


def _entries(prefix, count, **parameters):
    root = f'{prefix}{uuid.uuid4().hex[:8]}'
    return [
        {
            'namespace': f'{root}/m{k}',
            'params_file': None,
            # Freshness is judged on the receipt clock: on a loaded machine the cold first
            # solves can take longer than the default 0.5 s (see test_monitor_host.py).
            'parameters': {'cycle_trigger': 'load', 'input_timeout_s': 60.0, **parameters},
        }
        for k in range(count)
    ]


def _wrench(stamp_ns, force, frame='bearing', moment=(0.0, 0.0, 0.0)):
    msg = WrenchStamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = force
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = moment
    return msg


def _big_endian(msg):
    """The CDR bytes of ``msg`` in big-endian CDR (rosbags' serializer), which a peer may send."""
    ts = typestore()
    t = ts.types
    h, w = msg.header, msg.wrench
    vector = t['geometry_msgs/msg/Vector3']
    return ts.serialize_cdr(
        t['geometry_msgs/msg/WrenchStamped'](
            header=t['std_msgs/msg/Header'](
                stamp=t['builtin_interfaces/msg/Time'](sec=h.stamp.sec, nanosec=h.stamp.nanosec),
                frame_id=h.frame_id,
            ),
            wrench=t['geometry_msgs/msg/Wrench'](
                force=vector(x=w.force.x, y=w.force.y, z=w.force.z),
                torque=vector(x=w.torque.x, y=w.torque.y, z=w.torque.z),
            ),
        ),
        'geometry_msgs/msg/WrenchStamped',
        little_endian=False,
    )


def test_raw_loads_are_checked_as_message_loads(ros_context):
    """Raw bytes (little-endian: the decoder; big-endian: rclpy's) give what the messages give.

    Good loads, a non-finite force, an absurd one, a wrong frame and an
    unset stamp in turn: after each, both nodes have the same counters
    (rejections with their reasons, predictions) and the same load and state.
    """
    from acbb_ros.ros.monitor_host import close_monitors, create_monitors

    nodes = create_monitors(_entries('/hx', 2), context=ros_context)
    try:
        raw_node, msg_node = nodes
        for node in nodes:
            node._on_speed(Float64(data=2000 * RPM))
        stamp_ns = raw_node.get_clock().now().nanoseconds
        loads = [
            _wrench(stamp_ns + 10_000_000, (200.0, 200.0, 1000.0)),
            _wrench(stamp_ns + 20_000_000, (200.0, float('nan'), 1000.0)),
            _wrench(stamp_ns + 30_000_000, (200.0, 200.0, 1e12)),
            _wrench(stamp_ns + 40_000_000, (200.0, 200.0, 1000.0), frame='housing'),
            _wrench(0, (200.0, 200.0, 1000.0)),
            _wrench(stamp_ns + 50_000_000, (210.0, 190.0, 1100.0), moment=(0.5, -0.5, 0.0)),
        ]
        rejections = []
        for k, msg in enumerate(loads):
            little = serialize_message(msg)
            assert decode_wrench_stamped(little) is not None  # the decoder's path
            big = _big_endian(msg)
            assert decode_wrench_stamped(big) is None  # rclpy's deserializer's path
            raw_node._on_load_raw(little if k % 2 == 0 else big, {'received_timestamp': 1})
            msg_node._on_load(msg)
            a, b = raw_node._core, msg_node._core
            assert a.counters == b.counters, k
            assert (a.load is None) == (b.load is None) and (
                a.load is None or a.load[0] == b.load[0]
            ), k
            rejections.append(a.counters.last_rejection)
            if a.previous is not None or b.previous is not None:
                assert a.previous.cage_angle == b.previous.cage_angle
                np.testing.assert_array_equal(a.previous.displacement, b.previous.displacement)
        # Each bad load was rejected (and named), the good ones were solved.
        assert raw_node._core.counters.rejected['load'] == 4
        assert raw_node._core.counters.predictions == 2
        assert 'non-finite' in rejections[1], rejections
        assert 'exceeds' in rejections[2], rejections
        assert 'housing' in rejections[3], rejections
        assert 'stamp' in rejections[4], rejections
        assert len(set(rejections[1:5])) == 4, rejections
    finally:
        close_monitors(nodes)


def test_events_executor_batches_a_burst_and_keeps_the_message_info(ros_context):
    """On the EventsExecutor, loads sent over DDS are solved in batches of every monitor.

    Three monitors share a timer-driven batcher: a burst of one load each is
    solved as soon as the third arrives (batch size 3); a burst that misses
    one monitor is solved by the timer once its first cycle has waited the
    hold time (batch size 2, solved no sooner; the one-shot timer). The load's DDS receipt time
    reaches the callback through the executor's (msg, info) pair.
    """
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future

    from acbb_ros.ros.monitor_host import (
        BATCH_HOLD_S,
        CycleBatcher,
        close_monitors,
        create_monitors,
    )

    entries = _entries('/he', 3)
    nodes = create_monitors(entries, context=ros_context)
    peers = [Peer(ros_context, e['namespace'], f'events_peer{k}') for k, e in enumerate(entries)]
    executor = EventsExecutor(context=ros_context)
    never = Future()

    def spin(seconds, until):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not until():
            executor.spin_until_future_complete(never, timeout_sec=0.01)
        return until()

    try:
        # A hold far longer than DDS takes here: the partial batch below waits for the timer
        # however loaded the machine is (the host's BATCH_HOLD_S is tuned for 16 loads).
        hold_s = 100 * BATCH_HOLD_S
        batcher = CycleBatcher(nodes[0], nodes, timing=True, hold_s=hold_s)
        for node in nodes:
            node.cycle_batcher = batcher
            executor.add_node(node)
        # Warm up: the first cycles are cold (solved at once); until each monitor has one.
        deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
        while any(n._core.previous is None for n in nodes) and time.monotonic() < deadline:
            for peer in peers:
                peer.publish_inputs()
            spin(0.05, lambda: False)
        assert all(n._core.previous is not None for n in nodes)
        spin(0.5, lambda: False)  # what is in flight (nothing more is sent)
        del batcher.timing[:]
        fields = {name: k for k, name in enumerate(CycleBatcher.TIMING_FIELDS)}

        for peer in peers:
            peer.publish_inputs()
        assert spin(DISCOVERY_TIMEOUT_S, lambda: len(batcher.timing) >= 3), batcher.timing
        assert [row[fields['batch_size']] for row in batcher.timing] == [3, 3, 3]
        assert sorted(row[fields['monitor']] for row in batcher.timing) == [0, 1, 2]
        # The receipt time came through (0 when the info is lost) and precedes the take.
        assert all(
            0 < row[fields['received_ns']] <= row[fields['taken_ns']] for row in batcher.timing
        )

        del batcher.timing[:]
        for peer in peers[:2]:
            peer.publish_inputs()
        assert spin(DISCOVERY_TIMEOUT_S, lambda: len(batcher.timing) >= 2), batcher.timing
        assert [row[fields['batch_size']] for row in batcher.timing] == [2, 2]
        first_taken = min(row[fields['taken_ns']] for row in batcher.timing)
        waited_s = (batcher.timing[0][fields['batch_ns']] - first_taken) * 1e-9
        # Held for the hold time at least (the timer runs on the node's clock, the timing on
        # time_ns: both the system clock here; 0.5 ms for the rounding of timer wake-ups).
        assert waited_s >= hold_s - 0.5e-3, waited_s
    finally:
        executor.shutdown()
        for peer in peers:
            peer.close()
        close_monitors(nodes)


def test_a_batch_is_solved_when_every_member_has_a_cycle(ros_context):
    """The batch does not wait for the timer once each member's cycle is queued (no spin).

    Unless the loads are a backlog (taken long after DDS received them): then the
    batch grows, each monitor's cycles joining it, until the timer solves it.
    """
    from acbb_ros.ros.monitor_host import CycleBatcher, close_monitors, create_monitors

    nodes = create_monitors(_entries('/hf', 3), context=ros_context)
    try:
        # A timer period no test outlasts: only the full batch can solve it here.
        batcher = CycleBatcher(nodes[0], nodes, timing=True, hold_s=3600.0)
        for node in nodes:
            node.cycle_batcher = batcher
            node._on_speed(Float64(data=2000 * RPM))
        stamp_ns = nodes[0].get_clock().now().nanoseconds
        for node in nodes:  # the first cycles are cold: solved at once
            node._on_load(_wrench(stamp_ns, (200.0, 200.0, 1000.0)))
        assert batcher._queue == []
        for k, node in enumerate(nodes):
            node._on_load(_wrench(stamp_ns + 10_000_000, (200.0 + k, 200.0, 1000.0)))
            assert len(batcher._queue) == (k + 1) % 3, k  # the third empties it
        assert [row[-1] for row in batcher.timing] == [3, 3, 3]
        assert all(n._core.counters.predictions == 2 for n in nodes)
        # Loads DDS received long ago (a backlog): the batch keeps growing instead.
        old = {'received_timestamp': time.time_ns() - 1_000_000_000}
        for step in (2, 3):
            for node in nodes:
                raw = serialize_message(_wrench(stamp_ns + step * 10_000_000, (200.0, 200.0, 1e3)))
                node._on_load_raw(raw, old)
        assert len(batcher._queue) == 6
        batcher.flush()  # what the timer does
        assert [row[-1] for row in batcher.timing[3:]] == [6] * 6
        assert all(n._core.counters.predictions == 4 for n in nodes)
    finally:
        close_monitors(nodes)
