"""bearing_monitor as a real process over real DDS (loopback), checked against the pure model."""

import math
import time
import signal
import uuid

import numpy as np
import pytest

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from acbb_ros.cli.main import load_model
from acbb_ros.model.solver import Load
from ros_harness import (
    RPM,
    DISCOVERY_TIMEOUT_S,
    Peer,
    latest_status,
    start_node,
    stop_node,
    values_of,
)

# Needs a ROS installation to import at all (rclpy, message packages).
pytestmark = pytest.mark.ros

PAPER_FORCE = (200.0, 200.0, 1000.0)


@pytest.fixture
def namespace():
    return f'/t{uuid.uuid4().hex[:8]}/front'


@pytest.fixture
def monitor(namespace, tmp_path):
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        log_path=tmp_path / 'monitor.log',
    )
    yield process
    stop_node(process)


@pytest.fixture
def peer(ros_context, namespace):
    p = Peer(ros_context, namespace)
    yield p
    p.close()


def _named(msg):
    return dict(zip(msg.name, msg.position, strict=True))


def test_predictions_match_the_pure_model(monitor, peer, namespace):
    balls = peer.collect('ball_states', JointState)
    stiffness = peer.collect('stiffness', JointState)
    displacement = peer.collect('displacement', JointState)
    assert peer.run(
        DISCOVERY_TIMEOUT_S + 10,
        until=lambda: len(balls) >= 40 and len(stiffness) >= 40 and len(displacement) >= 40,
    )
    model = load_model('b218', 'config/defects/fig14.yaml')

    def key(m):
        return (m.header.stamp.sec, m.header.stamp.nanosec)

    # Predictions carry the stamp of the load they solved; in timer mode two cycles can
    # solve the same load (at different cage angles), so only unique stamps pair up.
    unique = set()
    for messages in (balls, stiffness, displacement):
        keys = [key(m) for m in messages]
        unique |= {k for k in keys if keys.count(k) > 1}
    by_stamp = {key(m): m for m in stiffness}
    disp_by_stamp = {key(m): m for m in displacement}
    checked = 0
    for msg in balls[-30:]:
        if key(msg) in unique or key(msg) not in by_stamp or key(msg) not in disp_by_stamp:
            continue
        key_ = key(msg)
        values = _named(msg)
        assert msg.header.frame_id == 'bearing'
        solution = model.solve(Load(*PAPER_FORCE), 2000 * RPM, values['ball_01/azimuth'])
        assert solution.converged
        # Same model, same inputs, solved from a different start: equal to solver tolerance.
        for j in range(16):
            assert values[f'ball_{j + 1:02d}/force_outer'] == pytest.approx(
                solution.force_outer[j], rel=1e-6
            )
            assert values[f'ball_{j + 1:02d}/contact_angle_inner'] == pytest.approx(
                solution.contact_angle_inner[j], rel=1e-7
            )
            assert values[f'ball_{j + 1:02d}/defect_drop'] == pytest.approx(
                solution.defect_drop[j], abs=1e-12
            )
        k = _named(by_stamp[key_])
        assert k['k_z_z'] == pytest.approx(solution.stiffness[2, 2], rel=1e-6)
        assert k['k_theta_x_theta_y'] == pytest.approx(solution.stiffness[3, 4], rel=1e-5, abs=1.0)
        d = _named(disp_by_stamp[key_])
        assert d['x'] == pytest.approx(solution.displacement[0], rel=1e-6)
        checked += 1
    assert checked >= 5

    # Names and types through the graph API.
    types = dict(peer.node.get_topic_names_and_types())
    expected = {
        'ball_states': 'sensor_msgs/msg/JointState',
        'stiffness': 'sensor_msgs/msg/JointState',
        'displacement': 'sensor_msgs/msg/JointState',
        'signature': 'sensor_msgs/msg/JointState',
        'markers': 'visualization_msgs/msg/MarkerArray',
        'speed': 'std_msgs/msg/Float64',
        'load': 'geometry_msgs/msg/WrenchStamped',
        'vibration': 'std_msgs/msg/Float64MultiArray',
    }
    for topic, msgtype in expected.items():
        assert types.get(f'{namespace}/{topic}') == [msgtype], topic
    assert types.get('/diagnostics') == ['diagnostic_msgs/msg/DiagnosticArray']
    publishers = peer.node.get_publishers_info_by_topic(f'{namespace}/ball_states')
    assert [p.node_name for p in publishers] == ['bearing_monitor']
    assert publishers[0].node_namespace == namespace


