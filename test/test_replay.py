"""
Tests of acbb_ros.replay: the monitor over recorded bags, checked against the live node.

Bags are written here with :func:`acbb_ros.replay.synthesize_rig_bag` (the
rig's signal code, no ROS) or come from ``bags/``; every output bag is read
back with rosbags' ``AnyReader`` and decoded values are compared, never raw
bytes (serializers differ in padding), except where the test is about bytes.
"""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from acbb_ros.errors import ConfigError
from acbb_ros.bag.writer import BagRecorder, TopicSpec
from acbb_ros.bag.cdr import JointStateEncoder, serialize_joint_state, typestore
from acbb_ros.cli.replay import replay_main
from acbb_ros.errors import ReplayError
from acbb_ros.monitor.contract import DIAGNOSTICS_PERIOD_NS, INPUT_TYPES, OUTPUT_TYPES
from acbb_ros.monitor.settings import NODE_SETTINGS
from acbb_ros.replay.engine import replay_bag
from acbb_ros.replay.settings import replay_settings
from acbb_ros.replay.topics import find_inputs
from acbb_ros.sim.sample_bags import synthesize_rig_bag

REPO = Path(__file__).resolve().parent.parent
SAMPLE_BAGS = REPO / 'bags'
HAS_DIAGNOSIS = importlib.util.find_spec('acbb_ros.diagnosis.fault') is not None
SECOND = 1_000_000_000


# --- helpers ---------------------------------------------------------------------------------


def read_named(bag, topic):
    """{stamp [ns]: (names, values)} of a JointState topic."""
    out = {}
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * SECOND + msg.header.stamp.nanosec
            out[stamp] = (list(msg.name), np.asarray(msg.position, dtype=float))
    return out


def topic_types(bag):
    with AnyReader([Path(bag)]) as reader:
        return {topic: info.msgtype for topic, info in reader.topics.items()}, {
            topic: info.msgcount for topic, info in reader.topics.items()
        }


def summary(out_dir):
    return json.loads((Path(out_dir) / 'summary.json').read_text())


def assert_same_predictions(expected, actual, names_checked=None):
    """Per stamp, the same names and values to solver tolerance.

    The two runs solve the same equations at the same cage angle, but may
    start Newton from different warm starts, so they agree to the solver's
    convergence tolerance, not bit for bit: 1e-6 relative per value, with an
    absolute floor of 1e-6 of the largest magnitude of that quantity in the
    message (off-diagonal stiffness terms and the defect drop pass through
    zero, where a relative bound means nothing).
    """
    for stamp, (names, values) in expected.items():
        other_names, other = actual[stamp]
        assert other_names == names
        quantity = np.array([n.rsplit('/', 1)[-1] for n in names])
        floor = np.zeros(len(values))
        for q in set(quantity):
            mask = quantity == q
            floor[mask] = 1e-6 * np.abs(values[mask]).max()
        assert np.all(np.abs(other - values) <= 1e-6 * np.abs(values) + floor), stamp


@pytest.fixture(scope='module')
def short_bag(tmp_path_factory):
    """2 s of rig inputs (defect, 2000 rpm) at the root namespace, MCAP."""
    path = tmp_path_factory.mktemp('inputs') / 'short'
    synthesize_rig_bag(path, {'seed': 11}, duration_s=2.0)
    return path


# --- pure parts ---------------------------------------------------------------------------------


@pytest.mark.ros
def test_output_topics_are_the_live_nodes():
    node = pytest.importorskip('acbb_ros.ros.monitor_node')
    outputs = {
        k: v for k, v in node.RECORDED_TYPES.items() if k not in INPUT_TYPES and k != 'markers'
    }
    assert OUTPUT_TYPES == outputs
    assert {role: types[0] for role, types in INPUT_TYPES.items()} == {
        k: node.RECORDED_TYPES[k] for k in INPUT_TYPES
    }
    # The replay writes diagnostics every DIAGNOSTICS_PERIOD_NS, the node's default period.
    assert NODE_SETTINGS['diagnostics.period_s'].default * 1e9 == DIAGNOSTICS_PERIOD_NS


