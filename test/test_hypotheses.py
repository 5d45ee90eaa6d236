"""
Tests of the fault-type decision (acbb_ros.diagnosis.hypotheses through diagnose).

Real signal processing on small generated signals (acbb_ros.sim.vibration):
an inner-race defect (strikes at BPFI, amplitude-modulated at the shaft rate
by the load zone), a ball defect (2 x BSF, modulated at the cage rate), a
shaft-locked once-per-revolution rub (lines at every shaft order), a line at
exactly 7x shaft inside b218's BPFO slip band, a weak BPFO train beside a
dominant inner-race fault, and an alpha = 0 bearing like the MFPT rig's at
its 48.8 kHz and 25 Hz. The orders come from the model's loaded contact angle
(b218) or from the kinematics (FaultOrders.from_bearing). Every tolerance
says why it is that value.
"""

import math

import numpy as np
import pytest

from acbb_ros.cli.main import load_model
from acbb_ros.diagnosis import FAULT_TYPE_CODES, FAULT_TYPES, FaultOrders, hypotheses
from acbb_ros.diagnosis.fault import (
    DESIGN_FALSE_ALARM_RATE,
    DiagnosisConfig,
    PassageTimeModel,
    diagnose,
)
from acbb_ros.errors import ConfigError
from acbb_ros.model.solver import Load
from acbb_ros.monitor.core import fault_record
from acbb_ros.sim.vibration import (
    FaultSignalConfig,
    OuterRaceFaultSignal,
    inner_race_fault_config,
    rolling_element_fault_config,
)
from acbb_ros.units import RPM

FS = 20000.0  # [Hz]
SPEED = 2000.0 * RPM  # [rad/s]
WINDOW = int(FS)  # 1 s
# Matched-frequency error allowed: the 1 Hz bins are 0.33-0.44 % of BPFI / BPFO
# and the log-parabola refinement over 3 harmonics brings the error well below
# one bin (outer race, measured: max 0.27 % over 530 windows); 0.5 % is above.
FREQUENCY_TOLERANCE = 0.005
# The rolling element's lines slip and broaden more (2 % jitter): one bin of 2 x BSF
# (184 Hz at 2000 rpm) is 0.54 %; allowed twice that.
BALL_FREQUENCY_TOLERANCE = 0.011


@pytest.fixture(scope='module')
def model():
    return load_model('b218', 'config/defects/fig14.yaml')


@pytest.fixture(scope='module')
def orders(model):
    """The characteristic orders at the loaded contact angle of the paper's operating point."""
    solution = model.solve(Load(fx=200.0, fy=200.0, fz=1000.0), SPEED)
    assert solution.converged
    return FaultOrders.from_frequencies(solution.frequencies, SPEED / (2 * math.pi))


def window(config, order, seed, speed=SPEED, n=WINDOW):
    return OuterRaceFaultSignal(config, order, seed).next_block(n, speed)


