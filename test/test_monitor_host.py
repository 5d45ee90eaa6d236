"""bearing_monitor_host: two monitors in one process over real DDS (loopback), independent."""

import os
import subprocess
import uuid
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from acbb_ros.errors import ConfigError
from acbb_ros.model.bearing import load_bearing
from acbb_ros.ros.monitor_host import load_host_config
from ros_harness import DISCOVERY_TIMEOUT_S, Peer, console, stop_node

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]


def _start_host(config, log_path):
    args = console('bearing_monitor_host', 'acbb_ros.ros.monitor_host') + ['--monitors', config]
    return subprocess.Popen(
        [*args], env=dict(os.environ), stdout=open(log_path, 'w'), stderr=subprocess.STDOUT
    )


def test_two_monitors_publish_with_their_own_parameters(ros_context, tmp_path):
    root = f'/h{uuid.uuid4().hex[:8]}'
    front, rear = f'{root}/front', f'{root}/rear'
    config = tmp_path / 'host.yaml'
    config.write_text(
        yaml.safe_dump(
            {
                'monitors': [
                    # The bundled parameters file (b218, defect, timer trigger) ...
                    {'namespace': front, 'params_file': str(ROOT / 'config' / 'monitor.yaml')},
                    # ... another bearing, frame, trigger and a recording for the second only.
                    {
                        'namespace': rear,
                        'parameters': {
                            'bearing': 'rpf7039',
                            'defect_enabled': False,
                            'frame_id': 'housing',
                            'cycle_trigger': 'load',
                            'recording': {
                                'enabled': True,
                                'directory': str(tmp_path / 'rear_bag'),
                            },
                        },
                    },
                ]
            }
        )
    )
    host = _start_host(str(config), tmp_path / 'host.log')
    peers = {front: Peer(ros_context, front), rear: Peer(ros_context, rear, 'rear_peer')}
    try:
        got = {ns: p.collect('ball_states', JointState) for ns, p in peers.items()}
        markers = peers[front].collect('markers', MarkerArray)
        frames = {front: 'bearing', rear: 'housing'}
        for ns, peer in peers.items():
            assert peer.run(
                DISCOVERY_TIMEOUT_S, until=lambda g=got[ns]: len(g) >= 3, frame=frames[ns]
            ), f'{ns}: no ball_states (host log: {(tmp_path / "host.log").read_text()[-2000:]})'
        # Each monitor publishes in its namespace, in its own frame, for its own bearing.
        assert {m.header.frame_id for m in got[front]} == {'bearing'}
        assert {m.header.frame_id for m in got[rear]} == {'housing'}
        balls = {ns: {n.split('/')[0] for n in msgs[-1].name} for ns, msgs in got.items()}
        assert len(balls[front]) != len(balls[rear])  # b218 and rpf7039 differ in ball count
        # Markers (10 Hz, reused between messages): 16 balls on the pitch circle and the
        # defect patch; the balls move with the cage from one message to the next.
        peers[front].run(DISCOVERY_TIMEOUT_S, until=lambda: len(markers) >= 3, frame='bearing')
        pitch_radius = load_bearing('b218').pitch_diameter / 2
        positions = []
        for array in markers[-2:]:
            balls = [m for m in array.markers if m.ns == 'balls']
            assert len(balls) == 16 and [m.ns for m in array.markers].count('defect') == 1
            xy = np.array([(m.pose.position.x, m.pose.position.y) for m in balls])
            # Positions are pitch_radius * (cos, sin): exact up to rounding.
            np.testing.assert_allclose(np.hypot(*xy.T), pitch_radius, rtol=1e-12)
            assert all(abs(m.color.r + m.color.b - 1.0) < 1e-6 for m in balls)  # float32 colour
            assert {m.header.frame_id for m in array.markers} == {'bearing'}
            positions.append(xy)
        assert not np.array_equal(*positions)
        # A load in the other monitor's frame is rejected there: parameters are independent.
        # (Load trigger: each prediction carries its load's stamp, so one made from a load
        # sent after the switch would have a later stamp; a backlog of earlier ones may come.)
        switch_ns = peers[rear].node.get_clock().now().nanoseconds
        before = len(got[rear])
        peers[rear].run(1.0, frame='bearing')
        later = [
            m
            for m in got[rear][before:]
            if m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec >= switch_ns
        ]
        assert later == []
    finally:
        for peer in peers.values():
            peer.close()
        assert stop_node(host) == 0, (tmp_path / 'host.log').read_text()[-2000:]
    # Only the rear monitor recorded, and its bag holds its own namespace's topics.
    with AnyReader([tmp_path / 'rear_bag']) as reader:
        topics = set(reader.topics)
    assert f'{rear}/ball_states' in topics
    assert not any(t.startswith(front) for t in topics)


