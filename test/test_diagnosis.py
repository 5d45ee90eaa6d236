"""
Tests of acbb_ros.diagnosis.fault: envelope analysis, kurtogram, order tracking, fault decision,
defect size.

Real signal processing on generated signals (acbb_ros.sim.vibration): a signal
with a closed-form squared envelope (amplitude modulation); defect signals of
b218 at the model's predicted ball-pass order; healthy signals over many seeds
for the false-alarm rate; a speed ramp; spall entry/exit events for the size.
Every tolerance says why it is that value.
"""

import math

import numpy as np
import pytest

from acbb_ros.cli.main import load_model
from acbb_ros.model.defect import Defect
from acbb_ros.diagnosis.fault import (
    DESIGN_FALSE_ALARM_RATE,
    SIZE_MIN_LAG_SAMPLES,
    Diagnosis,
    DiagnosisConfig,
    PassageTimeModel,
    diagnose,
    envelope_spectrum,
    fast_kurtogram,
    order_track,
    shaft_revolutions,
)
from acbb_ros.errors import ConfigError
from acbb_ros.model.signature import defect_signature
from acbb_ros.model.solver import Load
from acbb_ros.sim.vibration import FaultSignalConfig, OuterRaceFaultSignal
from acbb_ros.units import RPM

FS = 20000.0  # [Hz]
SPEED = 2000.0 * RPM  # the paper's operating point [rad/s]
PAPER_LOAD = Load(fx=200.0, fy=200.0, fz=1000.0)
WINDOW = int(FS)  # 1 s windows: 1 Hz bins, 229 ball passages at 2000 rpm
SEEDS = 40  # per population (healthy / faulty) in the rate test
# The SNR the hit rate is stated for: ring-down amplitude A over broadband
# noise rms sigma, A / sigma = 2 (6 dB), a fifth of the rig's default 10
# (20 dB). Below ~1.4 the kurtogram starts to lose the resonance in 1 s of
# 20 kHz noise (benchmarks/detection_figures.py: hit rate against SNR).
WEAK_AMPLITUDE = 1.0
STATED_HIT_RATE = 0.95
# Matched-frequency error allowed (relative); see the detection test.
FREQUENCY_TOLERANCE = 0.005


@pytest.fixture(scope='module')
def model():
    return load_model('b218', 'config/defects/fig14.yaml')


@pytest.fixture(scope='module')
def order(model):
    """BPFO / f_shaft from the model's loaded contact angle at the paper's operating point."""
    solution = model.solve(PAPER_LOAD, SPEED)
    assert solution.converged
    return solution.frequencies.bpfo / (SPEED / (2 * math.pi))


def fault_window(order, seed, speed=SPEED, n=WINDOW, **config):
    return OuterRaceFaultSignal(FaultSignalConfig(**config), order, seed).next_block(n, speed)


# --- envelope spectrum ------------------------------------------------------------------------


@pytest.mark.parametrize('band', [(2500.0, 3500.0), None])
def test_envelope_spectrum_of_am_signal_has_theory_lines(band):
    # x = (1 + m cos(2 pi fm t)) cos(2 pi fc t): its squared envelope is
    # (1 + m cos)^2 = 1 + m^2/2 + 2m cos(2 pi fm t) + (m^2/2) cos(4 pi fm t), so
    # lines at fm (amplitude 2m) and 2 fm (m^2 / 2), nothing at 3 fm or above.
    fc, fm, m = 3000.0, 50.0, 0.5
    t = np.arange(WINDOW) / FS
    x = (1 + m * np.cos(2 * np.pi * fm * t)) * np.cos(2 * np.pi * fc * t)
    spectrum = envelope_spectrum(x, FS, band)
    f, a = spectrum.frequency, spectrum.amplitude

    def line(freq):
        return a[np.argmin(np.abs(f - freq))]

    # fm sits on a bin (1 Hz bins), so the Hann window has no scalloping loss;
    # what is left is the filter's start/end transient (~ 1 ms of 1 s) under the
    # Hann taper, far below 0.5 %.
    assert line(fm) == pytest.approx(2 * m, rel=5e-3)
    assert line(2 * fm) == pytest.approx(m**2 / 2, rel=5e-3)
    assert line(2 * fm) / line(fm) == pytest.approx(m / 4, rel=5e-3)
    # No third harmonic: its bin is leakage only (Hann sidelobes < -31 dB of
    # the neighbouring lines, 100 Hz = 100 bins away: far below 1e-3).
    assert line(3 * fm) < 1e-3
    # The two theory lines are the two largest of the spectrum (DC removed).
    top = np.sort(f[np.argsort(a)[-6:]])
    assert set(np.round(top)) <= {fm - 1, fm, fm + 1, 2 * fm - 1, 2 * fm, 2 * fm + 1}
    assert spectrum.band == (band if band is not None else (0.0, FS / 2))