def test_signature_is_published_with_frequencies(monitor, peer):
    signature = peer.collect('signature', JointState)
    assert peer.run(DISCOVERY_TIMEOUT_S + 10, until=lambda: len(signature) >= 1)
    values = _named(signature[-1])
    model = load_model('b218', 'config/defects/fig14.yaml')
    expected = model.solve(Load(*PAPER_FORCE), 2000 * RPM, math.radians(270)).frequencies
    # BPFO from the loaded angle at the pitch-centre state vs at one cage angle: within 0.5 %.
    assert values['bpfo_hz'] == pytest.approx(expected.bpfo, rel=5e-3)
    assert values['stiffness_z_h1'] > 0


def _wait_status(peer, diagnostics, suffix, predicate, seconds=DISCOVERY_TIMEOUT_S, **inputs):
    return peer.run(
        seconds,
        until=lambda: (s := latest_status(diagnostics, suffix)) is not None and predicate(s),
        **inputs,
    )


@pytest.mark.parametrize(
    'bad, counter',
    [
        (dict(rpm=float('nan')), 'rejected_speed'),
        (dict(rpm=1e6), 'rejected_speed'),
        (dict(force=(200.0, 200.0, float('inf'))), 'rejected_load'),
        (dict(force=(200.0, 200.0, 1e9)), 'rejected_load'),
        (dict(frame='map'), 'rejected_load'),
        (dict(force=(200.0, 200.0, 0.0)), 'rejected_load'),  # no thrust: an ACBB cannot carry it
    ],
)
def test_bad_input_is_rejected_and_the_node_recovers(monitor, peer, bad, counter):
    balls = peer.collect('ball_states', JointState)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 5)
    assert _wait_status(
        peer, diagnostics, ': inputs', lambda s: int(values_of(s)[counter]) > 0, every=0.02, **bad
    )
    status = latest_status(diagnostics, ': inputs')
    assert status.level == DiagnosticStatus.WARN
    # Nothing new is published while the newest input is bad.
    del balls[:]
    peer.run(0.5, **bad)
    assert len(balls) <= 2  # at most what was already in flight
    # Good input again: predictions resume, diagnostics back to OK.
    assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 10)
    assert _wait_status(peer, diagnostics, ': inputs', lambda s: s.level == DiagnosticStatus.OK)


def test_vibration_blocks_are_validated_and_counted(monitor, peer):
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    pub = peer.node.create_publisher(Float64MultiArray, 'vibration', 10)
    good = Float64MultiArray(data=list(np.sin(np.arange(1000) * 0.1)))
    bad = Float64MultiArray(data=[0.0, float('nan'), 1.0])

    def send():
        pub.publish(good)
        pub.publish(bad)

    peer.node.create_timer(0.05, send)
    assert _wait_status(
        peer,
        diagnostics,
        ': inputs',
        lambda s: (
            int(values_of(s)['vibration_blocks']) > 0
            and int(values_of(s)['rejected_vibration']) > 0
        ),
    )


