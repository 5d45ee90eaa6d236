"""MonitorCore without ROS: input handling, freshness, cage angle, results and statuses."""

import math

import numpy as np
import pytest

from acbb_ros.errors import ConfigError
from acbb_ros.monitor import ERROR, OK, STALE, WARN, MonitorCore

RPM = 2 * math.pi / 60
S = 1_000_000_000     # one second in ns


def _feed(core, t_ns, rpm=2000.0, force=(200.0, 200.0, 1000.0), moment=(0.0, 0.0, 0.0), frame='bearing'):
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
    assert math.fmod(core.cage_angle - before + 2 * math.pi, 2 * math.pi) == pytest.approx(0.01 * cage_speed,
                                                                                          rel=1e-9)
    assert second.solution.azimuth[0] == pytest.approx(core.cage_angle)
    assert _level(core, S + S // 100, 'solver').level == OK


@pytest.mark.parametrize('bad', [dict(rpm=float('nan')), dict(rpm=1e6), dict(frame='map'),
                                 dict(force=(0.0, 0.0, -10.0)), dict(force=(3000.0, 0.0, 100.0)),
                                 dict(force=(200.0, 200.0, float('inf')))])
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
    assert core.cycle(S // 5).records is not None        # good input again: predictions resume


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
    assert _level(core, 0, 'solver').level == ERROR
    assert core.counters.failures == 1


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
    assert core.signature_job() is None                 # same inputs: cached
    _feed(core, S // 10, rpm=2100.0)                    # +5 % speed > 2 % tolerance
    assert core.signature_job() is not None
