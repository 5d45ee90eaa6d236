"""The live node under failures, as a real process over real DDS: a full disk, a bad directory."""

import os
import signal
import subprocess
import time
import uuid

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from fs_harness import fill, small_tmpfs
from ros_harness import (
    DISCOVERY_TIMEOUT_S,
    Peer,
    console,
    latest_status,
    start_node,
    stop_node,
    values_of,
)

pytestmark = pytest.mark.ros
ERROR_LEVEL = b'\x02'


@pytest.fixture
def namespace():
    return f'/f{uuid.uuid4().hex[:8]}/front'


@pytest.fixture
def peer(ros_context, namespace):
    p = Peer(ros_context, namespace)
    yield p
    p.close()


def _read_back(bag):
    """Messages per topic via rosbags; every listed file also opens with the mcap reader."""
    import yaml
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {}
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    for name in meta['relative_file_paths']:
        with open(bag / name, 'rb') as stream:
            summary = make_reader(stream).get_summary()
            assert summary is not None and summary.statistics.message_count > 0
    return counts, meta


def test_disk_full_keeps_the_node_predicting_and_resumes(peer, namespace, tmp_path):
    with small_tmpfs(tmp_path / 'fs', 2 * 2**20) as fs:
        # About 700 KiB for the bag: the node's default topics write ~150 kB/s
        # (ball_states dominate), so the disk is full within about five seconds.
        filler = fill(fs, 700 * 2**10)
        bag = fs / 'bag'
        process = start_node(
            'bearing_monitor',
            'acbb_ros.ros.monitor_node',
            namespace,
            [
                ('recording.enabled', 'true'),
                ('recording.directory', str(bag)),
                ('recording.min_free_bytes', 400 * 2**10),
                ('recording.reserve_bytes', 64 * 2**10),
            ],
            log_path=tmp_path / 'monitor.log',
        )
        balls = peer.collect('ball_states', JointState)
        diagnostics = peer.collect('/diagnostics', DiagnosticArray)

        def recording():
            return latest_status(diagnostics, ': recording')

        try:
            assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 20)
            full = peer.run(
                30.0,
                until=lambda: recording() is not None and recording().level == ERROR_LEVEL,
            )
            assert full, (tmp_path / 'monitor.log').read_text()[-2000:]
            status = recording()
            values = values_of(status)
            assert 'No space left on device' in status.message
            assert int(values['lost_messages']) > 0 and int(values['lost_bytes']) > 0
            assert any(key.startswith('lost /') for key in values)
            # The node goes on predicting with a full disk.
            before = len(balls)
            assert peer.run(3.0, until=lambda: len(balls) >= before + 100)
            assert process.poll() is None
            # Space returns: the recording resumes in a new segment.
            os.unlink(filler)
            resumed = peer.run(
                15.0,
                until=lambda: (
                    recording() is not None and values_of(recording()).get('resumes') == '1'
                ),
            )
            assert resumed, values_of(recording())
            assert peer.run(2.0)
        finally:
            rc = stop_node(process, signal.SIGINT)
        assert rc == 0, (tmp_path / 'monitor.log').read_text()[-2000:]
        counts, meta = _read_back(bag)
        assert len(meta['relative_file_paths']) >= 2
        assert counts[f'{namespace}/ball_states'] >= 50


def test_unwritable_recording_directory_names_the_parameter(namespace, tmp_path):
    with small_tmpfs(tmp_path / 'ro', 2**20, read_only=True) as fs:
        process = start_node(
            'bearing_monitor',
            'acbb_ros.ros.monitor_node',
            namespace,
            [('recording.enabled', 'true'), ('recording.directory', str(fs / 'bag'))],
            log_path=tmp_path / 'log',
        )
        assert process.wait(timeout=30) == 1
        log = (tmp_path / 'log').read_text()
        assert 'recording.directory' in log and 'Read-only file system' in log
        assert 'Traceback' not in log


def test_bad_params_file_names_it_without_a_traceback(namespace, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('bearing_monitor:\n  ros__parameters:\n    rate_hz: [1.0, 2.0\n')
    for path in (bad, tmp_path / 'missing.yaml'):
        log = tmp_path / f'{path.stem}.log'
        args = console('bearing_monitor', 'acbb_ros.ros.monitor_node')
        with open(log, 'w') as out:
            rc = subprocess.run(
                args + ['--ros-args', '--params-file', str(path)],
                stdout=out,
                stderr=subprocess.STDOUT,
                timeout=60,
            ).returncode
        text = log.read_text()
        assert rc == 1, text
        assert f'--params-file {path}' in text and 'Traceback' not in text


def test_message_types_come_only_from_interface_packages():
    from acbb_ros.errors import ConfigError
    from acbb_ros.ros.recording import message_class

    assert message_class('std_msgs/msg/Float64').__name__ == 'Float64'
    for name in ('os/msg/System', 'subprocess/msg/Popen', 'std_msgs/msg/NoSuch', 'x.y/msg/Z'):
        with pytest.raises(ConfigError):
            message_class(name)


def _vibration(samples):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='sample', size=len(samples), stride=len(samples))]
    msg.data = [float(v) for v in samples]
    return msg