def test_joint_state_encoder_gives_the_serializers_bytes():
    rng = np.random.default_rng(3)
    for frame, count in (('bearing', 96), ('b', 25), ('frame_of_odd_length', 5), ('', 1)):
        names = [f'name_{k}' * (1 + k % 3) for k in range(count)]
        encoder = JointStateEncoder(frame, names)
        assert encoder.fast
        for stamp in (0, 1_767_225_600_123_456_789, 5 * SECOND + 1):
            values = rng.normal(size=count) * 10.0 ** rng.integers(-9, 6, size=count)
            data = encoder.encode(stamp, values)
            assert data == serialize_joint_state(stamp, frame, names, values)
            msg = typestore().deserialize_cdr(data, 'sensor_msgs/msg/JointState')
            assert list(msg.name) == names and msg.header.frame_id == frame
            assert msg.header.stamp.sec * SECOND + msg.header.stamp.nanosec == stamp
            np.testing.assert_array_equal(msg.position, values)


def test_find_inputs_detects_the_namespace():
    std = {
        'speed': 'std_msgs/msg/Float64',
        'load': 'geometry_msgs/msg/WrenchStamped',
        'vibration': 'std_msgs/msg/Float64MultiArray',
    }
    root = {f'/{k}': v for k, v in std.items()}
    found = find_inputs(root)
    assert found.namespace == '' and found.topics == {
        'speed': '/speed',
        'load': '/load',
        'vibration': '/vibration',
    }
    one = {f'/rig/front/{k}': v for k, v in std.items()} | {
        '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'
    }
    assert find_inputs(one).namespace == '/rig/front'
    # Vibration is optional; then only speed and load are replayed.
    assert (
        'vibration' not in find_inputs({'/a/speed': std['speed'], '/a/load': std['load']}).topics
    )
    several = one | {f'/rig/rear/{k}': v for k, v in std.items()}
    with pytest.raises(ReplayError, match='several namespaces: /rig/front, /rig/rear'):
        find_inputs(several)
    assert find_inputs(several, namespace='/rig/rear/').topics['load'] == '/rig/rear/load'
    picked = find_inputs(several, {'speed': '/rig/rear/speed', 'load': '/rig/rear/load'})
    assert picked.namespace == '/rig/rear' and picked.topics['vibration'] == '/rig/rear/vibration'
    renamed = find_inputs(
        {'/s/rpm': std['speed'], '/s/wrench': std['load']}, {'speed': 'rpm', 'load': 'wrench'}
    )
    assert renamed.topics == {'speed': '/s/rpm', 'load': '/s/wrench'}
    with pytest.raises(ReplayError, match="no namespace holds both 'speed' and 'load'"):
        find_inputs({'/speed': std['speed']})
    with pytest.raises(ReplayError, match='vibration topic /rig/front/accel is not in the bag'):
        find_inputs(one, {'vibration': 'accel'})


def test_settings_from_the_command_line():
    values = replay_settings(
        options=[
            'cycle_trigger=timer',
            'rate_hz=50',
            'diagnosis.enabled=false',
            'hertz=brewe_hamrock_1977',
        ],
        vibration_rate=10000.0,
    )
    assert values['cycle_trigger'] == 'timer' and values['rate_hz'] == 50.0
    assert values['diagnosis.enabled'] is False and values['model.hertz'] == 'brewe_hamrock_1977'
    assert values['vibration_sample_rate_hz'] == 10000.0
    assert replay_settings()['cycle_trigger'] == 'load'
    # The node's parameters file is the other front door to the same names.
    assert (
        replay_settings(params_file=REPO / 'config' / 'monitor.yaml')['cycle_trigger'] == 'timer'
    )
    assert replay_settings(defect='fig14')['defect.angular_length_deg'] == 4.0
    with pytest.raises(
        ConfigError, match="unknown setting 'rate_hertz' \\(did you mean 'rate_hz'\\?\\)"
    ):
        replay_settings(options=['rate_hertz=5'])
    with pytest.raises(ConfigError, match='rate_hz'):
        replay_settings(options=['rate_hz=0.0'])
    with pytest.raises(ConfigError, match='diagnosis.enabled: expected true or false'):
        replay_settings(options=['diagnosis.enabled=maybe'])


def test_sample_bag_generator_is_deterministic(tmp_path):
    script = REPO / 'tools' / 'make-sample-bags'
    for run in ('a', 'b'):
        subprocess.run(
            [sys.executable, str(script), '--out', str(tmp_path / run), '--duration', '1'],
            check=True,
            stdout=subprocess.DEVNULL,
        )
    files = sorted(
        p.relative_to(tmp_path / 'a') for p in (tmp_path / 'a').rglob('*') if p.is_file()
    )
    assert len(files) == 7  # README.md, 3 x (metadata.yaml, .mcap)
    for relative in files:
        assert (tmp_path / 'a' / relative).read_bytes() == (
            tmp_path / 'b' / relative
        ).read_bytes(), relative