@pytest.mark.parametrize(
    'text, key',
    [
        ('monitors: []', 'monitors'),
        ('monitors: [{params_file: x.yaml}]', 'monitors[0].namespace'),
        ('monitors: [{namespace: relative}]', 'monitors[0].namespace'),
        ('monitors: [{namespace: /a}, {namespace: /a}]', 'monitors[1].namespace'),
        ('monitors: [{namespace: /a, params_file: nosuch.yaml}]', 'monitors[0].params_file'),
        ('monitors: [{namespace: /a, parameter: {}}]', 'monitors[0].parameter'),
        ('monitors: [{namespace: /a, parameters: [1]}]', 'monitors[0].parameters'),
        ('monitor: []', 'monitors'),
    ],
)
def test_bad_host_files_name_the_key(tmp_path, text, key):
    path = tmp_path / 'host.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_host_config(path)
    assert caught.value.key == key


def test_parameters_are_flattened_and_paths_resolved(tmp_path):
    (tmp_path / 'p.yaml').write_text('/**: {ros__parameters: {rate_hz: 50.0}}')
    path = tmp_path / 'host.yaml'
    path.write_text(
        'monitors:\n'
        '  - {namespace: /a/, params_file: p.yaml, parameters: {recording: {enabled: true}}}\n'
    )
    (monitor,) = load_host_config(path)
    assert monitor == {
        'namespace': '/a',
        'params_file': tmp_path / 'p.yaml',
        'parameters': {'recording.enabled': True},
    }


def _batched_and_alone(prefix):
    """Host entries of three monitors to batch and three to leave alone, load-triggered."""
    root = f'{prefix}{uuid.uuid4().hex[:8]}'
    return [
        {
            'namespace': f'{root}/{side}{k}',
            'params_file': None,
            # Freshness is judged on the receipt clock (real time): on a loaded machine the
            # cold first solves of six monitors can take longer than the default 0.5 s, making
            # some loads stale or "jumped" for some monitors only; what is compared here is the
            # cycle, so the inputs must stay fresh for the whole test.
            'parameters': {'cycle_trigger': 'load', 'input_timeout_s': 60.0},
        }
        for side in ('batched', 'alone')
        for k in range(3)
    ]


def test_batched_cycles_equal_the_cycles_of_lone_monitors(ros_context):
    """A host's batched solves (CycleBatcher) give what each monitor solving alone gives.

    Real nodes in this process, fed the same messages through their callbacks
    (DDS left out: what is compared is the cycle, not the transport): three
    monitors share a CycleBatcher, three more with the same parameters solve
    each cycle at once. Each batched step starts from its own monitor's last
    solution, as the lone one does, so the Newton iterates are the same and
    the states agree to the rounding of the batched products (1e-9 relative,
    as in test_solver.py); every load is solved in both (same counts).
    """
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import Float64

    from acbb_ros.ros.monitor_host import CycleBatcher, close_monitors, create_monitors
    from acbb_ros.units import RPM

    nodes = create_monitors(_batched_and_alone('/hb'), context=ros_context)
    try:
        batched, alone = nodes[:3], nodes[3:]
        batcher = CycleBatcher(nodes[0])
        for node in batched:
            node.cycle_batcher = batcher
        for node in nodes:
            node._on_speed(Float64(data=2000 * RPM))
        stamp_ns = nodes[0].get_clock().now().nanoseconds
        for step in range(6):
            stamp_ns += 10_000_000  # 100 Hz
            for k, node in enumerate(batched + alone):
                msg = WrenchStamped()
                msg.header.frame_id = 'bearing'
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
                msg.wrench.force.x = 200.0 + 40.0 * (k % 3) + 5.0 * step  # each its own load
                msg.wrench.force.y = 200.0
                msg.wrench.force.z = 1000.0 + 100.0 * (k % 3)
                node._on_load(msg)
            # The first cycles start cold (solved at once); the later ones wait for the batch.
            assert len(batcher._queue) == (3 if step else 0), step
            batcher.flush()  # what the guard condition does after the pass
            for mine, lone in zip(batched, alone, strict=True):
                a, b = mine._core.previous, lone._core.previous
                assert a is not None and b is not None, step
                assert a.cage_angle == b.cage_angle
                np.testing.assert_allclose(a.displacement, b.displacement, rtol=1e-9, atol=0)
                np.testing.assert_allclose(a.ball_state, b.ball_state, rtol=1e-9, atol=1e-18)
        for mine, lone in zip(batched, alone, strict=True):
            assert mine._core.counters.predictions == lone._core.counters.predictions == 6
    finally:
        close_monitors(nodes)