def test_stale_inputs_then_recovery(monitor, peer):
    balls = peer.collect('ball_states', JointState)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    assert _wait_status(
        peer, diagnostics, ': inputs', lambda s: s.level == DiagnosticStatus.STALE, publish=False
    )  # nothing published yet: STALE, no predictions
    assert balls == []
    assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 5)
    assert _wait_status(peer, diagnostics, ': inputs', lambda s: s.level == DiagnosticStatus.OK)
    del diagnostics[:]
    assert _wait_status(
        peer, diagnostics, ': inputs', lambda s: s.level == DiagnosticStatus.STALE, publish=False
    )
    count = len(balls)
    peer.run(0.5, publish=False)
    assert len(balls) == count  # stale: no predictions
    assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= count + 5)


def test_solver_failure_is_reported_and_recovered(monitor, peer):
    balls = peer.collect('ball_states', JointState)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 5)
    # A moment far beyond what 500 N of thrust can hold on a 63 mm lever: no equilibrium.
    impossible = dict(force=(0.0, 0.0, 500.0), moment=(0.0, 2000.0))
    assert _wait_status(
        peer, diagnostics, ': solver', lambda s: s.level == DiagnosticStatus.ERROR, **impossible
    )
    del balls[:]
    peer.run(0.5, **impossible)
    assert len(balls) <= 2
    assert _wait_status(peer, diagnostics, ': solver', lambda s: s.level == DiagnosticStatus.OK)
    assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 5)


def test_parameter_changes_are_validated(monitor, peer, namespace):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(peer.node, f'{namespace}/bearing_monitor')
    assert client.wait_for_services(timeout_sec=DISCOVERY_TIMEOUT_S)

    def set_one(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        peer.executor.spin_until_future_complete(future, timeout_sec=10)
        return future.result().results[0]

    rejected = set_one('defect.depth_mm', -0.1)
    assert not rejected.successful and 'depth_mm' in rejected.reason
    rejected = set_one('model.hertz', 'magic')
    assert not rejected.successful and 'hertz' in rejected.reason
    assert not set_one('rate_hz', 1e6).successful  # outside the declared range
    assert set_one('defect.depth_mm', 0.02).successful
    balls = peer.collect('ball_states', JointState)

    def drops():
        return [
            v
            for m in balls
            for n, v in zip(m.name, m.position, strict=True)
            if n.endswith('defect_drop')
        ]

    # The new depth H = 0.02 mm caps the drop: wait until a ball sits on the platform (h = H).
    assert peer.run(
        DISCOVERY_TIMEOUT_S, until=lambda: max(drops(), default=0) >= 0.02e-3 * (1 - 1e-9)
    )
    assert max(drops()) == pytest.approx(0.02e-3, rel=1e-9)


def test_invalid_start_up_configuration_exits_naming_the_key(namespace, tmp_path):
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('defect.axial_width_mm', -3.0)],
        log_path=tmp_path / 'log',
    )
    assert process.wait(timeout=30) != 0
    assert 'ERROR: defect.axial_width_mm' in (tmp_path / 'log').read_text()
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('bearing', 'no_such_bearing')],
        log_path=tmp_path / 'log2',
    )
    assert process.wait(timeout=30) != 0
    assert 'ERROR: bearing' in (tmp_path / 'log2').read_text()
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('rate_hz', 50)],
        log_path=tmp_path / 'log3',
    )  # an integer for a double parameter
    assert process.wait(timeout=30) != 0
    assert (
        'ERROR' in (tmp_path / 'log3').read_text() and 'rate_hz' in (tmp_path / 'log3').read_text()
    )
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('diagnosis.windw_s', 2.0)],
        log_path=tmp_path / 'log4',
    )  # a typo is not silently ignored
    assert process.wait(timeout=30) != 0
    assert 'diagnosis.windw_s' in (tmp_path / 'log4').read_text()


