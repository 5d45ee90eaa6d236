"""
Streaming synthetic accelerometer signal of a bearing with an outer-race defect.

A localized spall on the (fixed) outer race is struck once per ball passage.
Each strike excites a structural resonance between the contact and the
sensor, so the signal is a train of decaying sinusoids ("ring-downs") at the
ball-pass rate, on top of a shaft-rate (1x, unbalance) component and Gaussian
broadband noise -- the classic model behind envelope analysis (Randall &
Antoni, "Rolling element bearing diagnostics -- A tutorial", MSSP 25, 2011).

Signal, sample by sample (sample rate fs, sample k at t_k = k / fs)::

    a(t) = sum_i A_i r(t - t_i) + U (w/w_ref)^2 cos(theta(t) + phi_U) + n(t)
    r(tau) = exp(-zeta w_n tau) sin(w_d tau)  for tau >= 0, 0 before,
    w_n = 2 pi f_n,  w_d = w_n sqrt(1 - zeta^2)

* **Passage phase.** p(t) counts ball passages over the defect. Between two
  samples it grows linearly at ``order * |w_k| / (2 pi)`` passages per second
  (``order`` = BPFO / shaft frequency, from the bearing model, ``w_k`` the
  shaft speed at sample k), so a speed ramp changes the rate smoothly. An
  impact happens when p crosses the next threshold; its time t_i is
  interpolated between samples (sub-sample resolution).
* **Slip.** Successive thresholds are 1 + s e_i apart (e_i standard normal,
  truncated to keep the step above ``MIN_INTERVAL_FACTOR``): a random walk,
  as the cage slip it models accumulates. ``slip_jitter`` s is the relative
  rms of each inter-impact interval at constant speed.
* **Amplitude.** A_i = A M(q theta(t_i) + phi_m) (1 + j g_i): a
  constant impulse amplitude A by default (right for a fixed outer-race
  defect, which always sits in the same place of the load zone), an optional
  modulation M of depth m at q times the shaft rate and an optional random
  per-impact spread j (g_i standard normal). Amplitudes are clipped at zero.
  M(psi) = 1 + m cos(psi) by default (q = 1: a rotating unbalance load
  sweeping past an outer-race defect); with a load-zone half-angle psi_l > 0,
  M(psi) = 1 - m + m (1 - (1 - cos psi) / (1 - cos psi_l))^1.5 inside
  |psi| < psi_l and 1 - m outside -- the Stribeck/Harris ball-load
  distribution under a radial load, which a defect carried round by the shaft
  (inner race, q = 1) or by the cage (rolling element, q = FTF / f_shaft)
  passes once per turn.
* **Other defects.** The same generator makes the other fault types: an
  inner-race defect strikes at BPFI and passes the load zone once per shaft
  turn (:func:`inner_race_fault_config`); a ball defect strikes both races
  once per spin turn, i.e. at 2 x BSF, and passes the load zone once per cage
  turn (:func:`rolling_element_fault_config`); a shaft-locked rub or
  looseness strikes once per revolution without slip (order 1, jitter 0:
  envelope lines at every shaft order).
* **Step-like entry (optional).** ``entry_rise_time`` > 0 spreads the entry
  event over that time (a Hann-shaped force rate: the ball rolls off the
  edge rather than striking it), a smooth step whose excitation of the
  resonance is weak. The entry time is the centre of the step -- the ball's
  centre over the edge, half of its contact off it -- and the spall's
  passage time (hence the exit) runs from there.
* **Spall entry and exit (optional).** A spall of finite length is struck
  twice per passage: the ball drops in at its entry edge and strikes the
  exit edge one passage time theta_eff / omega_c later (docs/model.md §10.4),
  a fixed fraction ``spall_pitch_fraction`` = theta_eff N / (2 pi) of the
  ball-pass period (the defect's effective angular length over the ball
  pitch), so the events stay locked through a speed change. The entry
  event is at the passage threshold with amplitude
  ``entry_amplitude_ratio`` x A_i, the exit where p crosses the threshold
  plus that fraction, with A_i. Sawalhi & Randall (MSSP 25, 2011) find the
  entry a gentler, lower-frequency event than the exit impact; here both
  ring the same resonance and the entry is only weaker. 0 (default) keeps
  the single impact per passage, sample for sample.
* **Unbalance.** A 1x sinusoid of the shaft angle theta(t) (integrated from
  the signed speed); its amplitude scales with speed squared, as an
  unbalance force does, and equals ``unbalance_amplitude`` at
  ``unbalance_reference_speed``.
* **Noise.** White Gaussian noise of standard deviation ``noise_rms``.

Streaming: :meth:`OuterRaceFaultSignal.next_block` returns the next n
samples. Every piece of state (passage phase, shaft angle, the ring-downs
still decaying, the random streams) is carried between calls, so any
partition of a run into blocks gives the same samples up to rounding. The
impact draws and the noise come from two independent generators spawned from
the one seed, so neither depends on how the run is cut into blocks.

A healthy bearing is the same class with ``defect_enabled=False`` (or
``impulse_amplitude=0``): no impacts are generated or recorded.

Units: SI throughout -- seconds, hertz, rad/s, acceleration in m/s^2. This
module imports numpy only (no ROS).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from acbb_ros.checks import per_sample_speed
from acbb_ros.units import RPM

# A ring-down is truncated once its envelope exp(-zeta w_n tau) has fallen to
# this fraction of the impulse amplitude: 1e-6 (-120 dB) is far below any
# noise floor the signal carries, and it bounds the state kept between blocks.
RINGDOWN_TAIL_FRACTION = 1e-6
# Lower bound of the slip factor 1 + s e of one inter-impact interval: keeps
# the passage order monotonic even for an extreme draw (at s = 2 % a draw
# below 0.5 is a 25-sigma event, so the bound never shapes the statistics).
MIN_INTERVAL_FACTOR = 0.5
# Largest allowed slip jitter: beyond 20 % rms the impacts are no longer a
# train with a recognisable rate (real bearings show 1-2 %).
MAX_SLIP_JITTER = 0.2
# Largest spall fraction of the ball-pass period: below MIN_INTERVAL_FACTOR,
# so a passage's exit event always comes before the next passage's entry.
MAX_SPALL_PITCH_FRACTION = MIN_INTERVAL_FACTOR
# Sub-impulses per sample of a step-like entry's rise: 4 resolve the Hann force
# rate well below the resonance period at any sample rate the tests use.
ENTRY_SUBSTEPS = 4


def inner_race_fault_config(load_zone_half_angle=math.pi / 2, **overrides):
    """FaultSignalConfig of an inner-race defect: strikes modulated by the load zone at 1x.

    Use with the impact order BPFI / f_shaft. The defect turns with the shaft
    and passes the load zone (half-angle ``load_zone_half_angle`` [rad], 90 deg:
    a radial load with zero clearance) once per revolution, so its strikes are
    amplitude-modulated at the shaft rate (depth 1: nothing outside the zone).
    """
    values = dict(
        amplitude_modulation_depth=1.0,
        amplitude_modulation_order=1.0,
        load_zone_half_angle=load_zone_half_angle,
    )
    values.update(overrides)
    return FaultSignalConfig(**values)


def rolling_element_fault_config(ftf_order, load_zone_half_angle=math.pi / 2, **overrides):
    """FaultSignalConfig of a ball defect: strikes modulated by the load zone at the cage rate.

    Use with the impact order 2 x BSF / f_shaft (the spall meets both races once per
    spin turn). ``ftf_order`` = FTF / f_shaft [-]: the cage carries the ball through
    the load zone once per cage turn. The spin slips more than the races
    (slip jitter 2 % by default).
    """
    values = dict(
        amplitude_modulation_depth=1.0,
        amplitude_modulation_order=ftf_order,
        load_zone_half_angle=load_zone_half_angle,
        slip_jitter=0.02,
    )
    values.update(overrides)
    return FaultSignalConfig(**values)


@dataclass(frozen=True)
class FaultSignalConfig:
    """
    Parameters of the synthetic accelerometer signal, in SI units.

    Built once per sensor set-up. The constructor validates every field and
    raises ``ValueError`` naming the field for an impossible value.

    Attributes
    ----------
    sample_rate : float
        fs, sample rate of the accelerometer [Hz], > 0.
    resonance_frequency : float
        f_n, natural frequency of the structural resonance the impacts
        excite [Hz], in (0, fs/2).
    damping_ratio : float
        zeta, damping ratio of that resonance [-], in (0, 1).
    impulse_amplitude : float
        A, envelope amplitude of one ring-down at the impact [m/s^2], >= 0.
    slip_jitter : float
        s, relative rms of each inter-impact interval [-], in [0, 0.2].
    amplitude_jitter : float
        j, relative rms of the random per-impact amplitude spread [-], >= 0.
    amplitude_modulation_depth : float
        m, depth of the impulse-amplitude modulation at the shaft rate [-],
        in [0, 1]; 0 (default) for a constant amplitude.
    amplitude_modulation_phase : float
        phi_m, phase of that modulation against the shaft angle [rad].
    amplitude_modulation_order : float
        q, modulation cycles per shaft turn [-], > 0; 1 (default): shaft rate.
    load_zone_half_angle : float
        psi_l, half-angle of the load zone [rad], in [0, pi]; 0 (default):
        the cosine modulation.
    unbalance_amplitude : float
        U, amplitude of the 1x shaft-rate component at
        ``unbalance_reference_speed`` [m/s^2], >= 0.
    unbalance_reference_speed : float
        w_ref, shaft speed at which the 1x amplitude equals U [rad/s], > 0;
        it scales with (w / w_ref)^2.
    unbalance_phase : float
        phi_U, phase of the 1x component against the shaft angle [rad].
    noise_rms : float
        Standard deviation of the white Gaussian noise [m/s^2], >= 0.
    defect_enabled : bool
        False for a healthy bearing: no impacts at all.
    spall_pitch_fraction : float
        Separation of a spall's entry and exit events as a fraction of the
        ball-pass period [-] (theta_eff N / (2 pi)), in [0, 0.5); 0
        (default) for one impact per passage.
    entry_amplitude_ratio : float
        Amplitude of the entry event relative to the exit impact [-], >= 0;
        used only when ``spall_pitch_fraction`` > 0.
    entry_rise_time : float
        Duration of a step-like entry [s], >= 0; 0 (default): an impulse.

    """

    sample_rate: float = 20000.0
    resonance_frequency: float = 4000.0
    damping_ratio: float = 0.05
    impulse_amplitude: float = 5.0
    slip_jitter: float = 0.01
    amplitude_jitter: float = 0.0
    amplitude_modulation_depth: float = 0.0
    amplitude_modulation_phase: float = 0.0
    unbalance_amplitude: float = 0.2
    unbalance_reference_speed: float = 2000.0 * RPM
    unbalance_phase: float = 0.0
    noise_rms: float = 0.5
    defect_enabled: bool = True
    spall_pitch_fraction: float = 0.0
    entry_amplitude_ratio: float = 0.5
    amplitude_modulation_order: float = 1.0
    load_zone_half_angle: float = 0.0
    entry_rise_time: float = 0.0

    def __post_init__(self):
        for name in _REAL_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.floating, np.integer)
            ):
                raise ValueError(f'FaultSignalConfig.{name}: must be a real number, got {value!r}')
            if not math.isfinite(value):
                raise ValueError(f'FaultSignalConfig.{name}: must be finite, got {value!r}')
            object.__setattr__(self, name, float(value))
        if not isinstance(self.defect_enabled, (bool, np.bool_)):
            raise ValueError(
                f'FaultSignalConfig.defect_enabled: must be true or false, '
                f'got {self.defect_enabled!r}'
            )
        object.__setattr__(self, 'defect_enabled', bool(self.defect_enabled))
        problems = {
            'sample_rate': self.sample_rate <= 0 and 'must be > 0',
            'resonance_frequency': not 0 < self.resonance_frequency < self.sample_rate / 2
            and f'must be in (0, sample_rate/2 = {self.sample_rate / 2:g}) Hz',
            'damping_ratio': not 0 < self.damping_ratio < 1 and 'must be in (0, 1)',
            'impulse_amplitude': self.impulse_amplitude < 0 and 'must be >= 0',
            'slip_jitter': not 0 <= self.slip_jitter <= MAX_SLIP_JITTER
            and f'must be in [0, {MAX_SLIP_JITTER}]',
            'amplitude_jitter': self.amplitude_jitter < 0 and 'must be >= 0',
            'amplitude_modulation_depth': not 0 <= self.amplitude_modulation_depth <= 1
            and 'must be in [0, 1]',
            'unbalance_amplitude': self.unbalance_amplitude < 0 and 'must be >= 0',
            'unbalance_reference_speed': self.unbalance_reference_speed <= 0 and 'must be > 0',
            'noise_rms': self.noise_rms < 0 and 'must be >= 0',
            'spall_pitch_fraction': not 0 <= self.spall_pitch_fraction < MAX_SPALL_PITCH_FRACTION
            and f'must be in [0, {MAX_SPALL_PITCH_FRACTION})',
            'entry_amplitude_ratio': self.entry_amplitude_ratio < 0 and 'must be >= 0',
            'amplitude_modulation_order': self.amplitude_modulation_order <= 0 and 'must be > 0',
            'load_zone_half_angle': not 0 <= self.load_zone_half_angle <= math.pi
            and 'must be in [0, pi]',
            'entry_rise_time': self.entry_rise_time < 0 and 'must be >= 0',
        }
        for name, problem in problems.items():
            if problem:
                raise ValueError(
                    f'FaultSignalConfig.{name}: {problem} '
                    f'(got {getattr(self, name)!r} {_UNITS[name]})'
                )

    @property
    def has_impacts(self):
        """True when the configuration produces defect impacts at all."""
        return self.defect_enabled and self.impulse_amplitude > 0

    @property
    def ringdown_samples(self):
        """Samples after an impact over which its ring-down is evaluated [-]."""
        decay_rate = self.damping_ratio * 2 * math.pi * self.resonance_frequency  # [1/s]
        return (
            int(math.ceil(-math.log(RINGDOWN_TAIL_FRACTION) / decay_rate * self.sample_rate)) + 1
        )


_UNITS = {
    'sample_rate': 'Hz',
    'resonance_frequency': 'Hz',
    'damping_ratio': '-',
    'impulse_amplitude': 'm/s^2',
    'slip_jitter': '-',
    'amplitude_jitter': '-',
    'amplitude_modulation_depth': '-',
    'amplitude_modulation_phase': 'rad',
    'unbalance_amplitude': 'm/s^2',
    'unbalance_reference_speed': 'rad/s',
    'unbalance_phase': 'rad',
    'noise_rms': 'm/s^2',
    'spall_pitch_fraction': '-',
    'entry_amplitude_ratio': '-',
    'amplitude_modulation_order': '-',
    'load_zone_half_angle': 'rad',
    'entry_rise_time': 's',
}
_REAL_FIELDS = tuple(_UNITS)


class OuterRaceFaultSignal:
    """
    Stream of accelerometer samples of a bearing with an outer-race defect.

    Parameters
    ----------
    config : FaultSignalConfig
    bpfo_per_shaft_hz : float
        The ball-pass order BPFO / f_shaft [-] (ball passages over the defect
        per shaft revolution), > 0; the caller takes it from the bearing
        model at the operating point and may update it between blocks
        (attribute of the same name).
    seed : int or numpy.random.SeedSequence or None
        Seed of the random streams (slip, amplitude spread, noise); the same
        seed gives the same signal. None draws fresh entropy.
    impact_history : int or None, keyword-only
        Keep only the last ``impact_history`` impact times in
        :attr:`impact_times` (a stream that runs for days must not grow
        without bound); None (default) keeps them all.

    """

    def __init__(self, config, bpfo_per_shaft_hz, seed=None, *, impact_history=None):
        if not isinstance(config, FaultSignalConfig):
            raise TypeError(f'config must be a FaultSignalConfig, got {type(config).__name__}')
        if impact_history is not None and (
            isinstance(impact_history, bool)
            or not isinstance(impact_history, int)
            or impact_history < 0
        ):
            raise ValueError(
                f'impact_history: must be None or an integer >= 0, got {impact_history!r}'
            )
        self.config = config
        self.bpfo_per_shaft_hz = bpfo_per_shaft_hz
        sequence = (
            seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        )
        impact_sequence, noise_sequence = sequence.spawn(2)
        self._impact_rng = np.random.default_rng(impact_sequence)
        self._noise_rng = np.random.default_rng(noise_sequence)
        self._samples = 0  # samples generated so far (absolute index of the next one)
        self._passages = 0.0  # passage phase p at the next sample [passages]
        self._shaft_turns = 0.0  # shaft angle at the next sample [rev]
        # The first threshold is uniform in (0, 1]: the defect is somewhere
        # between two balls when the stream starts.
        self._next_threshold = 1.0 - self._impact_rng.random()
        # Ring-downs not yet finished: absolute sample position (float, sub-
        # sample) and amplitude of each, in impact order.
        self._active_positions = np.empty(0)
        self._active_amplitudes = np.empty(0)
        self._impact_times = collections.deque(maxlen=impact_history)
        self._entry_times = collections.deque(maxlen=impact_history)
        # Exit events of spall passages whose entry is scheduled but whose
        # exit threshold p has not crossed yet: (threshold, amplitude).
        self._pending_exits = collections.deque()
        self._impact_count = 0
        c = config
        self._decay_rate = c.damping_ratio * 2 * math.pi * c.resonance_frequency  # zeta w_n [1/s]
        self._damped_frequency = (
            2 * math.pi * c.resonance_frequency * math.sqrt(1 - c.damping_ratio**2)
        )
        self._ringdown_samples = c.ringdown_samples
        # A step-like entry: sub-impulses at sub-sample offsets over the rise time with
        # Hann weights summing to 1 (a smooth force step rolls off the resonance).
        self._entry_offsets = self._entry_weights = None
        if c.entry_rise_time > 0:
            count = max(2, int(math.ceil(c.entry_rise_time * c.sample_rate * ENTRY_SUBSTEPS)))
            u = (np.arange(count) + 0.5) / count
            weights = np.sin(math.pi * u) ** 2
            self._entry_offsets = u * c.entry_rise_time * c.sample_rate
            self._entry_weights = weights / weights.sum()

    # --- properties ---------------------------------------------------------------
    @property
    def bpfo_per_shaft_hz(self):
        """BPFO / shaft frequency [-] used for the passages from the next block on."""
        return self._order

    @bpfo_per_shaft_hz.setter
    def bpfo_per_shaft_hz(self, value):
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float, np.floating, np.integer))
            or not math.isfinite(value)
            or value <= 0
        ):
            raise ValueError(f'bpfo_per_shaft_hz: must be a finite number > 0, got {value!r}')
        self._order = float(value)

    @property
    def impact_times(self):
        """Times of the (kept) impacts so far [s] from the stream's first sample, ascending.

        With a spall (``spall_pitch_fraction`` > 0) these are the exit
        impacts; the entries are in :attr:`entry_times`.
        """
        return np.fromiter(self._impact_times, dtype=float, count=len(self._impact_times))

    @property
    def entry_times(self):
        """Times of the (kept) spall entry events [s], ascending; empty without a spall."""
        return np.fromiter(self._entry_times, dtype=float, count=len(self._entry_times))

    @property
    def impact_count(self):
        """Number of impacts so far, including those no longer kept [-]."""
        return self._impact_count

    @property
    def samples_generated(self):
        """Number of samples returned so far [-]."""
        return self._samples

    @property
    def time(self):
        """Time of the next sample [s] from the stream's first sample."""
        return self._samples / self.config.sample_rate

    # --- the stream ----------------------------------------------------------------
    def next_block(self, n_samples, shaft_speed_rad_s):
        """
        Generate the next ``n_samples`` samples.

        Parameters
        ----------
        n_samples : int
            Block length [-], >= 0.
        shaft_speed_rad_s : float or array_like of shape (n_samples,)
            Signed shaft (inner-ring) speed [rad/s] at each sample, or one
            value for the whole block. The passage rate uses its magnitude;
            the speed of sample k holds until sample k + 1.

        Returns
        -------
        numpy.ndarray
            Acceleration [m/s^2], shape (n_samples,), float64.

        """
        if (
            isinstance(n_samples, bool)
            or not isinstance(n_samples, (int, np.integer))
            or n_samples < 0
        ):
            raise ValueError(f'n_samples: must be an integer >= 0, got {n_samples!r}')
        n = int(n_samples)
        speed = per_sample_speed(shaft_speed_rad_s, n, 'shaft_speed_rad_s')
        c = self.config
        fs = c.sample_rate
        start = self._samples
        # Shaft angle [rev] at each sample of the block and at the next one.
        turns = np.cumsum(np.concatenate(([self._shaft_turns], speed / (2 * math.pi * fs))))
        out = np.zeros(n)
        if c.has_impacts:
            passages = np.cumsum(
                np.concatenate(
                    ([self._passages], self._order * np.abs(speed) / (2 * math.pi * fs))
                )
            )
            self._schedule_impacts(start, passages, turns)
            self._add_ringdowns(start, out)
            self._passages = float(passages[-1])
        if c.unbalance_amplitude > 0:
            scale = c.unbalance_amplitude / c.unbalance_reference_speed**2
            out += scale * speed**2 * np.cos(2 * math.pi * turns[:-1] + c.unbalance_phase)
        if c.noise_rms > 0:
            out += c.noise_rms * self._noise_rng.standard_normal(n)
        self._shaft_turns = float(turns[-1])
        self._samples = start + n
        return out

    def _schedule_impacts(self, start, passages, turns):
        """Append the impacts whose thresholds p crosses in this block to the active set."""
        c = self.config
        positions, amplitudes = [], []
        end_phase = passages[-1]
        spall = c.spall_pitch_fraction > 0
        while self._next_threshold <= end_phase:
            threshold = self._next_threshold
            position, shaft_turns = self._crossing(threshold, start, passages, turns)
            slip, spread = self._impact_rng.standard_normal(2)
            amplitude = c.impulse_amplitude * (1 + c.amplitude_jitter * spread)
            amplitude *= self._modulation(shaft_turns)
            amplitude = max(amplitude, 0.0)
            if spall:
                entry = c.entry_amplitude_ratio * amplitude
                if self._entry_weights is None:
                    positions.append(position)
                    amplitudes.append(entry)
                else:
                    positions.extend(position + self._entry_offsets)
                    amplitudes.extend(entry * self._entry_weights)
                # A step-like entry is timed at its centre (the ball's centre over the edge,
                # half of the contact off it): the spall's passage time runs from there, so
                # the exit comes half the rise later than for an impulsive entry.
                half_rise = 0.0
                if c.entry_rise_time > 0:
                    rate = np.interp(
                        position - start, np.arange(len(passages) - 1), np.diff(passages)
                    )
                    half_rise = 0.5 * c.entry_rise_time * c.sample_rate * float(rate)
                self._entry_times.append(position / c.sample_rate + 0.5 * c.entry_rise_time)
                self._pending_exits.append(
                    (threshold + half_rise + c.spall_pitch_fraction, amplitude)
                )
            else:
                positions.append(position)
                amplitudes.append(amplitude)
                self._impact_times.append(position / c.sample_rate)
                self._impact_count += 1
            self._next_threshold = threshold + max(1 + c.slip_jitter * slip, MIN_INTERVAL_FACTOR)
        while self._pending_exits and self._pending_exits[0][0] <= end_phase:
            threshold, amplitude = self._pending_exits.popleft()
            position, _ = self._crossing(threshold, start, passages, turns)
            positions.append(position)
            amplitudes.append(amplitude)
            self._impact_times.append(position / c.sample_rate)
            self._impact_count += 1
        if positions:
            self._active_positions = np.concatenate((self._active_positions, positions))
            self._active_amplitudes = np.concatenate((self._active_amplitudes, amplitudes))

    def _modulation(self, shaft_turns):
        """Amplitude factor M of an impact at ``shaft_turns`` [rev] (see the module notes)."""
        c = self.config
        m = c.amplitude_modulation_depth
        if m == 0:
            return 1.0
        psi = (
            2 * math.pi * c.amplitude_modulation_order * shaft_turns + c.amplitude_modulation_phase
        )
        if c.load_zone_half_angle == 0:
            return 1 + m * math.cos(psi)
        psi = math.remainder(psi, 2 * math.pi)
        if abs(psi) >= c.load_zone_half_angle:
            return 1 - m
        share = 1 - (1 - math.cos(psi)) / (1 - math.cos(c.load_zone_half_angle))
        return 1 - m + m * share**1.5

    @staticmethod
    def _crossing(threshold, start, passages, turns):
        """Absolute position [samples] and shaft angle [rev] where p crosses ``threshold``."""
        # First sample index k (within the block) with passages[k+1] >= threshold.
        k = int(np.searchsorted(passages, threshold, side='left')) - 1
        k = max(k, 0)
        step = passages[k + 1] - passages[k]
        fraction = (threshold - passages[k]) / step if step > 0 else 1.0
        return start + k + fraction, turns[k] + fraction * (turns[k + 1] - turns[k])

    def _add_ringdowns(self, start, out):
        """Add every active ring-down's samples in [start, start + len(out)) to ``out``."""
        n = len(out)
        if not len(self._active_positions) or n == 0:
            return
        fs = self.config.sample_rate
        length = self._ringdown_samples
        # First sample at or after each impact, relative to the block start.
        first = np.floor(self._active_positions).astype(np.int64) + 1 - start
        offsets = np.arange(length)
        index = first[:, None] + offsets[None, :]  # (impacts, length)
        tau = (index + start - self._active_positions[:, None]) / fs  # [s] since the impact
        inside = (index >= 0) & (index < n)
        values = (
            self._active_amplitudes[:, None]
            * np.exp(-self._decay_rate * tau)
            * np.sin(self._damped_frequency * tau)
        )
        out += np.bincount(index[inside], weights=values[inside], minlength=n)
        # Keep the ring-downs that continue past this block.
        alive = first + length > n
        self._active_positions = self._active_positions[alive]
        self._active_amplitudes = self._active_amplitudes[alive]