def test_batches_started_from_a_signature_agree_with_lone_monitors(ros_context):
    """With a signature sweep, a host's batches start from it (the reference start).

    The start differs from a lone monitor's (its previous solution), so the
    Newton iterates do too: the converged states agree to the solver's
    tolerances (LENGTH_TOLERANCE, TILT_TOLERANCE, twice: one for each solve),
    not to rounding; and the batch must really have used the reference (fewer
    iterations in total than the lone monitors took).
    """
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import Float64

    from acbb_ros.model.signature import defect_signature
    from acbb_ros.model.solver import LENGTH_TOLERANCE, TILT_TOLERANCE
    from acbb_ros.ros.monitor_host import CycleBatcher, close_monitors, create_monitors
    from acbb_ros.units import RPM

    nodes = create_monitors(_batched_and_alone('/hr'), context=ros_context)
    tolerance = 2 * np.array([LENGTH_TOLERANCE] * 3 + [TILT_TOLERANCE] * 2)
    try:
        batched, alone = nodes[:3], nodes[3:]
        batcher = CycleBatcher(nodes[0])
        for node in batched:
            node.cycle_batcher = batcher
        stamp_ns = nodes[0].get_clock().now().nanoseconds

        def load(k, step):
            msg = WrenchStamped()
            msg.header.frame_id = 'bearing'
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
            msg.wrench.force.x = 200.0 + 5.0 * k + 2.0 * step  # within the signature tolerance
            msg.wrench.force.y = 200.0
            msg.wrench.force.z = 1000.0
            return msg

        for node in nodes:
            node._on_speed(Float64(data=2000 * RPM))
            node._on_load(load(0, 0))  # a first cycle, then the signature at this load
        batcher.flush()
        for node in batched:
            # Computed here rather than by the node's worker (which the test does not spin).
            core = node._core
            signature = defect_signature(core.model, core.load[0], core.speed[0])
            assert core.accept_signature(core.model, signature) is not None
            assert core.solve_reference is not None
        iterations = {'batched': 0, 'alone': 0}
        for step in range(1, 6):
            stamp_ns += 10_000_000
            for k, node in enumerate(batched + alone):
                node._on_load(load(k % 3, step))
            batcher.flush()
            for mine, lone in zip(batched, alone, strict=True):
                a, b = mine._core.previous, lone._core.previous
                assert a.converged and b.converged, step
                assert a.cage_angle == b.cage_angle
                assert (np.abs(a.displacement - b.displacement) <= tolerance).all(), step
                iterations['batched'] += a.iterations
                iterations['alone'] += b.iterations
        assert iterations['batched'] < iterations['alone'], iterations
    finally:
        close_monitors(nodes)


def test_one_wake_up_takes_every_monitors_waiting_load(ros_context):
    """The batch's guard callback takes the loads waiting on every member: one batch of all.

    Three monitors of one batcher in this process, their loads sent over DDS
    by a peer node and left waiting (nothing spins): one call of the guard's
    callback begins the three cycles and solves them together (the timing
    says batch size 3, every cycle's load received before it was taken), as
    one executor wake-up of the host does.
    """
    import time

    from rclpy.executors import SingleThreadedExecutor

    from acbb_ros.ros.monitor_host import CycleBatcher, close_monitors, create_monitors

    root = f'/hw{uuid.uuid4().hex[:8]}'
    entries = [
        {
            'namespace': f'{root}/m{k}',
            'params_file': None,
            'parameters': {'cycle_trigger': 'load', 'input_timeout_s': 60.0},  # as above
        }
        for k in range(3)
    ]
    nodes = create_monitors(entries, context=ros_context)
    peers = [Peer(ros_context, e['namespace'], f'wake_peer{k}') for k, e in enumerate(entries)]
    executor = SingleThreadedExecutor(context=ros_context)
    try:
        batcher = CycleBatcher(nodes[0], nodes, timing=True)
        for node in nodes:
            node.cycle_batcher = batcher
            executor.add_node(node)
        # Warm up: the first cycles are cold (solved at once); spin until each monitor has one.
        deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
        while any(n._core.previous is None for n in nodes) and time.monotonic() < deadline:
            for peer in peers:
                peer.publish_inputs()
            executor.spin_once(timeout_sec=0.01)
        assert all(n._core.previous is not None for n in nodes)
        end = time.monotonic() + 0.5  # finish what is in flight (nothing more is sent)
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        batcher.flush()
        del batcher.timing[:]
        for peer in peers:
            peer.publish_inputs()
        # Wait (without taking) until every monitor's load subscription holds a message.
        time.sleep(0.5)  # in-process DDS delivers in well under a millisecond; 0.5 s is slack
        batcher._after_pass()
        assert len(batcher.timing) == 3, batcher.timing
        fields = {
            name: [row[k] for row in batcher.timing]
            for k, name in enumerate(CycleBatcher.TIMING_FIELDS)
        }
        assert fields['batch_size'] == [3, 3, 3]
        assert sorted(fields['monitor']) == [0, 1, 2]
        assert all(
            0 < r <= t for r, t in zip(fields['received_ns'], fields['taken_ns'], strict=True)
        )
    finally:
        executor.shutdown()
        for peer in peers:
            peer.close()
        close_monitors(nodes)