def test_sigint_closes_a_readable_bag(peer, namespace, tmp_path):
    bag = tmp_path / 'bag'
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('recording.enabled', 'true'), ('recording.directory', str(bag))],
        log_path=tmp_path / 'log',
    )
    balls = peer.collect('ball_states', JointState)
    try:
        assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 100)
    finally:
        assert stop_node(process, signal.SIGINT) == 0
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts[f'{namespace}/ball_states'] >= 50
        assert counts[f'{namespace}/load'] >= 50
        connection = next(c for c in reader.connections if c.topic == f'{namespace}/ball_states')
        _, _, raw = next(reader.messages(connections=[connection]))
        msg = reader.deserialize(raw, connection.msgtype)
        assert 'ball_03/force_outer' in msg.name
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    files = sorted(bag.glob('*.mcap'))
    assert files
    with open(files[0], 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        topics = {channel.topic for channel in reader.get_summary().channels.values()}
        assert f'{namespace}/stiffness' in topics
        decoded = next(reader.iter_decoded_messages(topics=[f'{namespace}/stiffness']))
        assert 'k_z_z' in decoded.decoded_message.name


def test_sigkill_then_salvage_loses_at_most_about_a_second(peer, namespace, tmp_path):
    from acbb_ros.bag.salvage import salvage

    bag = tmp_path / 'bag'
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('recording.enabled', 'true'), ('recording.directory', str(bag))],
        log_path=tmp_path / 'log',
    )
    balls = peer.collect('ball_states', JointState)
    try:
        assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 300)
        last_seen = balls[-1].header.stamp
    finally:
        stop_node(process, signal.SIGKILL)
    killed_at = time.time()
    report = salvage(bag, tmp_path / 'salvaged')
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / 'salvaged']) as reader:
        connection = next(c for c in reader.connections if c.topic == f'{namespace}/ball_states')
        stamps = [
            reader.deserialize(raw, connection.msgtype).header.stamp
            for _, _, raw in reader.messages(connections=[connection])
        ]
    assert len(stamps) >= 100
    newest = max(s.sec + s.nanosec * 1e-9 for s in stamps)
    loss = (last_seen.sec + last_seen.nanosec * 1e-9) - newest
    # The recorder flushes its chunk every 0.5 s, so at most ~0.5-1 s is lost
    # (brief: "about one second").
    assert loss <= 1.2, f'lost {loss:.2f} s of ball_states'
    assert report.message_count >= len(stamps)
    assert killed_at - newest < 5.0


def test_bundled_parameter_file_starts_the_node(peer, namespace, tmp_path):
    from acbb_ros.paths import config_dir
    from ros_harness import console
    import os
    import subprocess

    args = console('bearing_monitor', 'acbb_ros.ros.monitor_node') + [
        '--ros-args',
        '-r',
        f'__ns:={namespace}',
        '--params-file',
        str(config_dir() / 'monitor.yaml'),
    ]
    process = subprocess.Popen(
        args, env=dict(os.environ), stdout=open(tmp_path / 'log', 'w'), stderr=subprocess.STDOUT
    )
    balls = peer.collect('ball_states', JointState)
    try:
        assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 5), (
            tmp_path / 'log'
        ).read_text()
    finally:
        assert stop_node(process) == 0


def test_live_diagnosis_with_the_simulated_rig(peer, namespace, tmp_path):
    """Rig and monitor as real processes: the monitor finds the rig's defect at the
    predicted BPFO.
    """
    monitor = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        log_path=tmp_path / 'monitor.log',
    )
    rig = start_node(
        'bearing_rig',
        'acbb_ros.ros.rig_node',
        namespace,
        [('load_variation', 0.0)],
        log_path=tmp_path / 'rig.log',
    )
    fault = peer.collect('fault', JointState)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    try:
        # A full 1 s window is needed before the first diagnosis.
        assert peer.run(DISCOVERY_TIMEOUT_S + 10, publish=False, until=lambda: len(fault) >= 2), (
            tmp_path / 'monitor.log'
        ).read_text()[-2000:]
        assert _wait_status(
            peer,
            diagnostics,
            ': fault',
            lambda s: s.level == DiagnosticStatus.ERROR,
            publish=False,
        )
    finally:
        stop_node(rig)
        stop_node(monitor)
    values = _named(fault[-1])
    assert values['level'] == 2.0  # 'fault'
    # The rig places its impacts at the model's BPFO; the match is within the 2 % slip band.
    assert values['matched_frequency_hz'] == pytest.approx(
        values['predicted_frequency_hz'], rel=0.02
    )
    assert values['harmonics_found'] >= 2
    status = latest_status(diagnostics, ': fault')
    keys = values_of(status)
    assert 'fault' in status.name
    assert float(keys['indicator']) > 3.0
    assert float(keys['matched_frequency_hz']) == pytest.approx(
        float(keys['predicted_frequency_hz']), rel=0.02
    )


