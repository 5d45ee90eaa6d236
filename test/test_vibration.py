"""
Tests of acbb_ros.sim.vibration: the synthetic outer-race-fault accelerometer signal.

Four kinds: a reference ring-down against its closed form; invariants of the
stream (seed reproducibility, any partition into blocks gives the same
samples); statistics of the impact train against the kinematics (rate =
BPFO, slip jitter, speed ramp); and a real diagnosis on the generated signal
(squared-envelope spectrum of the band around the resonance, Randall &
Antoni, MSSP 25 (2011), section 3.3) that must find BPFO and its harmonics
for a faulty bearing and nothing for a healthy one.
"""

import math

import numpy as np
import pytest
from scipy import signal

from acbb_ros.model.bearing import load_bearing
from acbb_ros.model.kinematics import defect_frequencies
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.sim.vibration import FaultSignalConfig, OuterRaceFaultSignal
from acbb_ros.units import RPM

FS = 20000.0  # [Hz]
SPEED = 2000.0 * RPM  # the paper's operating point [rad/s]
PAPER_LOAD = Load(fx=200.0, fy=200.0, fz=1000.0)

# Quiet signal: only the ring-downs, so samples can be compared with a formula.
QUIET = dict(noise_rms=0.0, unbalance_amplitude=0.0)


@pytest.fixture(scope='module')
def bpfo_order():
    """BPFO / f_shaft of b218 at 2000 rpm and the paper's load (loaded contact angle)."""
    bearing = load_bearing('b218')
    solution = BearingModel(bearing).solve(PAPER_LOAD, SPEED)
    assert solution.converged
    # At 1 rev/s the BPFO in Hz is the order.
    return defect_frequencies(bearing, 2 * math.pi, solution.loaded_contact_angle).bpfo


def squared_envelope_spectrum(x, fs, centre, bandwidth):
    """Squared-envelope spectrum of x band-passed around ``centre`` [Hz]: (freqs [Hz], power)."""
    sos = signal.butter(
        4, [centre - bandwidth / 2, centre + bandwidth / 2], btype='bandpass', fs=fs, output='sos'
    )
    envelope = np.abs(signal.hilbert(signal.sosfiltfilt(sos, x))) ** 2
    envelope -= envelope.mean()
    power = np.abs(np.fft.rfft(envelope * np.hanning(len(envelope)))) ** 2
    return np.fft.rfftfreq(len(envelope), 1 / fs), power


def line_to_floor_ratios(freqs, power, line, harmonics=(1, 2, 3)):
    """Peak power within +-1 Hz of each harmonic of ``line`` over the median of 20-1000 Hz off the
    lines.
    """
    off_line = (freqs > 20) & (freqs < 1000)
    for k in range(1, 5):
        off_line &= np.abs(freqs - k * line) > 5
    floor = np.median(power[off_line])
    return [power[np.abs(freqs - k * line) <= 1.0].max() / floor for k in harmonics]


def test_the_order_is_the_kinematic_one(bpfo_order):
    # b218: 16 balls, D/Dm = 0.1774, loaded contact angle ~37.9 deg at this
    # point, so N/2 (1 - gamma cos a) = 6.88 (the solver's own frequencies
    # give the same BPFO at the shaft speed).
    assert bpfo_order == pytest.approx(6.88, abs=0.01)


# --- reference: one ring-down ---------------------------------------------------------
def test_a_single_impact_is_a_decaying_sinusoid_from_its_subsample_time():
    config = FaultSignalConfig(**QUIET, slip_jitter=0.0)
    stream = OuterRaceFaultSignal(config, 1.0, seed=4)
    # 0.5 rev/s x order 1: one passage every 2 s, so the first 0.1 s holds at
    # most one impact (the first threshold is uniform in (0, 1] passages).
    x = stream.next_block(int(2.2 * FS), math.pi)
    (t_impact,) = stream.impact_times[stream.impact_times < 1.9]
    t = np.arange(len(x)) / FS
    tau = t - t_impact
    wn = 2 * math.pi * config.resonance_frequency
    expected = np.where(
        tau >= 0,
        config.impulse_amplitude
        * np.exp(-config.damping_ratio * wn * tau)
        * np.sin(wn * math.sqrt(1 - config.damping_ratio**2) * tau),
        0.0,
    )
    # Only the truncation of the tail (1e-6 of the amplitude) separates them.
    window = t < 1.9
    np.testing.assert_allclose(
        x[window], expected[window], rtol=0, atol=2e-6 * config.impulse_amplitude
    )
    assert np.max(np.abs(x)) > 0.5 * config.impulse_amplitude


