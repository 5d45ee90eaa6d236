"""The faster replay gives what the replay before it gave (issue 11).

``test/data/replay_reference.npz`` holds the outputs of the sample bags
replayed by the implementation without the speed work (main at 06ce186,
with the fault-type diagnosis; ``test/data/make_replay_reference.py`` writes
it). A change that is meant to
change the predictions or verdicts (a new diagnosis, a model change) must
regenerate it with that script, and say so.

Also: the fast CDR decoders of the input types against the general
deserializer, on messages built to exercise every alignment case.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from acbb_ros.bag.cdr import (
    decode_float64,
    decode_float64_multi_array,
    decode_wrench_stamped,
    typestore,
)
from acbb_ros.replay.engine import replay_bag

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / 'test' / 'data' / 'replay_reference.npz'
BAGS = ('outer_defect_steady', 'healthy')
PREDICTIONS = ('/ball_states', '/stiffness', '/displacement')
#: As test/data/make_replay_reference.py keeps them.
PREDICTION_STRIDE = 5


def _outputs(bag):
    from rosbags.highlevel import AnyReader

    found = {}
    with AnyReader([Path(bag)]) as reader:
        for connection, _, raw in reader.messages():
            if connection.msgtype != 'sensor_msgs/msg/JointState':
                continue
            msg = reader.deserialize(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            found.setdefault(connection.topic, []).append((stamp, np.asarray(msg.position)))
    return {
        topic: (np.array([s for s, _ in rows]), np.array([v for _, v in rows]))
        for topic, rows in found.items()
    }


def _close(expected, actual, tolerance):
    """Every value within ``tolerance`` relative, with an absolute floor per message.

    The floor is ``tolerance`` times the message's largest magnitude: values
    that pass through zero (off-diagonal stiffness, defect drop) have no
    meaningful relative error. A NaN (a fault value not assessed) must stay NaN.
    """
    nan = np.isnan(expected)
    magnitude = np.where(nan, 0.0, np.abs(expected))
    floor = tolerance * magnitude.max(axis=1, keepdims=True)
    close = np.abs(actual - expected) <= tolerance * magnitude + floor
    return np.where(nan, np.isnan(actual), close)


def _same_row(expected, actual):
    """Diagnosis rows: strings, levels and counts equal; numbers to 1e-6 relative.

    The diagnosis runs on the same vibration window and on a predicted
    frequency that agrees to solver tolerance (1e-6 relative, below), so its
    numbers agree to about that; 1e-6 allows it with margin while a change of
    method (another band, another window) moves them by far more.
    """
    assert expected.keys() == actual.keys()
    for key, value in expected.items():
        if isinstance(value, float):
            assert actual[key] == pytest.approx(value, rel=1e-6, abs=1e-12), key
        elif isinstance(value, dict):
            _same_row(value, actual[key])
        else:
            assert actual[key] == value, key


@pytest.fixture(scope='module')
def replays(tmp_path_factory):
    work = tmp_path_factory.mktemp('replay_speed')
    return {name: replay_bag(ROOT / 'bags' / name, work / name, report=False) for name in BAGS}


@pytest.mark.parametrize('name', BAGS)
def test_predictions_equal_the_reference(replays, name):
    reference = np.load(REFERENCE)
    found = _outputs(replays[name].output_bag)
    for topic in (*PREDICTIONS, '/signature', '/fault'):
        stamps, values = found[topic]
        if topic in PREDICTIONS:
            stamps, values = stamps[::PREDICTION_STRIDE], values[::PREDICTION_STRIDE]
        np.testing.assert_array_equal(stamps, reference[f'{name}{topic}/stamps'])
        expected = reference[f'{name}{topic}/values']
        # Solver tolerance: the same equations solved from a warm start that may differ agree
        # to the Newton tolerance, ~1e-9 relative; 1e-6 (as test_replay's batched/unbatched
        # check) leaves margin, and any change of the equations or of the diagnosis moves the
        # values by far more.
        assert values.shape == expected.shape, topic
        assert _close(expected, values, 1e-6).all(), topic


@pytest.mark.parametrize('name', BAGS)
def test_diagnoses_and_verdict_equal_the_reference(replays, name):
    reference = np.load(REFERENCE)
    rows = json.loads(str(reference[f'{name}/diagnoses']))
    result = replays[name]
    assert len(result.diagnoses) == len(rows)
    for expected, actual in zip(rows, json.loads(json.dumps(list(result.diagnoses))), strict=True):
        _same_row(expected, actual)
    verdict = json.loads(str(reference[f'{name}/verdict']))
    _same_row(verdict, json.loads(json.dumps(result.verdict)))


# --- the decoders ---------------------------------------------------------------------------


def _serialize(msg, msgtype):
    return typestore().serialize_cdr(msg, msgtype)


@pytest.mark.parametrize('value', [0.0, -1.5, 2.0e300, float('inf')])
def test_float64_decoder(value):
    t = typestore().types
    raw = _serialize(t['std_msgs/msg/Float64'](data=value), 'std_msgs/msg/Float64')
    assert decode_float64(raw) == value


@pytest.mark.parametrize('frame_id', ['', 'b', 'bearing', 'bear', 'abcdefgh', 'ünïcode'])
def test_wrench_stamped_decoder(frame_id):
    t = typestore().types
    msg = t['geometry_msgs/msg/WrenchStamped'](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=1767225600, nanosec=123456789),
            frame_id=frame_id,
        ),
        wrench=t['geometry_msgs/msg/Wrench'](
            force=t['geometry_msgs/msg/Vector3'](x=1.0, y=-2.0, z=3.5),
            torque=t['geometry_msgs/msg/Vector3'](x=0.25, y=-0.5, z=7.0),
        ),
    )
    raw = _serialize(msg, 'geometry_msgs/msg/WrenchStamped')
    assert decode_wrench_stamped(raw) == (
        frame_id,
        (1.0, -2.0, 3.5),
        (0.25, -0.5, 7.0),
        1767225600_123456789,
    )
    assert decode_wrench_stamped(raw[:-1]) is None  # cut short: the general path reports it


@pytest.mark.parametrize(
    'labels, count',
    [((), 0), ((), 5), (('samples',), 1000), (('a', 'bc'), 3), (('abc', ''), 2), (('',), 0)],
)
def test_float64_multi_array_decoder(labels, count):
    t = typestore().types
    dims = [
        t['std_msgs/msg/MultiArrayDimension'](label=label, size=count + k, stride=7)
        for k, label in enumerate(labels)
    ]
    data = np.linspace(-1.0, 1.0, count)
    msg = t['std_msgs/msg/Float64MultiArray'](
        layout=t['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=3), data=data
    )
    raw = _serialize(msg, 'std_msgs/msg/Float64MultiArray')
    samples, size = decode_float64_multi_array(raw)
    np.testing.assert_array_equal(samples, data)
    assert size == (count if labels else None)
    assert decode_float64_multi_array(raw[: len(raw) - 8]) is None or count == 0


def test_big_endian_is_left_to_the_general_path():
    t = typestore().types
    raw = bytearray(_serialize(t['std_msgs/msg/Float64'](data=1.0), 'std_msgs/msg/Float64'))
    raw[1] = 0  # CDR_BE
    assert decode_float64(bytes(raw)) is None
    assert decode_wrench_stamped(bytes(raw)) is None
    assert decode_float64_multi_array(bytes(raw)) is None


def test_vibration_window_shifts_as_np_roll_did():
    from acbb_ros.monitor.core import VibrationWindow

    rng = np.random.default_rng(3)
    window = VibrationWindow(1000.0, 0.05)  # 50 samples
    samples, speeds = np.zeros(50), np.full(50, np.nan)
    last = np.nan
    for n in (1, 7, 50, 13, 80, 49, 2):  # shorter, equal to and longer than the window
        block, speed = rng.normal(size=n), float(rng.uniform(100, 200))
        window.append(block, speed)
        # The implementation before: two np.roll copies, then the tail overwritten.
        kept = block[-50:]
        k = len(kept)
        samples, speeds = np.roll(samples, -k), np.roll(speeds, -k)
        samples[-k:] = kept
        start = last if np.isfinite(last) else speed
        speeds[-k:] = start + (speed - start) * np.arange(1, k + 1) / k
        last = speed
        got_samples, got_speeds = window.contents()
        np.testing.assert_array_equal(got_samples, samples)
        np.testing.assert_array_equal(got_speeds, speeds)