# --- replay of bags ------------------------------------------------------------------------------


def test_sample_bags(tmp_path, capsys):
    """The committed sample bags, in parallel: the defect is found where there is one."""
    assert replay_main([str(SAMPLE_BAGS), '--out', str(tmp_path), '--jobs', '2']) == 0
    table = capsys.readouterr().out
    for name in ('healthy', 'outer_defect_steady', 'outer_defect_ramp'):
        assert name in table
        s = summary(tmp_path / name)
        assert s['predictions'] == s['messages']['load'] == 1000 and s['failures'] == 0
        assert sum(s['rejected'].values()) == 0
        types, counts = topic_types(tmp_path / name / 'bag')
        assert types == {
            '/speed': 'std_msgs/msg/Float64',
            '/load': 'geometry_msgs/msg/WrenchStamped',
            '/vibration': 'std_msgs/msg/Float64MultiArray',
        } | {(t if t.startswith('/') else f'/{t}'): m for t, m in OUTPUT_TYPES.items()}
        assert counts['/ball_states'] == counts['/stiffness'] == counts['/displacement'] == 1000
        assert counts['/signature'] >= 1 and counts['/diagnostics'] >= 9
        # The other reader of the project's bags decodes every output topic too.
        (mcap,) = (tmp_path / name / 'bag').glob('*.mcap')
        with open(mcap, 'rb') as stream:
            decoded = {
                channel.topic: message
                for _, channel, _, message in make_reader(
                    stream, decoder_factories=[DecoderFactory()]
                ).iter_decoded_messages()
            }
        assert set(decoded) == set(types)
        assert (
            len(decoded['/ball_states'].name) == 96
            and decoded['/ball_states'].header.frame_id == 'bearing'
        )
        for figure in ('summary.md', 'inputs.png', 'sweep.png'):
            assert (tmp_path / name / figure).stat().st_size > 0
        if not HAS_DIAGNOSIS:
            continue
        verdict = s['verdict']
        assert counts['/fault'] == len(s['diagnoses']) >= 8
        # Every window carries the fault type and one indicator per hypothesis.
        assert all(
            {'fault_type', 'indicator_outer_race', 'indicator_inner_race', 'indicator_shaft'}
            <= set(row)
            for row in s['diagnoses']
        )
        if name == 'healthy':
            assert verdict['level'] == 'ok' and verdict['fault_type'] == 'none'
            assert all(row['level'] != 'fault' for row in s['diagnoses'])
        else:
            assert verdict['level'] == 'fault' and verdict['counts']['fault'] >= 8
            # The simulated defect is on the outer race: typed so, not as another part.
            assert verdict['fault_type'] == 'outer_race'
            assert 'fault type: **outer_race**' in (tmp_path / name / 'summary.md').read_text()
            # The simulated BPFO comes from the same model: matched within the slip band (~1 %).
            assert verdict['matched_frequency_hz'] == pytest.approx(
                verdict['predicted_frequency_hz'], rel=0.01
            )
            assert verdict['harmonics_found'] >= 2
            assert (tmp_path / name / 'envelope.png').exists()
        assert (
            f'fault level: **{verdict["level"].upper()}**'
            in (tmp_path / name / 'summary.md').read_text()
        )


