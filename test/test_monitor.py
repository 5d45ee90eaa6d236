"""MonitorCore without ROS: input handling, freshness, cage angle, results and statuses."""

import math

import numpy as np
import pytest

from acbb_ros.errors import ConfigError
from acbb_ros.monitor.core import ERROR, OK, STALE, WARN, MonitorCore
from acbb_ros.units import RPM

S = 1_000_000_000  # one second in ns


def _feed(
    core, t_ns, rpm=2000.0, force=(200.0, 200.0, 1000.0), moment=(0.0, 0.0, 0.0), frame='bearing'
):
    return core.on_speed(rpm * RPM, t_ns), core.on_load(frame, force, moment, t_ns)


def _level(core, t_ns, suffix):
    return next(s for s in core.statuses(t_ns) if s.suffix == suffix)


def test_cycle_produces_records_and_advances_the_cage():
    core = MonitorCore({})
    assert core.cycle(0).state == 'missing'
    assert _level(core, 0, 'inputs').level == STALE
    _feed(core, 1 * S)
    first = core.cycle(1 * S)
    assert first.state == 'ok' and first.records is not None
    names, values = first.records['ball_states']
    assert names[3] == 'ball_01/force_inner' and len(values) == 16 * 6
    before = core.cage_angle
    _feed(core, S + S // 100)
    second = core.cycle(S + S // 100)
    # 10 ms at the nominal cage speed (w/2)(1 - D cos(a0)/Dm) of b218 at 2000 rpm.
    cage_speed = 2000 * RPM / 2 * (1 - 22.225 * math.cos(math.radians(40)) / 125.2601)
    assert math.fmod(core.cage_angle - before + 2 * math.pi, 2 * math.pi) == pytest.approx(
        0.01 * cage_speed, rel=1e-9
    )
    assert second.solution.azimuth[0] == pytest.approx(core.cage_angle)
    assert _level(core, S + S // 100, 'solver').level == OK


@pytest.mark.parametrize(
    'bad',
    [
        dict(rpm=float('nan')),
        dict(rpm=1e6),
        dict(frame='map'),
        dict(force=(0.0, 0.0, -10.0)),
        dict(force=(200.0, 200.0, 0.0)),
        dict(force=(200.0, 200.0, float('inf'))),
    ],
)
def test_bad_inputs_are_rejected_and_block_predictions(bad):
    core = MonitorCore({})
    _feed(core, 0)
    assert core.cycle(0).records is not None
    reasons = _feed(core, S // 10, **bad)
    assert any(reasons)
    result = core.cycle(S // 10)
    assert result.state == 'rejected' and result.records is None
    status = _level(core, S // 10, 'inputs')
    assert status.level == WARN and status.values['last_rejection']
    _feed(core, S // 5)
    assert core.cycle(S // 5).records is not None  # good input again: predictions resume


def test_stale_inputs_give_no_prediction():
    core = MonitorCore({'input_timeout_s': 0.5})
    _feed(core, 0)
    assert core.cycle(S // 10).state == 'ok'
    assert core.cycle(S).state == 'stale'
    assert _level(core, S, 'inputs').level == STALE


def test_state_outside_the_model_is_an_error_not_a_result():
    core = MonitorCore({})
    # A 2 kN m moment on 500 N of thrust: the only equilibrium has balls over the groove shoulder.
    _feed(core, 0, force=(0.0, 0.0, 500.0), moment=(0.0, 2000.0, 0.0))
    result = core.cycle(0)
    assert result.records is None
    status = _level(core, 0, 'solver')
    assert status.level == ERROR
    assert status.values['status'] == 'outside_model'
    assert 'groove shoulder' in status.values['reason']
    assert core.counters.failures == 1


@pytest.mark.parametrize('force', [(1000.0, 0.0, 0.0), (0.0, 0.0, 0.0), (500.0, 0.0, -200.0)])
def test_deep_groove_bearing_without_thrust_is_a_prediction(force):
    """The MFPT bearing under a pure radial load, no load and negative thrust: all predictions."""
    core = MonitorCore({'bearing': 'mfpt'})
    reasons = _feed(core, 0, force=force)
    assert not any(reasons)
    result = core.cycle(0)
    assert result.records is not None
    status = _level(core, 0, 'solver')
    assert status.level == OK and status.values['status'] == 'converged'


def test_reconfigure_validates_and_names_the_setting():
    core = MonitorCore({})
    with pytest.raises(ConfigError, match='defect.depth_mm'):
        core.reconfigure({**core.values, 'defect.depth_mm': -1.0})
    with pytest.raises(ConfigError, match='model.hertz'):
        core.reconfigure({**core.values, 'model.hertz': 'magic'})
    with pytest.raises(ConfigError, match='rate_hz'):
        core.reconfigure({**core.values, 'rate_hz': 0.0})
    model, values = core.reconfigure({**core.values, 'defect_enabled': False})
    core.apply(model, values)
    assert core.model.defect is None


def test_signature_is_cached_until_the_operating_point_moves():
    core = MonitorCore({})
    _feed(core, 0)
    core.cycle(0)
    job = core.signature_job()
    record = core.accept_signature(*job())
    names, values = record
    assert 'bpfo_hz' in names and np.all(np.isfinite(values))
    assert core.signature_job() is None  # same inputs: cached
    _feed(core, S // 10, rpm=2100.0)  # +5 % speed > 2 % tolerance
    assert core.signature_job() is not None


# --- a cycle in two halves: begin (inputs, cage) and finish (solution), for batched solving ------


def _drive(core, steps, solve):
    """Feed ``steps`` (t_ns, rpm, force) and cycle at each;
    ``solve(core, pending) -> Solution``.
    """
    results = []
    for t_ns, rpm, force in steps:
        _feed(core, t_ns, rpm=rpm, force=force)
        pending = core.begin_cycle(t_ns)
        results.append(
            pending
            if not hasattr(pending, 'load')
            else core.finish_cycle(pending, solve(core, pending))
        )
    return results


def _steps(count, start_ns=0):
    """100 Hz cycles with the rig's kind of load and speed variation (+-5 %)."""
    return [
        (
            start_ns + k * S // 100,
            2000.0 * (1 + 0.05 * math.sin(k / 7)),
            (200.0 * (1 + 0.05 * math.cos(k / 5)), 200.0, 1000.0 * (1 + 0.05 * math.sin(k / 3))),
        )
        for k in range(count)
    ]


def _same_records(a, b, tolerance):
    assert (a.records is None) == (b.records is None)
    if a.records is None:
        return
    for topic, (names, values) in a.records.items():
        other_names, other = b.records[topic]
        assert other_names == names
        assert np.abs(other - values).max() <= tolerance * np.abs(values).max(), topic


def test_cycle_is_begin_solve_finish():
    """cycle() = begin_cycle + model.solve + finish_cycle: the same records, bit for bit, and the
    same state.
    """
    whole, halves = MonitorCore({}), MonitorCore({})
    for step in _steps(6):
        (split,) = _drive(
            halves,
            [step],
            lambda core, p: core.model.solve(p.load, p.speed, p.cage_angle, initial=p.initial),
        )
        t_ns, rpm, force = step
        _feed(whole, t_ns, rpm=rpm, force=force)
        joined = whole.cycle(t_ns)
        _same_records(joined, split, 0.0)
        assert joined.state == split.state and whole.cage_angle == halves.cage_angle
    assert whole.counters == halves.counters


def test_begin_cycle_without_usable_inputs_is_final():
    core = MonitorCore({})
    assert not core.would_solve(0)
    result = core.begin_cycle(0)
    assert result.state == 'missing' and result.solution is None and result.records is None
    assert core.counters.cycles == 1
    _feed(core, S)
    assert core.would_solve(S)
    pending = core.begin_cycle(S)
    assert pending.state == 'ok' and pending.initial is None and pending.time_ns == S
    assert pending.speed == pytest.approx(2000 * RPM) and pending.load.fz == 1000.0


def test_cycles_solved_in_a_batch_finish_like_single_cycles():
    """Begin 40 cycles, solve them in one solve_batch, finish in order: what single cycles give,
    to tolerance.

    The batch warm-starts every step from the solution before it, not from the
    previous cycle's: the same equations from another start, so the results
    agree to the solver's tolerance (stiffness ~5e-7 relative, see
    test_solver), not bit for bit.
    """
    single, batched = MonitorCore({}), MonitorCore({})
    warm_up = _steps(1)
    _drive(
        single,
        warm_up,
        lambda core, p: core.model.solve(p.load, p.speed, p.cage_angle, initial=p.initial),
    )
    _drive(
        batched,
        warm_up,
        lambda core, p: core.model.solve(p.load, p.speed, p.cage_angle, initial=p.initial),
    )
    steps = _steps(40, start_ns=S // 100)
    pending = []
    for t_ns, rpm, force in steps:
        _feed(batched, t_ns, rpm=rpm, force=force)
        pending.append(batched.begin_cycle(t_ns))
    assert all(p.initial is pending[0].initial for p in pending)  # nothing finished yet
    sweep = batched.model.solve_batch(
        [p.load for p in pending],
        [p.speed for p in pending],
        [p.cage_angle for p in pending],
        initial=pending[0].initial,
    )
    deferred = [batched.finish_cycle(p, s) for p, s in zip(pending, sweep.steps(), strict=True)]
    for (t_ns, rpm, force), late in zip(steps, deferred, strict=True):
        _feed(single, t_ns, rpm=rpm, force=force)
        _same_records(single.cycle(t_ns), late, 1e-6)
    assert single.counters == batched.counters and single.cage_angle == batched.cage_angle
    assert batched.previous is deferred[-1].solution


def test_status_inputs_give_the_statuses_of_their_time():
    """Statuses due while cycles are pending: taken then, completed once the cycles before them are
    finished.
    """
    single, batched = MonitorCore({}), MonitorCore({})
    steps = _steps(12)
    for t_ns, rpm, force in steps[:8]:
        _feed(single, t_ns, rpm=rpm, force=force)
        single.cycle(t_ns)
    due_ns = steps[7][0] + S // 200
    expected = single.statuses(due_ns, 1e-4)
    pending = []
    for t_ns, rpm, force in steps[:8]:
        _feed(batched, t_ns, rpm=rpm, force=force)
        pending.append(batched.begin_cycle(t_ns))
    snapshot = batched.status_inputs(due_ns)
    batched.on_load(
        'map', (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), due_ns + 1
    )  # later inputs and cycles ...
    for t_ns, rpm, force in steps[8:]:
        _feed(batched, t_ns, rpm=rpm, force=force)
        pending.append(batched.begin_cycle(t_ns))
    sweep = batched.model.solve_batch(
        [p.load for p in pending],
        [p.speed for p in pending],
        [p.cage_angle for p in pending],
        initial=pending[0].initial,
    )
    # ... do not change what was due
    for p, solution in list(zip(pending, sweep.steps(), strict=True))[:8]:
        batched.finish_cycle(p, solution)
    late = batched.statuses(due_ns, 1e-4, snapshot)
    assert [(s.suffix, s.level, s.message) for s in late] == [
        (s.suffix, s.level, s.message) for s in expected
    ]
    for a, b in zip(expected, late, strict=True):
        # The last solve's iteration count and residual (below the force tolerance) depend on its
        # start.
        skip = {'iterations', 'residual_norm'} if a.suffix == 'solver' else set()
        assert {k: v for k, v in a.values.items() if k not in skip} == {
            k: v for k, v in b.values.items() if k not in skip
        }, a.suffix
    now = batched.statuses(due_ns)  # taken now instead: the later cycles and the rejection count
    assert now[1].values['cycles'] == 12 and now[0].values['rejected_load'] == 1
    assert late[1].values['cycles'] == 8 and late[0].values['rejected_load'] == 0


_RNG = np.random.default_rng(7)


def _noise(n):
    """A live sensor's block: 1 m/s^2 RMS noise (all zeros is a dead sensor, not diagnosed)."""
    return _RNG.standard_normal(n)


def test_diagnosis_due_needs_no_solution():
    """diagnosis_due: settings, window and period only; without a prediction the job runs on
    the kinematic frequencies at the free contact angle, and the fault status warns so.
    """
    core = MonitorCore(
        {'vibration_sample_rate_hz': 1000.0, 'diagnosis.window_s': 0.1, 'diagnosis.period_s': 0.5}
    )
    core.on_speed(2000 * RPM, 0)
    for k in range(1, 4):
        assert not core.diagnosis_due(k * S // 20)  # not a full window yet
        core.on_vibration(_noise(40), 40, k * S // 20)
    assert core.vibration.full and core.diagnosis_due(S // 5)
    job = core.diagnosis_job(S // 5)  # no prediction (no load yet): kinematic orders
    assert job is not None
    core.accept_diagnosis(*job())
    assert core.diagnosis.frequency_source == 'free contact angle (kinematics)'
    fault = [s for s in core.statuses(S // 5) if s.suffix == 'fault'][0]
    # Never a silent "not assessed": a WARN that names the fallback.
    assert fault.level == WARN and 'kinematic frequencies' in fault.message, fault.message
    assert fault.values['frequency_source'] == 'free contact angle (kinematics)'
    assert not core.diagnosis_due(S // 5 + S // 4)  # within diagnosis.period_s of the last
    _feed(core, S // 5 + S // 2)
    core.cycle(S // 5 + S // 2)
    assert core.diagnosis_due(S // 5 + S // 2)
    job = core.diagnosis_job(S // 5 + S // 2)
    core.accept_diagnosis(*job())
    assert core.diagnosis.frequency_source == 'loaded contact angle'
    fault = [s for s in core.statuses(S // 5 + S // 2) if s.suffix == 'fault'][0]
    assert 'kinematic' not in fault.message and fault.values['fault_type'] in (
        'none',
        'outer_race',
        'inner_race',
        'rolling_element',
    )


def test_diagnosis_jobs_share_the_configuration_until_the_settings_change():
    """The DiagnosisConfig and size map a job uses are those the settings and model give, built
    once for them: the same objects job after job, new ones (with the new values) after apply.
    """
    from acbb_ros.diagnosis.fault import DiagnosisConfig, PassageTimeModel

    settings = {
        'vibration_sample_rate_hz': 1000.0,
        'diagnosis.window_s': 0.1,
        'diagnosis.period_s': 0.1,
    }
    core = MonitorCore(settings)
    core.on_speed(2000 * RPM, 0)
    setups = []
    for k in range(1, 9):
        core.on_vibration(_noise(50), 50, k * S // 20)
        job = core.diagnosis_job(k * S // 20)
        if job is not None:
            core.accept_diagnosis(*job())
            setups.append(core._diagnosis_setup)
        if k == 5:
            core.apply(*core.reconfigure({**settings, 'diagnosis.line_frequency_hz': 60.0}))
    assert len(setups) >= 4
    model = setups[0][1]
    passage = PassageTimeModel.from_model(model) if model.defect is not None else None
    assert setups[0][2] == DiagnosisConfig() and setups[0][3] == passage
    before = [s for s in setups if s[0] is setups[0][0]]
    after = [s for s in setups if s[0] is not setups[0][0]]
    assert len(before) >= 2 and len(after) >= 1
    assert all(s[2] is before[0][2] and s[3] is before[0][3] for s in before)
    assert after[0][2] == DiagnosisConfig(line_frequency=60.0) and after[0][1] is core.model


def test_diagnosis_is_due_again_exactly_one_period_later():
    """The due time kept as whole nanoseconds gives the rule's answer at the boundary.

    The rule is (now - last) * 1e-9 >= diagnosis.period_s, in floats: 0.3 s is not
    a float, so the first due nanosecond is the one the product rounds to.
    """
    from acbb_ros.monitor.core import _first_ns

    period = 0.3
    core = MonitorCore(
        {
            'vibration_sample_rate_hz': 1000.0,
            'diagnosis.window_s': 0.1,
            'diagnosis.period_s': period,
        }
    )
    core.on_speed(2000 * RPM, 0)
    for k in range(1, 4):
        core.on_vibration(_noise(40), 40, k * S // 20)
    last = S // 5
    core.accept_diagnosis(*core.diagnosis_job(last)())
    first = next(
        d for d in range(int(period * 1e9) - 5, int(period * 1e9) + 5) if d * 1e-9 >= period
    )
    assert _first_ns(period) == first
    assert not core.diagnosis_due(last + first - 1)
    assert core.diagnosis_due(last + first)
    # Every period the settings allow: the smallest whole nanosecond that is due.
    for period in [0.05, 0.1, 1.0, 600.0, *np.random.default_rng(3).uniform(0.05, 600.0, 500)]:
        d = _first_ns(float(period))
        assert d * 1e-9 >= period > (d - 1) * 1e-9, period


def test_diagnosis_waits_for_a_window_of_usable_speeds():
    """A window holding a zero or unknown speed cannot be order-tracked: not due until it has slid
    past.
    """
    core = MonitorCore({'vibration_sample_rate_hz': 1000.0, 'diagnosis.window_s': 0.1})
    core.on_vibration(_noise(30), 30, 0)  # before any speed: unknown
    core.on_speed(2000 * RPM, 1)
    t = 2
    for block, speed in [(40, 2000), (40, 2000), (20, 0), (30, 2000), (40, 2000), (40, 2000)] + [
        (50, 1900)
    ] * 3:
        core.on_speed(speed * RPM, t)
        core.on_vibration(_noise(block), block, t)
        _, speeds = core.vibration.contents()
        direct = bool(np.isfinite(speeds).all() and np.abs(speeds).min() > 0)
        assert core.vibration.speeds_usable == direct, t
        assert core.diagnosis_due(t) == (core.vibration.full and direct), t
        t += 1
    assert core.diagnosis_due(t)


def test_settings_are_type_checked_naming_the_setting():
    for name, bad in (
        ('defect.depth_mm', True),
        ('rate_hz', 'fast'),
        ('defect_enabled', 'no'),
        ('diagnosis.enabled', 'false'),
        ('model.gyro_sign', 0.5),
        ('max_speed_rpm', float('nan')),
    ):
        with pytest.raises(ConfigError, match=name.replace('.', r'\.')):
            MonitorCore({name: bad})
    MonitorCore({'rate_hz': 50})  # an integer for a double is fine (YAML 50)
    with pytest.raises(ConfigError, match='diagnosis.window_s'):
        MonitorCore({'diagnosis.window_s': 0.01, 'vibration_sample_rate_hz': 1000.0})


def test_load_stamps_that_are_unset_jump_or_run_backwards_are_rejected():
    core = MonitorCore({'cycle_trigger': 'load', 'input_timeout_s': 0.5})
    t = 4000 * S  # receipt times
    offset = -3600 * S  # a bag played back: fine
    core.on_speed(2000 * RPM, t)
    wrench = ('bearing', (200.0, 200.0, 1000.0), (0.0, 0.0, 0.0))
    assert core.on_load(*wrench, t, stamp_ns=0)  # unset
    assert core.on_load(*wrench, t, stamp_ns=t + offset) is None
    assert core.on_load(*wrench, t + S // 100, stamp_ns=t + S // 100 + offset) is None
    assert core.on_load(*wrench, t + S // 50, stamp_ns=t + 2 * S + offset)  # jumped 2 s ahead
    assert core.on_load(*wrench, t + S // 50, stamp_ns=t + offset)  # went backwards


def test_a_failed_signature_is_not_retried_every_cycle():
    core = MonitorCore({})
    _feed(core, 0)
    core.cycle(0)
    model, signature = core.signature_job()()
    import dataclasses

    assert core.accept_signature(model, dataclasses.replace(signature, converged=False)) is None
    assert core.signature_job() is None  # same operating point: not again
    assert next(s for s in core.statuses(0) if s.suffix == 'signature').level == WARN
    _feed(core, S // 10, rpm=2200.0)
    assert core.signature_job() is not None  # moved: try again


def test_a_moment_change_triggers_a_new_signature():
    core = MonitorCore({})
    _feed(core, 0)
    core.cycle(0)
    core.accept_signature(*core.signature_job()())
    assert core.signature_job() is None
    # 5 N m on b218: far below the 5 % of |F| in newtons, but ~6 % of |F| x pitch radius
    # (1.06e3 N x 0.063 m).
    _feed(core, S // 10, moment=(5.0, 0.0, 0.0))
    assert core.signature_job() is not None


def test_vibration_window_ring_keeps_the_ramped_speeds_and_their_usability():
    """The ring window against a plain list of (sample, speed) pairs, steady speeds included."""
    from acbb_ros.monitor.core import VibrationWindow

    rng = np.random.default_rng(8)
    window = VibrationWindow(1000.0, 0.1)  # 100 samples
    samples, speeds, usable = [], [], []
    last = math.nan
    # Steady stretches (the constant-speed path), ramps, a stop (0), a NaN speed, blocks
    # longer than the window, many wraps.
    plan = [250.0] * 6 + [260.0, 0.0, 0.0, 120.0, math.nan, 130.0, 130.0, -40.0] + [90.0] * 9
    for speed in plan:
        n = int(rng.integers(1, 140))
        block = rng.normal(size=n)
        window.append(block, speed)
        start = last if math.isfinite(last) else speed
        ramp = start + (speed - start) * np.arange(1, n + 1) / n
        last = speed
        samples.extend(block)
        speeds.extend(ramp)
        usable.extend(np.isfinite(ramp) & (ramp != 0))
        got_samples, got_speeds = window.contents()
        np.testing.assert_array_equal(
            got_samples,
            samples[-100:]
            if len(samples) >= 100
            else np.concatenate((np.zeros(100 - len(samples)), samples)),
        )
        expected = (
            speeds[-100:]
            if len(speeds) >= 100
            else np.concatenate((np.full(100 - len(speeds), np.nan), speeds))
        )
        np.testing.assert_array_equal(got_speeds, expected)
        assert window.speeds_usable == (len(usable) >= 100 and all(usable[-100:])), speed
