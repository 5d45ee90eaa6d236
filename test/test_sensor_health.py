"""Sensor health of the vibration input: each fault warns on `inputs`, and `fault` is not assessed.

Real signal processing on generated signals, through MonitorCore (what the node and the replay
share) and through a replay of a real bag.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from acbb_ros.monitor.core import OK, STALE, WARN, MonitorCore, fault_record
from acbb_ros.monitor.inputs import (
    InputLimits,
    SensorLimits,
    block_extremes,
    sensor_problem,
    vibration_problem,
)
from acbb_ros.units import RPM

S = 1_000_000_000  # one second [ns]
RATE = 20000.0  # vibration sample rate [Hz] (the default)
BLOCK = 1000  # samples per block (the rig's default: 20 blocks/s)
RNG = np.random.default_rng(3)


def live_block(n=BLOCK, rms=0.5):
    """A working accelerometer: broadband noise plus a 1x tone (what the rig sends)."""
    t = np.arange(n) / RATE
    return rms * RNG.standard_normal(n) + 0.2 * np.sin(2 * math.pi * 33.3 * t)


FAULTS = {
    'flat line': lambda: np.zeros(BLOCK),
    'flat line (offset)': lambda: np.full(BLOCK, 2.5),
    'stuck value': lambda: np.concatenate([live_block(600), np.full(400, 0.123)]),
    'clipping': lambda: np.clip(live_block(rms=5.0), -4.0, 4.0),
    'implausible RMS (low)': lambda: 2e-4 * RNG.standard_normal(BLOCK),
    'implausible RMS (high)': lambda: live_block(rms=5000.0),
}
EXPECTED_WORD = {
    'flat line': 'flat line',
    'flat line (offset)': 'flat line',
    'stuck value': 'stuck value',
    'clipping': 'clipping',
    'implausible RMS (low)': 'implausible RMS',
    'implausible RMS (high)': 'implausible RMS',
}


def test_a_working_sensor_passes_every_check():
    limits = SensorLimits(stuck_run=100)
    for _ in range(50):
        assert sensor_problem(live_block(), limits) is None
    # A full-scale sine on a 16-bit ADC: quantised, 0.5 % of samples at the top code,
    # below the 1 % clipping default.
    t = np.arange(BLOCK) / RATE
    codes = np.round(32767 * np.sin(2 * math.pi * 157.0 * t)) / 32767
    assert sensor_problem(codes, limits) is None


def _reference_sensor_problem(values, limits):
    """The checks as first written (one numpy pass per statistic), to compare with."""
    n = len(values)
    if float(values.max() - values.min()) <= limits.flat_ptp:
        return f'flat line: every sample is {values[0]:.6g} m/s^2 (dead or disconnected sensor?)'
    magnitude = np.abs(values)
    at_peak = int(np.count_nonzero(magnitude >= magnitude.max()))
    if at_peak > 1 and at_peak >= limits.clip_fraction * n:
        return (
            f'clipping: {at_peak} of {n} samples at the peak {magnitude.max():.6g} m/s^2 '
            '(sensor or input range saturated)'
        )
    if n >= limits.stuck_run:
        changes = np.flatnonzero(np.diff(values) != 0)
        run = int(np.diff(np.concatenate(([-1], changes, [n - 1]))).max())
        if run >= limits.stuck_run:
            return f'stuck value: one value repeated for {run} samples'
    rms = float(np.std(values))
    if rms < limits.min_rms:
        return f'implausible RMS {rms:.3g} m/s^2 (below {limits.min_rms:g}: no live sensor?)'
    if rms > limits.max_rms:
        return f'implausible RMS {rms:.3g} m/s^2 (above {limits.max_rms:g}: overload or scale?)'
    return None


def _edge_case_blocks():
    rng = np.random.default_rng(11)
    for _ in range(300):
        n = int(rng.integers(2, 1500))
        x = rng.normal(size=n) * 10 ** rng.uniform(-4, 3) + rng.normal() * 10 ** rng.uniform(-2, 2)
        kind = rng.integers(6)
        if kind == 1:  # clipped at one or both rails, at the block's own peak
            top = np.quantile(np.abs(x), rng.uniform(0.9, 1.0))
            x = np.clip(x, -top if rng.random() < 0.5 else -np.inf, top)
        elif kind == 2:  # runs of one value, some just short of stuck_run
            start, length = int(rng.integers(0, n)), int(rng.integers(1, 130))
            x[start : start + length] = x[start]
        elif kind == 3:  # many short repeats (quantised), no long run
            x = np.round(x * 4) / 4
        elif kind == 4:  # symmetric rails: +peak and -peak both present
            x[: n // 3] = 1.0
            x[n // 3 : 2 * n // 3] = -1.0
        elif kind == 5:  # nearly flat
            x = np.full(n, 1.25) + rng.normal(size=n) * 1e-7
        yield x


def test_the_one_pass_checks_say_what_the_separate_statistics_said():
    """Same verdict and message on every block (the block's min/max shared or not)."""
    for limits in (SensorLimits(), SensorLimits(stuck_run=20, clip_fraction=0.001)):
        for x in _edge_case_blocks():
            expected = _reference_sensor_problem(x, limits)
            assert sensor_problem(x, limits) == expected
            assert sensor_problem(x, limits, extremes=block_extremes(x)) == expected


@pytest.mark.parametrize(
    'block, word',
    [
        (np.array([0.0, np.nan, 1.0]), 'non-finite'),
        (np.array([0.0, np.inf]), 'non-finite'),
        (np.array([-np.inf, 0.0]), 'non-finite'),
        (np.array([0.0, -2e5]), 'beyond'),
        (np.array([0.0, 2e5]), 'beyond'),
        (np.array([]), 'empty'),
    ],
)
def test_the_block_checks_from_shared_extremes(block, word):
    limits = InputLimits()
    assert word in vibration_problem(block, None, limits)
    if len(block):
        assert word in vibration_problem(block, None, limits, extremes=block_extremes(block))
    assert vibration_problem(np.array([0.0, 1e5]), None, limits) is None  # at the limit: fine


@pytest.mark.parametrize('name', sorted(FAULTS))
def test_each_fault_is_named(name):
    problem = sensor_problem(FAULTS[name](), SensorLimits(stuck_run=100))
    assert problem is not None and EXPECTED_WORD[name] in problem


def _core(**settings):
    core = MonitorCore({'diagnosis.window_s': 0.5, **settings})
    return core


def _run(core, blocks, t0=0, period_ns=BLOCK * S // int(RATE)):
    """Feed speed, load and one block per period; returns the time after the last block."""
    t = t0
    for block in blocks:
        core.on_speed(2000 * RPM, t)
        core.on_load('bearing', (200.0, 200.0, 1000.0), (0.0, 0.0, 0.0), t)
        core.on_vibration(block, len(block), t)
        t += period_ns
    return t


def _status(core, t, suffix):
    return next(s for s in core.statuses(t) if s.suffix == suffix)


def _diagnose(core, t):
    """Run the cycle and, if due, the diagnosis (inline, as the replay does)."""
    core.cycle(t)
    job = core.diagnosis_job(t)
    if job is not None:
        core.accept_diagnosis(*job())
    return job is not None


@pytest.mark.parametrize('name', sorted(FAULTS) + ['NaN blocks'])
def test_a_faulty_sensor_warns_and_is_not_assessed(name):
    core = _core()
    t = _run(core, [live_block() for _ in range(20)])  # 1 s of a working sensor
    assert _diagnose(core, t)
    assert _status(core, t, 'fault').level in (OK, WARN, 2)  # a verdict
    make = (lambda: np.full(BLOCK, np.nan)) if name == 'NaN blocks' else FAULTS[name]
    t = _run(core, [make() for _ in range(40)], t0=t)  # 2 s of the fault
    inputs = _status(core, t, 'inputs')
    assert inputs.level == WARN and 'sensor fault' in inputs.message, inputs.message
    word = 'non-finite' if name == 'NaN blocks' else EXPECTED_WORD[name]
    assert word in inputs.values['sensor_fault']
    fault = _status(core, t, 'fault')
    assert fault.level == STALE and fault.message.startswith('not assessed'), fault.message
    assert not _diagnose(core, t + S)  # never a verdict from the faulty window
    # The latched `fault` topic withdraws the last verdict: its names, every value NaN, once.
    assert core.withdrawal_due(t + S)
    names, values = core.withdrawn_verdict(t + S)
    assert list(names) == list(fault_record(core.diagnosis)[0]) and np.isnan(values).all()
    assert core.withdrawn_verdict(t + 2 * S) is None
    # A working sensor again: assessed once the window is clean.
    t = _run(core, [live_block() for _ in range(12)], t0=t + S)
    assert _status(core, t, 'inputs').level == OK
    assert _diagnose(core, t)
    assert _status(core, t, 'fault').level != STALE
    assert not core.withdrawal_due(t) and core.withdrawn_verdict(t) is None


def test_missing_samples_are_a_sensor_fault():
    core = _core()
    # Half the blocks lost: a block every 100 ms holding 50 ms of samples.
    t = _run(core, [live_block() for _ in range(80)], period_ns=S // 10)  # 8 s: 5 s judged
    inputs = _status(core, t, 'inputs')
    assert inputs.level == WARN and 'missing samples' in inputs.values['sensor_fault']
    assert _status(core, t, 'fault').level == STALE


def test_no_vibration_at_all_makes_the_fault_stale():
    core = _core()
    t = _run(core, [live_block() for _ in range(20)])
    assert _diagnose(core, t)
    verdict = _status(core, t, 'fault')
    assert verdict.level != STALE
    # The sensor stream stops; speed and load go on.
    for k in range(1, 30):
        core.on_speed(2000 * RPM, t + k * S // 10)
        core.on_load('bearing', (200.0, 200.0, 1000.0), (0.0, 0.0, 0.0), t + k * S // 10)
    later = t + 3 * S
    fault = _status(core, later, 'fault')
    assert fault.level == STALE and 'no vibration for' in fault.message
    assert np.isnan(core.withdrawn_verdict(later)[1]).all()
    assert _status(core, later, 'inputs').level == WARN


def test_checks_can_be_switched_off():
    core = _core(**{'vibration.checks_enabled': False})
    t = _run(core, [np.zeros(BLOCK) for _ in range(20)])
    assert _status(core, t, 'inputs').level == OK
    assert _diagnose(core, t)


def test_replay_of_a_dead_sensor_is_not_assessed(tmp_path):
    """All-zero vibration in a bag: the replay's verdict is 'not assessed', never 'ok'."""
    from acbb_ros.replay.engine import replay_bag
    from acbb_ros.sim.sample_bags import synthesize_rig_bag

    synthesize_rig_bag(
        tmp_path / 'in',
        {
            'seed': 4,
            'defect_enabled': False,
            'noise_rms': 0.0,
            'unbalance_amplitude': 0.0,
        },
        duration_s=3.0,
    )
    result = replay_bag(tmp_path / 'in', tmp_path / 'out')
    assert result.predictions > 0
    assert result.verdict is None and result.diagnoses == ()
    summary = (tmp_path / 'out' / 'summary.md').read_text()
    assert 'not assessed' in summary
    # ... saying why: the sensor, with the first fault's reason and how many blocks.
    assert result.sensor_fault_blocks == result.messages['vibration'] > 0
    assert 'flat line' in result.sensor_fault
    assert 'not assessed: the vibration sensor failed (flat line' in summary
    assert f'vibration sensor fault in {result.sensor_fault_blocks} of ' in summary


def test_missing_samples_are_counted_over_the_last_span_only():
    """The running count of received samples drops the blocks that leave the span."""
    core = _core()
    t = _run(core, [live_block() for _ in range(400)])  # 20 s, every sample
    assert core.sensor_fault is None
    assert core._arrived == sum(n for _, n in core._arrivals) < 400 * BLOCK
    # Then half the blocks lost: found once the complete stretch has left the span.
    t = _run(core, [live_block() for _ in range(150)], t0=t, period_ns=S // 10)
    assert core.sensor_fault is not None and 'missing samples' in core.sensor_fault[0]
    assert core._arrived == sum(n for _, n in core._arrivals)


def test_replay_withdraws_the_verdict_when_the_sensor_dies(tmp_path):
    """Vibration that goes flat mid-bag: `fault` carries verdicts, then one all-NaN record."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    from acbb_ros.bag.cdr import typestore
    from acbb_ros.replay.engine import replay_bag
    from acbb_ros.sim.sample_bags import SAMPLE_EPOCH_NS, synthesize_rig_bag

    synthesize_rig_bag(tmp_path / 'rig', {'seed': 4}, duration_s=5.0)
    dies_ns = SAMPLE_EPOCH_NS + 3 * S  # two verdicts of 1 s windows (0.5 s apart) before it
    store = typestore()
    bag = tmp_path / 'dies'
    with AnyReader([tmp_path / 'rig'], default_typestore=store) as reader:
        with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            out = {
                c.id: writer.add_connection(c.topic, c.msgtype, typestore=store)
                for c in reader.connections
            }
            for c, t, raw in reader.messages():
                if c.msgtype == 'std_msgs/msg/Float64MultiArray' and t >= dies_ns:
                    msg = reader.deserialize(raw, c.msgtype)
                    msg.data = np.zeros_like(msg.data)  # a dead accelerometer: a flat line
                    raw = store.serialize_cdr(msg, c.msgtype)
                writer.write(out[c.id], t, bytes(raw))
    result = replay_bag(bag, tmp_path / 'out', report=False)
    assert result.predictions > 0
    with AnyReader([Path(result.output_bag)]) as reader:
        fault = [c for c in reader.connections if c.topic.endswith('/fault')]
        records = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(fault)]
    verdicts = [t for t, m in records if np.isfinite(m.position).any()]
    withdrawn = [t for t, m in records if np.isnan(m.position).all()]
    assert verdicts and min(verdicts) < dies_ns, records
    assert len(withdrawn) == 1 and withdrawn[0] > dies_ns and withdrawn[0] > max(verdicts)
    # The summary keeps the verdict of the working stretch and says the rest was not assessed.
    assert result.verdict is not None and 0 < result.sensor_fault_blocks < 100
    assert records[-1][0] == withdrawn[0]  # the latched topic ends on 'not assessed'