def test_use_sim_time_stamps_follow_the_clock_topic(peer, namespace, tmp_path):
    from rosgraph_msgs.msg import Clock

    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('use_sim_time', 'true')],
        log_path=tmp_path / 'log',
    )
    clock = peer.node.create_publisher(Clock, '/clock', 10)
    sim = {'t': 1000.0}

    def tick():  # simulated time runs at real rate from t = 1000 s
        sim['t'] += 0.01
        now = Time(sec=int(sim['t']), nanosec=int((sim['t'] % 1) * 1e9))
        clock.publish(Clock(clock=now))
        # The inputs are stamped on the same simulated clock, as a bag played with --clock.
        load = WrenchStamped()
        load.header.frame_id, load.header.stamp = 'bearing', now
        load.wrench.force.x, load.wrench.force.y, load.wrench.force.z = PAPER_FORCE
        peer.load_pub.publish(load)
        peer.speed_pub.publish(Float64(data=2000.0 * RPM))

    peer.node.create_timer(0.01, tick)
    balls = peer.collect('ball_states', JointState)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    try:
        assert peer.run(
            DISCOVERY_TIMEOUT_S,
            until=lambda: len(balls) >= 20 and len(diagnostics) >= 2,
            publish=False,
        ), (tmp_path / 'log').read_text()
    finally:
        stop_node(process)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in balls[-10:]]
    stamps += [a.header.stamp.sec + a.header.stamp.nanosec * 1e-9 for a in diagnostics[-2:]]
    # Stamps are simulated time (~1000 s + the run time), not the wall clock (~1.8e9 s).
    assert all(1000.0 < t < 1000.0 + DISCOVERY_TIMEOUT_S + 5 for t in stamps)


def test_timer_mode_outputs_carry_the_stamps_of_their_inputs(peer, namespace, tmp_path):
    """Predictions: the stamp of the load solved; fault: the end of its vibration window."""
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('diagnosis.window_s', 0.5), ('diagnosis.period_s', 0.25)],
        log_path=tmp_path / 'log',
    )
    # Loads stamped on a clock of their own (5000 s + k * 10 ms): no node clock is near it.
    sent = []
    load_pub = peer.load_pub

    def publish_load():
        k = len(sent)
        msg = WrenchStamped()
        msg.header.frame_id = 'bearing'
        msg.header.stamp = Time(sec=5000 + k // 100, nanosec=(k % 100) * 10_000_000)
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = PAPER_FORCE
        load_pub.publish(msg)
        sent.append((msg.header.stamp.sec, msg.header.stamp.nanosec))
        peer.speed_pub.publish(Float64(data=2000.0 * RPM))

    # Vibration once a second, 10000 samples at 20 kHz (a full window each), diagnosed
    # every 0.25 s: the verdicts on one block carry one stamp, when that block arrived
    # (the end of their window), never when their job ended.
    vib_pub = peer.node.create_publisher(Float64MultiArray, 'vibration', 10)
    block = Float64MultiArray(data=list(np.sin(np.arange(10000) * 0.3)))
    block_times = []

    def publish_block():
        block_times.append(peer.node.get_clock().now().nanoseconds)
        vib_pub.publish(block)

    peer.node.create_timer(0.01, publish_load)
    peer.node.create_timer(1.0, publish_block)
    balls = peer.collect('ball_states', JointState)
    signature = peer.collect('signature', JointState)
    fault = peer.collect('fault', JointState)
    try:
        assert peer.run(
            DISCOVERY_TIMEOUT_S + 10,
            until=lambda: len(balls) >= 50 and signature and len(fault) >= 6,
            publish=False,
        ), (tmp_path / 'log').read_text()[-2000:]
    finally:
        stop_node(process)
    sent_set = set(sent)
    for msg in balls[-40:] + signature:
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) in sent_set
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in fault]
    # About four verdicts per block share its stamp (job end times would all differ).
    assert len(set(stamps)) <= len(stamps) - 2, stamps
    for stamp in stamps:
        # The block's DDS source timestamp: same machine, same clock, taken just after
        # block_times; 50 ms of slack for a preempted test process on a loaded machine.
        after = [stamp - t for t in block_times if t <= stamp]
        assert after and min(after) < 50_000_000, (stamp, block_times[-5:])