def test_a_dead_accelerometer_is_not_a_healthy_bearing(peer, namespace, tmp_path):
    """All-zero vibration, live: 'inputs' warns 'flat line', 'fault' is not assessed."""
    from std_msgs.msg import Float64MultiArray

    process = start_node(
        'bearing_monitor', 'acbb_ros.ros.monitor_node', namespace, log_path=tmp_path / 'log'
    )
    vibration = peer.node.create_publisher(Float64MultiArray, 'vibration', 50)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    zeros = _vibration([0.0] * 1000)  # 50 ms at the default 20 kHz
    peer.node.create_timer(0.05, lambda: vibration.publish(zeros))

    def warned():
        inputs, fault = (
            latest_status(diagnostics, ': inputs'),
            latest_status(diagnostics, ': fault'),
        )
        return (
            inputs is not None
            and 'flat line' in values_of(inputs).get('sensor_fault', '')
            and fault is not None
            and fault.message.startswith('not assessed')
        )

    try:
        assert peer.run(DISCOVERY_TIMEOUT_S + 5.0, until=warned)
        inputs = latest_status(diagnostics, ': inputs')
        assert inputs.level == b'\x01'  # WARN
        assert latest_status(diagnostics, ': fault').level == b'\x03'  # STALE
    finally:
        assert stop_node(process) == 0
    assert 'vibration sensor fault: flat line' in (tmp_path / 'log').read_text()


def test_the_latched_verdict_is_withdrawn_when_the_accelerometer_dies(peer, namespace, tmp_path):
    """A verdict on `fault`, then the sensor goes flat: `fault` ends on an all-NaN record."""
    import math

    import numpy as np
    from std_msgs.msg import Float64MultiArray

    process = start_node(
        'bearing_monitor', 'acbb_ros.ros.monitor_node', namespace, log_path=tmp_path / 'log'
    )
    vibration = peer.node.create_publisher(Float64MultiArray, 'vibration', 50)
    fault = peer.collect('fault', JointState, qos=50)  # reliable, volatile: matches the latch
    rng = np.random.default_rng(3)
    alive = {'on': True}

    def block():
        samples = rng.normal(0.0, 0.5, 1000) if alive['on'] else np.zeros(1000)
        vibration.publish(_vibration(samples))  # 50 ms at the default 20 kHz

    peer.node.create_timer(0.05, block)

    def finite(m):
        return any(math.isfinite(v) for v in m.position)

    try:
        assert peer.run(DISCOVERY_TIMEOUT_S + 6.0, until=lambda: any(map(finite, fault)))
        alive['on'] = False
        assert peer.run(6.0, until=lambda: fault and not any(map(finite, fault[-1:])))
    finally:
        assert stop_node(process) == 0
    assert all(math.isnan(v) for v in fault[-1].position)
    assert list(fault[-1].name) == list(next(m for m in fault if finite(m)).name)


def test_a_hostile_bearing_file_at_run_time_is_refused_quickly(peer, namespace, tmp_path):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from test_failsafe_cli import BOMB

    bomb = tmp_path / 'bomb.yaml'
    bomb.write_text(BOMB)
    process = start_node(
        'bearing_monitor', 'acbb_ros.ros.monitor_node', namespace, log_path=tmp_path / 'log'
    )
    balls = peer.collect('ball_states', JointState)
    try:
        assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 20)
        client = AsyncParameterClient(peer.node, f'{namespace}/bearing_monitor')
        assert client.wait_for_services(timeout_sec=DISCOVERY_TIMEOUT_S)
        started = time.monotonic()
        future = client.set_parameters([Parameter('bearing', value=str(bomb))])
        peer.executor.spin_until_future_complete(future, timeout_sec=10)
        result = future.result().results[0]
        # The unfixed node spent 7-16 s and 1.5 GB here; a refusal is milliseconds (2 s: a
        # loaded 2-core machine).
        assert time.monotonic() - started < 2.0
        assert not result.successful and 'aliases' in result.reason and len(result.reason) < 600
        before = len(balls)
        assert peer.run(2.0, until=lambda: len(balls) >= before + 50)  # still predicting
    finally:
        assert stop_node(process) == 0