# --- invariants of the stream ------------------------------------------------------------
def test_same_seed_same_signal_other_seed_other_signal(bpfo_order):
    config = FaultSignalConfig()
    a = OuterRaceFaultSignal(config, bpfo_order, seed=7).next_block(5000, SPEED)
    b = OuterRaceFaultSignal(config, bpfo_order, seed=7).next_block(5000, SPEED)
    c = OuterRaceFaultSignal(config, bpfo_order, seed=8).next_block(5000, SPEED)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.mark.parametrize('sizes', [[1000] * 10, [1, 999, 3000, 0, 17, 5983]])
def test_any_partition_into_blocks_gives_the_same_samples(bpfo_order, sizes):
    config = FaultSignalConfig(amplitude_jitter=0.1, amplitude_modulation_depth=0.3)
    # A ramp, so that the per-sample speed and both phases matter at the cuts.
    speed = np.linspace(500 * RPM, 3000 * RPM, sum(sizes))
    whole_stream = OuterRaceFaultSignal(config, bpfo_order, seed=11)
    whole = whole_stream.next_block(len(speed), speed)
    pieces_stream = OuterRaceFaultSignal(config, bpfo_order, seed=11)
    cuts = np.cumsum([0] + sizes)
    pieces = np.concatenate(
        [pieces_stream.next_block(b - a, speed[a:b]) for a, b in zip(cuts, cuts[1:], strict=False)]
    )
    # The same operations in the same order: equal up to rounding (the
    # ring-down sums are accumulated per block; 1e-12 m/s^2 is 1e4 ulp of the
    # 5 m/s^2 amplitude and 1e-12 of it).
    np.testing.assert_allclose(pieces, whole, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(pieces_stream.impact_times, whole_stream.impact_times)
    # The test means something only if ring-downs really straddle some cuts.
    positions = whole_stream.impact_times * FS
    tail = config.ringdown_samples
    straddling = [
        cut for cut in cuts[1:-1] if np.any((positions < cut) & (positions > cut - tail))
    ]
    assert straddling


def test_ringing_continues_into_the_next_block(bpfo_order):
    stream = OuterRaceFaultSignal(FaultSignalConfig(**QUIET), bpfo_order, seed=2)
    first = stream.next_block(1000, SPEED)
    second = stream.next_block(200, SPEED)
    last_impact = stream.impact_times[stream.impact_times < 1000 / FS][-1]
    assert first.size == 1000 and second.size == 200
    # An impact in the last few ms of block 1 still rings at the start of block 2.
    assert 1000 / FS - last_impact < 0.005
    assert np.max(np.abs(second[:20])) > 1e-3 * stream.config.impulse_amplitude


def test_a_float_speed_equals_a_constant_array(bpfo_order):
    config = FaultSignalConfig()
    a = OuterRaceFaultSignal(config, bpfo_order, seed=1).next_block(3000, SPEED)
    b = OuterRaceFaultSignal(config, bpfo_order, seed=1).next_block(3000, np.full(3000, SPEED))
    np.testing.assert_array_equal(a, b)


def test_the_direction_of_rotation_does_not_change_the_impacts(bpfo_order):
    config = FaultSignalConfig(**QUIET)
    forward = OuterRaceFaultSignal(config, bpfo_order, seed=5)
    backward = OuterRaceFaultSignal(config, bpfo_order, seed=5)
    np.testing.assert_array_equal(
        forward.next_block(4000, SPEED), backward.next_block(4000, -SPEED)
    )
    np.testing.assert_array_equal(forward.impact_times, backward.impact_times)


def test_no_impacts_at_standstill(bpfo_order):
    stream = OuterRaceFaultSignal(FaultSignalConfig(), bpfo_order, seed=1)
    x = stream.next_block(20000, 0.0)
    assert stream.impact_count == 0
    # At rest the 1x term vanishes too (it scales with speed squared): noise only.
    assert np.std(x) == pytest.approx(stream.config.noise_rms, rel=0.05)


# --- the impact train against the kinematics -------------------------------------------
@pytest.mark.parametrize('jitter', [0.0, 0.01, 0.02])
def test_impact_rate_is_bpfo_within_the_slip_jitter(bpfo_order, jitter):
    stream = OuterRaceFaultSignal(FaultSignalConfig(slip_jitter=jitter), bpfo_order, seed=3)
    for _ in range(200):  # 10 s in 20 blocks/s
        stream.next_block(1000, SPEED)
    intervals = np.diff(stream.impact_times)
    bpfo = bpfo_order * SPEED / (2 * math.pi)  # ~229 Hz
    n = len(intervals)
    assert stream.impact_count == pytest.approx(10.0 * bpfo, abs=2 + 5 * jitter * math.sqrt(n))
    # The mean of n random-walk steps is off by jitter/sqrt(n) (1 sigma);
    # 5 sigma, plus 1e-9 for the sub-sample interpolation's rounding.
    assert np.mean(intervals) * bpfo == pytest.approx(1.0, abs=5 * jitter / math.sqrt(n) + 1e-9)
    # The relative rms of the intervals is the jitter (its estimate from
    # n ~ 2300 intervals has a relative standard error 1/sqrt(2n) = 1.5 %).
    assert np.std(intervals) * bpfo == pytest.approx(jitter, rel=0.1, abs=1e-9)


def test_a_speed_ramp_gives_impacts_whose_rate_follows_the_speed(bpfo_order):
    jitter = 0.01
    stream = OuterRaceFaultSignal(FaultSignalConfig(slip_jitter=jitter), bpfo_order, seed=9)
    block, duration = 1000, 10.0
    t = np.arange(int(duration * FS)) / FS
    speed = (500 + (3000 - 500) * t / duration) * RPM  # 500 -> 3000 rpm
    for start in range(0, len(t), block):
        stream.next_block(block, speed[start : start + block])
    times = stream.impact_times
    midpoints = 0.5 * (times[1:] + times[:-1])
    measured_rate = 1 / np.diff(times)
    expected_rate = bpfo_order * np.interp(midpoints, t, speed) / (2 * math.pi)
    relative = measured_rate / expected_rate - 1
    # Each interval scatters by the jitter (1 % rms) around the local rate;
    # the speed changes by < 0.06 % within one interval, far less.
    assert np.sqrt(np.mean(relative**2)) == pytest.approx(jitter, rel=0.15)
    assert abs(np.mean(relative)) < 5 * jitter / math.sqrt(len(relative))
    # Early (slow) and late (fast) impacts alike follow the local rate, which
    # grows six-fold over the ramp.
    for window in (midpoints < 1, midpoints > duration - 1):
        assert np.mean(measured_rate[window]) / np.mean(expected_rate[window]) == pytest.approx(
            1.0, abs=5 * jitter / math.sqrt(np.sum(window))
        )
    assert expected_rate[-1] / expected_rate[0] > 5.5
    # The number of impacts is the passage phase: order x shaft revolutions.
    revolutions = np.sum(speed) / FS / (2 * math.pi)
    assert stream.impact_count == pytest.approx(
        bpfo_order * revolutions, abs=2 + 5 * jitter * math.sqrt(stream.impact_count)
    )


def test_updating_the_order_changes_the_rate_from_the_next_block(bpfo_order):
    stream = OuterRaceFaultSignal(FaultSignalConfig(slip_jitter=0.0), bpfo_order, seed=1)
    stream.next_block(20000, SPEED)
    stream.bpfo_per_shaft_hz = 2 * bpfo_order
    stream.next_block(20000, SPEED)
    intervals = np.diff(stream.impact_times)
    times = stream.impact_times[1:]
    bpfo = bpfo_order * SPEED / (2 * math.pi)
    np.testing.assert_allclose(intervals[times < 1.0] * bpfo, 1.0, rtol=1e-9)
    np.testing.assert_allclose(intervals[times > 1.01] * 2 * bpfo, 1.0, rtol=1e-9)


def test_impact_history_keeps_the_latest_only(bpfo_order):
    stream = OuterRaceFaultSignal(FaultSignalConfig(), bpfo_order, seed=1, impact_history=10)
    stream.next_block(20000, SPEED)
    assert stream.impact_count > 200
    assert len(stream.impact_times) == 10
    assert stream.impact_times[-1] < 1.0 and np.all(np.diff(stream.impact_times) > 0)


# --- diagnosis on the generated signal ---------------------------------------------------
@pytest.mark.parametrize('seed', [0, 1, 2])
@pytest.mark.parametrize(
    'levels',
    [
        dict(),  # defaults: impacts visible in the raw signal
        dict(
            impulse_amplitude=1.5, noise_rms=1.0
        ),  # buried: kurtosis ~ 0, only the envelope shows it
    ],
    ids=['default', 'buried'],
)
def test_squared_envelope_spectrum_shows_bpfo_and_harmonics(bpfo_order, seed, levels):
    config = FaultSignalConfig(**levels)
    x = OuterRaceFaultSignal(config, bpfo_order, seed=seed).next_block(int(2 * FS), SPEED)
    freqs, power = squared_envelope_spectrum(x, FS, config.resonance_frequency, 2000.0)
    bpfo = bpfo_order * SPEED / (2 * math.pi)
    # Off the lines the envelope spectrum of noise has exponentially
    # distributed bins: P(bin > 20 x median) = 2^-20 ~ 1e-6, so a ratio of 20
    # is a line; the buried case measures 37-390 at k = 1..3.
    assert min(line_to_floor_ratios(freqs, power, bpfo)) > 20
    # ... and it is the strongest line of the band, within the 0.5 Hz bins.
    band = (freqs > 20) & (freqs < 1000)
    assert freqs[band][np.argmax(power[band])] == pytest.approx(bpfo, abs=1.0)


@pytest.mark.parametrize('seed', [0, 1, 2])
@pytest.mark.parametrize(
    'healthy',
    [dict(defect_enabled=False), dict(impulse_amplitude=0.0)],
    ids=['disabled', 'zero-amplitude'],
)
def test_a_healthy_signal_has_no_impacts_and_no_envelope_line(bpfo_order, seed, healthy):
    config = FaultSignalConfig(**healthy)
    stream = OuterRaceFaultSignal(config, bpfo_order, seed=seed)
    x = stream.next_block(int(2 * FS), SPEED)
    assert stream.impact_count == 0 and stream.impact_times.size == 0
    freqs, power = squared_envelope_spectrum(x, FS, config.resonance_frequency, 2000.0)
    bpfo = bpfo_order * SPEED / (2 * math.pi)
    # The largest of the 5 bins in +-1 Hz of each would-be line exceeds 20 x
    # median with probability 5 x 2^-20: never, for these fixed seeds.
    assert max(line_to_floor_ratios(freqs, power, bpfo)) < 20


def test_healthy_signal_is_unbalance_plus_noise():
    config = FaultSignalConfig(
        defect_enabled=False, noise_rms=0.0, unbalance_amplitude=0.3, unbalance_phase=0.4
    )
    x = OuterRaceFaultSignal(config, 6.88, seed=1).next_block(int(FS), 2 * SPEED)
    # 1x at twice the reference speed: four times the amplitude (w^2 scaling).
    t = np.arange(len(x)) / FS
    np.testing.assert_allclose(x, 4 * 0.3 * np.cos(2 * SPEED * t + 0.4), rtol=0, atol=1e-9)
    noisy = OuterRaceFaultSignal(
        FaultSignalConfig(defect_enabled=False, unbalance_amplitude=0.0), 6.88, seed=1
    ).next_block(int(FS), SPEED)
    # The rms of 20000 normal draws is within 1.5 % (3 sigma of 0.5 %).
    assert np.std(noisy) == pytest.approx(0.5, rel=0.015)


# --- validation -------------------------------------------------------------------------
@pytest.mark.parametrize(
    'field, value',
    [
        ('sample_rate', 0.0),
        ('resonance_frequency', 10000.0),
        ('resonance_frequency', -1.0),
        ('damping_ratio', 0.0),
        ('damping_ratio', 1.0),
        ('impulse_amplitude', -1.0),
        ('slip_jitter', -0.01),
        ('slip_jitter', 0.5),
        ('amplitude_jitter', -0.1),
        ('amplitude_modulation_depth', 1.5),
        ('unbalance_amplitude', -1.0),
        ('unbalance_reference_speed', 0.0),
        ('noise_rms', -0.1),
        ('noise_rms', float('nan')),
        ('noise_rms', 'loud'),
        ('noise_rms', True),
        ('defect_enabled', 'yes'),
    ],
)
def test_impossible_configuration_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        FaultSignalConfig(**{field: value})


@pytest.mark.parametrize('order', [0.0, -1.0, float('inf'), 'x'])
def test_impossible_order_raises(order):
    with pytest.raises(ValueError, match='bpfo_per_shaft_hz'):
        OuterRaceFaultSignal(FaultSignalConfig(), order)


def test_bad_block_arguments_raise(bpfo_order):
    stream = OuterRaceFaultSignal(FaultSignalConfig(), bpfo_order)
    with pytest.raises(ValueError, match='n_samples'):
        stream.next_block(-1, SPEED)
    with pytest.raises(ValueError, match='shaft_speed_rad_s'):
        stream.next_block(10, np.zeros(9))
    with pytest.raises(ValueError, match='shaft_speed_rad_s'):
        stream.next_block(2, [1.0, float('nan')])
    assert stream.next_block(0, SPEED).shape == (0,)


# --- spall entry and exit events (spall_pitch_fraction) ---------------------------------------


def test_zero_spall_fraction_is_the_single_impact_stream(bpfo_order):
    # The option is off by default and, when off, leaves the stream as it was:
    # the same samples bit for bit and the same impact times.
    plain = OuterRaceFaultSignal(FaultSignalConfig(), bpfo_order, 21)
    explicit = OuterRaceFaultSignal(FaultSignalConfig(spall_pitch_fraction=0.0), bpfo_order, 21)
    assert np.array_equal(plain.next_block(5000, SPEED), explicit.next_block(5000, SPEED))
    assert np.array_equal(plain.impact_times, explicit.impact_times)
    assert len(explicit.entry_times) == 0


def test_spall_entry_and_exit_are_one_passage_fraction_apart(bpfo_order):
    # At constant speed the exit follows its entry by fraction / BPFO exactly
    # (both crossings are interpolated linearly in a linear phase: rounding
    # only, 1e-9 s). Through a ramp the separation follows the speed at the
    # event: fraction / (order x f_shaft(t)), to within the speed change over
    # one separation (< 0.1 % here).
    fraction = 0.1778  # the fig14 spall: theta_eff N / (2 pi) = 4 deg x 16 / 360
    bpfo = bpfo_order * SPEED / (2 * math.pi)
    stream = OuterRaceFaultSignal(
        FaultSignalConfig(spall_pitch_fraction=fraction, **QUIET), bpfo_order, 22
    )
    stream.next_block(int(FS), SPEED)
    entries, exits = stream.entry_times, stream.impact_times
    assert len(entries) == len(exits) or len(entries) == len(exits) + 1
    assert np.allclose(exits - entries[: len(exits)], fraction / bpfo, atol=1e-9)
    ramp = np.linspace(1500, 2500, int(FS)) * RPM
    stream = OuterRaceFaultSignal(
        FaultSignalConfig(spall_pitch_fraction=fraction, **QUIET), bpfo_order, 23
    )
    stream.next_block(int(FS), ramp)
    entries, exits = stream.entry_times, stream.impact_times
    shaft_hz = np.interp(entries, np.arange(int(FS)) / FS, ramp) / (2 * math.pi)
    assert np.allclose(
        exits - entries[: len(exits)], fraction / (bpfo_order * shaft_hz[: len(exits)]), rtol=1e-3
    )


def test_spall_stream_is_block_partition_invariant(bpfo_order):
    # A pending exit is carried across a block boundary: any partition gives
    # the same samples to rounding (1e-12 of the 5 m/s^2 ring-downs).
    config = FaultSignalConfig(spall_pitch_fraction=0.3, entry_amplitude_ratio=0.7)
    whole = OuterRaceFaultSignal(config, bpfo_order, 24).next_block(6000, SPEED)
    pieces = OuterRaceFaultSignal(config, bpfo_order, 24)
    parts = [pieces.next_block(size, SPEED) for size in (1, 7, 300, 1000, 13, 4679)]
    assert np.allclose(np.concatenate(parts), whole, atol=1e-12)


def test_spall_entry_amplitude(bpfo_order):
    # The entry rings with ratio x A: on a quiet signal its Hilbert envelope
    # times exp(zeta w_n tau) (the decay undone) is that amplitude. Read
    # between 3 samples after the onset (the envelope of a ring-down that
    # starts at sin(0) = 0 needs a few samples) and half-way to the exit; the
    # Hilbert transform of a block-limited ring-down errs by < 1 % there.
    config = FaultSignalConfig(spall_pitch_fraction=0.25, entry_amplitude_ratio=0.4, **QUIET)
    stream = OuterRaceFaultSignal(config, bpfo_order, 25)
    x = stream.next_block(int(FS) // 10, SPEED)
    envelope = np.abs(signal.hilbert(x))
    entry, exit_ = stream.entry_times[0], stream.impact_times[0]
    k = np.arange(int(entry * FS) + 3, int(entry * FS) + int((exit_ - entry) * FS) // 2)
    decay = config.damping_ratio * 2 * math.pi * config.resonance_frequency
    amplitude = np.median(envelope[k] * np.exp(decay * (k / FS - entry)))
    assert amplitude == pytest.approx(0.4 * config.impulse_amplitude, rel=0.01)


@pytest.mark.parametrize(
    'name, value',
    [
        ('spall_pitch_fraction', 0.5),
        ('spall_pitch_fraction', -0.1),
        ('entry_amplitude_ratio', -1.0),
    ],
)
def test_spall_config_is_validated(name, value):
    with pytest.raises(ValueError, match=f'FaultSignalConfig.{name}'):
        FaultSignalConfig(**{name: value})