def test_b218_orders_put_7x_shaft_inside_the_bpfo_slip_band(orders):
    # The case the shaft hypothesis is for: 7 / 6.882 = 1.017 < 1.02.
    assert orders.bpfo == pytest.approx(6.88, abs=0.01)
    assert abs(7.0 / orders.bpfo - 1) < DiagnosisConfig().slip_tolerance
    assert orders.bpfo + orders.bpfi == pytest.approx(16.0, rel=1e-12)  # N = 16 balls
    assert orders.ftf * 16 == pytest.approx(orders.bpfo, rel=1e-12)


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_inner_race_fault_with_load_zone_sidebands(orders, seed):
    # Load zone of half-angle 90 deg, strikes modulated to zero outside it: the
    # envelope carries BPFI harmonics with +-1x (and more) shaft sidebands.
    x = window(inner_race_fault_config(impulse_amplitude=2.5), orders.bpfi, seed)
    d = diagnose(x, FS, SPEED, orders)
    assert d.level == 'fault' and d.fault_type == 'inner_race' and d.hypothesis == 'inner_race'
    inner = d.result('inner_race')
    assert inner.margin >= 1
    # Carriers and sidebands: more lines found than the 3 carriers alone.
    assert inner.lines_found > 3, inner
    assert abs(d.frequency_error) < FREQUENCY_TOLERANCE
    assert d.predicted_frequency == pytest.approx(orders.bpfi * SPEED / (2 * math.pi))
    # Not an outer-race fault, and no size (the model's defect is on the outer race).
    assert d.result('outer_race').margin < 1
    assert d.size_estimate is None and 'outer-race' in d.size_note
    assert d.dominance > 1


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_rolling_element_fault_with_cage_sidebands(orders, seed):
    x = window(
        rolling_element_fault_config(orders.ftf, impulse_amplitude=2.5), 2 * orders.bsf, seed
    )
    d = diagnose(x, FS, SPEED, orders)
    assert d.level == 'fault' and d.fault_type == 'rolling_element', d.message
    assert abs(d.frequency_error) < BALL_FREQUENCY_TOLERANCE
    assert d.result('outer_race').margin < 1 and d.result('inner_race').margin < 1


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_shaft_harmonics_only_are_not_a_bearing_fault(orders, seed):
    # A shaft-locked rub once per revolution: envelope lines at every shaft order,
    # 7x (in the BPFO slip band), 9x (in the BPFI one: 8.94-9.30) and their
    # harmonics among them.
    x = window(FaultSignalConfig(slip_jitter=0.0, impulse_amplitude=2.5), 1.0, seed)
    d = diagnose(x, FS, SPEED, orders)
    assert d.fault_type == 'none' and d.level == 'ok', d.message
    assert d.result('shaft').margin >= 1
    assert 'shaft-related lines' in d.message
    # The race hypotheses that would have matched integer orders say what explained them.
    assert d.result('inner_race').explained_by == 'shaft'


def test_a_7x_line_alone_does_not_raise_an_outer_race_fault(orders):
    # Strikes locked at exactly 7 per revolution (e.g. a 7-vane impeller): lines at
    # 7x, 14x, 21x -- inside the BPFO slip bands of all three harmonics -- and nothing
    # else at a non-integer order to support a bearing fault.
    x = window(FaultSignalConfig(slip_jitter=0.0, impulse_amplitude=2.5), 7.0, 4)
    d = diagnose(x, FS, SPEED, orders)
    assert d.fault_type == 'none' and d.level == 'ok', d.message
    assert d.result('outer_race').explained_by == 'shaft'
    # ... while the same strikes at the BPFO order, 1.7 % away, are one.
    x = window(FaultSignalConfig(slip_jitter=0.0, impulse_amplitude=2.5), orders.bpfo, 4)
    assert diagnose(x, FS, SPEED, orders).fault_type == 'outer_race'


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_bpfo_line_next_to_a_dominant_bpfi_is_an_inner_race_fault(orders, seed):
    # A weak outer-race train (A / sigma = 1.6) beside a strong inner-race fault.
    weak = window(FaultSignalConfig(impulse_amplitude=0.8), orders.bpfo, seed)
    strong = window(
        inner_race_fault_config(impulse_amplitude=6.0, noise_rms=0.0, unbalance_amplitude=0.0),
        orders.bpfi,
        seed + 100,
    )
    d = diagnose(weak + strong, FS, SPEED, orders)
    assert d.fault_type == 'inner_race', d.message
    # The BPFO family is weaker than the BPFI family and does not raise its fault.
    assert d.result('outer_race').margin < d.result('inner_race').margin
    assert d.dominance > 1


@pytest.mark.parametrize('seed', [1, 2])
def test_outer_race_fault_is_outer_race_among_all_hypotheses(model, orders, seed):
    x = window(FaultSignalConfig(), orders.bpfo, seed)
    d = diagnose(x, FS, SPEED, orders)
    assert d.fault_type == 'outer_race' and d.hypothesis == 'outer_race'
    assert abs(d.frequency_error) < FREQUENCY_TOLERANCE
    assert d.harmonics_found == 3 and d.dominance > 1
    # The other families stay below their thresholds once the BPFO family is
    # explained (its 4th harmonic, 27.5, lies in BPFI's third slip band).
    assert all(h.margin < 1 for h in d.hypotheses if h.name not in ('outer_race', 'shaft'))


