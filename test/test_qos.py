"""Input QoS of bearing_monitor over real DDS: which publishers connect, and qos_overrides."""

import uuid

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Float64, Float64MultiArray

from ros_harness import (
    DISCOVERY_TIMEOUT_S,
    Peer,
    latest_status,
    start_node,
    stop_node,
    values_of,
)

pytestmark = pytest.mark.ros


#: Blocks each publisher sends once matched.
BLOCKS = 40
#: Seconds an incompatible publisher is given to match before it publishes
#: anyway: endpoint matching between discovered nodes takes well under 1 s.
INCOMPATIBLE_WAIT_S = 4.0
RELIABILITY = {
    'reliable': ReliabilityPolicy.RELIABLE,
    'best_effort': ReliabilityPolicy.BEST_EFFORT,
}


def _received_blocks(peer, diagnostics, at_least, seconds):
    """Newest ``vibration_blocks`` of the monitor's diagnostics, waiting up to ``seconds``."""

    def count():
        status = latest_status(diagnostics, ': inputs')
        return -1 if status is None else int(values_of(status)['vibration_blocks'])

    peer.run(seconds, until=lambda: count() >= at_least, publish=False)
    return count()


def _send_blocks(peer, reliability, diagnostics, before, wait_s):
    """Publish BLOCKS vibration blocks at 100 Hz with ``reliability``; return how many arrived.

    Waits up to ``wait_s`` for the publisher to match the monitor's subscription first.
    """
    pub = peer.node.create_publisher(
        Float64MultiArray, 'vibration', QoSProfile(depth=BLOCKS, reliability=reliability)
    )
    peer.run(wait_s, until=lambda: pub.get_subscription_count() >= 1, publish=False)
    matched = pub.get_subscription_count() >= 1
    peer.run(0.3, publish=False)  # let the subscriber side finish matching too
    block = Float64MultiArray(data=list(np.sin(np.arange(1000) * 0.1)))
    for _ in range(BLOCKS):
        pub.publish(block)
        peer.run(0.01, publish=False)
    # Diagnostics come at 1 Hz: wait for one that has counted them all (or 2.5 periods).
    received = _received_blocks(peer, diagnostics, before + BLOCKS, 2.5) - before
    peer.node.destroy_publisher(pub)
    return matched, received


@pytest.mark.parametrize(
    'subscriber, expected',
    [
        # subscriber setting -> blocks expected from a (reliable, best-effort) publisher
        ('default', ('all', 'all')),
        ('reliable', ('all', 'none')),  # override honoured: best effort cannot feed reliable
        ('best_effort', ('all', 'all')),
    ],
)
def test_qos_matrix(ros_context, tmp_path, subscriber, expected, record_property):
    namespace = f'/t{uuid.uuid4().hex[:8]}/front'
    parameters = []
    if subscriber != 'default':
        parameters.append(
            (f'qos_overrides.{namespace}/vibration.subscription.reliability', subscriber)
        )
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        parameters,
        log_path=tmp_path / 'monitor.log',
    )
    peer = Peer(ros_context, namespace)
    try:
        diagnostics = peer.collect('/diagnostics', DiagnosticArray)
        before = _received_blocks(peer, diagnostics, 0, DISCOVERY_TIMEOUT_S)
        assert before == 0, (tmp_path / 'monitor.log').read_text()
        row = {}
        for publisher, want in zip(('reliable', 'best_effort'), expected, strict=True):
            # The monitor's node is discovered (its diagnostics arrived), so a compatible
            # pair matches within INCOMPATIBLE_WAIT_S; an incompatible one never does.
            wait_s = DISCOVERY_TIMEOUT_S if want == 'all' else INCOMPATIBLE_WAIT_S
            matched, received = _send_blocks(
                peer, RELIABILITY[publisher], diagnostics, before, wait_s
            )
            before += received
            row[publisher] = received
            if want == 'all':
                assert matched, f'{publisher} publisher vs {subscriber} subscription: no match'
                # Loopback drops nothing at 100 Hz; a best-effort pair may still lose a
                # block or two on a loaded 2-core machine, never more than 10 %.
                assert received >= 0.9 * BLOCKS, (publisher, subscriber, received)
            else:
                assert not matched and received == 0, (publisher, subscriber, received)
        record_property('qos_row', row)
        print(f'QoS matrix: {subscriber:>11} subscription <- {row} of {BLOCKS} blocks')
    finally:
        peer.close()
        stop_node(process)


def test_sensor_data_publishers_feed_the_monitor(ros_context, tmp_path):
    """The issue's symptom: SensorDataQoS speed/load publishers left it 'waiting'."""
    namespace = f'/t{uuid.uuid4().hex[:8]}/front'
    process = start_node(
        'bearing_monitor', 'acbb_ros.ros.monitor_node', namespace, log_path=tmp_path / 'm.log'
    )
    peer = Peer(ros_context, namespace)
    peer.node.destroy_publisher(peer.speed_pub)  # the harness's reliable ones: replaced
    peer.node.destroy_publisher(peer.load_pub)
    try:
        peer.speed_pub = peer.node.create_publisher(Float64, 'speed', qos_profile_sensor_data)
        peer.load_pub = peer.node.create_publisher(WrenchStamped, 'load', qos_profile_sensor_data)
        diagnostics = peer.collect('/diagnostics', DiagnosticArray)
        assert peer.run(
            DISCOVERY_TIMEOUT_S,
            until=lambda: (
                (s := latest_status(diagnostics, ': inputs')) is not None
                and s.level == DiagnosticStatus.OK
            ),
        ), (tmp_path / 'm.log').read_text()
    finally:
        peer.close()
        stop_node(process)