# --- kurtogram ------------------------------------------------------------------------------


@pytest.mark.parametrize('resonance', [4000.0, 6500.0])
def test_kurtogram_picks_a_band_containing_the_resonance(order, resonance):
    # A weak fault (A / sigma = 2), so the noise matters and the choice is not
    # trivial: the whole band (0..fs/2) must not win.
    x = fault_window(order, 3, impulse_amplitude=1.0, resonance_frequency=resonance)
    band, kurtosis_map = fast_kurtogram(x, FS, min_bandwidth=920.0)
    assert band[0] <= resonance <= band[1]
    assert band[1] - band[0] < FS / 2
    assert band[1] - band[0] >= 920.0
    assert kurtosis_map.levels[:4] == pytest.approx([0.0, 1.0, math.log2(3), 2.0])


def test_kurtogram_of_gaussian_noise_is_near_zero():
    # The spectral kurtosis of a complex Gaussian envelope is 0; its estimate
    # <p^2> / <p>^2 - 2 from m independent bins (p = |c|^2 exponential) has sd
    # 2 / sqrt(m) by the delta method (var(p^2 - 4p) = 20 - 32 + 16 = 4); 5 sd
    # keeps a false failure below 1e-5 over the ~200 bands.
    x = np.random.default_rng(7).standard_normal(WINDOW)
    _, kurtosis_map = fast_kurtogram(x, FS)
    for edges, values in zip(kurtosis_map.band_edges, kurtosis_map.kurtosis, strict=True):
        bins = (edges[1] - edges[0]) / (FS / WINDOW)
        assert np.all(np.abs(values) < 5 * 2 / math.sqrt(bins))


# --- order tracking ------------------------------------------------------------------------------


def test_order_track_makes_an_angle_locked_tone_a_pure_tone():
    # A component locked to the shaft angle, cos(2 pi q theta) with theta the
    # shaft angle in revolutions, becomes cos(2 pi q k / spr) in the angle
    # domain whatever the speed. The spline runs through the time samples, >= 64
    # per cycle (fs / (7.5 x 41.7 Hz)): interior error ~ (2 pi / 64)^4 / 384
    # ~ 2.4e-7, a few times more at the ends (not-a-knot); 1e-5 holds both. The
    # trapezoidal angle is exact for a linear ramp.
    q = 7.5
    speed = np.linspace(1500, 2500, WINDOW) * RPM
    theta = shaft_revolutions(speed, FS)
    x = np.cos(2 * np.pi * q * theta)
    y, spr = order_track(x, FS, speed)
    assert spr == math.ceil(FS / (1500 * RPM / (2 * math.pi)))  # 800 per rev at 1500 rpm
    k = np.arange(len(y))
    inside = ~np.isnan(y)
    assert inside.sum() >= len(y) - 1
    assert np.max(np.abs(y[inside] - np.cos(2 * np.pi * q * k[inside] / spr))) < 1e-5


def test_order_track_rejects_a_stopped_shaft():
    with pytest.raises(ValueError, match='shaft_speed'):
        order_track(np.ones(WINDOW), FS, np.zeros(WINDOW))


# --- detection -----------------------------------------------------------------------------------


def test_defect_is_detected_at_the_predicted_frequency(order):
    d = diagnose(fault_window(order, 1), FS, SPEED, order)
    assert isinstance(d, Diagnosis)
    assert d.assessed and d.level == 'fault' and d.harmonics_found == 3
    assert d.predicted_frequency == pytest.approx(order * SPEED / (2 * math.pi))
    # Within the slip band by construction; measured: the 1 Hz bins (0.44 %)
    # are refined by a log-parabola fit over 3 harmonics, and the random-walk
    # slip (1 % per interval) moves the mean rate over 229 passages.
    # benchmarks/detection_figures.py: |error| median 0.06 %, max 0.27 % over
    # 530 windows; 0.5 % is above that max.
    assert abs(d.frequency_error) < FREQUENCY_TOLERANCE, d.frequency_error
    assert not d.order_tracked  # constant speed: 'auto' does not track
    assert d.band[0] < 4000.0 < d.band[1]  # the generator's resonance
    assert d.band_choice == 'kurtogram' and d.band_kurtosis > 0
    assert 'fault' in d.message