def test_healthy_windows_raise_no_fault_of_any_type(orders):
    seeds = 40
    verdicts = [
        diagnose(
            window(FaultSignalConfig(defect_enabled=False), orders.bpfo, 5000 + s),
            FS,
            SPEED,
            orders,
        )
        for s in range(seeds)
    ]
    # Design: 0.5 % per window over all types; over 40 windows that allows 0.2
    # alarms, i.e. none (calibration: none in 1000 windows of 6 conditions).
    assert sum(d.level == 'fault' for d in verdicts) <= DESIGN_FALSE_ALARM_RATE * seeds
    assert all(d.fault_type == 'none' for d in verdicts)
    # Each indicator sits near its noise level (calibration means 1.73-1.88, sd
    # 0.13-0.24: the mean of 40 has sd < 0.04, so 0.25 is > 6 sd).
    means = {
        name: np.mean([d.result(name).indicator for d in verdicts])
        for name in ('outer_race', 'inner_race', 'rolling_element', 'shaft')
    }
    assert means['outer_race'] == pytest.approx(1.88, abs=0.25), means
    assert means['inner_race'] == pytest.approx(1.78, abs=0.25), means
    assert means['rolling_element'] == pytest.approx(1.79, abs=0.25), means
    assert means['shaft'] == pytest.approx(1.80, abs=0.25), means


# --- an alpha = 0 bearing at the MFPT rig's rates ---

MFPT_FS = 48828.0  # [Hz]
MFPT_SHAFT = 25.0 * 2 * math.pi  # [rad/s]
#: The MFPT rig bearing: 8 balls of 0.235 in on a 1.245 in pitch, 0 deg; its
#: published factors are BPFO 3.245 and BPFI 4.755 x shaft.
MFPT_GAMMA = 0.235 / 1.245
MFPT = FaultOrders(
    bpfo=4 * (1 - MFPT_GAMMA),
    bpfi=4 * (1 + MFPT_GAMMA),
    bsf=1.245 / (2 * 0.235) * (1 - MFPT_GAMMA**2),
    ftf=(1 - MFPT_GAMMA) / 2,
    contact_angle=0.0,
)


def mfpt_window(config, order, seed, n=int(MFPT_FS)):
    config = FaultSignalConfig(
        **{
            **{f: getattr(config, f) for f in config.__dataclass_fields__},
            'sample_rate': MFPT_FS,
            'resonance_frequency': 10000.0,
            'unbalance_reference_speed': MFPT_SHAFT,
        }
    )
    return OuterRaceFaultSignal(config, order, seed).next_block(n, MFPT_SHAFT)


def test_mfpt_like_orders_match_the_published_factors():
    # The published factors to their 3 decimals.
    assert MFPT.bpfo == pytest.approx(3.245, abs=5e-4)
    assert MFPT.bpfi == pytest.approx(4.755, abs=5e-4)


@pytest.mark.parametrize('seed', [1, 2])
def test_alpha_zero_bearing_inner_and_outer_race_at_48_kHz(seed):
    inner = diagnose(
        mfpt_window(inner_race_fault_config(impulse_amplitude=2.5), MFPT.bpfi, seed),
        MFPT_FS,
        MFPT_SHAFT,
        MFPT,
    )
    assert inner.fault_type == 'inner_race', inner.message
    outer = diagnose(
        mfpt_window(FaultSignalConfig(), MFPT.bpfo * 0.99, seed), MFPT_FS, MFPT_SHAFT, MFPT
    )
    assert outer.fault_type == 'outer_race', outer.message
    # The target: the matched BPFO within 2 % of the published 3.245 x shaft.
    assert outer.matched_frequency / (3.245 * 25.0) == pytest.approx(1.0, abs=0.02)
    healthy = diagnose(
        mfpt_window(FaultSignalConfig(defect_enabled=False), MFPT.bpfo, seed),
        MFPT_FS,
        MFPT_SHAFT,
        MFPT,
    )
    assert healthy.fault_type == 'none' and healthy.level == 'ok'


# --- orders, outputs, configuration ---


def test_kinematic_orders_at_the_free_contact_angle(model):
    kinematic = FaultOrders.from_bearing(model.bearing)
    assert kinematic.contact_angle == model.bearing.free_contact_angle
    assert 'free contact angle' in kinematic.source
    # BPFO + BPFI = N for any contact angle; FTF = BPFO / N.
    n = model.bearing.ball_count
    assert kinematic.bpfo + kinematic.bpfi == pytest.approx(n, rel=1e-12)
    assert kinematic.ftf * n == pytest.approx(kinematic.bpfo, rel=1e-12)
    d = diagnose(window(FaultSignalConfig(), kinematic.bpfo, 1), FS, SPEED, kinematic)
    assert d.fault_type == 'outer_race' and 'free contact angle' in d.message


