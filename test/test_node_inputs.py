"""bearing_monitor on a real plant's inputs, as a real process over real DDS (loopback).

Empty load frame_id, a static load instead of a load topic, the speed from a
``sensor_msgs/JointState`` joint and ``std_msgs/Float32MultiArray`` vibration.
"""

import uuid

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray

from ros_harness import (
    DISCOVERY_TIMEOUT_S,
    RPM,
    Peer,
    latest_status,
    start_node,
    stop_node,
    values_of,
)

pytestmark = pytest.mark.ros


@pytest.fixture
def namespace():
    return f'/t{uuid.uuid4().hex[:8]}/plant'


@pytest.fixture
def peer(ros_context, namespace):
    p = Peer(ros_context, namespace)
    yield p
    p.close()


def _monitor(namespace, tmp_path, parameters=()):
    return start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        parameters,
        log_path=tmp_path / 'monitor.log',
    )


def _inputs_status(peer, diagnostics, predicate, **inputs):
    return peer.run(
        DISCOVERY_TIMEOUT_S,
        until=lambda: (s := latest_status(diagnostics, ': inputs')) is not None and predicate(s),
        **inputs,
    )


def test_empty_frame_id_is_taken_as_the_bearing_frame_and_warned_once(peer, namespace, tmp_path):
    process = _monitor(namespace, tmp_path)
    try:
        balls = peer.collect('ball_states', JointState)
        diagnostics = peer.collect('/diagnostics', DiagnosticArray)
        assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 10, frame='')
        assert _inputs_status(
            peer,
            diagnostics,
            lambda s: int(values_of(s)['loads_empty_frame_id']) >= 10,
            frame='',
        )
        status = latest_status(diagnostics, ': inputs')
        assert status.level == DiagnosticStatus.OK
        assert int(values_of(status)['rejected_load']) == 0
    finally:
        assert stop_node(process) == 0
    log = (tmp_path / 'monitor.log').read_text()
    assert log.count('empty header.frame_id') == 1, log


def test_empty_frame_id_rejected_when_not_accepted(peer, namespace, tmp_path):
    process = _monitor(namespace, tmp_path, [('accept_empty_frame_id', 'false')])
    try:
        diagnostics = peer.collect('/diagnostics', DiagnosticArray)
        assert _inputs_status(
            peer, diagnostics, lambda s: int(values_of(s)['rejected_load']) > 0, frame=''
        )
        status = latest_status(diagnostics, ': inputs')
        assert status.level == DiagnosticStatus.WARN
        assert 'accept_empty_frame_id is false' in status.message
    finally:
        stop_node(process)


def test_static_load_joint_state_speed_and_float32_vibration(peer, namespace, tmp_path):
    process = _monitor(
        namespace,
        tmp_path,
        [
            ('cycle_trigger', 'timer'),
            ('static_load.enabled', 'true'),
            ('static_load.force_x_n', '200.0'),
            ('static_load.force_y_n', '200.0'),
            ('static_load.force_z_n', '1000.0'),
            ('speed_joint', 'spindle'),
            ('vibration_type', 'float32'),
        ],
    )
    try:
        joints = peer.node.create_publisher(JointState, 'joint_states', 10)
        vibration = peer.node.create_publisher(Float32MultiArray, 'vibration', 10)
        block = Float32MultiArray(data=np.sin(np.arange(500) * 0.3).astype(np.float32).tolist())

        def send():
            msg = JointState(name=['arm', 'spindle'], velocity=[0.2, 2000 * RPM])
            msg.header.stamp = peer.node.get_clock().now().to_msg()
            joints.publish(msg)
            vibration.publish(block)

        peer.node.create_timer(0.02, send)
        balls = peer.collect('ball_states', JointState)
        diagnostics = peer.collect('/diagnostics', DiagnosticArray)
        # No speed and no load topic: the joint's velocity and the static load.
        assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 10, publish=False)
        assert _inputs_status(
            peer,
            diagnostics,
            lambda s: int(values_of(s)['vibration_blocks']) > 0,
            publish=False,
        )
        values = values_of(latest_status(diagnostics, ': inputs'))
        assert values['load_source'] == (
            'static Fx 200 N, Fy 200 N, Fz 1000 N, Mx 0 N m, My 0 N m'
        )
        assert int(values['rejected_vibration']) == 0 and int(values['rejected_speed']) == 0
        types = dict(peer.node.get_topic_names_and_types())

        def monitor_subscribes(topic):
            infos = peer.node.get_subscriptions_info_by_topic(topic)
            return any(i.node_name == 'bearing_monitor' for i in infos)

        assert monitor_subscribes(f'{namespace}/joint_states')
        assert not monitor_subscribes(f'{namespace}/speed')  # no std_msgs/Float64 speed
        assert types[f'{namespace}/vibration'] == ['std_msgs/msg/Float32MultiArray']
    finally:
        assert stop_node(process) == 0