@pytest.mark.parametrize('slip', [-0.01, -0.018])
def test_slip_below_the_kinematic_bpfo_is_matched_and_measured(order, slip):
    # Real BPFO runs 1-2 % below the kinematic one: generate at (1 + slip) x order.
    x = OuterRaceFaultSignal(FaultSignalConfig(), order * (1 + slip), 2).next_block(WINDOW, SPEED)
    d = diagnose(x, FS, SPEED, order)
    assert d.level == 'fault' and d.harmonics_found == 3
    # The same 0.5 % as above (measured |error - slip| max 0.22 % over 100).
    assert d.frequency_error == pytest.approx(slip, abs=FREQUENCY_TOLERANCE)


def test_false_alarm_rate_and_hit_rate(order):
    healthy = [
        diagnose(fault_window(order, 1000 + s, defect_enabled=False), FS, SPEED, order)
        for s in range(SEEDS)
    ]
    faulty = [
        diagnose(fault_window(order, 2000 + s, impulse_amplitude=WEAK_AMPLITUDE), FS, SPEED, order)
        for s in range(SEEDS)
    ]
    false_alarms = sum(d.level == 'fault' for d in healthy)
    hits = sum(d.level == 'fault' for d in faulty)
    # The stated rate is 0.5 % per window; over 40 windows that allows 0.2
    # alarms, i.e. none (the calibration saw 0 in 1000 steady windows).
    assert false_alarms <= DESIGN_FALSE_ALARM_RATE * SEEDS, [d.indicator for d in healthy]
    assert hits >= STATED_HIT_RATE * SEEDS, sorted(d.indicator for d in faulty)
    # Sanity of the indicator scale: noise sits near 2 (mean over 1000 seeds
    # 1.93, sd 0.25; the mean of 40 has sd 0.04, so 0.2 is 5 sd).
    assert np.mean([d.indicator for d in healthy]) == pytest.approx(1.93, abs=0.2)
    # A matched frequency exactly when some harmonic stood above its floor.
    assert all((d.matched_frequency is None) == (d.harmonics_found == 0) for d in healthy + faulty)


def test_speed_ramp_is_found_with_order_tracking_only(order):
    speed = np.linspace(1500, 2500, WINDOW) * RPM
    x = fault_window(order, 4, speed=speed)
    tracked = diagnose(x, FS, speed, order)  # 'auto'
    untracked = diagnose(x, FS, speed, order, DiagnosisConfig(order_tracking=False))
    assert tracked.order_tracked and not untracked.order_tracked
    assert tracked.level == 'fault' and tracked.harmonics_found == 3
    # predicted and matched at the window's mean speed (2000 rpm); the same
    # 0.5 % as at constant speed (the order axis has the same resolution).
    assert tracked.predicted_frequency == pytest.approx(
        order * 2000 * RPM / (2 * math.pi), rel=1e-9
    )
    assert abs(tracked.frequency_error) < FREQUENCY_TOLERANCE
    # Without tracking the lines smear over +-25 % of BPFO: at most one
    # harmonic stands out and the indicator falls by an order of magnitude
    # (measured 70 -> 7); a factor 5 is the claim.
    assert untracked.harmonics_found <= 1
    assert untracked.indicator < tracked.indicator / 5


def test_overlapping_ring_downs_fall_back_to_the_wide_band(order):
    # At 6000 rpm the impacts come every 1.45 ms and each ring-down lasts
    # ~0.8 ms (1 / (zeta w_n)): the resonance band is barely more impulsive
    # than noise, the kurtogram's best band is not significant and the wide
    # band (above the minimum width) is used -- where the fault is plain.
    speed = 6000 * RPM
    x = fault_window(order, 8, speed=speed, impulse_amplitude=1.0, unbalance_reference_speed=speed)
    d = diagnose(x, FS, speed, order)
    assert d.band_choice == 'wide' and d.band[1] == FS / 2
    # The squared envelope of one ring-down, exp(-2 zeta w_n t), has a
    # spectrum falling as 1 / sqrt(1 + (f / 400 Hz)^2): the third harmonic,
    # 2065 Hz, keeps 0.19 / 0.50 ~ 40 % of the first's amplitude, in the wide
    # band's extra noise, and may sink into the floor.
    assert d.level == 'fault' and d.harmonics_found >= 2
    healthy = diagnose(fault_window(order, 8, defect_enabled=False), FS, SPEED, order)
    assert healthy.band_choice == 'wide' and healthy.level == 'ok'