def test_a_bare_bpfo_order_tests_only_outer_race_and_shaft(orders):
    d = diagnose(window(FaultSignalConfig(), orders.bpfo, 1), FS, SPEED, orders.bpfo)
    assert [h.name for h in d.hypotheses] == ['outer_race', 'shaft']
    assert d.fault_type == 'outer_race' and 'only the outer-race hypothesis' in d.message


def test_fault_record_carries_type_and_indicators(orders):
    x = window(inner_race_fault_config(impulse_amplitude=2.5), orders.bpfi, 1)
    d = diagnose(x, FS, SPEED, orders)
    names, values = fault_record(d)
    record = dict(zip(names, values, strict=True))
    assert record['fault_type'] == FAULT_TYPE_CODES['inner_race'] == 2.0
    assert FAULT_TYPES[int(record['fault_type'])] == 'inner_race'
    for name in ('outer_race', 'inner_race', 'rolling_element', 'shaft'):
        assert record[f'indicator_{name}'] == pytest.approx(d.result(name).indicator)
    assert record['kinematic_frequencies'] == 0.0


@pytest.mark.parametrize(
    'key, value',
    [
        ('inner_race_threshold', 1.0),
        ('rolling_element_threshold', 'high'),
        ('shaft_threshold', -2.0),
        ('rolling_element_slip_tolerance', 0.5),
        ('line_frequency', -50.0),
    ],
)
def test_bad_hypothesis_config_names_the_key(key, value):
    with pytest.raises(ConfigError) as info:
        DiagnosisConfig(**{key: value})
    assert info.value.key == key


# --- size estimate: step-like entries, resolution ---


def spall_window(model, orders, theta_b, seed, fs=FS, **config):
    mapping = PassageTimeModel.from_model(model)
    fraction = mapping.effective_length(theta_b) * model.bearing.ball_count / (2 * math.pi)
    signal = OuterRaceFaultSignal(
        FaultSignalConfig(sample_rate=fs, spall_pitch_fraction=fraction, **config),
        orders.bpfo,
        seed,
    )
    return signal.next_block(int(fs), SPEED), mapping


@pytest.mark.parametrize('rise_ms', [0.1, 0.3])
@pytest.mark.parametrize('theta_deg', [2.0, 4.0])
def test_size_of_a_spall_with_a_step_like_entry(model, orders, rise_ms, theta_deg):
    # The entry spread over 0.1-0.3 ms (2-6 samples) instead of an impulse.
    theta_b = math.radians(theta_deg)
    x, mapping = spall_window(model, orders, theta_b, 21, entry_rise_time=rise_ms * 1e-3)
    d = diagnose(x, FS, SPEED, orders, defect_passage_time=mapping)
    assert d.fault_type == 'outer_race' and d.size_estimate is not None, d.size_note
    # Honest: the error within the stated (~95 %) uncertainty ...
    assert abs(d.size_estimate - theta_b) <= d.size_uncertainty
    # ... and the uncertainty still useful (a few samples of timing at most).
    assert d.size_uncertainty < 0.25 * theta_b


@pytest.mark.parametrize('rise_ms', [0.0, 0.3])
def test_no_size_when_the_spall_is_not_resolvable_at_12_kHz(model, orders, rise_ms):
    # 1.3 deg (a 0.5 mm spall on a ~23 mm raceway radius) at 2000 rpm lasts
    # 0.25 ms: 3 samples at 12 kHz, below the 6-sample limit.
    fs = 12000.0
    theta_b = math.radians(1.3)
    x, mapping = spall_window(
        model,
        orders,
        theta_b,
        22,
        fs=fs,
        resonance_frequency=3000.0,
        entry_rise_time=rise_ms * 1e-3,
    )
    assert mapping(theta_b, SPEED) * fs < 6
    d = diagnose(x, fs, SPEED, orders, defect_passage_time=mapping)
    assert d.fault_type == 'outer_race'
    assert d.size_estimate is None and d.size_uncertainty is None
    assert 'not resolvable' in d.size_note and '12000 Hz' in d.size_note, d.size_note


