"""``acbb replay --publish --clock``: /clock carries bag time, use_sim_time nodes follow it."""

import os
import subprocess
import threading
import uuid

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from acbb_ros.ros.publish import CLOCK_QOS
from acbb_ros.sim.sample_bags import SAMPLE_EPOCH_NS, synthesize_rig_bag
from ros_harness import DISCOVERY_TIMEOUT_S, Peer, console, start_node, stop_node

pytestmark = pytest.mark.ros

DURATION_S = 3.0


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_use_sim_time_monitor_follows_the_played_bag(ros_context, tmp_path):
    namespace = f'/t{uuid.uuid4().hex[:8]}/front'
    bag = tmp_path / 'inputs'
    synthesize_rig_bag(bag, {'seed': 5}, duration_s=DURATION_S, namespace=namespace)
    monitor = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('use_sim_time', 'true'), ('diagnosis.enabled', 'false')],
        log_path=tmp_path / 'monitor.log',
    )
    peer = Peer(ros_context, namespace)
    clock = []
    peer.node.create_subscription(Clock, '/clock', clock.append, CLOCK_QOS)
    balls = peer.collect('ball_states', JointState)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    # The peer takes the inputs too, so that the player can wait for two subscribers (the
    # monitor and the peer) on every topic, /clock included: the peer's ticks then start with
    # the bag (it once matched 2.9 s late and saw 5 ticks).
    inputs = (('speed', Float64), ('load', WrenchStamped), ('vibration', Float64MultiArray))
    for name, kind in inputs:
        peer.collect(name, kind)
    result = {}

    def play():
        result['player'] = subprocess.run(
            console('acbb', 'acbb_ros.cli.main')
            + ['replay', '--publish', '--clock', str(bag), '--wait', '30', '--subscribers', '2']
            + ['--no-progress'],
            env=dict(os.environ),
            capture_output=True,
            text=True,
            timeout=120,
        )

    player = threading.Thread(target=play)
    try:
        player.start()
        peer.run(
            DISCOVERY_TIMEOUT_S + DURATION_S + 10, until=lambda: 'player' in result, publish=False
        )
        player.join(timeout=60)
        peer.run(0.5, publish=False)  # the last messages in flight
    finally:
        peer.close()
        assert stop_node(monitor) == 0
    assert result['player'].returncode == 0, result['player'].stderr
    end_ns = SAMPLE_EPOCH_NS + int(DURATION_S * 1e9)
    # /clock: bag time, never backwards, over most of the bag (discovery may eat the start).
    ticks = [_ns(c.clock) for c in clock]
    assert len(ticks) >= 100
    assert ticks == sorted(ticks)
    assert SAMPLE_EPOCH_NS <= ticks[0] and ticks[-1] <= end_ns
    assert ticks[-1] - ticks[0] >= 0.8 * DURATION_S * 1e9
    # The monitor's own clock follows it: its diagnostics are stamped in bag time.
    stamps = [_ns(a.header.stamp) for a in diagnostics]
    assert [s for s in stamps if SAMPLE_EPOCH_NS <= s <= end_ns], stamps
    # ... and its predictions carry the bag's load stamps.
    assert len(balls) >= 50
    assert all(SAMPLE_EPOCH_NS <= _ns(m.header.stamp) <= end_ns for m in balls)