def test_short_window_is_not_assessed(order):
    d = diagnose(fault_window(order, 5, n=400), FS, SPEED, order)  # 20 ms: 4.6 passages
    assert not d.assessed and d.level == 'ok' and 'not assessed' in d.message


def test_signature_correlation(model, order):
    signature = defect_signature(model, PAPER_LOAD, SPEED)
    x = fault_window(order, 6)
    with_signature = diagnose(x, FS, SPEED, order, signature=signature)
    assert diagnose(x, FS, SPEED, order).signature_correlation is None
    # Both the measured envelope harmonics (a ring-down's squared envelope
    # falls off with frequency) and the stiffness harmonics fall with k, so
    # the correlation is positive.
    assert 0 < with_signature.signature_correlation <= 1


# --- defect size ---------------------------------------------------------------------------------


def entry_exit_window(model, order, theta_b, seed, speed=SPEED, n=WINDOW, **config):
    """Spall of angular length theta_b: entry and exit events one passage time apart."""
    mapping = PassageTimeModel.from_model(model)
    # The generator separates entry and exit by a fraction of the ball-pass
    # period. A ball crosses theta_eff at the real cage speed, which also sets
    # the ball-pass period, so the fraction is theta_eff N / (2 pi) whatever
    # the speed or the slip.
    fraction = mapping.effective_length(theta_b) * model.bearing.ball_count / (2 * math.pi)
    signal = OuterRaceFaultSignal(
        FaultSignalConfig(spall_pitch_fraction=fraction, **config), order, seed
    )
    return signal.next_block(n, speed), mapping


def test_passage_time_model_matches_the_spec(model):
    # docs/model.md §6: b218 at 2000 rpm, one passage over 2 deg lasts 0.386 ms.
    mapping = PassageTimeModel.from_model(model)
    assert mapping(math.radians(2.0), SPEED) == pytest.approx(0.386e-3, abs=0.5e-6)


@pytest.mark.parametrize('theta_deg, rpm', [(4.0, 2000.0), (2.0, 1000.0), (6.0, 3000.0)])
def test_size_estimate_within_its_uncertainty(model, order, theta_deg, rpm):
    theta_b = math.radians(theta_deg)
    x, mapping = entry_exit_window(model, order, theta_b, 11, speed=rpm * RPM)
    d = diagnose(x, FS, rpm * RPM, order, defect_passage_time=mapping)
    assert d.level == 'fault'
    assert d.size_estimate is not None, d.size_note
    assert abs(d.size_estimate - theta_b) <= d.size_uncertainty
    # A useful estimate: the uncertainty is one sample of timing at most
    # (x 2 coverage / sqrt(12) ~ 0.58 sample), i.e. a small part of theta_b.
    assert d.size_uncertainty < 0.1 * theta_b
    assert d.passage_time == pytest.approx(mapping(theta_b, rpm * RPM), abs=1 / FS)


def test_size_estimate_through_a_speed_ramp(model, order):
    # Order tracked: the entry/exit lag is constant in shaft angle.
    theta_b = math.radians(4.0)
    speed = np.linspace(1500, 2500, WINDOW) * RPM
    x, mapping = entry_exit_window(model, order, theta_b, 12, speed=speed)
    d = diagnose(x, FS, speed, order, defect_passage_time=mapping)
    assert d.order_tracked and d.size_estimate is not None, d.size_note
    assert abs(d.size_estimate - theta_b) <= d.size_uncertainty


def test_no_size_without_entry_exit_events(model, order):
    mapping = PassageTimeModel.from_model(model)
    single = diagnose(fault_window(order, 13), FS, SPEED, order, defect_passage_time=mapping)
    assert (
        single.level == 'fault'
        and single.size_estimate is None
        and single.size_uncertainty is None
    )
    assert 'no resolvable entry/exit events' in single.size_note
    unmapped = diagnose(fault_window(order, 13), FS, SPEED, order)
    assert unmapped.size_estimate is None and 'defect_passage_time' in unmapped.size_note
    healthy = diagnose(
        fault_window(order, 13, defect_enabled=False),
        FS,
        SPEED,
        order,
        defect_passage_time=mapping,
    )
    assert healthy.size_estimate is None and 'no fault' in healthy.size_note


def test_no_size_when_events_are_closer_than_the_resolution(model, order):
    # 2 deg at 3000 rpm: 0.257 ms = 5.1 samples, below the 6-sample limit.
    theta_b = math.radians(2.0)
    assert PassageTimeModel.from_model(model)(theta_b, 3000 * RPM) * FS < SIZE_MIN_LAG_SAMPLES
    x, mapping = entry_exit_window(model, order, theta_b, 14, speed=3000 * RPM)
    d = diagnose(x, FS, 3000 * RPM, order, defect_passage_time=mapping)
    assert d.level == 'fault' and d.size_estimate is None
    assert 'closer than the shortest resolvable lag' in d.size_note


