"""Plausibility checks of live inputs, free of ROS so the node and replay share them.

Each check returns None for a good value or a short reason for a bad one; the
caller counts, logs and reports the reason. Limits are passed in (they are
node parameters), never global.
"""

import math
from dataclasses import dataclass

import numpy as np

from acbb_ros.model.solver import SolveStatus
from acbb_ros.units import RPM


@dataclass(frozen=True)
class InputLimits:
    """What counts as absurd. Defaults fit industrial spindles and test rigs."""

    max_speed: float = 20000 * RPM  #: [rad/s]
    max_force: float = 1e6  #: per component [N]
    max_moment: float = 1e4  #: per component [N m]
    max_acceleration: float = 1e5  #: per sample [m/s^2] (10^4 g: beyond any accelerometer)
    max_block_samples: int = 1_000_000  #: per vibration message


def speed_problem(speed, limits):
    if not math.isfinite(speed):
        return f'speed is not finite ({speed})'
    if abs(speed) > limits.max_speed:
        return f'|speed| {abs(speed):.1f} rad/s exceeds the limit {limits.max_speed:.1f} rad/s'
    return None


def load_problem(force, moment, limits, kind='angular_contact'):
    """Check a wrench (force [N], moment [N m], 3-vectors): finite, not absurd, physical.

    ``kind`` is the bearing kind (acbb_ros.model.bearing.KINDS; None: not
    known yet, taken as angular contact). A deep-groove bearing takes any
    thrust, including none and either sign. An angular-contact row takes no
    negative thrust (its balls would be over the groove shoulder) and no
    radial load or moment without thrust (its ring would slide off the balls);
    with no load at all (an idle machine) it is fine.

    Whether a thrust can hold a given radial load and moment is left to the
    solver: an equilibrium that exists but is outside the model has status
    OUTSIDE_MODEL (:func:`solution_problem`), one that does not exist does not
    converge; both are reported, neither is published.
    """
    # Plain tests of the six numbers: this runs for every load message.
    fx, fy, fz = force
    mx, my, mz = moment
    bound, moment_bound = limits.max_force, limits.max_moment
    # A component strictly inside its bound is finite (NaN fails every comparison, an
    # infinity a strict one even against an infinite bound) and not beyond it: the usual
    # load passes both tests of _wrench_bound_problem in twelve comparisons (instead of six
    # calls of isfinite and six of abs); any other load is given its reason there.
    if not (
        -bound < fx < bound
        and -bound < fy < bound
        and -bound < fz < bound
        and -moment_bound < mx < moment_bound
        and -moment_bound < my < moment_bound
        and -moment_bound < mz < moment_bound
    ):
        problem = _wrench_bound_problem(fx, fy, fz, mx, my, mz, bound, moment_bound)
        if problem:
            return problem
    if kind == 'deep_groove' or fz > 0:
        return None
    if fz < 0:
        return f'thrust Fz = {fz:g} N: an angular-contact bearing needs positive thrust'
    if fx != 0 or fy != 0 or mx != 0 or my != 0 or mz != 0:  # Fz = 0 here
        return (
            'thrust Fz = 0 N with a radial load or moment: an angular-contact bearing needs '
            'positive thrust to carry them'
        )
    return None


def _wrench_bound_problem(fx, fy, fz, mx, my, mz, bound, moment_bound):
    """:func:`load_problem`'s finiteness and bound tests of a wrench: the reason, or None."""
    isfinite = math.isfinite
    if not (
        isfinite(fx)
        and isfinite(fy)
        and isfinite(fz)
        and isfinite(mx)
        and isfinite(my)
        and isfinite(mz)
    ):
        return 'load has a non-finite component'
    if abs(fx) > bound or abs(fy) > bound or abs(fz) > bound:
        return f'a force component exceeds {bound:g} N'
    if abs(mx) > moment_bound or abs(my) > moment_bound or abs(mz) > moment_bound:
        return f'a moment component exceeds {moment_bound:g} N m'
    return None


def block_extremes(values):
    """(min, max) of a float block, NaN if it has a NaN; None for an empty block.

    The two reductions both checks need (:func:`vibration_problem`,
    :func:`sensor_problem`), computed once per block by the caller that runs both.
    """
    if len(values) == 0:
        return None
    return float(values.min()), float(values.max())


