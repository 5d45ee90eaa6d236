"""
Competing fault hypotheses tested on one envelope (order) spectrum.

A localized defect on a rolling-element bearing shows as lines of the squared
envelope's spectrum whose pattern names the part (Randall & Antoni, MSSP 25,
2011, sections 2 and 3):

* **outer race** -- harmonics of BPFO; the defect is fixed, the load on it
  constant: no sidebands;
* **inner race** -- harmonics of BPFI with sidebands at +-1x shaft: the
  defect turns with the shaft through the load zone, which modulates the
  strikes once per revolution;
* **rolling element** -- harmonics of 2 x BSF (the spall strikes both races
  once per spin revolution) with sidebands at +-FTF (the ball is carried
  through the load zone by the cage);
* **shaft** -- lines at 1x, 2x, ... shaft (unbalance, misalignment,
  looseness): not a bearing fault, but an explanation of lines that happen to
  sit where a race hypothesis looks (b218's BPFO order 6.88 has 7x shaft
  inside its +-2 % slip band).

Each hypothesis is scored the same way on the same normalized spectrum: the
spectrum divided by one noise floor (a running median with the lines
masked, :func:`noise_floor`), maximum-filtered over +-1 bin; the indicator is
the weighted mean of that ratio over the hypothesis' lines (carriers weight 1,
each sideband ``SIDEBAND_WEIGHT``) at the best fundamental within its slip
band. Each has its own threshold for a common false-alarm rate (see the
thresholds in :mod:`acbb_ros.diagnosis.fault`), so their *margins*
(indicator / threshold) are comparable. Explaining away, in this order:

1. a race hypothesis whose found lines (or whose pattern's lines at the
   best fundamental) all sit on integer shaft orders -- or, when the
   electrical line frequency is configured, on its multiples (mains
   interference: 120 Hz and 360 Hz in the MFPT baselines) -- is searched
   again with those orders masked (nothing else supports it);
2. the hypothesis with the largest margin is accepted first; the lines it
   found are masked for the others, which are searched again, and so on. A
   weaker family cannot borrow a stronger family's lines.

The verdict is the accepted-first race hypothesis when its margin reaches 1;
``dominance`` is its margin over the next race hypothesis' margin.

Pure numpy (no ROS); axes in orders (cycles per shaft revolution).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

#: Names of the hypotheses, in the order they are reported.
HYPOTHESES = ('outer_race', 'inner_race', 'rolling_element', 'shaft')
#: The race (bearing-fault) hypotheses: the values of ``fault_type`` besides 'none'.
RACE_HYPOTHESES = HYPOTHESES[:3]
FAULT_TYPES = ('none',) + RACE_HYPOTHESES
#: Numeric code of each fault type on the ``fault`` topic (a JointState carries numbers only).
FAULT_TYPE_CODES = {name: float(i) for i, name in enumerate(FAULT_TYPES)}

#: Weight of each sideband line against its carrier's 1: a sideband pair weighs as
#: much as the carrier, so a strongly modulated inner-race fault (carrier weak,
#: sidebands strong, as on a heavily radially loaded rig) and an unmodulated one
#: (pure thrust: a uniform load zone, no sidebands) score alike.
SIDEBAND_WEIGHT = 0.5
#: Half-width of the running-median noise floor [fraction of the lowest race
#: fundamental]: half the line spacing, so the floor stays local (the squared
#: envelope's spectrum of band-limited noise falls towards the band width).
FLOOR_HALF_WIDTH = 0.5
#: ... but never fewer than this many bins either side: the median of n
#: Rayleigh-distributed bins scatters by ~1.2 / sqrt(n) relative, so >= 100
#: bins keep the floor within ~12 % (1 sd).
MIN_FLOOR_HALF_BINS = 50
#: Step of the running median's centres [fraction of its half-width]: the floor
#: is interpolated linearly between them (it varies over many line spacings only).
FLOOR_STEP_FRACTION = 0.25
#: The first pass's bins this many times above its floor are lines (for noise,
#: P(Rayleigh > 4 x median) = exp(-(4 x 1.18)^2 / 2) ~ 1.5e-5 per bin: no noise
#: bin is lost), and are left out of the second pass with FLOOR_GUARD_BINS
#: either side (the Hann main lobe, +-2 bins, and one more).
FLOOR_OUTLIER_RATIO = 4.0
FLOOR_GUARD_BINS = 3
#: Lowest bin the floor uses: bins 0-2 carry the Hann leakage of the squared
#: envelope's (removed) mean.
FLOOR_FIRST_BIN = 3
#: A line's peak is the largest bin within +-1 bin of its position: the Hann
#: main lobe (+-2 bins) and the broadening by slip jitter both fit.
PEAK_HALF_WIDTH_BINS = 1
#: The candidate fundamental is stepped in this fraction of a bin over the
#: highest multiplier, so every line visits every bin of its band.
CANDIDATE_STEP_BINS = 0.5
#: A slip band is never narrower than this many bins either side (short windows).
MIN_SLIP_HALF_WIDTH_BINS = 2
#: A line coincides with an integer shaft order (or with another hypothesis'
#: found line) when its peak bin lies within this many bins of it: the peak
#: search's +-1 bin plus one bin of the other line's own spread.
COINCIDENCE_BINS = 2
#: The ratio a masked (explained) line counts with: the floor itself, 1.
EXPLAINED_RATIO = 1.0
#: Sidebands either side of each harmonic an accepted inner-race or
#: rolling-element family claims: a load zone of half-angle 90 deg modulates
#: with 1x, 2x, 3x... (its Fourier series falls by ~10 dB by the third), so
#: lines up to +-3 spacings belong to it, not to a weaker hypothesis.
FAMILY_SIDEBANDS = 3
#: Relative half-width a family line claims around its peak [-]: the cage slip is a
#: random walk, so harmonic k of a slipping fault spreads into skirts that grow with
#: k (b218's 4th BPFO harmonic, 27.5 orders, stands 2-6 x the floor over +-0.3
#: orders with 1 % jitter); half the 2 % slip band holds them.
FAMILY_SPREAD = 0.01


@dataclass(frozen=True)
class FaultOrders:
    """
    The characteristic orders (frequency / shaft frequency) the hypotheses look for.

    Attributes
    ----------
    bpfo, bpfi, bsf, ftf : float
        Ball-pass orders of the outer and inner race, ball-spin order and
        cage (fundamental train) order [-], > 0 (bpfi, bsf, ftf may be None:
        that hypothesis is then not tested).
    contact_angle : float or None
        Contact angle they were computed at [rad].
    source : str
        Where they come from, for messages: 'loaded contact angle' (the
        model's solution) or 'free contact angle (kinematics)'.

    """

    bpfo: float
    bpfi: Optional[float] = None
    bsf: Optional[float] = None
    ftf: Optional[float] = None
    contact_angle: Optional[float] = None
    source: str = 'loaded contact angle'

    def __post_init__(self):
        for name in ('bpfo', 'bpfi', 'bsf', 'ftf'):
            value = getattr(self, name)
            if value is None and name != 'bpfo':
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float, np.integer, np.floating))
                or not math.isfinite(value)
                or value <= 0
            ):
                raise ValueError(f'FaultOrders.{name}: must be a finite number > 0, got {value!r}')
            object.__setattr__(self, name, float(value))

    @classmethod
    def from_frequencies(cls, frequencies, shaft_frequency, source='loaded contact angle'):
        """Build from ``DefectFrequencies`` [Hz] (model.kinematics) at ``shaft_frequency`` [Hz]."""
        f = abs(float(shaft_frequency))
        return cls(
            bpfo=frequencies.bpfo / f,
            bpfi=frequencies.bpfi / f,
            bsf=frequencies.bsf / f,
            ftf=frequencies.ftf / f,
            contact_angle=float(frequencies.contact_angle),
            source=source,
        )

    @classmethod
    def from_bearing(cls, bearing, contact_angle=None):
        """Build the kinematic orders of ``bearing`` at ``contact_angle`` [rad] (None: free)."""
        from acbb_ros.model.kinematics import defect_frequencies

        angle = bearing.free_contact_angle if contact_angle is None else contact_angle
        source = 'free contact angle (kinematics)' if contact_angle is None else 'contact angle'
        # At 2 pi rad/s the shaft turns at 1 Hz: the frequencies are the orders.
        return cls.from_frequencies(defect_frequencies(bearing, 2 * math.pi, angle), 1.0, source)

    def fundamental(self, name):
        """Return the predicted fundamental order of ``name``, or None if not testable."""
        if name == 'outer_race':
            return self.bpfo
        if name == 'inner_race':
            return self.bpfi
        if name == 'rolling_element':
            return None if self.bsf is None or self.ftf is None else 2 * self.bsf
        if name == 'shaft':
            return 1.0
        raise ValueError(f'unknown hypothesis {name!r}')


@dataclass(frozen=True)
class HypothesisResult:
    """
    One hypothesis scored on the envelope spectrum.

    Attributes
    ----------
    name : str
        One of :data:`HYPOTHESES`.
    indicator : float
        Weighted mean peak-to-floor ratio of its lines at the best fundamental
        [-] (about 1.5-2 on noise), after explaining away.
    threshold : float
        Its threshold [-] (same false-alarm rate for every hypothesis).
    predicted_order : float
        Predicted fundamental [orders].
    matched_order : float or None
        Fundamental measured from the found lines [orders], None without one.
    lines_found : int
        Lines whose peak is >= the harmonic threshold x floor.
    lines : int
        Lines searched (carriers and sidebands).
    carrier_ratios, carrier_amplitudes, carrier_floors : tuple of float
        (H,) peak / floor, peak [(signal unit)^2] and floor at each carrier
        harmonic k x fundamental.
    explained_by : str
        '' or what masked lines of it: 'shaft' or another hypothesis' name.

    """

    name: str
    indicator: float
    threshold: float
    predicted_order: float
    matched_order: Optional[float]
    lines_found: int
    lines: int
    carrier_ratios: Tuple[float, ...]
    carrier_amplitudes: Tuple[float, ...]
    carrier_floors: Tuple[float, ...]
    explained_by: str = ''

    @property
    def margin(self):
        """Margin indicator / threshold [-]: >= 1 raises this hypothesis."""
        return self.indicator / self.threshold


@dataclass(frozen=True)
class _Pattern:
    """Lines of one hypothesis: position = multiplier x fundamental + offset [orders]."""

    name: str
    fundamental: float
    tolerance: float  # relative half-width of the slip band
    multipliers: np.ndarray
    offsets: np.ndarray
    weights: np.ndarray
    carrier: np.ndarray  # bool: a k x fundamental line
    spacing: float  # of the sidebands [orders] (the largest |offset|), 0 without them
    highest: float  # the largest multiplier
    weight_sum: float  # the sum of the weights


def patterns(orders, config):
    """Return the line patterns of the testable hypotheses for ``orders`` and ``config``."""
    H = config.harmonics
    out = []
    for name in HYPOTHESES:
        f = orders.fundamental(name)
        if f is None:
            continue
        sidebands = name not in ('outer_race', 'shaft')
        multipliers, sides, weights, carrier, highest, weight_sum = _line_layout(H, sidebands)
        spacing = 0.0
        if sidebands:
            spacing = 1.0 if name == 'inner_race' else orders.ftf
            offsets = sides * spacing
        else:
            offsets = sides
        tolerance = {
            'outer_race': config.slip_tolerance,
            'inner_race': config.slip_tolerance,
            'rolling_element': config.rolling_element_slip_tolerance,
            'shaft': 0.0,  # the shaft speed is measured: its lines do not slip
        }[name]
        out.append(
            _Pattern(
                name,
                f,
                tolerance,
                multipliers,
                offsets,
                weights,
                carrier,
                spacing,
                highest,
                weight_sum,
            )
        )
    return out


@functools.lru_cache(maxsize=8)
def _line_layout(harmonics, sidebands):
    """(multipliers, offsets / spacing, weights, carrier, highest, weight sum) of a pattern.

    Without sidebands: the harmonics 1..H, offsets 0, weights 1, all carriers. With
    them: each harmonic followed by its lower and upper sideband (offsets -1, +1
    spacing, weight SIDEBAND_WEIGHT). The last line is thus the highest: the largest
    multiplier with the largest offset. Then the largest multiplier and the weights'
    sum. The same for every window: built once per H (the arrays read-only).
    """
    k = np.arange(1, harmonics + 1, dtype=float)
    if sidebands:
        layout = (
            np.repeat(k, 3),
            np.tile([0.0, -1.0, 1.0], harmonics),
            np.tile([1.0, SIDEBAND_WEIGHT, SIDEBAND_WEIGHT], harmonics),
            np.tile([True, False, False], harmonics),
        )
    else:
        layout = (k, np.zeros(harmonics), np.ones(harmonics), np.ones(harmonics, dtype=bool))
    for array in layout:
        array.flags.writeable = False
    return (*layout, float(layout[0].max()), layout[2].sum())


def highest_order(pattern_list):
    """Highest line position any pattern searches [orders].

    Each pattern's highest is its last line (:func:`_line_layout`): the largest
    multiplier x the top of the slip band plus the largest offset (rounding keeps the
    order, so this is the largest of every line's multiplier x fundamental x (1 +
    tolerance) + offset, not only close to it).
    """
    return max(
        float(p.highest * p.fundamental * (1 + p.tolerance) + p.spacing) for p in pattern_list
    )


def _neighbour_maximum(values):
    """Maximum of each value and its two neighbours (an edge counts its own value twice).

    What ``scipy.ndimage.maximum_filter1d(values, size=3)`` gives (its default
    'reflect' edges), in two numpy passes and without importing scipy.ndimage.
    """
    out = np.array(values, dtype=float)
    np.maximum(out[1:], values[:-1], out=out[1:])
    np.maximum(out[:-1], values[1:], out=out[:-1])
    return out


def _dilate(mask, reach):
    """``mask`` widened by ``reach`` positions either side (False beyond the ends).

    What ``scipy.ndimage.binary_dilation(mask, iterations=reach)`` gives in 1-D.
    """
    out = np.array(mask, dtype=bool)
    for shift in range(1, min(reach, len(out)) + 1):
        out[shift:] |= mask[:-shift]
        out[:-shift] |= mask[shift:]
    return out


def _row_nanmedians(windows, finite=None):
    """Median of each row of ``windows`` leaving out NaN (NaN for an all-NaN row).

    What ``numpy.nanmedian(windows, axis=1)`` gives (the same two middle values
    averaged), without its masked-array path for short rows, ~9x slower here:
    one sort (NaN sorts last), then the middle of each row's finite values (an
    all-NaN row's middle values are NaN). ``finite``: each row's count of
    non-NaN values, when the caller has it; then ``windows`` (C-contiguous, the
    caller's copy) is sorted in place.
    """
    if finite is None:
        ordered = np.sort(windows, axis=1)
        finite = np.count_nonzero(~np.isnan(windows), axis=1)
    else:
        ordered = windows
        ordered.sort(axis=1)
    # Row r's k-th smallest value is ordered.flat[r x width + k].
    width = ordered.shape[1]
    starts = np.arange(0, ordered.size, width)
    flat = ordered.ravel()
    lower = flat[starts + np.maximum((finite - 1) // 2, 0)]
    upper = flat[starts + finite // 2]
    return (lower + upper) / 2


def _window_counts(values, centres, half, inside):
    """Non-NaN values of ``values`` within +-``half`` of each of ``centres``.

    ``inside``: how many bins each window holds inside the spectrum. Those less the NaN
    bins within it, counted by two binary searches in the few NaN bins: what counting
    them in the gathered windows gives, without a pass over each of the ~8 overlapping
    windows.
    """
    nan = np.flatnonzero(np.isnan(values))
    return inside - (
        np.searchsorted(nan, centres + half, 'right') - np.searchsorted(nan, centres - half)
    )


def noise_floor(amplitude, step, half_width):
    """
    Running-median noise floor of an envelope spectrum, lines masked.

    Parameters
    ----------
    amplitude : numpy.ndarray
        (F,) spectrum.
    step : float
        Bin width [axis unit].
    half_width : float
        Half-width of the median [axis unit] (at least MIN_FLOOR_HALF_BINS bins).

    Returns
    -------
    numpy.ndarray
        (F,) floor, > 0. Two passes: the second leaves out the bins the first
        found FLOOR_OUTLIER_RATIO above it (and their neighbours).

    Notes
    -----
    The second pass takes again only the medians whose windows hold a bin the
    first pass found a line's: the others see the same values, so the same
    median (and without any line the floor is the first pass').
    """
    n = len(amplitude)
    half = max(int(round(half_width / step)), MIN_FLOOR_HALF_BINS)
    centres, bins, inside = _floor_windows(n, half)
    width = 2 * half + 1
    amplitude = np.asarray(amplitude, dtype=float)
    # NaN-padded by ``half`` either side; the pads stay NaN, the middle is refilled for the
    # second pass. Window c is padded[centres[c] : centres[c] + width].
    padded = np.full(n + 2 * half, np.nan)
    values = padded[half : half + n]
    values[:] = amplitude
    values[: min(FLOOR_FIRST_BIN, n)] = np.nan
    # Window s is row s of the sliding view (what numpy's sliding_window_view and as_strided
    # give, without their ~5-15 us of checks): gathering the rows of the median's centres
    # copies whole rows (~2x faster than gathering their bins one by one).
    windows = np.ndarray((n, width), padded.dtype, padded, 0, padded.strides * 2)
    counts = _window_counts(values, centres, half, inside)
    medians = _row_nanmedians(windows[centres], counts)
    floor = _interpolated_floor(bins, centres, medians)
    if floor is None:
        return np.full(n, _TINY)
    lines = _dilate(amplitude > FLOOR_OUTLIER_RATIO * floor, FLOOR_GUARD_BINS)
    values[lines] = np.nan
    kept = _window_counts(values, centres, half, inside)
    changed = kept != counts
    if changed.any():
        medians[changed] = _row_nanmedians(windows[centres[changed]], kept[changed])
        floor = _interpolated_floor(bins, centres, medians)
        if floor is None:
            return np.full(n, _TINY)
    return np.maximum(floor, _TINY)


def _interpolated_floor(bins, centres, medians):
    """Interpolate the floor at ``bins`` between the usable (finite, > 0) medians (or None)."""
    good = np.isfinite(medians) & (medians > 0)
    if good.all():
        return np.interp(bins, centres, medians)
    if not good.any():
        return None
    return np.interp(bins, centres[good], medians[good])


#: Window layouts of the running median kept per (spectrum length, half-width): a monitor's
#: windows have one length and their floors nearly one half-width, so the centres are
#: built once, not once a window. Bounded so that sweeps over lengths cannot grow it.
FLOOR_LAYOUT_CACHE_SIZE = 32


@functools.lru_cache(maxsize=FLOOR_LAYOUT_CACHE_SIZE)
def _floor_windows(n, half):
    """(centres, bins, inside) of the running median (read-only: shared between calls).

    The median centres step by FLOOR_STEP_FRACTION of the half-width (the last one at the
    last bin); bins: the (n,) bin numbers as floats, where the floor is interpolated;
    inside: how many bins of each centre's window lie inside the spectrum.
    """
    stride = max(1, int(round(FLOOR_STEP_FRACTION * half)))
    centres = np.minimum(np.arange(0, n + stride, stride), n - 1)
    bins = np.arange(n, dtype=float)
    inside = np.minimum(centres + half, n - 1) - np.maximum(centres - half, 0) + 1
    for table in (centres, bins, inside):
        table.flags.writeable = False
    return centres, bins, inside


@dataclass
class _Search:
    """One hypothesis' best fundamental and its lines (internal)."""

    indicator: float
    candidate: float
    peaks: np.ndarray  # (J,) peak bin of each line
    ratios: np.ndarray  # (J,) peak / floor at it (EXPLAINED_RATIO where masked)
    found: np.ndarray  # (J,) bool
    matched: Optional[float]


#: Offsets -PEAK_HALF_WIDTH_BINS .. PEAK_HALF_WIDTH_BINS of the bins a line's peak is searched
#: in, from its position.
_PEAK_OFFSETS = np.arange(-PEAK_HALF_WIDTH_BINS, PEAK_HALF_WIDTH_BINS + 1)


def _candidates(pattern, step, last):
    """(candidate fundamentals, (J, C) bin of each line at each candidate) of ``pattern``.

    The candidates step through the slip band by CANDIDATE_STEP_BINS of a bin at the highest
    multiplier (:func:`_fundamentals`); the bins are clipped to 0 .. ``last``. They depend on
    the pattern and the spectrum's bin width only: computed once per pattern and spectrum,
    however often it is searched with other bins masked.
    """
    candidates = _fundamentals(pattern, step)
    positions = pattern.multipliers[:, None] * candidates[None, :] + pattern.offsets[:, None]
    return candidates, _line_bins(positions, step, last)


def _fundamentals(pattern, step):
    """Return the candidate fundamentals of ``pattern`` on a spectrum of bin width ``step``.

    Its slip band (at least MIN_SLIP_HALF_WIDTH_BINS bins either side) in steps of
    CANDIDATE_STEP_BINS of a bin at the highest multiplier.
    """
    f0 = pattern.fundamental
    half = max(pattern.tolerance * f0, MIN_SLIP_HALF_WIDTH_BINS * step)
    stride = CANDIDATE_STEP_BINS * step / pattern.highest
    return np.arange(f0 - half, f0 + half + stride / 2, stride)


def _line_bins(positions, step, last):
    """Return the bins nearest ``positions`` [orders], clipped to 0 .. ``last``."""
    index = np.rint(positions / step).astype(int)
    # Clipped to 0 .. last (numpy.clip's result, without its wrapper's overhead).
    np.maximum(index, 0, out=index)
    np.minimum(index, last, out=index)
    return index


def _search(pattern, step, amplitude, ratio, zmax, masked, harmonic_threshold, grid=None):
    """Best fundamental of ``pattern`` in its slip band, masked bins counting as explained.

    ``grid``: its :func:`_candidates` on this spectrum, when the caller has them.
    """
    last = len(amplitude) - 1
    candidates, index = _candidates(pattern, step, last) if grid is None else grid
    any_masked = bool(masked.any())
    if any_masked:
        # Masked bins neither count nor lend their peaks to neighbours through the +-1 bin
        # maximum: filter after masking.
        z = _neighbour_maximum(np.where(masked, EXPLAINED_RATIO, ratio))
    else:
        z = zmax
    score = (pattern.weights[:, None] * z[index]).sum(axis=0) / pattern.weight_sum
    best = int(np.argmax(score))
    # Each line's peak: the largest unmasked bin within +-PEAK_HALF_WIDTH_BINS of its
    # position (and inside 1 .. last - 1), for all lines at once; the first of equal
    # ones, and the lowest bin when all are masked (what argmax over the slice gave).
    # The bins are clipped to 1 .. last - 1: a clipped one repeats its edge neighbour,
    # which changes neither the lowest largest bin nor the lowest bin.
    centres = index[:, best]
    near = _near(centres, last)
    values = amplitude[near]
    if any_masked:
        values = np.where(masked[near], -np.inf, values)
    i = near[np.arange(len(centres)), np.argmax(values, axis=1)]
    explained = masked[i]
    peaks = np.where(explained, centres, i)
    at_peaks = ratio[i]
    ratios = np.where(explained, EXPLAINED_RATIO, at_peaks)
    found = ~explained & (at_peaks >= harmonic_threshold)
    hits = np.flatnonzero(found)
    lines = _found_lines(hits, pattern.multipliers, pattern.offsets, i, amplitude, ratio)
    matched = _matched(*lines, step)
    return _Search(float(score[best]), float(candidates[best]), peaks, ratios, found, matched)


def _near(centres, last):
    """(J, 3) bins within +-PEAK_HALF_WIDTH_BINS of each of ``centres``, clipped to 1..last-1."""
    near = centres[:, None] + _PEAK_OFFSETS[None, :]
    np.maximum(near, 1, out=near)
    np.minimum(near, last - 1, out=near)
    return near


def _found_lines(hits, multipliers, offsets, peaks, amplitude, ratio):
    """Gather what :func:`_matched` reads of the lines ``hits`` (indices into the arrays).

    Lists of their multipliers, offsets, peak bins, the 3 bins around each peak and the
    ratios at the peaks, each gathered at once.
    """
    lines = peaks[hits]
    return (
        multipliers[hits].tolist(),
        offsets[hits].tolist(),
        lines.tolist(),
        amplitude[lines[:, None] + _PEAK_OFFSETS[None, :]].tolist(),
        ratio[lines].tolist(),
    )


def _matched(multipliers, offsets, lines, around, ratios, step):
    """Fundamental measured from found lines (lists of :func:`_found_lines`), or None.

    Each line's sub-bin peak position gives one estimate (position - offset) / k; they are
    averaged with weights (k x peak ratio)^2.
    """
    if not lines:
        return None
    estimates, weights = [], []
    for k, offset, line, values, r in zip(
        multipliers, offsets, lines, around, ratios, strict=True
    ):
        position = (line + _log_parabola_offset(*values)) * step
        estimates.append((position - offset) / k)
        weights.append((k * r) ** 2)
    return _weighted_mean(estimates, weights)


def _first_searches(pattern_list, step, amplitude, ratio, zmax, harmonic_threshold):
    """
    :func:`_search` of every pattern with nothing masked, and each pattern's :func:`_candidates`.

    The same searches, with the patterns' lines stacked: one gather of the +-1 bin maximum
    at every line and candidate, one peak search over every line, instead of a dozen small
    numpy calls per pattern. Each pattern's score is still the sum over its own lines (the
    same sums in the same order), its best candidate the first largest.

    Returns
    -------
    searches : list of _Search
        In ``pattern_list`` order.
    grids : list of (candidates, index)
        Each pattern's :func:`_candidates` (views of the stacked tables), for its searches with
        bins masked.
    lines : tuple
        (peaks, found, multipliers, offsets, candidates, starts): the stacked lines -- every
        pattern's in turn, pattern p's from row starts[p] -- their peaks, whether found, their
        multipliers and offsets, and each line's pattern's best candidate.
    """
    last = len(amplitude) - 1
    fundamentals = [_fundamentals(p, step) for p in pattern_list]
    counts = [len(p.multipliers) for p in pattern_list]
    width = max(len(c) for c in fundamentals)
    # Row p: pattern p's candidates, the columns past its own repeating its last (a column is
    # gathered for every line; only a pattern's own columns are summed).
    candidates = np.empty((len(pattern_list), width))
    for row, own in zip(candidates, fundamentals, strict=True):
        row[: len(own)] = own
        row[len(own) :] = own[-1]
    owner, starts = _stacking(tuple(counts))
    multipliers = np.concatenate([p.multipliers for p in pattern_list])
    offsets = np.concatenate([p.offsets for p in pattern_list])
    weights = np.concatenate([p.weights for p in pattern_list])
    positions = multipliers[:, None] * candidates[owner] + offsets[:, None]
    index = _line_bins(positions, step, last)
    products = weights[:, None] * zmax[index]
    best = []
    grids = []
    for p, start, count, own in zip(pattern_list, starts, counts, fundamentals, strict=True):
        rows = slice(start, start + count)
        score = products[rows, : len(own)].sum(axis=0) / p.weight_sum
        b = int(np.argmax(score))
        best.append((b, float(score[b])))
        grids.append((own, index[rows, : len(own)]))
    columns = np.array([b for b, _ in best])[owner]
    rows = np.arange(len(owner))
    near = _near(index[rows, columns], last)
    peaks = near[rows, np.argmax(amplitude[near], axis=1)]
    ratios = ratio[peaks]
    found = ratios >= harmonic_threshold
    hits = np.flatnonzero(found)
    every = _found_lines(hits, multipliers, offsets, peaks, amplitude, ratio)
    # The found lines of every pattern in turn: pattern p's are hits[ends[p - 1] : ends[p]].
    ends = np.searchsorted(hits, starts + counts).tolist()
    searches = []
    begin = 0
    for start, count, end, own, (b, indicator) in zip(
        starts, counts, ends, fundamentals, best, strict=True
    ):
        rows = slice(start, start + count)
        matched = _matched(*(found_list[begin:end] for found_list in every), step)
        begin = end
        searches.append(
            _Search(indicator, float(own[b]), peaks[rows], ratios[rows], found[rows], matched)
        )
    lines = (peaks, found, multipliers, offsets, candidates[owner, columns], starts)
    return searches, grids, lines


@functools.lru_cache(maxsize=8)
def _stacking(counts):
    """(owner, starts) of patterns of ``counts`` lines stacked (read-only).

    Each row's pattern and each pattern's first row: the same for every window of one
    layout.
    """
    owner = np.repeat(np.arange(len(counts)), counts)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    for table in (owner, starts):
        table.flags.writeable = False
    return owner, starts


def _weighted_mean(values, weights):
    """sum(w x) / sum(w) of two short lists: ``numpy.average``'s result, in plain Python."""
    return sum(w * v for v, w in zip(values, weights, strict=True)) / sum(weights)


def _peak_offset(values, i):
    """Sub-bin offset of the peak at i by a Gaussian (log-parabola) fit, in [-0.5, 0.5]."""
    return _log_parabola_offset(*values[i - 1 : i + 2])


def _log_parabola_offset(left, centre, right):
    """Sub-bin offset of a peak ``centre`` between two neighbours: :func:`_peak_offset`."""
    a, b, c = (math.log(max(v, _TINY)) for v in (left, centre, right))
    curvature = a - 2 * b + c
    if curvature >= 0:
        return 0.0
    return float(min(max(0.5 * (a - c) / curvature, -0.5), 0.5))


_TINY = float(np.finfo(float).tiny)  # the floor of a log


def _cover(bins, centres, reaches):
    """
    Bool mask (len ``bins``) of the positions within ``reaches`` of ``centres`` (all >= 0).

    ``reaches``: one number for all (gathered at once from an offset table), or one per
    centre (a slice per centre over Python ints: for the dozen or so lines of a family
    about twice as cheap as the offset table or as counting the intervals' starts and
    ends with numpy).
    """
    mask = np.zeros(bins, dtype=bool)
    if np.ndim(reaches) == 0:
        # One reach for all (the shaft orders, the line-frequency multiples): every covered
        # position at once from the offsets -reach .. reach, those outside the mask dropped
        # (what the slices' ends clip); ~half the cost of the loop for ~34 shaft orders.
        index = (np.asarray(centres)[:, None] + _reach_offsets(int(reaches))).ravel()
        mask[index[(index >= 0) & (index < bins)]] = True
        return mask
    centres = np.asarray(centres)
    if not isinstance(reaches, np.ndarray) or reaches.shape != centres.shape:
        reaches = np.broadcast_to(reaches, centres.shape)
    for centre, reach in zip(centres.tolist(), reaches.tolist(), strict=True):
        mask[max(0, centre - reach) : centre + reach + 1] = True
    return mask


@functools.lru_cache(maxsize=8)
def _reach_offsets(reach):
    """(2 reach + 1,) offsets -reach .. reach of :func:`_cover` (read-only), once per reach."""
    offsets = np.arange(-reach, reach + 1)
    offsets.flags.writeable = False
    return offsets


#: The sidebands (multiples of the spacing) a family claims either side of each harmonic; and
#: the carrier alone, for a family without sidebands.
_FAMILY_SIDEBANDS = np.arange(-FAMILY_SIDEBANDS, FAMILY_SIDEBANDS + 1)
_NO_SIDEBANDS = np.zeros(1, dtype=int)
_FAMILY_SIDEBANDS.flags.writeable = False
_NO_SIDEBANDS.flags.writeable = False


def _family_lines(pattern, search, step, ratio, harmonic_threshold):
    """(peak bins, reaches [bins]) of the lines of an accepted hypothesis' whole family.

    Its found lines, plus every harmonic of the matched fundamental up to the top
    of the spectrum with sidebands up to +-FAMILY_SIDEBANDS spacings (a load zone
    modulates with many harmonics), wherever the spectrum peaks above the
    harmonic threshold within +-1 bin. Each line claims +-FAMILY_SPREAD of its
    order around its peak, at least COINCIDENCE_BINS.
    """
    f = search.matched if search.matched is not None else search.candidate
    peaks = [search.peaks[search.found]]
    spacing = pattern.spacing
    sidebands = _FAMILY_SIDEBANDS if spacing > 0 else _NO_SIDEBANDS
    top = len(ratio) * step
    last = len(ratio) - 1
    # Every harmonic and sideband at once (np.rint, like round, rounds half to even).
    k = np.arange(1, int(top / f) + 1)
    centres = np.rint((k[:, None] * f + sidebands[None, :] * spacing) / step)
    centres = centres.astype(int).ravel()
    centres = centres[(centres >= 1) & (centres < last)]
    if len(centres):
        near = centres[:, None] + _PEAK_OFFSETS[None, :]
        i = near[np.arange(len(centres)), np.argmax(ratio[near], axis=1)]
        peaks.append(i[ratio[i] >= harmonic_threshold])
    peaks = np.concatenate(peaks)
    reaches = np.maximum(COINCIDENCE_BINS, np.rint(FAMILY_SPREAD * (peaks * step) / step))
    return peaks, reaches.astype(int)


#: Shaft-order masks kept per (spectrum length, bin width): a monitor's windows at one speed
#: share them. Bounded so that sweeps over speeds cannot grow it.
SHAFT_BINS_CACHE_SIZE = 32


@functools.lru_cache(maxsize=SHAFT_BINS_CACHE_SIZE)
def _shaft_bins(n, step):
    """(n,) bins within COINCIDENCE_BINS of an integer shaft order (read-only)."""
    integer_orders = np.arange(1, int(n * step) + 1)
    mask = _cover(n, np.rint(integer_orders / step).astype(int), COINCIDENCE_BINS)
    mask.flags.writeable = False
    return mask


@functools.lru_cache(maxsize=SHAFT_BINS_CACHE_SIZE)
def _no_bins(n):
    """(n,) False: nothing masked (read-only)."""
    mask = np.zeros(n, dtype=bool)
    mask.flags.writeable = False
    return mask


@dataclass(frozen=True)
class Verdict:
    """What :func:`score_hypotheses` concludes (internal to the diagnosis)."""

    results: Tuple[HypothesisResult, ...]  #: in HYPOTHESES order (testable ones)
    strongest: str  #: the race hypothesis with the largest margin after explaining away
    dominance: Optional[float]  #: its margin / the next race hypothesis' margin


def score_hypotheses(
    step, amplitude, pattern_list, thresholds, floor_half_width, config, line_order=None
):
    """
    Score every pattern on one spectrum (axis in orders, bin ``step``), explaining away.

    ``thresholds`` maps hypothesis name -> threshold. ``line_order``: the
    electrical line frequency in orders (None: not explained); its multiples
    explain lines as integer shaft orders do. Returns a :class:`Verdict`.
    """
    floor = noise_floor(amplitude, step, floor_half_width)
    ratio = amplitude / floor
    zmax = _neighbour_maximum(ratio)  # the +-PEAK_HALF_WIDTH_BINS (1) bin maximum
    n = len(amplitude)
    shaft_bins = _shaft_bins(n, step)
    ht = config.harmonic_threshold
    first, grid_list, lines = _first_searches(pattern_list, step, amplitude, ratio, zmax, ht)
    # Each pattern's candidates and their bins, for all of its searches on this spectrum.
    grids = {p.name: grid for p, grid in zip(pattern_list, grid_list, strict=True)}
    # Shaft lines explain a candidate when every line it found, or every line of its
    # pattern, sits on an integer shaft order: nothing else supports it. For every pattern
    # at once: a line not found counts as on them (the found ones decide), ...
    peaks, found, multipliers, offsets, candidates, starts = lines
    any_found = np.logical_or.reduceat(found, starts)
    on_shaft = any_found & np.logical_and.reduceat(shaft_bins[peaks] | ~found, starts)
    # ... and the pattern at its best candidate is locked to them when every line is.
    positions = multipliers * candidates + offsets
    locked = np.logical_and.reduceat(
        np.abs(positions - np.rint(positions)) <= COINCIDENCE_BINS * step, starts
    )
    # Electrical interference (line-frequency multiples) explains the same way; without a
    # line frequency no bin is a line's, and shaft or line is shaft alone.
    none = _no_bins(n)
    on_line = on_either = np.zeros(len(pattern_list), dtype=bool)
    line_bins = none
    if line_order:
        multiples = np.arange(1, int(n * step / line_order) + 1) * line_order
        line_bins = _cover(n, np.rint(multiples / step).astype(int), COINCIDENCE_BINS)
        on_line = any_found & np.logical_and.reduceat(line_bins[peaks] | ~found, starts)
        either = shaft_bins | line_bins
        on_either = any_found & np.logical_and.reduceat(either[peaks] | ~found, starts)
    searches, masks, explained = {}, {}, {}
    for k, p in enumerate(pattern_list):
        s = first[k]
        masks[p.name] = none
        explained[p.name] = ''
        if p.name != 'shaft' and (on_shaft[k] or locked[k] or on_line[k] or on_either[k]):
            if on_shaft[k] or locked[k]:
                masks[p.name], explained[p.name] = shaft_bins, 'shaft'
            elif on_line[k]:
                masks[p.name], explained[p.name] = line_bins, 'line frequency'
            else:
                masks[p.name] = shaft_bins | line_bins
                explained[p.name] = 'shaft, line frequency'
            s = _search(p, step, amplitude, ratio, zmax, masks[p.name], ht, grids[p.name])
        searches[p.name] = s
    by_name = {p.name: p for p in pattern_list}
    races = [p.name for p in pattern_list if p.name != 'shaft']
    remaining = list(races)
    accepted = []
    while remaining:
        best = max(remaining, key=lambda name: searches[name].indicator / thresholds[name])
        remaining.remove(best)
        accepted.append(best)
        s = searches[best]
        # Its family can take lines only from the hypotheses left that found some: without
        # any (always after the last), its lines need not be gathered.
        claimable = [other for other in remaining if searches[other].found.any()]
        if not claimable or not s.found.any():
            continue
        cover = _cover(n, *_family_lines(by_name[best], s, step, ratio, ht))
        for other in claimable:
            o = searches[other]
            if not np.any(cover[o.peaks[o.found]]):
                continue
            masks[other] = masks[other] | cover
            searches[other] = _search(
                by_name[other], step, amplitude, ratio, zmax, masks[other], ht, grids[other]
            )
            explained[other] = ', '.join(filter(None, (explained[other], best)))
    results = []
    for p in pattern_list:
        s = searches[p.name]
        peaks = s.peaks[p.carrier]
        results.append(
            HypothesisResult(
                name=p.name,
                indicator=s.indicator,
                threshold=float(thresholds[p.name]),
                predicted_order=p.fundamental,
                matched_order=s.matched,
                lines_found=int(np.count_nonzero(s.found)),
                lines=len(p.multipliers),
                carrier_ratios=tuple(s.ratios[p.carrier].tolist()),
                carrier_amplitudes=tuple(amplitude[peaks].tolist()),
                carrier_floors=tuple(floor[peaks].tolist()),
                explained_by=explained[p.name],
            )
        )
    margins = {r.name: r.margin for r in results}
    strongest, dominance = '', None
    # Explaining away only lowers the later ones: the first accepted keeps the largest margin.
    if accepted:
        strongest = max(accepted, key=lambda name: margins[name])
        if len(accepted) > 1:
            others = max(margins[name] for name in accepted if name != strongest)
            dominance = margins[strongest] / others if others > 0 else math.inf
    return Verdict(tuple(results), strongest, dominance)