def test_no_size_when_the_passage_time_does_not_depend_on_the_length(model, order):
    # The paper's Fig. 22 defect (a = 0.02 mm, theta_b = 2 deg) deflected by
    # 1 deg > alpha_gamma = 0.44 deg: the track crosses only the long sides,
    # theta_eff = a / (Ro sin 1 deg) = 0.889 deg whatever theta_b.
    defect = Defect(
        center_azimuth=math.radians(270.0),
        axial_width=0.02e-3,
        angular_length=math.radians(2.0),
        depth=0.05e-3,
        deflection=math.radians(1.0),
    )
    mapping = PassageTimeModel.from_bearing(model.bearing, defect)
    assert math.degrees(mapping.effective_length(math.radians(2.0))) == pytest.approx(
        0.889, abs=1e-3
    )
    # 0.889 deg at 800 rpm lasts 0.43 ms = 8.6 samples: resolvable.
    fraction = (
        mapping.effective_length(math.radians(2.0))
        / mapping.cage_speed_ratio
        * order
        / (2 * math.pi)
    )
    x = OuterRaceFaultSignal(
        FaultSignalConfig(spall_pitch_fraction=fraction), order, 15
    ).next_block(WINDOW, 800 * RPM)
    d = diagnose(x, FS, 800 * RPM, order, defect_passage_time=mapping)
    assert d.passage_time is not None and d.size_estimate is None
    assert 'long sides' in d.size_note, d.size_note


# --- configuration -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    'key, value',
    [
        ('band', 'spectral'),
        ('band', (5000.0, 1000.0)),
        ('band', (1.0, 2.0, 3.0)),
        ('kurtogram_levels', 0),
        ('order_tracking', 'yes'),
        ('speed_variation_tolerance', 0.0),
        ('samples_per_revolution', 4),
        ('harmonics', 0),
        ('slip_tolerance', 0.5),
        ('threshold', 0.5),
        ('warn_fraction', 1.5),
        ('harmonic_threshold', 'high'),
        ('signature_dof', 'w'),
    ],
)
def test_bad_config_names_the_key(key, value):
    with pytest.raises(ConfigError) as info:
        DiagnosisConfig(**{key: value})
    assert info.value.key == key and str(info.value).startswith(key)


def test_config_from_mapping():
    config = DiagnosisConfig.from_mapping({'band': [3000, 5000], 'harmonics': 4})
    assert config.band == (3000.0, 5000.0) and config.harmonics == 4
    with pytest.raises(ConfigError) as info:
        DiagnosisConfig.from_mapping({'treshold': 3.0})
    assert info.value.key == 'treshold'
    with pytest.raises(ConfigError) as info:
        DiagnosisConfig.from_mapping({'slip_tolerance': -1}, source='monitor.yaml')
    assert info.value.key == 'slip_tolerance' and 'monitor.yaml' in str(info.value)


def test_fixed_band_above_nyquist_names_the_key(order):
    with pytest.raises(ConfigError) as info:
        diagnose(
            fault_window(order, 1), FS, SPEED, order, DiagnosisConfig(band=(12000.0, 15000.0))
        )
    assert info.value.key == 'band'


def test_bad_input_raises(order):
    with pytest.raises(ValueError, match='shaft_speed'):
        diagnose(np.zeros(WINDOW), FS, np.zeros(10), order)
    with pytest.raises(ValueError, match='predicted_order'):
        diagnose(np.zeros(WINDOW), FS, SPEED, -1.0)
    with pytest.raises(ValueError, match='signal'):
        diagnose(np.full(WINDOW, np.nan), FS, SPEED, order)


def test_size_estimate_is_not_biased_by_cage_slip(model, order):
    """The balls run 1.5 % slower than the kinematics say: the size comes from the matched BPFO."""
    theta_b = math.radians(4.0)
    slipping = order * 0.985
    x, mapping = entry_exit_window(model, slipping, theta_b, seed=7)
    d = diagnose(x, FS, SPEED, order, defect_passage_time=mapping)
    assert d.level == 'fault' and d.size_estimate is not None, d.size_note
    # Mapped at the nominal cage speed the estimate would read 1.5 % long (0.06 deg);
    # from the matched BPFO it is within the timing resolution (~0.01 deg here).
    assert abs(d.size_estimate - theta_b) < 0.005 * theta_b