@pytest.mark.ros
def test_replay_equals_the_live_node(tmp_path):
    """bearing_monitor (cycle_trigger load, recording) fed by `acbb replay --publish`; its recorded
    inputs replayed.

    The live node solves each load at its stamp, so the replay of its
    recording gives the same predictions for the same stamps. The live node
    may process fewer loads than it recorded (its load subscription keeps 10
    messages and drops older ones while its executor is stalled, e.g. by the
    first diagnosis importing scipy.signal), never more: the live stamps
    must be a subset of the replay's. The speed is steady, so a skipped load
    does not change the later cage angles (they integrate speed over time).
    """
    from ros_harness import console, start_node, stop_node

    namespace = f'/t{uuid.uuid4().hex[:8]}/front'
    inputs = tmp_path / 'inputs'
    synthesize_rig_bag(inputs, {'seed': 21}, duration_s=3.0, namespace=namespace)
    recording = tmp_path / 'live'
    monitor = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [
            ('cycle_trigger', 'load'),
            ('recording.enabled', 'true'),
            ('recording.directory', str(recording)),
        ],
        log_path=tmp_path / 'monitor.log',
    )
    try:
        # Two subscriptions per input (the monitor's and its recorder's) must be matched before
        # playing.
        player = subprocess.run(
            console('acbb', 'acbb_ros.cli.main')
            + ['replay', '--publish', str(inputs), '--subscribers', '2', '--wait', '30'],
            env=dict(os.environ),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert player.returncode == 0, player.stderr
        assert 'no 2 subscriber' not in player.stderr
    finally:
        assert stop_node(monitor) == 0, (tmp_path / 'monitor.log').read_text()
    result = replay_bag(recording, tmp_path / 'out', report=False)
    assert result.ok and result.ignored_messages > 0  # the recorded outputs are not inputs
    assert result.messages['load'] == 300 and result.predictions == 300
    for topic in ('ball_states', 'stiffness', 'displacement'):
        live = read_named(recording, f'{namespace}/{topic}')
        replayed = read_named(result.output_bag, f'{namespace}/{topic}')
        assert len(live) >= 150, topic
        assert set(live) <= set(replayed), topic
        assert_same_predictions(live, replayed)
    # Diagnostics under the live node's name.
    with AnyReader([Path(result.output_bag)]) as reader:
        connection = next(c for c in reader.connections if c.topic == '/diagnostics')
        _, _, raw = next(iter(reader.messages(connections=[connection])))
        names = {s.name for s in reader.deserialize(raw, connection.msgtype).status}
    assert f'{namespace}/bearing_monitor: solver' in names


def test_sqlite3_input_gives_the_same_predictions(tmp_path):
    synthesize_rig_bag(tmp_path / 'in_mcap', {'seed': 4}, duration_s=1.5, namespace='/db')
    synthesize_rig_bag(
        tmp_path / 'in_sqlite', {'seed': 4}, duration_s=1.5, namespace='/db', storage='sqlite3'
    )
    assert list((tmp_path / 'in_sqlite').glob('*.db3'))
    a = replay_bag(tmp_path / 'in_mcap', tmp_path / 'a', report=False)
    b = replay_bag(tmp_path / 'in_sqlite', tmp_path / 'b', report=False)
    assert b.storage == 'sqlite3' and b.ok and b.predictions == a.predictions == 150
    # Same inputs, same deterministic computation: identical values.
    for topic in ('/db/ball_states', '/db/stiffness'):
        x, y = read_named(a.output_bag, topic), read_named(b.output_bag, topic)
        assert x.keys() == y.keys()
        assert all(np.array_equal(x[k][1], y[k][1]) for k in x)


def test_bag_without_vibration(tmp_path):
    synthesize_rig_bag(tmp_path / 'in', {'seed': 5}, duration_s=1.5, vibration=False)
    result = replay_bag(tmp_path / 'in', tmp_path / 'out')
    assert result.ok and result.predictions == 150 and 'vibration' not in result.topics
    assert result.diagnoses == () and result.verdict is None
    _, counts = topic_types(result.output_bag)
    assert (
        counts['/ball_states'] == 150
        and counts.get('/fault', 0) == 0
        and counts['/signature'] == 1
    )
    assert (
        'no vibration topic in the bag: predictions only'
        in (tmp_path / 'out' / 'summary.md').read_text()
    )


def test_timer_mode_cycles_on_bag_time(short_bag, tmp_path):
    result = replay_bag(
        short_bag, tmp_path / 'out', {'cycle_trigger': 'timer', 'rate_hz': 50.0}, report=False
    )
    # 2 s of bag at 50 Hz: a cycle every 20 ms from the first message on.
    assert result.cycles == pytest.approx(100, abs=1) and result.predictions == result.cycles
    stamps = sorted(read_named(result.output_bag, '/ball_states'))
    assert set(np.diff(stamps)) == {20_000_000}


@pytest.mark.parametrize('bare', [False, True], ids=['folder', 'bare_mcap'])
def test_truncated_bag(short_bag, tmp_path, capsys, bare):
    """An MCAP cut in half: a clear error, and everything before the cut replayed."""
    (mcap,) = short_bag.glob('*.mcap')
    if bare:
        bag = tmp_path / 'cut.mcap'
        shutil.copy(mcap, bag)
        target = bag
    else:
        bag = tmp_path / 'cut'
        shutil.copytree(short_bag, bag)
        target = bag / mcap.name
    os.truncate(target, target.stat().st_size // 2)
    assert replay_main([str(bag), '--out', str(tmp_path / 'out'), '--no-report']) == 1
    err = capsys.readouterr().err
    assert f'ERROR: {bag}: damaged bag ({target.name}: file ends inside a record)' in err
    assert 'replayed the' in err and 'messages readable before the damage' in err
    result = replay_bag(bag, tmp_path / 'again', report=False)
    assert 40 <= result.predictions < 200 and result.duration_s < 1.5
    _, counts = topic_types(result.output_bag)  # the output bag is whole
    assert counts['/ball_states'] == result.predictions


def test_corrupted_chunk_is_skipped(short_bag, tmp_path, capsys):
    """A closed bag with garbage in one chunk: that chunk is skipped, the others are replayed."""
    bag = tmp_path / 'corrupt'
    with AnyReader(
        [short_bag]
    ) as reader:  # the same inputs in 64 KiB chunks, as the live recorder writes
        recorder = BagRecorder(
            bag,
            {c.topic: c.msgtype for c in reader.connections},
            flush_interval_s=None,
            background_flush=False,
            chunk_size=64 * 1024,
        )
        try:
            for connection, log_ns, raw in reader.messages():
                recorder.write(connection.topic, raw, log_ns)
        finally:
            recorder.close()
    (mcap,) = bag.glob('*.mcap')
    data = bytearray(mcap.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 256] = bytes(256)
    mcap.write_bytes(bytes(data))
    assert replay_main([str(bag), '--out', str(tmp_path / 'out'), '--no-report']) == 1
    err = capsys.readouterr().err
    assert f'ERROR: {bag}: damaged bag ({mcap.name}: chunk at byte' in err and 'skipped' in err
    result = replay_bag(bag, tmp_path / 'again', report=False)
    # One 64 KiB chunk holds ~0.4 s of this bag (mostly vibration): most loads survive, before and
    # after it.
    assert 100 <= result.predictions < 200
    stamps = sorted(read_named(result.output_bag, '/ball_states'))
    assert stamps[-1] - stamps[0] > 1.8 * SECOND  # predictions after the damaged chunk too


def test_killed_recording_is_salvaged(tmp_path):
    """A recording whose last segment metadata.yaml does not list (the recorder was killed)."""
    source = tmp_path / 'source'
    synthesize_rig_bag(source, {'seed': 6}, duration_s=1.0, vibration=False)
    killed = tmp_path / 'killed'
    with AnyReader([source]) as reader:
        recorder = BagRecorder(
            killed,
            {c.topic: c.msgtype for c in reader.connections},
            flush_interval_s=None,
            background_flush=False,
        )
        for connection, log_ns, raw in reader.messages():
            recorder.write(connection.topic, raw, log_ns)
        recorder.flush()  # the data reaches the file, the footer never does
    result = replay_bag(killed, tmp_path / 'out', report=False)
    assert 'killed_0.mcap: no footer (the recording was not closed)' in result.damage
    assert result.predictions == 100


def test_unknown_and_mismatched_topic_types(tmp_path, capsys):
    ts = typestore()
    string = ts.serialize_cdr(ts.types['std_msgs/msg/String'](data='fast'), 'std_msgs/msg/String')
    custom = TopicSpec('/speed', 'acme_msgs/msg/Speed', 'float64 rpm\n')
    for name, speed_spec, payload, expected in (
        (
            'string',
            'std_msgs/msg/String',
            string,
            'speed topic /speed has type std_msgs/msg/String; '
            'speed is read from std_msgs/msg/Float64 or std_msgs/msg/Float32',
        ),
        (
            'custom',
            custom,
            b'\x00\x01\x00\x00' + np.float64(2000.0).tobytes(),
            'speed topic /speed has type acme_msgs/msg/Speed, a type unknown to ROS 2 Jazzy',
        ),
    ):
        bag = tmp_path / name
        recorder = BagRecorder(
            bag, {'/speed': speed_spec, '/load': 'geometry_msgs/msg/WrenchStamped'}
        )
        try:
            recorder.write('/speed', payload, SECOND)
        finally:
            recorder.close()
        assert replay_main([str(bag), '--out', str(tmp_path / 'out')]) == 1
        err = capsys.readouterr().err
        assert expected in err, err
        assert not (
            tmp_path / 'out' / name
        ).exists()  # nothing written for a bag that cannot be replayed


def test_errors_of_the_command_line(short_bag, tmp_path, capsys):
    assert replay_main([str(tmp_path / 'missing'), '--out', str(tmp_path / 'o')]) == 1
    assert 'no such bag' in capsys.readouterr().err
    assert replay_main([str(short_bag), '--topics', 'speed', '--out', str(tmp_path / 'o')]) == 1
    assert "--topics: expected ROLE=NAME, got 'speed'" in capsys.readouterr().err
    assert replay_main([str(short_bag), '--option', 'nope=1', '--out', str(tmp_path / 'o')]) == 1
    assert "unknown setting 'nope'" in capsys.readouterr().err
    assert replay_main(['--jobs', 'x', str(short_bag)]) == 1
    assert 'ERROR: acbb replay:' in capsys.readouterr().err
    # An earlier replay's output is replaced, anything else is not touched.
    (tmp_path / 'busy' / 'short').mkdir(parents=True)
    (tmp_path / 'busy' / 'short' / 'notes.txt').write_text('mine')
    assert replay_main([str(short_bag), '--out', str(tmp_path / 'busy')]) == 1
    assert 'is not the output of an earlier replay' in capsys.readouterr().err
    assert (tmp_path / 'busy' / 'short' / 'notes.txt').exists()


def test_replay_survives_a_missing_diagnosis_module(short_bag, tmp_path, monkeypatch):
    """diagnosis.py is another module's job: without it the replay still predicts, and says why
    there is no verdict.
    """
    monkeypatch.setitem(
        sys.modules, 'acbb_ros.diagnosis.fault', None
    )  # makes `import` raise ImportError
    result = replay_bag(short_bag, tmp_path / 'out')
    assert result.predictions == 200 and result.verdict is None
    count, first = result.job_failures['diagnosis']
    assert count >= 1 and 'acbb_ros.diagnosis.fault' in first
    assert 'diagnosis failed' in (tmp_path / 'out' / 'summary.md').read_text()


# --- batched solves ------------------------------------------------------------------------------


def _edited_inputs(source, target):
    """``source``'s inputs with trouble added: rejected inputs, unsolvable loads, a gap.

    0.30-0.35 s: loads in the wrong frame (rejected); 0.50 s and 0.90 s: a
    non-finite speed (the load of the same tick then finds the inputs
    rejected: an unsolvable cycle between solvable ones); 0.70-0.72 s: a
    2 kN m moment on 500 N of thrust (balls over the groove shoulder: solver
    failures); 1.30-1.50 s: no speed or load at all (stale with a 0.1 s
    timeout, in timer mode).
    """
    ts = typestore()
    with AnyReader([Path(source)]) as reader:
        start = reader.start_time
        recorder = BagRecorder(target, {c.topic: c.msgtype for c in reader.connections})
        try:
            for connection, log_ns, raw in reader.messages():
                t = (log_ns - start) * 1e-9
                if connection.topic != '/vibration' and 1.30 <= t < 1.50:
                    continue
                if connection.topic == '/speed' and (abs(t - 0.5) < 1e-6 or abs(t - 0.9) < 1e-6):
                    raw = ts.serialize_cdr(
                        ts.types['std_msgs/msg/Float64'](data=float('nan')), connection.msgtype
                    )
                elif connection.topic == '/load' and (0.30 <= t < 0.35 or 0.70 <= t < 0.72):
                    msg = ts.deserialize_cdr(raw, connection.msgtype)
                    if t < 0.5:
                        msg.header.frame_id = 'map'
                    else:
                        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (
                            0.0,
                            0.0,
                            500.0,
                        )
                        msg.wrench.torque.x, msg.wrench.torque.y = 0.0, 2000.0
                    raw = ts.serialize_cdr(msg, connection.msgtype)
                recorder.write(connection.topic, raw, log_ns)
        finally:
            recorder.close()
    return target


def _diagnostics(bag):
    """{stamp: [(name, level, message, {key: text})]} of /diagnostics."""
    out = {}
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections if c.topic == '/diagnostics']
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * SECOND + msg.header.stamp.nanosec
            out[stamp] = [
                (s.name, s.level, s.message, {v.key: v.value for v in s.values})
                for s in msg.status
            ]
    return out


def _file_order(bag):
    """(topic, log time) of every message in the order the MCAP file holds them."""
    (path,) = Path(bag).glob('*.mcap')
    with open(path, 'rb') as stream:
        return [
            (channel.topic, message.log_time)
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False)
        ]