def test_diagnostics_hardware_id_period_and_input_rates(peer, namespace, tmp_path):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        # A wide tolerance: the test's Python publisher slows down on a loaded machine, and
        # the check under test is that a missing input (vibration, 0 of 20 Hz) is named.
        [
            ('hardware_id', 'spindle 3 front'),
            ('diagnostics.period_s', 0.5),
            ('diagnostics.rate_tolerance', 0.9),
        ],
        log_path=tmp_path / 'log',
    )
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    try:
        # Speed and load at 100 Hz (the expected rate), no vibration (expected 20 Hz).
        assert _wait_status(
            peer,
            diagnostics,
            ': input rates',
            lambda s: (
                s.level == DiagnosticStatus.WARN
                and s.message == 'input rate off: vibration 0 Hz (expected 20 Hz)'
            ),
        ), latest_status(diagnostics, ': input rates')
        status = latest_status(diagnostics, ': input rates')
        values = values_of(status)
        # Published every 10 ms by the test: measured within the 90 % tolerance.
        assert 10.0 <= float(values['speed_measured_hz']) <= 190.0
        assert 'speed' not in status.message and 'load' not in status.message
        assert {s.hardware_id for a in diagnostics for s in a.status} == {'spindle 3 front'}
        # Vibration not expected any more: the rates are as expected.
        client = AsyncParameterClient(peer.node, f'{namespace}/bearing_monitor')
        assert client.wait_for_services(timeout_sec=DISCOVERY_TIMEOUT_S)
        future = client.set_parameters(
            [Parameter('diagnostics.expected_rate.vibration_hz', value=0.0)]
        )
        peer.executor.spin_until_future_complete(future, timeout_sec=DISCOVERY_TIMEOUT_S)
        assert future.result().results[0].successful
        assert _wait_status(
            peer, diagnostics, ': input rates', lambda s: s.level == DiagnosticStatus.OK
        )
        # Descriptors: read-only ones say so, choices are listed.
        future = client.describe_parameters(['hardware_id', 'cycle_trigger', 'rate_hz'])
        peer.executor.spin_until_future_complete(future, timeout_sec=DISCOVERY_TIMEOUT_S)
        hardware, trigger, rate = future.result().descriptors
        assert hardware.read_only and trigger.read_only and not rate.read_only
        assert 'one of: timer, load' in trigger.additional_constraints
        peer.run(1.6)  # a few more periods for the timing check below
    finally:
        stop_node(process)
    # Published every 0.5 s: the median gap between the arrays' stamps (the node's clock
    # when it published; a timer on a loaded machine is late by ms, not by 0.1 s).
    stamps = [a.header.stamp.sec + a.header.stamp.nanosec * 1e-9 for a in diagnostics]
    gaps = sorted(b - a for a, b in zip(stamps, stamps[1:], strict=False))
    assert len(gaps) >= 3
    assert gaps[len(gaps) // 2] == pytest.approx(0.5, abs=0.1)
