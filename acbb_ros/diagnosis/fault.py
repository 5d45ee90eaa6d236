"""
Fault diagnosis of a measured vibration window against the model: which part, and how big.

The model predicts *where* defects show up (the characteristic orders BPFO,
BPFI, BSF, FTF / f_shaft from the loaded contact angle, and the stiffness
signature of its outer-raceway defect over one passage); this module looks for
them in an accelerometer window by the standard chain of Randall & Antoni
("Rolling element bearing diagnostics -- A tutorial", MSSP 25, 2011):

1. **Band selection** -- the impacts ring a structural resonance, so the
   fault is visible as impulsiveness in some frequency band. The band is
   either fixed or picked by :func:`fast_kurtogram` (spectral kurtosis over a
   1/3-binary tree of bands, Antoni, MSSP 21, 2007), among the bands wide
   enough to carry the highest line any hypothesis searches. When even the best band is
   not significantly impulsive (overlapping ring-downs at high speed, a weak
   fault, a healthy bearing) the widest band above that minimum width is
   used instead.
2. **Squared envelope** -- zero-phase Butterworth band-pass, Hilbert
   envelope, squared (:func:`envelope_spectrum`).
3. **Computed order tracking** -- when the speed varies within the window the
   squared envelope is resampled at uniform shaft-angle increments
   (:func:`order_track`), so the defect lines stay at the BPFO *order*.
   The band-pass and the envelope are done first, in time: the resonance is
   fixed in hertz, not in orders.
4. **Competing hypotheses** -- the envelope (order) spectrum is divided by
   one running-median noise floor and the outer-race (BPFO harmonics),
   inner-race (BPFI harmonics with +-1x sidebands), rolling-element (2 x BSF
   harmonics with +-FTF sidebands) and shaft (1x, 2x, 3x) patterns are each
   scored by the weighted mean peak-to-floor ratio of their lines at the best
   fundamental within their slip band, explaining away lines that shaft
   orders or a stronger family account for
   (:mod:`acbb_ros.diagnosis.hypotheses`). Each indicator (about 1.5-2 on
   noise) has its own threshold for the same false-alarm rate (see
   :data:`DEFAULT_THRESHOLD`); the fault type is the race hypothesis with the
   largest indicator / threshold, when that reaches 1.
5. **Defect size** (outer race) -- a spall is entered and left: two events per passage,
   separated by the passage time tau = theta_eff / omega_c (docs/model.md §10.4,
   omega_c the cage speed). The signal is whitened by linear prediction (the
   residual of an autoregressive model, which cancels the ring-downs so each
   event becomes a sharp spike: Sawalhi & Randall's AR pre-whitening); the
   autocorrelation of the residual's power has a peak at the entry-exit lag.
   tau is mapped back to the angular length theta_b with the model's
   size -> passage-time map (:class:`PassageTimeModel`), inverted
   numerically; the uncertainty is a delete-one jackknife over segments
   combined with the one-sample timing resolution and the excess width of
   a spread (step-like) entry. Entry and exit closer than
   SIZE_MIN_LAG_SAMPLES, a lag peak not separated from the events' own
   width, or segments that disagree, give no estimate and
   say why.

Everything here is pure numpy (no ROS, no scipy); SI units throughout: seconds,
hertz, rad/s, rad. Amplitudes of envelope spectra are in (signal unit)^2.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np
from numpy import fft as _fft

# numpy only: scipy.fft (which pulls in scipy.special), .signal, .interpolate, .optimize and
# .linalg cost ~0.8 s of imports (issue 11), so the Butterworth design and zero-phase filter,
# the spline, the root finder and the Toeplitz solve are numpy versions checked against
# scipy (acbb_ros/diagnosis/numerics.py), and the FFTs are numpy's (numpy 2's pocketfft,
# as fast as scipy's for these lengths).

from acbb_ros.checks import integer as _integer
from acbb_ros.checks import per_sample_speed
from acbb_ros.checks import real as _real
from acbb_ros.diagnosis.hypotheses import (
    FLOOR_HALF_WIDTH,
    FaultOrders,
    HypothesisResult,
    highest_order,
    patterns,
    score_hypotheses,
)
from acbb_ros.diagnosis.numerics import (
    CubicSpline,
    ZeroPhaseFilter,
    brentq,
    butterworth_sos,
    next_fast_len,
    solve_yule_walker,
)
from acbb_ros.errors import ConfigError
from acbb_ros.model.kinematics import nominal_cage_speed
from acbb_ros.model.defect import effective_angular_length

# --- constants (each says why its value) ---------------------------------------------

#: Order of the Butterworth band-pass (applied forward and backward, so the
#: magnitude response is that of order 8 and the phase is zero). 4 gives a
#: flat pass band and > 40 dB rejection one band width outside the band
#: without the ringing of higher orders.
BANDPASS_ORDER = 4
#: Deepest kurtogram level by default: level 6 splits 0..fs/2 into 64 bands
#: (156 Hz at 20 kHz), finer than any band that can carry 3 BPFO harmonics of a
#: bearing at speed, so the finest useful band is always in the map.
DEFAULT_KURTOGRAM_LEVELS = 6
#: Fewest FFT bins a kurtogram band may hold: the kurtosis of fewer complex
#: samples has a standard error above ~0.5 (sqrt(24 / n) for n ~ 2 x bins), too
#: noisy to rank bands; finer levels are dropped for short windows.
MIN_KURTOGRAM_BAND_BINS = 32
#: The kurtogram's best band is used only when its kurtosis stands this many
#: standard errors above 0, the standard error of Gaussian noise's estimate
#: from m bins being 2 / sqrt(m) (delta method with |c|^2 exponential; the
#: measured spread is 0.8 of it). Otherwise nothing in the window is
#: impulsive enough to choose by -- ring-downs that overlap (passage period
#: below ~2 decay times) or a weak fault -- and the widest band is used,
#: (min bandwidth, fs/2). Over ~24 eligible bands noise passes 5
#: standard errors (6 measured sd) with probability < 1e-7.
KURTOGRAM_SIGNIFICANCE = 5.0
#: A band must be at least this many times the highest searched harmonic
#: frequency wide: the squared envelope of a band of width B holds modulation
#: frequencies up to B only, and one line of margin above the last harmonic
#: keeps it clear of the band-edge roll-off.
BAND_WIDTH_HARMONIC_MARGIN = 1.0
#: Fewest ball passages a window must hold to be assessed: below ~10 periods
#: an envelope line is not narrower than the distance to its neighbours.
MIN_PASSAGES = 10
#: Outer-race indicator threshold (mean peak-to-floor ratio over the BPFO
#: harmonics), for a false-alarm rate of at most DESIGN_FALSE_ALARM_RATE per
#: window over all race hypotheses together. First calibrated on the
#: outer-race hypothesis alone (noise + 1x unbalance, b218, 20 kHz, kurtogram
#: band, 3 harmonics, 2 % slip band): 5 in 5600 windows >= 3.0, at most 0.33 %
#: in any one condition. With the common running-median floor
#: (acbb_ros.diagnosis.hypotheses) on 1000 healthy windows (b218 at 500, 2000
#: and 6000 rpm, a 1500 -> 2500 rpm ramp, 0.25 s windows, and an alpha = 0
#: MFPT-like bearing at 25 Hz and 48.8 kHz): mean 1.86, sd 0.28, max 2.85,
#: none >= 3.0; the rates are printed by benchmarks/detection_figures.py (a).
DEFAULT_THRESHOLD = 3.0
#: Thresholds of the other hypotheses, for the same false-alarm rate. The
#: inner-race and rolling-element indicators average 9 lines (3 carriers,
#: their sidebands at half weight), so on noise they scatter less: on the same
#: 1000 windows inner race mean 1.73, sd 0.19, max 2.25 (worst condition
#: 500 rpm: mean 1.55, sd 0.24); rolling element mean 1.76, sd 0.16, max 2.38.
#: 2.6 lies ~4.5 sd above the mean in the worst condition of each, as 3.0 does
#: for the outer race. The shaft indicator (3 lines, like the outer race's:
#: mean 1.79, sd 0.25, max 2.98) keeps 3.0.
DEFAULT_INNER_RACE_THRESHOLD = 2.6
DEFAULT_ROLLING_ELEMENT_THRESHOLD = 2.6
DEFAULT_SHAFT_THRESHOLD = 3.0
#: The false-alarm rate per window the default thresholds are chosen for [-]:
#: 0.5 % for 'fault' of any type (benchmarks/detection_figures.py (a) prints
#: each hypothesis' rate and the total).
DESIGN_FALSE_ALARM_RATE = 0.005
#: 'warn' from this fraction of the threshold upwards: 0.9 x 3.0 = 2.7 sits
#: near the 99.5th percentile of the healthy outer-race indicator: a healthy
#: bearing warns in ~0.5-1 % of windows, so a node should ask for persistence
#: before acting on 'warn'.
DEFAULT_WARN_FRACTION = 0.9
#: A single line counts as found when its peak is this many times the
#: local floor: for a Rayleigh-distributed noise amplitude (median 1.18 sigma)
#: P(peak > 4 x median) = exp(-(4 x 1.18)^2 / 2) ~ 1.5e-5 per bin, so even the
#: ~30 bins of the third harmonic's slip band give < 0.1 % false finds.
DEFAULT_HARMONIC_THRESHOLD = 4.0
#: Relative half-width of the rolling-element slip band [-]: the ball's spin
#: slips more than the cage (its spin axis and rolling radii change with the
#: contact angles and spin-to-roll), so BSF lines stray further from the
#: kinematic value than the race lines do.
DEFAULT_ROLLING_ELEMENT_SLIP = 0.04

#: Signature degree of freedom compared by default: 'radial' is the
#: root-sum-square of the x and y stiffness harmonics (an accelerometer on
#: the housing sees the radial motion, whatever its azimuth).
SIGNATURE_DOFS = ('radial', 'x', 'y', 'z', 'theta_x', 'theta_y')
#: Fewest harmonics a correlation is computed over: with two points a Pearson
#: correlation is +-1 whatever the data.
MIN_CORRELATION_HARMONICS = 3

#: Order of the autoregressive (linear-prediction) model whose residual
#: whitens the signal before the entry/exit events are timed: the prediction
#: error filter cancels the free ring-down of every resonance it has a pole
#: pair for, so each event becomes a spike one or two samples wide, whatever
#: the ring-downs of the events before it (Sawalhi & Randall's AR
#: pre-whitening). 32 poles hold a few structural modes and the noise shape; a
#: Yule-Walker fit of 32 coefficients on >= 10^4 samples is well conditioned.
SIZE_AR_ORDER = 32
#: Relative diagonal loading of the Yule-Walker system: keeps it solvable for
#: a band-limited signal (Toeplitz matrix nearly singular) without changing
#: the fit of a broadband one (1e-9 of the signal power).
SIZE_AR_LOADING = 1e-9
#: 3-tap smoothing of the squared residual: a whitened event is 1-2 samples
#: wide, too narrow for a stable parabolic sub-sample fit of the lag peak.
SIZE_SMOOTHING = (0.5, 1.0, 0.5)
#: Smallest entry/exit lag searched [samples at fs]: the autocorrelation of the
#: smoothed squared residual of single impacts falls to the noise level by
#: ~6 samples (measured on single-impact signals), so a shorter lag cannot be
#: told from the zero-lag peak. At 20 kHz: 0.3 ms, i.e. theta_eff ~ 1.6 deg of
#: b218 at 2000 rpm.
SIZE_MIN_LAG_SAMPLES = 6
#: ... and up to this fraction of the ball-pass period: a longer "spall" would
#: be confused with the next passage (and two balls would share it).
SIZE_MAX_PERIOD_FRACTION = 0.45
#: A lag peak is an entry/exit pair when it stands this many robust standard
#: deviations (1.4826 MAD) above the median of the autocorrelation over the
#: search range. Single-impact signals (no entry event) peak below ~5 over 40
#: seeds, entry/exit pairs of the fig14 spall at 1000-3000 rpm above ~12.
SIZE_SIGNIFICANCE = 8.0
#: Segments of the window for the delete-one jackknife of the lag.
SIZE_JACKKNIFE_SEGMENTS = 8
#: Largest jackknife standard deviation of the lag, relative to the lag, for
#: an estimate: generated entry/exit pairs give < 1 % (sub-sample timing of
#: hundreds of pairs); a lag peak that moves by more than 10 % between
#: segments is not one event pair repeated every passage (a measured 0.53 mm
#: spall, 1.3 deg, was once reported as 3.4 +- 1.8 deg from such a peak).
SIZE_MAX_RELATIVE_SPREAD = 0.10
#: Coverage factor of the stated size uncertainty (about 95 % for a normal
#: error): ``size_uncertainty`` is an expanded uncertainty, |error| <= it in
#: ~95 % of cases (checked over seeds by the benchmark).
SIZE_COVERAGE_FACTOR = 2.0
#: Relative step of the central difference used to check that the size ->
#: passage-time map still depends on the size at the estimate.
SIZE_MAP_STEP = 1e-4
#: Angular-length range the map is inverted over [rad]: (0, pi], as Defect.
SIZE_MAP_RANGE = (1e-6, math.pi)

#: The values of ``Diagnosis.level``, in increasing severity.
LEVELS = ('ok', 'warn', 'fault')
ORDER_TRACKING_CHOICES = ('auto', True, False)


# --- results ----------------------------------------------------------------------------


@dataclass(frozen=True)
class EnvelopeSpectrum:
    """
    Squared-envelope spectrum of one window.

    Attributes
    ----------
    frequency : numpy.ndarray
        (F,) frequency [Hz] (or order [-] where documented).
    amplitude : numpy.ndarray
        (F,) amplitude of the squared envelope's spectrum [(signal unit)^2]:
        a sinusoidal component c cos(2 pi f t) of the squared envelope shows
        as amplitude c at f (Hann window, coherent-gain corrected).
    band : tuple of float
        (lo, hi) band the envelope was taken in [Hz].

    """

    frequency: np.ndarray
    amplitude: np.ndarray
    band: Tuple[float, float]


@dataclass(frozen=True)
class KurtosisMap:
    """
    Spectral kurtosis of the bands of a 1/3-binary tree (the kurtogram).

    Attributes
    ----------
    levels : tuple of float
        Level of each row, log2 of its number of bands: 0, 1, 1.585, 2,
        2.585, ... (Antoni's 0, 1, 1.6, 2, 2.6, ...).
    band_edges : tuple of numpy.ndarray
        Per level, (B + 1,) band edges [Hz].
    kurtosis : tuple of numpy.ndarray
        Per level, (B,) spectral kurtosis of each band's complex envelope
        [-] (0 for Gaussian noise, -1 for a pure tone, > 0 impulsive).

    """

    levels: Tuple[float, ...]
    band_edges: Tuple[np.ndarray, ...]
    kurtosis: Tuple[np.ndarray, ...]

    def bands(self):
        """Every band as (level, lo [Hz], hi [Hz], kurtosis), flattened."""
        rows = []
        for level, edges, values in zip(self.levels, self.band_edges, self.kurtosis, strict=True):
            for i, value in enumerate(values):
                rows.append((level, float(edges[i]), float(edges[i + 1]), float(value)))
        return rows


@dataclass(frozen=True)
class Diagnosis:
    """
    Result of :func:`diagnose` for one window (SI units).

    Attributes
    ----------
    indicator : float
        Indicator of ``hypothesis``: weighted mean over its lines of the
        peak-to-noise-floor ratio of the envelope (order) spectrum at the
        best fundamental within the slip band [-], linear. About 1.5-2 on
        noise; 0 when not assessed.
    level : str
        'ok', 'warn' (the strongest race hypothesis' indicator >=
        warn_fraction x its threshold) or 'fault' (>= its threshold).
    assessed : bool
        False when the window cannot be judged (too few passages, speed
        through zero); then ``level`` is 'ok' and ``message`` says why.
    predicted_frequency : float
        Fundamental of ``hypothesis`` (BPFO, BPFI or 2 x BSF) at the window's
        mean speed [Hz] (predicted order x mean shaft frequency).
    matched_frequency : float or None
        Measured fault frequency at the mean speed [Hz] when at least one
        harmonic was found, else None.
    frequency_error : float or None
        (matched - predicted) / predicted [-].
    harmonics_found : int
        Harmonics whose peak is >= ``harmonic_threshold`` x floor.
    harmonic_amplitudes : tuple of float
        (H,) squared-envelope spectrum peak at each harmonic [(signal unit)^2].
    noise_floor : tuple of float
        (H,) local median floor at each harmonic [(signal unit)^2].
    harmonic_ratios : tuple of float
        (H,) peak / floor at each harmonic [-].
    band : tuple of float
        (lo, hi) band of the envelope [Hz].
    band_kurtosis : float or None
        Spectral kurtosis of the kurtogram's best band (also when it was not
        significant and the wide band was used), else None.
    band_choice : str
        'kurtogram', 'wide' (the kurtogram found no significantly impulsive
        band: (min bandwidth, fs/2) is used), 'fixed', or 'none' when not
        assessed.
    order_tracked : bool
        True when the envelope was resampled in the shaft-angle domain.
    shaft_frequency : float
        Mean shaft frequency over the window [Hz].
    signature_correlation : float or None
        Pearson correlation of the measured harmonic amplitudes with the
        predicted signature's harmonic amplitudes (None without a signature
        or with fewer than 3 harmonics). Meaningful only when the harmonics
        were found.
    passage_time : float or None
        Measured entry-to-exit separation at the mean speed [s].
    size_estimate : float or None
        Angular length theta_b of the defect [rad].
    size_uncertainty : float or None
        Expanded (~95 %) uncertainty of ``size_estimate`` [rad].
    size_note : str
        Why there is no size estimate ('' when there is one).
    message : str
        One line for a human.
    fault_type : str
        'none', 'outer_race', 'inner_race' or 'rolling_element': the race
        hypothesis with the largest margin (indicator / its threshold) after
        explaining away, when that margin reaches 1 (``level`` 'fault').
    hypothesis : str
        The hypothesis the frequency, harmonic and indicator fields above
        describe: the strongest race hypothesis when ``level`` is 'warn' or
        'fault', else 'outer_race' (the model's defect).
    threshold : float
        The threshold of that hypothesis [-].
    hypotheses : tuple of HypothesisResult
        Every hypothesis tested (outer race, inner race, rolling element,
        shaft; those whose orders were given).
    dominance : float or None
        Margin of the strongest race hypothesis over the next one's [-]
        (> 1; None with a single race hypothesis).
    frequency_source : str
        Where the predicted orders come from (``FaultOrders.source``).
    spectrum : EnvelopeSpectrum
        The envelope spectrum searched, its axis in Hz at the mean speed
        (orders x mean shaft frequency); excluded from repr and comparison.

    """

    indicator: float
    level: str
    assessed: bool
    predicted_frequency: float
    matched_frequency: Optional[float]
    frequency_error: Optional[float]
    harmonics_found: int
    harmonic_amplitudes: Tuple[float, ...]
    noise_floor: Tuple[float, ...]
    harmonic_ratios: Tuple[float, ...]
    band: Tuple[float, float]
    band_kurtosis: Optional[float]
    band_choice: str
    order_tracked: bool
    shaft_frequency: float
    signature_correlation: Optional[float]
    passage_time: Optional[float]
    size_estimate: Optional[float]
    size_uncertainty: Optional[float]
    size_note: str
    message: str
    fault_type: str = 'none'
    hypothesis: str = 'outer_race'
    threshold: float = DEFAULT_THRESHOLD
    hypotheses: Tuple[HypothesisResult, ...] = ()
    dominance: Optional[float] = None
    frequency_source: str = 'loaded contact angle'
    spectrum: Optional[EnvelopeSpectrum] = field(default=None, repr=False, compare=False)

    def indicators(self):
        """{hypothesis name: indicator [-]} of every hypothesis tested (empty if not assessed)."""
        return {h.name: h.indicator for h in self.hypotheses}

    def result(self, name):
        """Return the :class:`HypothesisResult` of hypothesis ``name``, or None if not tested."""
        for h in self.hypotheses:
            if h.name == name:
                return h
        return None


# --- configuration ------------------------------------------------------------------------


@dataclass(frozen=True)
class DiagnosisConfig:
    """
    What :func:`diagnose` looks for and when it raises the alarm.

    Built once per monitored bearing (node parameters or a YAML mapping via
    :meth:`from_mapping`). The constructor validates every field and raises
    :class:`~acbb_ros.errors.ConfigError` naming the key.

    Attributes
    ----------
    band : str or tuple of float
        'kurtogram' (default): the most impulsive band wide enough for the
        harmonics -- or, when no band is significantly impulsive, the widest
        band above that width (``Diagnosis.band_choice`` says which); or a
        fixed (lo, hi) band [Hz], 0 <= lo < hi (hi above fs/2 is clipped to
        fs/2).
    kurtogram_levels : int
        Deepest kurtogram level, 1..10.
    order_tracking : 'auto', True or False
        'auto' (default) resamples in the shaft-angle domain when the speed
        varies by more than ``speed_variation_tolerance`` within the window.
    speed_variation_tolerance : float or None
        Relative speed variation (max - min) / mean above which 'auto'
        order-tracks [-], in (0, 1). None (default): when the highest
        harmonic would smear over more than one frequency bin, i.e. above
        1 / (harmonics x passages in the window).
    samples_per_revolution : int or None
        Angle-domain sampling of the order tracking [1/rev], >= 16; None:
        as dense as the time sampling at the window's lowest speed.
    harmonics : int
        Number of BPFO harmonics searched, 1..20.
    slip_tolerance : float
        Relative half-width of the band around k x predicted order searched
        for harmonic k [-], in (0, 0.2]. Real BPFO sits 1-2 % below the
        kinematic one (cage slip), so 0.02 by default.
    threshold : float
        Outer-race indicator threshold [-], > 1 (the indicator of noise is ~2).
    warn_fraction : float
        'warn' from warn_fraction x threshold, in (0, 1].
    harmonic_threshold : float
        Peak-to-floor ratio above which a harmonic counts as found [-], > 1.
    signature_dof : str
        Signature stiffness harmonics compared: 'radial' (rss of x and y),
        or one of 'x', 'y', 'z', 'theta_x', 'theta_y'.
    inner_race_threshold, rolling_element_threshold, shaft_threshold : float
        Thresholds of the other hypotheses' indicators [-], > 1; the
        defaults give each the outer race's false-alarm rate.
    rolling_element_slip_tolerance : float
        Relative half-width of the 2 x BSF slip band [-], in (0, 0.2]
        (wider than the races': the ball spin slips more).
    line_frequency : float
        Electrical line frequency [Hz] (50 or 60) whose multiples, like
        integer shaft orders, explain lines that alone support a race
        hypothesis (mains pickup in the envelope); 0 (default): off.

    """

    band: object = 'kurtogram'
    kurtogram_levels: int = DEFAULT_KURTOGRAM_LEVELS
    order_tracking: object = 'auto'
    speed_variation_tolerance: Optional[float] = None
    samples_per_revolution: Optional[int] = None
    harmonics: int = 3
    slip_tolerance: float = 0.02
    threshold: float = DEFAULT_THRESHOLD
    warn_fraction: float = DEFAULT_WARN_FRACTION
    harmonic_threshold: float = DEFAULT_HARMONIC_THRESHOLD
    signature_dof: str = 'radial'
    inner_race_threshold: float = DEFAULT_INNER_RACE_THRESHOLD
    rolling_element_threshold: float = DEFAULT_ROLLING_ELEMENT_THRESHOLD
    shaft_threshold: float = DEFAULT_SHAFT_THRESHOLD
    rolling_element_slip_tolerance: float = DEFAULT_ROLLING_ELEMENT_SLIP
    line_frequency: float = 0.0

    def thresholds(self):
        """{hypothesis name: threshold [-]}."""
        return {
            'outer_race': self.threshold,
            'inner_race': self.inner_race_threshold,
            'rolling_element': self.rolling_element_threshold,
            'shaft': self.shaft_threshold,
        }

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        if isinstance(self.band, str):
            if self.band != 'kurtogram':
                raise ConfigError(
                    'band', f"must be 'kurtogram' or a (lo, hi) pair in Hz, got {self.band!r}"
                )
        else:
            set_('band', _band_pair('band', self.band))
        set_('kurtogram_levels', _integer('kurtogram_levels', self.kurtogram_levels, 1, 10))
        if self.order_tracking not in ORDER_TRACKING_CHOICES or (
            not isinstance(self.order_tracking, (bool, str))
        ):
            raise ConfigError(
                'order_tracking', f"must be 'auto', true or false, got {self.order_tracking!r}"
            )
        if self.speed_variation_tolerance is not None:
            set_(
                'speed_variation_tolerance',
                _real(
                    'speed_variation_tolerance',
                    self.speed_variation_tolerance,
                    0.0,
                    1.0,
                    open_low=True,
                    open_high=True,
                ),
            )
        if self.samples_per_revolution is not None:
            set_(
                'samples_per_revolution',
                _integer('samples_per_revolution', self.samples_per_revolution, 16, 10**7),
            )
        set_('harmonics', _integer('harmonics', self.harmonics, 1, 20))
        set_(
            'slip_tolerance', _real('slip_tolerance', self.slip_tolerance, 0.0, 0.2, open_low=True)
        )
        for name in ('threshold', 'inner_race_threshold', 'rolling_element_threshold'):
            set_(
                name,
                _real(name, getattr(self, name), 1.0, math.inf, open_low=True, open_high=True),
            )
        set_(
            'shaft_threshold',
            _real(
                'shaft_threshold',
                self.shaft_threshold,
                1.0,
                math.inf,
                open_low=True,
                open_high=True,
            ),
        )
        set_('line_frequency', _real('line_frequency', self.line_frequency, 0.0, 1000.0))
        set_(
            'rolling_element_slip_tolerance',
            _real(
                'rolling_element_slip_tolerance',
                self.rolling_element_slip_tolerance,
                0.0,
                0.2,
                open_low=True,
            ),
        )
        set_('warn_fraction', _real('warn_fraction', self.warn_fraction, 0.0, 1.0, open_low=True))
        set_(
            'harmonic_threshold',
            _real(
                'harmonic_threshold',
                self.harmonic_threshold,
                1.0,
                math.inf,
                open_low=True,
                open_high=True,
            ),
        )
        if self.signature_dof not in SIGNATURE_DOFS:
            raise ConfigError(
                'signature_dof',
                f'must be one of {", ".join(SIGNATURE_DOFS)}, got {self.signature_dof!r}',
            )

    @classmethod
    def from_mapping(cls, mapping, source=None):
        """
        Build from a {key: value} mapping (YAML, node parameters).

        Keys are the field names; unknown keys raise ``ConfigError``. A
        ``band`` of [lo, hi] is a pair in Hz.
        """
        if not isinstance(mapping, dict):
            raise ConfigError(
                '<top level>', f'must be a mapping, got {type(mapping).__name__}', source
            )
        names = [f.name for f in dataclasses.fields(cls)]
        values = {}
        for key, value in mapping.items():
            if key not in names:
                raise ConfigError(str(key), f'unknown key (allowed: {", ".join(names)})', source)
            values[key] = value
        try:
            return cls(**values)
        except ConfigError as exc:
            if source is None:
                raise
            raise ConfigError(exc.key, str(exc)[len(exc.key) + 2 :], source) from exc


def _band_pair(key, value):
    if not isinstance(value, (list, tuple, np.ndarray)) or len(value) != 2:
        raise ConfigError(key, f'must be a (lo, hi) pair in Hz, got {value!r}')
    lo, hi = (_real(key, v, 0.0, math.inf, open_high=True) for v in value)
    if not lo < hi:
        raise ConfigError(key, f'needs lo < hi, got ({lo:g}, {hi:g}) Hz')
    return (lo, hi)


# --- building blocks ------------------------------------------------------------------------


def _as_signal(signal):
    x = np.asarray(signal, dtype=float)
    if x.ndim != 1:
        raise ValueError(f'signal: must be one-dimensional, got shape {x.shape}')
    if len(x) < 2 * MIN_KURTOGRAM_BAND_BINS:
        raise ValueError(
            f'signal: needs at least {2 * MIN_KURTOGRAM_BAND_BINS} samples, got {len(x)}'
        )
    if not np.all(np.isfinite(x)):
        raise ValueError('signal: must be finite')
    return x


def _as_rate(sample_rate):
    if (
        isinstance(sample_rate, bool)
        or not isinstance(sample_rate, (int, float, np.integer, np.floating))
        or not math.isfinite(sample_rate)
        or sample_rate <= 0
    ):
        raise ValueError(f'sample_rate: must be a finite number > 0, got {sample_rate!r}')
    return float(sample_rate)


def _as_speed(shaft_speed, n):
    return np.abs(per_sample_speed(shaft_speed, n, 'shaft_speed'))


def _clip_band(band, sample_rate, key='band'):
    nyquist = sample_rate / 2
    lo, hi = float(band[0]), min(float(band[1]), nyquist)
    if not 0 <= lo < hi:
        raise ConfigError(
            key, f'({band[0]:g}, {band[1]:g}) Hz does not fit below fs/2 = {nyquist:g} Hz'
        )
    return lo, hi


def band_pass(signal, sample_rate, band):
    """
    Zero-phase Butterworth band-pass of ``signal`` in ``band`` = (lo, hi) [Hz].

    lo = 0 makes it a low-pass, hi >= fs/2 a high-pass, and both together
    the identity (mean removed). Filtered forward and backward (``sosfiltfilt``): no phase shift,
    so events keep their times.
    """
    x = np.asarray(signal, dtype=float)
    fs = _as_rate(sample_rate)
    lo, hi = _clip_band(band, fs)
    nyquist = fs / 2
    if lo <= 0 and hi >= nyquist:
        return x - x.mean()
    return _zero_phase_filter(fs, lo, hi)(x - x.mean())


#: Filter designs, windows and grids kept per (sample rate, band) or length: a monitor
#: diagnoses windows of one length at one rate, in one of a few bands, so each is designed
#: once, not once a window. Bounded so that odd lengths (tests, sweeps) cannot grow it.
DESIGN_CACHE_SIZE = 64


@functools.lru_cache(maxsize=DESIGN_CACHE_SIZE)
def _butterworth(fs, lo, hi):
    """Second-order sections of the BANDPASS_ORDER Butterworth for (lo, hi) at fs (read-only).

    lo <= 0 gives the low-pass, hi >= fs/2 the high-pass. Keyed by the float values
    themselves: another rate or band is another design.
    """
    if lo <= 0:
        sos = butterworth_sos(BANDPASS_ORDER, hi, fs, 'lowpass')
    elif hi >= fs / 2:
        sos = butterworth_sos(BANDPASS_ORDER, lo, fs, 'highpass')
    else:
        sos = butterworth_sos(BANDPASS_ORDER, (lo, hi), fs, 'bandpass')
    sos.flags.writeable = False
    return sos


@functools.lru_cache(maxsize=DESIGN_CACHE_SIZE)
def _zero_phase_filter(fs, lo, hi):
    """``sosfiltfilt`` with :func:`_butterworth`'s design, its responses kept per length."""
    return ZeroPhaseFilter(_butterworth(fs, lo, hi))


def _quadrature(x, spectrum=None):
    """
    Hilbert transform of real x: the imaginary part of its analytic signal.

    ``scipy.signal.hilbert(x, N=next_fast_len(len(x)))[:len(x)]`` is ``x + 1j h``: its
    one-sided spectrum (X_0, 2 X_k, X_{N/2}) has the real part x and, as the imaginary
    part, the real signal of spectrum -i X_k at 0 < k < N/2 (0 at DC and at fs/2). So h
    is one real inverse FFT (half the work of the complex one the analytic signal
    takes), and the real part is x itself, not its FFT round trip. ``spectrum`` may give
    ``rfft(x, n=next_fast_len(len(x)))`` when the caller has it already.
    """
    n = len(x)
    n_fft = next_fast_len(n)
    if spectrum is None:
        rotated = _fft.rfft(x, n=n_fft)
        rotated *= -1j  # its own transform: rotated in place
    else:
        rotated = spectrum * -1j
    rotated[0] = 0.0
    if n_fft % 2 == 0:
        rotated[-1] = 0.0
    return _fft.irfft(rotated, n=n_fft)[:n]


def _power(x, h):
    """|x + i h|^2 of real arrays x and h: the squared envelope, without forming x + i h."""
    power = np.square(x)
    power += np.square(h)
    return power


def squared_envelope(signal, sample_rate, band=None):
    """|analytic(band-passed signal)|^2 [(signal unit)^2], same length as ``signal``."""
    x = np.asarray(signal, dtype=float)
    fs = _as_rate(sample_rate)
    return _owned_envelope(x - x.mean() if band is None else band_pass(x, fs, band))


def _owned_envelope(x):
    """|x + i h|^2, h the Hilbert transform of a real array x the caller hands over.

    :func:`_power` of x and :func:`_quadrature`'s h, squared in place in x and h (neither
    is used afterwards: no two more arrays of the window's length).
    """
    quadrature = _quadrature(x)
    power = np.square(x, out=x)
    power += np.square(quadrature, out=quadrature)
    return power


@functools.lru_cache(maxsize=DESIGN_CACHE_SIZE)
def _hann(n):
    """(Hann window of n points, its sum), the window read-only: built once per length."""
    window = np.hanning(n)
    window.flags.writeable = False
    return window, float(window.sum())


def amplitude_spectrum(x, rate):
    """
    Hann-windowed amplitude spectrum of x sampled at ``rate`` (mean removed).

    Returns (frequency [1/unit of 1/rate], amplitude): a component
    c cos(2 pi f t) shows as c at f when f sits on a bin.
    """
    frequency, amplitude = _owned_amplitude_spectrum(np.array(x, dtype=float), rate)
    return frequency.copy(), amplitude


def _owned_amplitude_spectrum(x, rate):
    """:func:`amplitude_spectrum` of a float array x the caller hands over (mean removed).

    x is centred and windowed in place (it is not used afterwards: no copy of it), and
    the frequency axis is :func:`_frequency_axis`'s read-only one, shared between calls.
    """
    window, window_sum = _hann(len(x))
    n_fft = next_fast_len(len(x))
    x -= x.mean()
    x *= window
    amplitude = np.abs(_fft.rfft(x, n=n_fft))
    amplitude *= 2.0 / window_sum
    return _frequency_axis(n_fft, float(rate)), amplitude


@functools.lru_cache(maxsize=DESIGN_CACHE_SIZE)
def _frequency_axis(n_fft, rate):
    """``numpy.fft.rfftfreq(n_fft, 1 / rate)``, read-only: built once per length and rate."""
    frequency = _fft.rfftfreq(n_fft, 1.0 / rate)
    frequency.flags.writeable = False
    return frequency


def envelope_spectrum(signal, sample_rate, band=None):
    """
    Squared-envelope spectrum of ``signal`` in ``band``.

    Parameters
    ----------
    signal : array_like
        (n,) samples.
    sample_rate : float
        [Hz].
    band : tuple of float or None
        (lo, hi) [Hz] of the zero-phase band-pass before the envelope; None:
        the whole band 0..fs/2 (no filter).

    Returns
    -------
    EnvelopeSpectrum
        The spectrum of |analytic signal|^2 (mean removed, Hann window),
        amplitudes in (signal unit)^2.

    """
    x = _as_signal(signal)
    fs = _as_rate(sample_rate)
    used = (0.0, fs / 2) if band is None else _clip_band(band, fs)
    envelope = squared_envelope(x, fs, None if band is None else used)
    frequency, amplitude = amplitude_spectrum(envelope, fs)
    return EnvelopeSpectrum(frequency=frequency, amplitude=amplitude, band=used)


def _tree_band_counts(levels):
    """Band counts of the 1/3-binary tree down to ``levels``.

    The counts are 1, 2, 3, 4, 6, 8, 12, ..., 2^levels.
    """
    counts = [1]
    for k in range(1, levels + 1):
        counts.append(2**k)
        if k < levels:
            counts.append(3 * 2 ** (k - 1))
    return sorted(set(counts))


def fast_kurtogram(signal, sample_rate, levels=DEFAULT_KURTOGRAM_LEVELS, *, min_bandwidth=0.0):
    """
    Pick the most impulsive frequency band by spectral kurtosis.

    A frequency-domain variant of Antoni's fast kurtogram (MSSP 21, 2007):
    the same 1/3-binary tree of bands (level k: 2^k equal bands of 0..fs/2;
    between levels k and k+1: 3 x 2^(k-1) bands), but each band's complex
    envelope is obtained exactly rather than by the cascade of
    quasi-analytic filters: the FFT bins of the band, zero-padded x 2,
    inverse-transformed (a brick-wall band-pass, decimated to twice the
    band width; any length from twice the bins minus one on gives the same
    kurtosis, so a fast one is used). The spectral kurtosis of a band is that
    of its complex envelope c: SK = <|c|^4> / <|c|^2>^2 - 2 (0 for Gaussian noise). One
    forward FFT and one batched inverse FFT per level: O(n log n x levels).

    Parameters
    ----------
    signal : array_like
        (n,) samples.
    sample_rate : float
        [Hz].
    levels : int
        Deepest level (2^levels bands); levels whose bands would hold fewer
        than ``MIN_KURTOGRAM_BAND_BINS`` bins are left out.
    min_bandwidth : float, keyword-only
        Narrowest band that may be chosen [Hz] (the map still holds all).
        When no band is that wide, the whole band 0..fs/2 is chosen.

    Returns
    -------
    band : tuple of float
        (lo, hi) [Hz] of the band with the largest kurtosis.
    kurtosis_map : KurtosisMap

    """
    x = _as_signal(signal)
    fs = _as_rate(sample_rate)
    if (
        isinstance(levels, bool)
        or not isinstance(levels, (int, np.integer))
        or not 0 <= levels <= 20
    ):
        raise ValueError(f'levels: must be a whole number in [0, 20], got {levels!r}')
    centred = x - x.mean()
    # Only bins below fs/2 are used: the half spectrum of the real signal (the same values).
    best, rows, _ = _kurtogram(centred, _fft.rfft(centred), fs, levels, min_bandwidth, False)
    kurtosis_map = KurtosisMap(
        levels=tuple(r[0] for r in rows),
        band_edges=tuple(r[1] for r in rows),
        kurtosis=tuple(r[2] for r in rows),
    )
    return best[1], kurtosis_map


def _kurtogram(centred, spectrum, fs, levels, min_bandwidth, eligible_only):
    """
    Compute the rows of :func:`fast_kurtogram` from ``centred`` = x - mean and its rfft.

    Returns ((kurtosis, band) of the best eligible band, [(level, edges, kurtosis)]
    per level, the Hilbert transform of ``centred`` (:func:`_quadrature`) when level 0
    was taken from it, else None). With ``eligible_only`` the levels stop at the first
    whose bands are narrower than ``min_bandwidth``: the bands only get narrower
    further down, so none of them could be chosen, and :func:`diagnose` needs only the
    choice (half the levels and their transforms at the default depth).

    Level 0 (bins 0 .. n/2 - 1) of an even, fast length n: its complex envelope on n
    samples, ifft(X[:n/2], n), is half the analytic signal centred + i h without the DC
    bin's surplus and the fs/2 bin (which the band leaves out), i.e. ((centred + d) + i h)
    / 2 with d[m] = (X_0 - X_{n/2} (-1)^m) / n: the same samples to round-off from one real
    inverse transform (h) instead of a complex one, and h serves the envelope again.
    Other lengths take level 0 at :func:`_envelope_samples` as the other levels.
    """
    n = len(centred)
    positive = n // 2  # bins 0 .. positive - 1 span [0, fs/2)
    bin_width = fs / n
    narrowest = min(min_bandwidth, positive * bin_width)
    rows = []
    best = (-np.inf, (0.0, fs / 2))
    quadrature = None
    for count in _tree_band_counts(levels):
        width = positive // count
        if width < MIN_KURTOGRAM_BAND_BINS and count > 1:
            break
        eligible = width * bin_width >= narrowest
        if eligible_only and not eligible:
            break
        if count == 1 and n % 2 == 0 and next_fast_len(n) == n:
            quadrature = _quadrature(centred, spectrum)
            nyquist = spectrum[positive].real / n
            real = centred + spectrum[0].real / n
            real[0::2] -= nyquist
            real[1::2] += nyquist
            power = _power(real, quadrature)[None, :]
        else:
            envelope = _band_envelopes(spectrum, count, width)
            power = _power(envelope.real, envelope.imag)
        kurtosis = _spectral_kurtosis(power)
        edges = np.arange(count + 1) * width * bin_width
        rows.append((math.log2(count), edges, kurtosis))
        values = kurtosis.tolist()
        if eligible and any(map(math.isfinite, values)):
            # The level's first largest (numpy.nanargmax's choice: NaN ranks lowest, and
            # compares False) when it beats the best so far; in Python for a few bands.
            for i, value in enumerate(values):
                if value > best[0]:
                    best = (value, (float(edges[i]), float(edges[i + 1])))
    return best, rows, quadrature


def _band_envelopes(spectrum, count, width):
    """
    (count, M) complex envelopes of the ``count`` bands of ``width`` bins of ``spectrum``.

    Row j holds the M samples of the forward transform of the band's bins zero-padded to
    M = :func:`_envelope_samples` = 2 L, the even samples first, then the odd ones: M x
    ifft(spectrum[j width : (j + 1) width], n=M) reversed in time and reordered. The
    kurtosis, a ratio of means over all samples, sees neither the scale (the forward
    transform skips the 1 / M) nor the order.

    The padded transform is taken as two of length L (decimation in time of an input
    that is zero past ``width`` <= L): sample 2 r is the L-point transform of the bins,
    sample 2 r + 1 that of the bins times exp(-2 pi i k / M). The same samples as the
    M-point transform of the padded bins, to round-off, without transforming the zeros:
    the two shorter transforms of each band cost about a quarter less than the long one
    (measured on the 20 kHz kurtogram's levels), and no array of M zeros is written.
    """
    half = next_fast_len(width)
    envelope = np.empty((count, 2, half), dtype=complex)
    bins = spectrum[: count * width].reshape(count, width)
    envelope[:, 0, :width] = bins
    np.multiply(bins, _odd_sample_twiddle(width, half), out=envelope[:, 1, :width])
    envelope[:, :, width:] = 0.0
    rows = envelope.reshape(2 * count, half)
    _fft.fft(rows, axis=1, out=rows)
    return envelope.reshape(count, 2 * half)


@functools.lru_cache(maxsize=DESIGN_CACHE_SIZE)
def _odd_sample_twiddle(width, half):
    """exp(-2 pi i k / (2 half)), k < ``width``, read-only: the odd samples' shift (per length)."""
    twiddle = np.exp(-1j * math.pi / half * np.arange(width))
    twiddle.flags.writeable = False
    return twiddle


def _spectral_kurtosis(power):
    """<p^2> / <p>^2 - 2 of each row of ``power`` = |c|^2 (NaN where <p> = 0).

    As M sum(p^2) / sum(p)^2 - 2 (M samples a row): the same ratio, one pass for each sum.
    """
    total = power.sum(axis=1)
    # An empty band (sum 0) divides by NaN: its kurtosis is NaN, without a 0 / 0 warning.
    total = np.where(total > 0, total, np.nan)
    return power.shape[1] * np.einsum('ij,ij->i', power, power) / total**2 - 2.0


def _envelope_samples(width):
    """Return how many samples of a band's complex envelope the kurtogram takes.

    2 L, L the fastest FFT length >= ``width``: :func:`_band_envelopes` takes them as two
    transforms of length L.

    The band's |c|^2 holds frequencies -(width - 1) .. width - 1 (bin differences), so
    any M >= 2 width - 1 samples of c over the window give the same <|c|^2> (its DC
    term) and <|c|^4> (the sum of its squared Fourier coefficients: no two of them
    alias to DC when M exceeds their largest sum, 2 width - 2); only the scale of c,
    which the kurtosis divides out, follows M. So the kurtosis is the same number
    (to round-off) as from the 2 ``width`` samples of the zero-padded x 2 transform,
    from two fast transforms instead: 3 bands of 3333 bins (2 x 3333 = 2 3 11 101, a
    slow transform) take 2 x 3360 samples; the whole band of a 1 s MFPT record at
    97656 Hz (48828 = 2^2 3 13 313 bins) 2 x 49000.
    """
    return 2 * next_fast_len(width)


def shaft_revolutions(shaft_speed, sample_rate):
    """Shaft angle [rev] at each sample from the speed [rad/s].

    A trapezoidal integral, 0 at sample 0.
    """
    w = np.abs(np.asarray(shaft_speed, dtype=float))
    steps = (w[1:] + w[:-1]) / 2 / (2 * math.pi * sample_rate)
    return np.concatenate(([0.0], np.cumsum(steps)))


def order_track(signal, sample_rate, shaft_speed, samples_per_revolution=None):
    """
    Resample ``signal`` at uniform increments of shaft angle (computed order tracking).

    The measured speed is integrated to the shaft angle (trapezoidal rule),
    and the signal is interpolated (cubic spline through the samples) at
    angles k / samples_per_revolution. A spectrum of the result has its axis
    in orders (cycles per revolution): a component locked to the shaft
    angle stays one line however the speed changes.

    Parameters
    ----------
    signal : array_like
        (n,) samples at ``sample_rate`` [Hz].
    sample_rate : float
        [Hz].
    shaft_speed : float or array_like
        Shaft speed [rad/s], one value or (n,) per sample; its magnitude is
        used and must be > 0 at every sample.
    samples_per_revolution : int or None
        Angle-domain sampling [1/rev]; None: ceil(fs / f_min), as dense in
        angle as the time sampling is at the lowest speed of the window
        (never coarser than the data anywhere).

    Returns
    -------
    angle_domain_signal : numpy.ndarray
        (m,) samples at shaft angles 0, 1/spr, 2/spr, ... [rev].
    samples_per_revolution : int

    """
    x = _as_signal(signal)
    fs = _as_rate(sample_rate)
    w = _as_speed(shaft_speed, len(x))
    if np.min(w) <= 0:
        raise ValueError('shaft_speed: must be non-zero at every sample for order tracking')
    if samples_per_revolution is None:
        samples_per_revolution = int(math.ceil(fs / (np.min(w) / (2 * math.pi))))
    else:
        samples_per_revolution = _integer(
            'samples_per_revolution', samples_per_revolution, 1, 10**9
        )
    revolutions = shaft_revolutions(w, fs)
    count = int(math.floor(revolutions[-1] * samples_per_revolution)) + 1
    grid = np.arange(count) / samples_per_revolution
    spline = CubicSpline(revolutions, x)  # not-a-knot; NaN outside, as extrapolate=False
    return spline(grid), samples_per_revolution


# --- the size -> passage-time map ---------------------------------------------------------------


@dataclass(frozen=True)
class PassageTimeModel:
    """
    The model's map from defect angular length to passage time (docs/model.md §10.4).

    ``model(theta_b, shaft_speed)`` = theta_eff(theta_b) / omega_c [s], with
    theta_eff from :func:`acbb_ros.defect.effective_angular_length` (the
    defect's width and deflection held) and omega_c the nominal cage speed.
    Build with :meth:`from_model` or :meth:`from_bearing`.

    Attributes
    ----------
    cage_speed_ratio : float
        omega_c / omega_shaft [-] (``nominal_cage_speed`` at 1 rad/s).
    defect : acbb_ros.defect.Defect
        The configured defect (its angular length is replaced when mapping).
    outer_raceway_radius : float
        Ro [m].

    """

    cage_speed_ratio: float
    defect: object
    outer_raceway_radius: float
    pass_order: float = math.nan  #: nominal ball-pass order N omega_c / omega_shaft [-]

    @classmethod
    def from_bearing(cls, bearing, defect):

        ratio = abs(float(nominal_cage_speed(bearing, 1.0)))
        return cls(
            cage_speed_ratio=ratio,
            defect=defect,
            outer_raceway_radius=bearing.outer_raceway_radius,
            pass_order=bearing.ball_count * ratio,
        )

    @classmethod
    def from_model(cls, model):
        if model.defect is None:
            raise ValueError('model: has no defect to map')
        return cls.from_bearing(model.bearing, model.defect)

    def effective_length(self, angular_length):
        """theta_eff [rad] of a defect like the configured one but of another length.

        ``angular_length`` is that length, theta_b [rad].
        """
        if isinstance(angular_length, float) and 0.0 < angular_length <= math.pi:
            # A length Defect accepts (the size inversion's brentq asks for dozens a
            # window): the configured defect copied with it, without revalidating the rest
            # (its fields copied as copy.copy copies them, at a quarter of copy.copy's cost).
            resized = object.__new__(type(self.defect))
            resized.__dict__.update(self.defect.__dict__)
            object.__setattr__(resized, 'angular_length', angular_length)
        else:
            resized = dataclasses.replace(self.defect, angular_length=float(angular_length))
        return effective_angular_length(resized, self.outer_raceway_radius)

    def __call__(self, angular_length, shaft_speed):
        """Passage time [s] of theta_b = ``angular_length`` [rad] at ``shaft_speed`` [rad/s]."""
        return self.effective_length(angular_length) / (
            self.cage_speed_ratio * abs(float(shaft_speed))
        )


# --- the diagnosis ------------------------------------------------------------------------------


def _signature_correlation(signature, amplitudes, dof):
    if signature is None:
        return None
    harmonics = np.asarray(signature.stiffness_harmonics, dtype=float)
    if dof == 'radial':
        predicted = np.hypot(harmonics[:, 0], harmonics[:, 1])
    else:
        predicted = harmonics[:, SIGNATURE_DOFS.index(dof) - 1]
    count = min(len(predicted), len(amplitudes))
    if count < MIN_CORRELATION_HARMONICS:
        return None
    measured = [float(v) for v in amplitudes[:count]]
    predicted = predicted[:count] / predicted[0] if predicted[0] > 0 else predicted[:count]
    return _pearson(measured, predicted.tolist())


def _pearson(a, b):
    """Pearson correlation of two short lists of floats, or None when either is constant.

    ``numpy.corrcoef``'s arithmetic (deviations from the mean, the covariance over the
    two standard deviations, clipped to [-1, 1]) in plain Python: for the few harmonics
    compared, numpy's array bookkeeping cost ~20 times the sums. Constant means every
    deviation from the mean is 0 (what ``numpy.std(x) == 0`` tests).
    """
    n = len(a)
    mean_a, mean_b = sum(a) / n, sum(b) / n
    da = [v - mean_a for v in a]
    db = [v - mean_b for v in b]
    if not any(da) or not any(db):
        return None
    scale = n - 1
    covariance = sum(x * y for x, y in zip(da, db, strict=True)) / scale
    sd_a = math.sqrt(sum(x * x for x in da) / scale)
    sd_b = math.sqrt(sum(y * y for y in db) / scale)
    return min(max(covariance / sd_a / sd_b, -1.0), 1.0)


def _median(values):
    """Median of a short 1-D float array: what ``numpy.median`` gives, without its overhead.

    The middle value of the sorted values, or the mean of the two middle ones (halving
    their sum is exact, as numpy's mean of the two is). For the lag search's ~30-300
    values, where ``numpy.median``'s own bookkeeping costs several times the sort.
    """
    ordered = np.sort(values)
    n = len(ordered)
    return float((ordered[(n - 1) // 2] + ordered[n // 2]) / 2)


def _lag_peak(correlation, lo, hi, median=None):
    """(peak index, significance) of correlation[lo:hi+1]; the index is sub-sample.

    ``median``: the median of correlation[lo:hi+1] when the caller has it.
    """
    part = correlation[lo : hi + 1]
    i = int(np.argmax(part))
    if median is None:
        median = _median(part)
    spread = 1.4826 * _median(np.abs(part - median))
    significance = (part[i] - median) / spread if spread > 0 else 0.0
    offset = 0.0
    if 0 < i < len(part) - 1:
        a, b, c = part[i - 1 : i + 2]
        curvature = a - 2 * b + c
        if curvature < 0:
            offset = min(max(float(0.5 * (a - c) / curvature), -0.5), 0.5)  # numpy.clip's
    return lo + i + offset, float(significance), 0 < i < len(part) - 1


def _lag_peak_positions(correlations, lo, hi):
    """Sub-sample peak index of each row of correlations[:, lo:hi+1], as :func:`_lag_peak`'s.

    The same argmax and parabolic offset, for all rows at once (the jackknife needs the
    positions only, not the significance).
    """
    part = correlations[:, lo : hi + 1]
    i = np.argmax(part, axis=1)
    interior = (i > 0) & (i < part.shape[1] - 1)
    rows = np.arange(len(part))
    a = part[rows, np.maximum(i - 1, 0)]
    b = part[rows, i]
    c = part[rows, np.minimum(i + 1, part.shape[1] - 1)]
    curvature = a - 2 * b + c
    bent = interior & (curvature < 0)
    # The offset where the peak is bent (curvature < 0: no division by 0), clipped to
    # +-0.5 (numpy.clip's result, without its wrapper), 0 elsewhere.
    offset = np.zeros(len(part))
    offset[bent] = np.minimum(np.maximum(0.5 * (a[bent] - c[bent]) / curvature[bent], -0.5), 0.5)
    return lo + i + offset


def _autocorrelation(x, max_lag):
    """(max_lag + 1,) linear autocorrelation sum_i x[i] x[i + k] of x minus its mean."""
    n = len(x)
    # Any length from n + max_lag + 1 on gives the same sums (zero padding); a 5-smooth one
    # (real=True) is the fast kind for real transforms (20250 points: 15 % faster than 20160).
    n_fft = next_fast_len(n + max_lag + 1, real=True)
    spectrum = _fft.rfft(x - x.mean(), n=n_fft)
    return _fft.irfft(spectrum.real**2 + spectrum.imag**2, n=n_fft)[: max_lag + 1]


def _segment_autocorrelations(x, segments, max_lag):
    """
    (segments, max_lag + 1) autocorrelations of the contiguous segments of x, each's mean removed.

    The segments are those of ``numpy.array_split``; each row is what
    ``_autocorrelation(segment, max_lag)`` gives (the same sums, to round-off), by
    direct lag products (:func:`_lag_products`): for the ~40 lags the size estimate
    searches, 8 of them cost about half of the segments' transforms (a forward and an
    inverse each). A segment no longer than ``max_lag`` is transformed.
    """
    if len(x) % segments == 0:
        # Equal segments (the usual case: a window of whole blocks): one reshape.
        # (numpy.mean's sums and division, without its wrapper's bookkeeping.)
        stacked = x.reshape(segments, -1)
        parts = stacked - np.add.reduce(stacked, axis=1, keepdims=True) / stacked.shape[1]
    else:
        parts = [part - part.mean() for part in np.array_split(x, segments)]
    return np.array(
        [
            _lag_products(part, max_lag)
            if max_lag < len(part)
            else _autocorrelation(part, max_lag)
            for part in parts
        ]
    )


def _lag_products(x, max_lag):
    """
    (max_lag + 1,) sums sum_i x[i] x[i + k], k = 0 .. max_lag, of x (n,), 0 < max_lag < n.

    :func:`_autocorrelation`'s sums (of x as given: no mean is removed here) directly,
    for a few lags: ``numpy.correlate`` of x with its first n - max_lag samples gives
    every lag's products but those that start in the last max_lag samples, which are
    the lag products of that tail alone. (max_lag + 1) n multiplications: for the AR
    fit's 33 lags of a 1 s window cheaper than a transform of the window.
    """
    n = len(x)
    tail = x[n - max_lag :]
    sums = np.correlate(x, x[: n - max_lag], mode='valid')
    sums[:max_lag] += np.correlate(tail, tail, mode='full')[max_lag - 1 :]
    return sums


def _whole_from_segments(x, parts):
    """
    Return :func:`_autocorrelation` of x from its segments' (:func:`_segment_autocorrelations`).

    The lag-k products of x minus its mean m are those within each segment j --
    its own centred products plus, with d_j = m_j - m, d_j times the sums of its
    first and last n_j - k centred values plus (n_j - k) d_j^2 -- and those across
    each boundary (k of them, found by one short convolution). The same sums, to
    round-off, without another transform of the whole window. Falls back to the
    transform when a lag reaches past a segment.
    """
    segments, width = parts.shape
    max_lag = width - 1
    layout = _segment_layout(len(x), segments, max_lag)
    if layout is None:
        return _autocorrelation(x, max_lag)
    lengths, starts, first, last, left, right, counts = layout
    mean = x.mean()
    sums = np.add.reduceat(x, starts)
    means = sums / lengths
    first = x[first] - means[:, None]  # (segments, max_lag), centred
    last = x[last] - means[:, None]  # newest first
    zero = np.zeros((segments, 1))
    head = np.concatenate((zero, np.cumsum(first, axis=1)), axis=1)  # sums of the first k
    tail = np.concatenate((zero, np.cumsum(last, axis=1)), axis=1)  # ... of the last k
    total = (sums - lengths * means)[:, None]  # ~0: round-off
    shift = (means - mean)[:, None]
    within = (parts + shift * ((total - tail) + (total - head)) + counts * shift**2).sum(axis=0)
    # Across boundary b: sum over t = 1..k of x[b - t] x[b - t + k] (centred on the mean), the
    # convolution of the reversed tail of one segment with the head of the next: lag k
    # (1..max_lag) is entry k - 1 of the convolution. A few hundred products a boundary,
    # directly: cheaper than three transforms of (segments - 1, 2 max_lag).
    left = x[left] - mean  # reversed: x[b - 1], x[b - 2], ...
    right = x[right] - mean
    across = np.zeros(max_lag)
    for tail, head in zip(left, right, strict=True):
        across += np.convolve(tail, head)[:max_lag]
    within[1:] += across
    return within


@functools.lru_cache(maxsize=DESIGN_CACHE_SIZE)
def _segment_layout(n, segments, max_lag):
    """Index tables of :func:`_whole_from_segments` for n samples (read-only), or None.

    (lengths, starts, first, last, left, right, counts): the segments' lengths and starts
    as ``numpy.array_split`` cuts them (the first n % segments one longer); the indices
    of each segment's first max_lag samples and of its last max_lag (newest first); of
    the max_lag samples before each inner boundary (newest first) and after it; and
    (segments, max_lag + 1) lengths minus lags. A monitor's windows have one length and
    a few lag ranges: built once for them, not once a window. None when a lag reaches
    past a segment (or max_lag < 1): :func:`_autocorrelation` is taken instead.
    """
    lengths = np.full(segments, n // segments)
    lengths[: n % segments] += 1
    if max_lag < 1 or lengths.min() <= max_lag:
        return None
    ends = np.cumsum(lengths)
    starts = ends - lengths
    steps = np.arange(max_lag)
    layout = (
        lengths,
        starts,
        starts[:, None] + steps,
        ends[:, None] - 1 - steps,
        ends[:-1, None] - 1 - steps,
        starts[1:, None] + steps,
        lengths[:, None] - np.arange(max_lag + 1),
    )
    for table in layout:
        table.flags.writeable = False
    return layout


def prediction_residual(signal, order=SIZE_AR_ORDER):
    """
    Residual of an autoregressive (linear-prediction) model fitted to ``signal``.

    Yule-Walker fit of ``order`` coefficients, then the prediction-error
    filter e[n] = x[n] - sum_k a_k x[n-k]. Returns the (n - order,) residual
    (the first ``order`` samples, where the filter has no history, dropped).
    """
    x = np.asarray(signal, dtype=float)
    return _centred_residual(x - x.mean(), order)


def _centred_residual(x, order=SIZE_AR_ORDER):
    """:func:`prediction_residual` of ``x`` whose mean is removed already (x - its mean)."""
    r = _lag_products(x, order) if 0 < order < len(x) else _autocorrelation(x, order)
    r[0] *= 1 + SIZE_AR_LOADING
    coefficients = solve_yule_walker(r[: order + 1])  # Toeplitz: T(r[:order]) a = r[1:]
    # The FIR filter's output from sample ``order`` on, where it has its whole history
    # (what lfilter gives there, without scipy.signal).
    return np.convolve(x, np.concatenate(([1.0], -coefficients)), mode='valid')


def _entry_exit_separation(centred, fs, speed, mean_speed, tracked, spr, passage_period):
    """
    Measured entry-to-exit lag [s at the mean speed] and its standard uncertainty, or a reason.

    The signal (``centred``: x minus its mean; ``mean_speed``: the mean of ``speed``) is
    whitened (:func:`prediction_residual`), squared and
    smoothed; its autocorrelation has a peak at the entry-exit lag. In the
    order-tracked case this is done in the shaft-angle domain (the lag is then
    constant in angle through a speed change) and converted to time at the
    mean speed. Returns (lag, standard uncertainty, None) or (None, None,
    reason).
    """
    power = _centred_residual(centred)
    power = np.convolve(np.square(power, out=power), SIZE_SMOOTHING, mode='same')
    if tracked:
        power, spr = order_track(power, fs, speed[SIZE_AR_ORDER:], spr)
        rate = spr * mean_speed / (2 * math.pi)  # angle samples per second at the mean speed
    else:
        rate = fs
    lo = int(math.ceil(SIZE_MIN_LAG_SAMPLES / fs * rate))
    hi = int(math.floor(SIZE_MAX_PERIOD_FRACTION * passage_period * rate))
    if hi <= lo + 4:
        return (
            None,
            None,
            (
                f'passage period {passage_period * 1e3:.2f} ms is too short to resolve entry and '
                f'exit at {fs:g} Hz (lags from {lo / rate * 1e3:.2f} ms)'
            ),
        )
    # The jackknife's segment correlations first: the whole window's follows from them.
    parts = _segment_autocorrelations(power, SIZE_JACKKNIFE_SEGMENTS, hi + 1)
    correlation = _whole_from_segments(power, parts)
    # The median of the search range: the baseline of the peak's significance, of the dip
    # test and of both half widths below (one sort, not four).
    base = _median(correlation[lo : hi + 1])
    lag, significance, interior = _lag_peak(correlation, lo, hi, base)
    if not interior and lag <= lo + 1 and significance >= SIZE_SIGNIFICANCE:
        return (
            None,
            None,
            (
                'no resolvable entry/exit events: they are closer than the shortest '
                f'resolvable lag {lo / rate * 1e3:.2f} ms '
                f'({SIZE_MIN_LAG_SAMPLES} samples at {fs:g} Hz)'
            ),
        )
    if significance < SIZE_SIGNIFICANCE or not interior:
        return (
            None,
            None,
            (
                f'no resolvable entry/exit events: no event pair {lo / rate * 1e3:.2f}-'
                f'{hi / rate * 1e3:.2f} ms apart (best lag peak {significance:.1f} robust sd, '
                f'needs {SIZE_SIGNIFICANCE:g})'
            ),
        )
    # The lag peak must be a peak of its own, not the shoulder of the zero-lag peak (the
    # whitened events' own width, which on measured data can reach past
    # SIZE_MIN_LAG_SAMPLES): between the two the correlation dips below half the lag
    # peak's height over the median (the Rayleigh criterion for two resolved peaks).
    peak = int(round(lag))
    if float(np.min(correlation[1 : peak + 1])) > base + 0.5 * (correlation[peak] - base):
        return (
            None,
            None,
            (
                f'no resolvable entry/exit events: the lag peak at {lag / rate * 1e3:.3f} ms is '
                'not separated from the events\' own width (no dip between them)'
            ),
        )
    # Delete-one jackknife over contiguous segments.
    total = np.sum(parts, axis=0)
    window = max(2, int(round(0.25 * (hi - lo))))
    a, b = max(lo, int(lag) - window), min(hi, int(lag) + window + 1)
    estimates = _lag_peak_positions(total - parts, a, b)
    g = len(estimates)
    jackknife_sd = math.sqrt((g - 1) / g * np.sum((estimates - estimates.mean()) ** 2))
    if jackknife_sd > SIZE_MAX_RELATIVE_SPREAD * lag:
        return (
            None,
            None,
            (
                f'no consistent entry/exit lag: the window\'s segments disagree '
                f'({lag / rate * 1e3:.3f} ms +- {jackknife_sd / rate * 1e3:.3f} ms, more than '
                f'{SIZE_MAX_RELATIVE_SPREAD:.0%})'
            ),
        )
    # A gentle (step-like) entry spreads the entry event: its whitened power
    # peaks at the entry's centre (the ball's centre over the edge, which is where
    # the model's passage time starts), and a lag peak wider than the events' own
    # zero-lag peak says how uncertain that centre is: the excess width counts as
    # a uniform uncertainty (excess / sqrt(12)).
    excess = max(
        0.0,
        _half_widths(correlation, int(round(lag)), lo, hi, base)
        - _zero_lag_width(correlation, lo, hi, base),
    )
    shape_sd = excess / math.sqrt(12.0)
    # The data hold no finer timing than one sample (uniform, 1/sqrt(12)); the
    # sub-sample fit's bias measured on generated pairs stays below 0.15 sample.
    resolution_sd = (rate / fs) / math.sqrt(12.0)
    standard = math.sqrt(jackknife_sd**2 + resolution_sd**2 + shape_sd**2)
    return lag / rate, standard / rate, None


def _crossing_distance(values, start, level, direction):
    """Distance [samples, interpolated] from ``start`` until ``values`` drops below ``level``."""
    i = start
    while 0 < i < len(values) - 1 and values[i + direction] >= level:
        i += direction
    j = i + direction
    if not 0 <= j < len(values) or values[i] == values[j]:
        return float(abs(i - start))
    return abs(i - start) + float((values[i] - level) / (values[i] - values[j]))


def _half_widths(correlation, peak, lo, hi, base=None):
    """Full width at half height (over the search range's median) of the lag peak [samples].

    ``base``: that median, when the caller has it.
    """
    if base is None:
        base = _median(correlation[lo : hi + 1])
    level = base + (correlation[peak] - base) / 2
    return _crossing_distance(correlation, peak, level, -1) + _crossing_distance(
        correlation, peak, level, 1
    )


def _zero_lag_width(correlation, lo, hi, base=None):
    """Full width at half height of the zero-lag peak [samples]: the events' own width.

    ``base``: the median of correlation[lo:hi+1], when the caller has it.
    """
    if base is None:
        base = _median(correlation[lo : hi + 1])
    level = base + (correlation[0] - base) / 2
    return 2 * _crossing_distance(correlation, 0, level, 1)


def _smallest_size_note(mapping, fs, mean_speed):
    """'; ...' naming the smallest defect whose entry and exit are resolvable at ``fs``."""
    shortest = SIZE_MIN_LAG_SAMPLES / fs
    lo, hi = SIZE_MAP_RANGE
    try:
        if not mapping(lo, mean_speed) < shortest < mapping(hi, mean_speed):
            return ''
        theta = brentq(lambda t: mapping(t, mean_speed) - shortest, lo, hi, xtol=1e-9)
    except (ValueError, ZeroDivisionError):
        return ''
    radius = getattr(mapping, 'outer_raceway_radius', None)
    length = '' if radius is None else f', {theta * radius * 1e3:.2f} mm'
    return (
        f'; defects shorter than {math.degrees(theta):.2f} deg{length} are not resolvable at '
        f'{fs:g} Hz and this speed ({SIZE_MIN_LAG_SAMPLES} samples)'
    )


def _invert_size_map(mapping, passage_time, expanded, mean_speed):
    """theta_b estimate and expanded uncertainty [rad] from the passage time, or a reason."""
    lo, hi = SIZE_MAP_RANGE
    bottom, top = mapping(lo, mean_speed), mapping(hi, mean_speed)

    def solve(target):
        if not bottom <= target <= top:
            return None
        return brentq(lambda theta: mapping(theta, mean_speed) - target, lo, hi, xtol=1e-9)

    if passage_time + expanded >= top:
        h = SIZE_MAP_STEP * hi
        if mapping(hi - h, mean_speed) >= top:
            return (
                None,
                None,
                (
                    f'the model\'s passage time stops growing with theta_b at {top * 1e3:.3f} ms '
                    f'(measured {passage_time * 1e3:.3f} ms): '
                    f'for a deflected defect the track then '
                    f'crosses only its long sides, so the length is not bounded'
                ),
            )
        return (
            None,
            None,
            (
                f'measured passage time {passage_time * 1e3:.3f} ms (+- {expanded * 1e3:.3f} ms) '
                f'reaches what the model maps for theta_b = pi ({top * 1e3:.3f} ms)'
            ),
        )
    estimate, lower, upper = (
        solve(passage_time),
        solve(passage_time - expanded),
        solve(passage_time + expanded),
    )
    if estimate is None or lower is None or upper is None:
        return (
            None,
            None,
            (
                f'measured passage time {passage_time * 1e3:.3f} ms '
                f'(+- {expanded * 1e3:.3f} ms) is '
                f'below what the model maps'
            ),
        )
    h = SIZE_MAP_STEP * max(estimate, 1e-3)
    slope = (
        mapping(min(estimate + h, hi), mean_speed) - mapping(max(estimate - h, lo), mean_speed)
    ) / (2 * h)
    if not slope > 0:
        return None, None, 'the model\'s passage time does not depend on theta_b at the estimate'
    return float(estimate), float((upper - lower) / 2), None


def _not_assessed(reason, predicted_frequency, shaft_frequency, config, orders, band=(0.0, 0.0)):
    H = config.harmonics
    zeros = tuple([0.0] * H)
    return Diagnosis(
        indicator=0.0,
        level='ok',
        assessed=False,
        predicted_frequency=predicted_frequency,
        matched_frequency=None,
        frequency_error=None,
        harmonics_found=0,
        harmonic_amplitudes=zeros,
        noise_floor=zeros,
        harmonic_ratios=zeros,
        band=band,
        band_kurtosis=None,
        band_choice='none',
        order_tracked=False,
        shaft_frequency=shaft_frequency,
        signature_correlation=None,
        passage_time=None,
        size_estimate=None,
        size_uncertainty=None,
        size_note=f'not assessed: {reason}',
        message=f'not assessed: {reason}',
        threshold=config.threshold,
        frequency_source=orders.source,
    )


def _as_orders(predicted_order):
    if isinstance(predicted_order, FaultOrders):
        return predicted_order
    if (
        isinstance(predicted_order, bool)
        or not isinstance(predicted_order, (int, float, np.integer, np.floating))
        or not math.isfinite(predicted_order)
        or predicted_order <= 0
    ):
        raise ValueError(
            f'predicted_order: must be a FaultOrders or a finite number > 0, '
            f'got {predicted_order!r}'
        )
    return FaultOrders(bpfo=float(predicted_order))


def _band_kurtosis(rows, band):
    """Kurtosis of the band (lo, hi) in the kurtogram ``rows``, None if it is none of them."""
    value = None
    for _, edges, values in rows:
        for i, v in enumerate(values):
            if (float(edges[i]), float(edges[i + 1])) == band:
                value = float(v)
    return value


def _band_envelope(x, fs, band, centred=None, spectrum=None, quadrature=None):
    """:func:`squared_envelope` of x in ``band``.

    For the whole band the envelope is centred^2 + h^2, ``centred`` = x - mean and h its
    Hilbert transform: ``quadrature``, the kurtogram's (:func:`_kurtogram`), when given;
    else from ``spectrum`` = rfft(centred) when n is a fast FFT length (the transform
    :func:`_quadrature` would take); else computed. Other bands are filtered (``centred``,
    as :func:`band_pass` filters x - mean).
    """
    lo, hi = _clip_band(band, fs)
    if centred is None:
        centred = x - x.mean()
    if lo > 0 or hi < fs / 2:
        # band_pass's filter of x - its mean: the kurtogram's ``centred`` (left as it is).
        return _owned_envelope(_zero_phase_filter(fs, lo, hi)(centred))
    if quadrature is None:
        fast = spectrum is not None and next_fast_len(len(x)) == len(x)
        quadrature = _quadrature(centred, spectrum if fast else None)
    return _power(centred, quadrature)


def diagnose(
    signal,
    sample_rate,
    shaft_speed,
    predicted_order,
    config=DiagnosisConfig(),
    signature=None,
    defect_passage_time=None,
):
    """
    Judge one vibration window: which bearing part, if any, is faulty.

    Parameters
    ----------
    signal : array_like
        (n,) acceleration (any unit) at ``sample_rate``.
    sample_rate : float
        [Hz].
    shaft_speed : float or array_like
        Shaft speed [rad/s], one value or (n,) per sample (sign ignored).
    predicted_order : FaultOrders or float
        The characteristic orders (frequency / shaft frequency) from the model
        at the operating point (loaded contact angle): every hypothesis whose
        order is given is tested (:mod:`acbb_ros.diagnosis.hypotheses`). A
        number is BPFO / shaft frequency alone (> 0): only the outer-race and
        shaft hypotheses are then tested.
    config : DiagnosisConfig
    signature : acbb_ros.signature.DefectSignature or None
        The predicted stiffness signature; gives ``signature_correlation``.
    defect_passage_time : callable or None
        The model's size -> passage-time map, ``f(theta_b [rad],
        shaft_speed [rad/s]) -> [s]``, increasing in theta_b (e.g.
        :class:`PassageTimeModel`); needed for ``size_estimate``.

    Returns
    -------
    Diagnosis

    Raises
    ------
    ValueError
        For malformed input (shape, non-finite values, order <= 0).
    ConfigError
        When a fixed band does not fit below fs/2.

    Notes
    -----
    Window length T: the envelope spectrum's bins are 1 / T wide, i.e.
    1 / (T x BPFO) of the line; the thresholds were calibrated with windows of
    57-690 passages (T x BPFO), 1 s at 2000 rpm being 229. Fewer than
    MIN_PASSAGES passages are not assessed. To tell a 1-2 % slip from the
    kinematic line the bins must be finer than ~1 % of BPFO: T >= 100 / BPFO.
    The size estimate needs an outer-race 'fault', entry and exit resolvable
    (at least SIZE_MIN_LAG_SAMPLES samples apart) and at most 0.45 ball-pass
    periods apart.

    """
    x = _as_signal(signal)
    fs = _as_rate(sample_rate)
    if not isinstance(config, DiagnosisConfig):
        raise TypeError(f'config: must be a DiagnosisConfig, got {type(config).__name__}')
    orders = _as_orders(predicted_order)
    order = orders.bpfo
    speed = _as_speed(shaft_speed, len(x))
    n = len(x)
    duration = n / fs
    mean_speed = float(np.mean(speed))
    shaft_frequency = mean_speed / (2 * math.pi)
    predicted_frequency = order * shaft_frequency
    passages = predicted_frequency * duration
    if passages < MIN_PASSAGES:
        return _not_assessed(
            f'{passages:.1f} ball passages in the window, needs {MIN_PASSAGES} '
            f'(longer window or higher speed)',
            predicted_frequency,
            shaft_frequency,
            config,
            orders,
        )
    pattern_list = patterns(orders, config)
    top = highest_order(pattern_list)

    # Order tracking: on when the highest line would smear by more than a bin.
    fastest, slowest = float(np.max(speed)), float(np.min(speed))
    variation = (fastest - slowest) / mean_speed
    tolerance = config.speed_variation_tolerance
    if tolerance is None:
        tolerance = order / (top * passages)
    tracked = (
        config.order_tracking if isinstance(config.order_tracking, bool) else variation > tolerance
    )
    if tracked and slowest <= 0:
        return _not_assessed(
            'the shaft stops within the window (no angle to track)',
            predicted_frequency,
            shaft_frequency,
            config,
            orders,
        )

    # Band: wide enough for the highest line of every hypothesis, plus one
    # fundamental of margin above it (clear of the band-edge roll-off).
    fundamentals = [p.fundamental for p in pattern_list if p.name != 'shaft']
    highest = top * fastest / (2 * math.pi)
    band_kurtosis = centred = spectrum = quadrature = None
    if config.band == 'kurtogram':
        min_bandwidth = highest + BAND_WIDTH_HARMONIC_MARGIN * max(fundamentals) * fastest / (
            2 * math.pi
        )
        # fast_kurtogram's choice, from the levels that can be chosen only; its spectrum
        # and level 0's Hilbert transform serve the envelope again for the whole band.
        centred = x - x.mean()
        spectrum = _fft.rfft(centred)
        (best, band), rows, quadrature = _kurtogram(
            centred, spectrum, fs, config.kurtogram_levels, min_bandwidth, eligible_only=True
        )
        # The chosen band's kurtosis is the best value (no two bands of the map are the same
        # (lo, hi)); when none was chosen, the default band's, looked up in the map.
        band_kurtosis = best if best > -math.inf else _band_kurtosis(rows, band)
        bins = (band[1] - band[0]) * n / fs
        if band_kurtosis is not None and band_kurtosis >= KURTOGRAM_SIGNIFICANCE * 2 / math.sqrt(
            bins
        ):
            band_choice = 'kurtogram'
        else:
            band_choice = 'wide'
            band = (min(min_bandwidth, fs / 4), fs / 2)
    else:
        band = _clip_band(config.band, fs)
        band_choice = 'fixed'

    # Squared envelope, (order-tracked) spectrum with the axis in orders.
    envelope = _band_envelope(x, fs, band, centred, spectrum, quadrature)
    spr = None
    if tracked:
        envelope, spr = order_track(envelope, fs, speed, config.samples_per_revolution)
        axis, amplitude = _owned_amplitude_spectrum(envelope, spr)
    else:
        axis, amplitude = _owned_amplitude_spectrum(envelope, fs)
        axis = axis / shaft_frequency
    floor_half_width = FLOOR_HALF_WIDTH * min(fundamentals)
    if top + floor_half_width > axis[-1]:
        return _not_assessed(
            f'the highest line searched (order {top:.1f}) lies above the envelope spectrum '
            f'(up to order {axis[-1]:.1f})',
            predicted_frequency,
            shaft_frequency,
            config,
            orders,
        )
    d = axis[1] - axis[0]
    # Only the part of the spectrum the lines and their floors reach is searched.
    used = min(len(axis), int(math.ceil((top + 2 * floor_half_width) / d)) + 1)
    verdict = score_hypotheses(
        d,
        amplitude[:used],
        pattern_list,
        config.thresholds(),
        floor_half_width,
        config,
        line_order=config.line_frequency / shaft_frequency if config.line_frequency else None,
    )
    results = {h.name: h for h in verdict.results}
    strongest = results[verdict.strongest]
    margin = strongest.margin
    level = 'fault' if margin >= 1 else 'warn' if margin >= config.warn_fraction else 'ok'
    reported = strongest if level != 'ok' else results['outer_race']
    fault_type = reported.name if level == 'fault' else 'none'
    scale = shaft_frequency
    predicted_frequency = reported.predicted_order * scale
    matched_order = reported.matched_order
    matched_frequency = None if matched_order is None else matched_order * scale
    frequency_error = (
        None if matched_frequency is None else matched_frequency / predicted_frequency - 1
    )
    found = sum(r >= config.harmonic_threshold for r in reported.carrier_ratios)
    correlation = (
        _signature_correlation(signature, reported.carrier_amplitudes, config.signature_dof)
        if reported.name == 'outer_race'
        else None
    )

    # Size: the model's defect is on the outer race.
    passage_time = size = size_uncertainty = None
    if fault_type == 'none':
        size_note = 'no fault detected: nothing to size'
    elif fault_type != 'outer_race':
        size_note = f'{fault_type} fault: the size estimate is for outer-race defects only'
    elif defect_passage_time is None:
        size_note = 'no size -> passage-time map given (defect_passage_time)'
    else:
        period_order = matched_order if matched_order is not None else order
        passage_period = 1.0 / (period_order * shaft_frequency)
        passage_time, standard, size_note = _entry_exit_separation(
            x - x.mean() if centred is None else centred,
            fs,
            speed,
            mean_speed,
            tracked,
            spr,
            passage_period,
        )
        if passage_time is None:
            size_note += _smallest_size_note(defect_passage_time, fs, mean_speed)
        if passage_time is not None:
            # The balls cross the defect at the real (loaded, slipping) cage speed, which the
            # matched BPFO measures: map at the shaft speed at which the nominal cage speed
            # equals it, rather than at the measured shaft speed (1-2 % of slip otherwise).
            map_speed = mean_speed
            pass_order = getattr(defect_passage_time, 'pass_order', math.nan)
            if matched_order is not None and math.isfinite(pass_order):
                map_speed = mean_speed * matched_order / pass_order
            size, size_uncertainty, size_note = _invert_size_map(
                defect_passage_time, passage_time, SIZE_COVERAGE_FACTOR * standard, map_speed
            )
            size_note = size_note or ''

    message = _message(
        level,
        fault_type,
        reported,
        verdict,
        results,
        config,
        predicted_frequency,
        matched_frequency,
        frequency_error,
        found,
        band,
        band_choice,
        tracked,
        size,
        size_uncertainty,
        size_note,
        orders,
    )
    return Diagnosis(
        indicator=reported.indicator,
        level=level,
        assessed=True,
        predicted_frequency=predicted_frequency,
        matched_frequency=matched_frequency,
        frequency_error=frequency_error,
        harmonics_found=found,
        harmonic_amplitudes=reported.carrier_amplitudes,
        noise_floor=reported.carrier_floors,
        harmonic_ratios=reported.carrier_ratios,
        band=(float(band[0]), float(band[1])),
        band_kurtosis=band_kurtosis,
        band_choice=band_choice,
        order_tracked=bool(tracked),
        shaft_frequency=shaft_frequency,
        signature_correlation=correlation,
        passage_time=passage_time,
        size_estimate=size,
        size_uncertainty=size_uncertainty,
        size_note=size_note,
        message=message,
        fault_type=fault_type,
        hypothesis=reported.name,
        threshold=reported.threshold,
        hypotheses=verdict.results,
        dominance=verdict.dominance,
        frequency_source=orders.source,
        spectrum=EnvelopeSpectrum(
            frequency=axis * shaft_frequency,
            amplitude=amplitude,
            band=(float(band[0]), float(band[1])),
        ),
    )


#: Short names of the hypotheses' fundamentals, for messages.
FUNDAMENTAL_NAMES = {
    'outer_race': 'BPFO',
    'inner_race': 'BPFI',
    'rolling_element': '2xBSF',
    'shaft': '1x',
}


def _message(
    level,
    fault_type,
    reported,
    verdict,
    results,
    config,
    predicted,
    matched,
    error,
    found,
    band,
    band_choice,
    tracked,
    size,
    size_u,
    size_note,
    orders,
):
    name = FUNDAMENTAL_NAMES[reported.name]
    what = fault_type.replace('_', ' ') + ' fault' if fault_type != 'none' else level
    head = (
        f'{what}: {reported.name} indicator {reported.indicator:.2f} '
        f'(threshold {reported.threshold:g}), {name} predicted {predicted:.1f} Hz'
    )
    if matched is not None:
        head += (
            f', matched {matched:.1f} Hz ({error * 100:+.2f} %), '
            f'{found}/{config.harmonics} harmonics'
        )
    else:
        head += ', no harmonic found'
    if verdict.dominance is not None and level != 'ok':
        head += f', {verdict.dominance:.1f}x the next hypothesis'
    others = ', '.join(
        f'{h.name} {h.indicator:.2f}'
        + (f' (explained by {h.explained_by})' if h.explained_by else '')
        for h in verdict.results
        if h.name != reported.name
    )
    if others:
        head += f'; others: {others}'
    shaft = results.get('shaft')
    if shaft is not None and shaft.margin >= 1 and level == 'ok':
        head += '; shaft-related lines (1x, 2x, ... shaft), not a bearing fault'
    if orders.bpfi is None:
        head += '; only the outer-race hypothesis (no BPFI/BSF given)'
    if orders.source != 'loaded contact angle':
        head += f'; orders from the {orders.source}'
    head += f', band {band[0]:.0f}-{band[1]:.0f} Hz ({band_choice})' + (
        ', order-tracked' if tracked else ''
    )
    if size is not None:
        head += f', size {math.degrees(size):.2f} deg +- {math.degrees(size_u):.2f} deg'
    elif fault_type == 'outer_race' and size_note:
        head += f'; no size: {size_note}'
    return head