def _same_row(a, b):
    """Two diagnosis rows: strings and counts equal, numbers to 1e-6 relative."""
    assert a.keys() == b.keys()
    for key, value in a.items():
        if isinstance(value, float) and not isinstance(value, bool):
            assert b[key] == pytest.approx(value, rel=1e-6, abs=1e-12), key
        elif isinstance(value, dict):
            _same_row(value, b[key])
        else:
            assert b[key] == value, key


# Diagnostics values that differ between runs of the same inputs: the wall time of a cycle, and
# the iteration count and residual (below the force tolerance) of the last solve, which depend on
# its warm start (the previous cycle's solution, or the one before the batch).
START_DEPENDENT = {'cycle_time_ms', 'iterations', 'residual_norm'}


@pytest.mark.parametrize('trigger, batch_steps', [('load', 256), ('load', 7), ('timer', 256)])
def test_batched_replay_equals_unbatched(short_bag, tmp_path, trigger, batch_steps):
    """Batched solves change nothing but the warm starts: every output agrees with
    --no-batch to 1e-6.

    The bag has rejected inputs, unsolvable cycles, solver failures and a gap,
    so batches end at each kind of boundary (a job, diagnostics, an
    unsolvable cycle, a full batch with batch_steps 7, the end).
    """
    bag = _edited_inputs(short_bag, tmp_path / 'troubled')
    settings = {
        'cycle_trigger': trigger,
        'input_timeout_s': 0.1,
        'diagnosis.window_s': 0.5,
        'diagnosis.period_s': 0.25,
    }
    single = replay_bag(bag, tmp_path / 'single', settings, report=False, batch_steps=0)
    batched = replay_bag(
        bag, tmp_path / 'batched', settings, report=False, batch_steps=batch_steps
    )
    assert single.batches == 0 and batched.batches > 1
    assert 0 < single.failures and 0 < single.predictions and sum(single.rejected.values()) > 0
    for field in (
        'messages',
        'cycles',
        'predictions',
        'failures',
        'rejected',
        'rejection_examples',
        'signatures',
        'job_failures',
    ):
        assert getattr(batched, field) == getattr(single, field), field
    assert len(batched.diagnoses) == len(single.diagnoses) >= 3
    for a, b in zip(single.diagnoses, batched.diagnoses, strict=True):
        _same_row(a, b)
    if single.verdict is not None:
        _same_row(single.verdict, batched.verdict)
    for topic in ('/ball_states', '/stiffness', '/displacement', '/signature', '/fault'):
        expected, actual = (
            read_named(single.output_bag, topic),
            read_named(batched.output_bag, topic),
        )
        assert expected.keys() == actual.keys() and expected, topic
        assert_same_predictions(expected, actual)
    expected, actual = _diagnostics(single.output_bag), _diagnostics(batched.output_bag)
    assert expected.keys() == actual.keys()
    for stamp, statuses in expected.items():
        for (name, level, message, values), (other_name, other_level, other_message, other) in zip(
            statuses, actual[stamp], strict=False
        ):
            assert (other_name, other_level, other_message) == (name, level, message), (
                stamp,
                name,
            )
            assert {k: v for k, v in values.items() if k not in START_DEPENDENT} == {
                k: v for k, v in other.items() if k not in START_DEPENDENT
            }, (stamp, name)
    # The same messages in the same order in the file, not just the same set.
    assert _file_order(batched.output_bag) == _file_order(single.output_bag)


def test_no_batch_on_the_command_line(short_bag, tmp_path, capsys):
    assert replay_main([str(short_bag), '--out', str(tmp_path), '--no-batch']) == 0
    assert '200 predictions' in capsys.readouterr().out
    text = (tmp_path / 'short' / 'summary.md').read_text()
    assert 'each cycle solved on its own (--no-batch)' in text
    assert summary(tmp_path / 'short')['batches'] == 0
    with pytest.raises(ConfigError, match='batch_steps'):
        replay_bag(short_bag, tmp_path / 'bad', batch_steps=-1)