def vibration_problem(samples, declared_size, limits, *, extremes=None):
    """Check a vibration block: ``samples`` as received.

    ``declared_size`` is the size from the layout (None if no layout).
    ``extremes``: :func:`block_extremes` of the block as floats, if the caller has them.
    """
    n = len(samples)
    if n == 0:
        return 'empty vibration block'
    if n > limits.max_block_samples:
        return f'vibration block of {n} samples exceeds {limits.max_block_samples}'
    if declared_size is not None and declared_size != n:
        return f'layout says {declared_size} samples but the block has {n}'
    low, high = extremes or block_extremes(np.asarray(samples, dtype=float))
    # min and max propagate NaN and reach any infinity: both finite iff every sample is.
    if not (math.isfinite(low) and math.isfinite(high)):
        return 'vibration block has non-finite samples'
    if max(-low, high) > limits.max_acceleration:
        return f'vibration sample beyond {limits.max_acceleration:g} m/s^2'
    return None


@dataclass(frozen=True)
class SensorLimits:
    """
    What a live accelerometer channel's blocks look like; outside it the sensor is faulty.

    ISO 13373-1 (data acquisition for vibration condition monitoring) asks
    that the measurement chain be checked before data are analysed: a dead,
    disconnected, saturated or overloaded channel gives data that look like a
    quiet machine. These are the usual acquisition checks (the defaults are
    the monitor settings ``vibration.*`` in :mod:`acbb_ros.monitor.settings`).
    """

    flat_ptp: float = 1e-6  #: a block whose peak-to-peak is below this is constant [m/s^2]
    stuck_run: int = 100  #: this many equal consecutive samples: a stuck value [samples]
    clip_fraction: float = 0.01  #: share of samples at the block's peak: clipping [-]
    min_rms: float = 1e-3  #: AC RMS below this: no live sensor [m/s^2]
    max_rms: float = 1000.0  #: AC RMS above this: overload or wrong scale [m/s^2]


def sensor_problem(values, limits, *, extremes=None):
    """
    Why a finite vibration block cannot be from a working sensor, or None.

    Checks, in order: flat line (constant block), clipping (many samples exactly
    at the block's peak magnitude, the plateau a saturated amplifier or ADC
    leaves), stuck value (a long run of one value), implausible RMS.
    ``values`` is a float array (already checked finite by
    :func:`vibration_problem`); ``extremes`` its :func:`block_extremes`, if known.
    """
    n = len(values)
    low, high = extremes or block_extremes(values)

    def equal_to(level):
        return int(np.count_nonzero(values == level))

    def repeats():
        return n - 1 - int(np.count_nonzero(values[1:] != values[:-1]))

    def rms():
        # np.std's arithmetic (mean, deviations, pairwise sum of squares), without its overhead.
        deviation = values - values.sum() / n
        return math.sqrt(float((deviation * deviation).sum() / n))

    return _sensor_verdict(values, low, high, limits, equal_to, repeats, rms)


def sensor_problems(blocks, limits):
    """
    :func:`block_extremes` and :func:`sensor_problem` of each row of ``blocks``.

    ``blocks`` is a (blocks, samples) float array, samples >= 1. The same
    numbers and answers as the functions of each row (the reductions run
    along each row as they run along a 1-D block), with each reduction made
    once for all rows: for the replay, which has a chunk's blocks at once.
    A row that is not finite gets its extremes and a meaningless problem
    (:func:`vibration_problem` refuses such a block first).

    Returns
    -------
    list of ((low, high), problem or None)

    """
    count, n = blocks.shape
    with np.errstate(invalid='ignore', over='ignore'):
        lows, highs = blocks.min(axis=1), blocks.max(axis=1)
        # The samples at the peak magnitude max(-low, high): those at +peak (= high) if high
        # is it, and those at -peak (= low) if -low is. One comparison of every sample with
        # its row's level at the peak; a row with both ends there (high = -low) counts its
        # low end on its own.
        peaks = np.maximum(-lows, highs)
        high_end, low_end = highs == peaks, -lows == peaks
        at_level = _row_counts(blocks == np.where(high_end, highs, lows)[:, None])
        at_peak = np.where(high_end | low_end, at_level, 0)
        for k in np.flatnonzero(high_end & low_end).tolist():
            at_peak[k] += np.count_nonzero(blocks[k] == lows[k])
        # Equal neighbours (a != b is exactly not a == b, NaN included).
        repeats = _row_counts(blocks[:, 1:] == blocks[:, :-1])
        deviation = blocks - (blocks.sum(axis=1) / n)[:, None]
        mean_squares = np.multiply(deviation, deviation, out=deviation).sum(axis=1) / n
        # The rows where a check of _sensor_verdict could fire (its tests, vectorized; NaN
        # fails every comparison, so a row that is not finite is among them): only they
        # go through it, the others have no problem (the verdict of a live block, in
        # Python, was most of the cost).
        rms = np.sqrt(np.maximum(mean_squares, 0.0))  # math.sqrt's correctly rounded root
        quiet = (
            (highs - lows > limits.flat_ptp)
            & ~((at_peak > 1) & (at_peak >= limits.clip_fraction * n))
            & ((n < limits.stuck_run) | (repeats < limits.stuck_run - 1))
            & (rms >= limits.min_rms)
            & (rms <= limits.max_rms)
        )
    repeats = repeats.tolist()
    mean_squares = mean_squares.tolist()
    out = []
    for k, (low, high, fine) in enumerate(
        zip(lows.tolist(), highs.tolist(), quiet.tolist(), strict=True)
    ):
        if fine:
            out.append(((low, high), None))
            continue

        def equal_to(level, row=blocks[k]):
            return int(np.count_nonzero(row == level))

        problem = _sensor_verdict(
            blocks[k],
            low,
            high,
            limits,
            equal_to,
            lambda k=k: repeats[k],
            lambda k=k: math.sqrt(mean_squares[k]) if mean_squares[k] >= 0 else math.nan,
        )
        out.append(((low, high), problem))
    return out