def test_mains_lines_explained_when_the_line_frequency_is_given():
    # Envelope lines at 120, 240, 360 Hz (2 x 60 Hz mains pickup; the MFPT
    # baselines show 120 and 360 Hz): 0.95 % above BPFI = 118.9 Hz of the
    # alpha = 0 bearing at 25 Hz, inside its slip band, without shaft sidebands.
    x = mfpt_window(FaultSignalConfig(slip_jitter=0.0, impulse_amplitude=1.5), 120.0 / 25.0, 3)
    unexplained = diagnose(x, MFPT_FS, MFPT_SHAFT, MFPT)
    assert unexplained.fault_type == 'inner_race', unexplained.message
    explained = diagnose(x, MFPT_FS, MFPT_SHAFT, MFPT, DiagnosisConfig(line_frequency=60.0))
    assert explained.fault_type == 'none', explained.message
    assert explained.result('inner_race').explained_by == 'line frequency'
    # A real inner-race fault keeps its type: its load-zone sidebands are not mains lines.
    fault = mfpt_window(inner_race_fault_config(impulse_amplitude=2.5), MFPT.bpfi * 0.99, 3)
    d = diagnose(fault, MFPT_FS, MFPT_SHAFT, MFPT, DiagnosisConfig(line_frequency=60.0))
    assert d.fault_type == 'inner_race', d.message


def test_no_line_frequency_scores_as_one_whose_lines_lie_beyond_the_spectrum():
    """Without a line frequency no line is explained as mains: the verdict is that of a line
    frequency whose first multiple lies past the spectrum (every line bin False), which takes
    the line-frequency tests that score_hypotheses skips without one.
    """
    for x, orders in (
        (mfpt_window(FaultSignalConfig(slip_jitter=0.0, impulse_amplitude=1.5), 4.8, 3), MFPT),
        (mfpt_window(inner_race_fault_config(impulse_amplitude=2.5), MFPT.bpfi * 0.99, 3), MFPT),
        (mfpt_window(FaultSignalConfig(impulse_amplitude=0.0), 4.8, 5), MFPT),
    ):
        config = DiagnosisConfig()
        d = diagnose(x, MFPT_FS, MFPT_SHAFT, orders, config)
        f = d.spectrum.frequency / d.shaft_frequency
        step, amplitude = f[1] - f[0], d.spectrum.amplitude
        pattern_list = hypotheses.patterns(orders, config)
        half = hypotheses.FLOOR_HALF_WIDTH * min(
            p.fundamental for p in pattern_list if p.name != 'shaft'
        )
        args = (step, amplitude, pattern_list, config.thresholds(), half, config)
        beyond = 2 * len(amplitude) * step
        assert hypotheses.score_hypotheses(*args) == hypotheses.score_hypotheses(
            *args, line_order=beyond
        )


def test_no_size_from_the_shoulder_of_wide_events(model, orders):
    # One wide, rough event per passage (white noise under a power profile of 13
    # samples: 5 strong, 3 at 0.3, 5 strong): whitening leaves it wide, and the
    # autocorrelation of its power has a local maximum at ~7 samples on the
    # shoulder of the zero-lag peak, past the 6-sample minimum lag, without a dip
    # between (without that check it was sized 1.84 deg). It is no entry/exit
    # pair; on the MFPT outer-race records such shoulders at 0.13 ms were sized
    # ~0.5 deg.
    rng = np.random.default_rng(24)
    x = 0.05 * rng.standard_normal(WINDOW)
    profile = np.sqrt([1.0] * 5 + [0.3] * 3 + [1.0] * 5)
    period = FS / (orders.bpfo * SPEED / (2 * math.pi))
    for start in np.arange(10.0, WINDOW - 30, period):
        k = int(round(start))
        x[k : k + len(profile)] += 2.0 * profile * rng.standard_normal(len(profile))
    d = diagnose(x, FS, SPEED, orders, defect_passage_time=PassageTimeModel.from_model(model))
    assert d.fault_type == 'outer_race', d.message
    assert d.size_estimate is None and 'not separated' in d.size_note, d.size_note