def _row_counts(mask):
    """Count the True elements of each row of a 2-D boolean array (``count_nonzero(m, 1)``).

    Counted from the positions of the True ones, which a live block has few of: a pass
    over the mask instead of a conversion to integers and a sum along the rows.
    """
    rows, width = mask.shape
    if not width:
        return np.zeros(rows, dtype=np.intp)
    return np.bincount(np.flatnonzero(mask) // width, minlength=rows)


def _sensor_verdict(values, low, high, limits, equal_to, repeats, rms):
    """:func:`sensor_problem` of a block given its extremes and ways to count and measure it.

    ``equal_to(level)``: samples equal to ``low`` or ``high``; ``repeats()``:
    equal neighbours; ``rms()``: AC RMS [m/s^2]. Each is asked for only when a
    check needs it.
    """
    n = len(values)
    peak_to_peak = high - low
    if peak_to_peak <= limits.flat_ptp:
        return f'flat line: every sample is {values[0]:.6g} m/s^2 (dead or disconnected sensor?)'
    # The peak magnitude is max |v| = max(-min, max); |v| reaches it only at +-peak.
    peak = max(-low, high)
    at_peak = equal_to(high) if high == peak else 0
    if -low == peak:
        at_peak += equal_to(low)
    if at_peak > 1 and at_peak >= limits.clip_fraction * n:
        return (
            f'clipping: {at_peak} of {n} samples at the peak {peak:.6g} m/s^2 '
            '(sensor or input range saturated)'
        )
    # A run of r equal samples holds r - 1 equal neighbours: with fewer than
    # stuck_run - 1 in the whole block (a live signal has next to none) there is none.
    if n >= limits.stuck_run and repeats() >= limits.stuck_run - 1:
        changes = np.flatnonzero(np.diff(values) != 0)
        edges = np.concatenate(([-1], changes, [n - 1]))
        run = int(np.diff(edges).max())
        if run >= limits.stuck_run:
            return f'stuck value: one value repeated for {run} samples'
    value = rms()
    if value < limits.min_rms:
        return f'implausible RMS {value:.3g} m/s^2 (below {limits.min_rms:g}: no live sensor?)'
    if value > limits.max_rms:
        return f'implausible RMS {value:.3g} m/s^2 (above {limits.max_rms:g}: overload or scale?)'
    return None


def solution_problem(solution):
    """Why a converged solution is outside what the model describes, or None.

    The rule is the model's (:class:`acbb_ros.model.solver.SolveStatus`
    ``OUTSIDE_MODEL``, decided with the bearing's kind): for an angular-contact
    bearing a ball loaded against the inner ring at a contact angle outside
    (0, 90) deg is over the groove shoulder (the model's groove is a full
    circle, a real bearing has a shoulder there), e.g. under an extreme
    moment or a radial load with too little thrust; for a deep-groove bearing
    either sign is physical and only |angle| at its shoulder limit (if the
    bearing gives one) or 90 deg is outside. A ball whose inner contact has
    opened does not count (it is held on the outer race by its centrifugal
    force alone, at an outer angle of about zero, docs/model.md §4).
    """
    return status_problem(solution.status, solution.status_message)


def status_problem(status, message):
    """:func:`solution_problem` of a converged solution with ``status`` and ``status_message``.

    For the steps of a batch, which hold them as sequences (``Sweep.status``).
    """
    if status is SolveStatus.OUTSIDE_MODEL:
        return message
    return None
