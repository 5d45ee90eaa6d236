"""What the monitor does each cycle, without ROS: the live node and the offline replay share it.

``MonitorCore`` takes inputs with their receipt times [ns], validates them,
tracks their freshness and the cage angle, solves the model warm-started from
the previous cycle and turns the result into *records*: ``(names, values)``
pairs, one per output topic, that the node wraps into messages and the replay
writes to a bag. Diagnostics come out the same way, as plain status records.

A cycle has two halves around the solve: :meth:`MonitorCore.begin_cycle`
(input state, cage angle; what to solve) and :meth:`MonitorCore.finish_cycle`
(the solution's checks, counters, warm start, records). :meth:`MonitorCore.cycle`
does both with one ``model.solve`` in between (the live node); the replay
begins many cycles, solves them in one batch and finishes them in order.
"""

import collections
import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from acbb_ros.errors import ConfigError
from acbb_ros.monitor.inputs import (
    InputLimits,
    SensorLimits,
    load_problem,
    block_extremes,
    sensor_problem,
    solution_problem,
    speed_problem,
    status_problem,
    vibration_problem,
)
from acbb_ros.model.kinematics import nominal_cage_speed
from acbb_ros.model.signature import defect_signature
from acbb_ros.model.solver import DOF_NAMES, Load, SolveStatus
from acbb_ros.monitor.settings import STATIC_LOAD_KEYS, build_model, check_settings
from acbb_ros.units import RPM

OK, WARN, ERROR, STALE = 0, 1, 2, 3
_TWO_PI = 2 * math.pi  # the cage angle's period [rad] (a constant, not a product a cycle)
#: Span of block receipts over which missing samples are counted [ns]. Receipt
#: times carry the transport's latency: on a loaded host a burst can arrive
#: 0.5 s late, which over 10 s is 5 %, half the default tolerance
#: (vibration.missing_fraction); a lasting loss still shows within 5-10 s.
MISSING_SPAN_NS = 10_000_000_000
#: Shortest span that is judged [ns]: 0.5 s of latency over 5 s is 10 %.
MIN_MISSING_SPAN_NS = 5_000_000_000

BALL_QUANTITIES = (
    'azimuth',
    'contact_angle_inner',
    'contact_angle_outer',
    'force_inner',
    'force_outer',
    'defect_drop',
)
STIFFNESS_NAMES = tuple(f'k_{a}_{b}' for a in DOF_NAMES for b in DOF_NAMES)


@functools.lru_cache(maxsize=8)
def _ball_names(ball_count):
    return tuple(f'ball_{j + 1:02d}/{q}' for j in range(ball_count) for q in BALL_QUANTITIES)


def ball_record(solution):
    names = list(_ball_names(len(solution.azimuth)))
    # (quantity, ball) transposed to ball-major order: the values of np.stack(..., -1).ravel()
    # in a third of its time (this runs every cycle).
    values = np.array([getattr(solution, q) for q in BALL_QUANTITIES], dtype=float)
    return names, values.T.ravel()


def stiffness_record(solution):
    return list(STIFFNESS_NAMES), solution.stiffness.ravel()


def displacement_record(solution):
    return list(DOF_NAMES), np.asarray(solution.displacement)


def signature_record(signature):
    summary = signature.summary()
    return list(summary), np.array(list(summary.values()), dtype=float)


def status_texts(values):
    """[(key, text)] of a status's values, as diagnostic_msgs/KeyValue wants them."""
    out = []
    for key, value in values.items():
        if isinstance(value, float):
            text = f'{value:.6g}'
        elif value is None:
            text = ''
        else:
            text = str(value)
        out.append((key, text))
    return out


FAULT_LEVELS = {'ok': 0.0, 'warn': 1.0, 'fault': 2.0}
#: Hypotheses whose indicators the ``fault`` topic and status carry (as
#: acbb_ros.diagnosis.hypotheses.HYPOTHESES; not imported: the diagnosis costs ~0.2 s of imports).
FAULT_HYPOTHESES = ('outer_race', 'inner_race', 'rolling_element', 'shaft')
#: ``fault_type`` codes on the ``fault`` topic (as acbb_ros.diagnosis.FAULT_TYPE_CODES).
FAULT_TYPE_CODES = {'none': 0.0, 'outer_race': 1.0, 'inner_race': 2.0, 'rolling_element': 3.0}
#: ``Diagnosis.frequency_source`` of orders from the model's loaded contact angle.
MODEL_FREQUENCIES = 'loaded contact angle'


def fault_record(diagnosis):
    """Build the ``fault`` topic: the diagnosis as named values (NaN where there is none)."""

    def value(x, scale=1.0):
        return math.nan if x is None or not math.isfinite(x) else float(x) * scale

    d = diagnosis
    pairs = [
        ('level', FAULT_LEVELS[d.level]),
        ('indicator', value(d.indicator)),
        ('predicted_frequency_hz', value(d.predicted_frequency)),
        ('matched_frequency_hz', value(d.matched_frequency)),
        ('frequency_error', value(d.frequency_error)),
        ('harmonics_found', float(d.harmonics_found)),
        ('signature_correlation', value(d.signature_correlation)),
        ('size_estimate_deg', value(d.size_estimate, 180 / math.pi)),
        ('size_uncertainty_deg', value(d.size_uncertainty, 180 / math.pi)),
        ('fault_type', FAULT_TYPE_CODES[d.fault_type]),
        ('dominance', value(d.dominance)),
        ('kinematic_frequencies', float(d.frequency_source != MODEL_FREQUENCIES)),
    ]
    indicators = d.indicators()
    pairs += [(f'indicator_{h}', value(indicators.get(h))) for h in FAULT_HYPOTHESES]
    return [p[0] for p in pairs], np.array([p[1] for p in pairs])


#: The reductions themselves (ndarray.min and .max go through a Python wrapper first).
_minimum, _maximum = np.minimum.reduce, np.maximum.reduce


class VibrationWindow:
    """The newest ``duration`` seconds of vibration samples, with the shaft speed at each."""

    def __init__(self, sample_rate, duration):
        self.sample_rate, self.duration = float(sample_rate), float(duration)
        self.size = int(round(sample_rate * duration))
        # A ring: sample k (of all ever appended) is at k % size, so a block is written once
        # and the window is put in time order only when it is read (once a diagnosis, not
        # once a block: shifting 2 x size values per block was most of append's cost).
        self._samples = np.zeros(self.size)
        self._speeds = np.full(self.size, np.nan)
        self._count = 0  # samples ever appended
        self._last_speed = math.nan
        self._last_unusable = (
            -1
        )  # index (in samples ever appended) of the newest non-finite or zero speed
        self._last_bad = -1  # index of the newest sample of a block with a sensor fault
        self._steps = np.arange(0.0)  # 1 .. n of the last block's ramp

    def append(self, samples, speed):
        block = np.asarray(samples, dtype=float)
        size = self.size
        count = len(block)
        if count > size:
            block = block[-size:]
        n = len(block)
        # The speed topic is sampled far slower than the vibration: ramp linearly
        # from the previous block's speed so that order tracking sees no steps.
        start = self._last_speed if math.isfinite(self._last_speed) else speed
        self._last_speed = speed
        # The block's last n samples end at sample count + len(samples) - 1.
        head = (self._count + count - n) % size
        first = min(n, size - head)
        wraps = first < n  # (most blocks do not: one copy each, not two)
        if wraps:
            self._samples[head:] = block[:first]
            self._samples[: n - first] = block[first:]
        else:
            self._samples[head : head + n] = block  # (no view of the whole block first)
        self._count += count
        if speed == start and math.isfinite(speed):
            # A steady speed: the ramp is that value throughout (start + 0 x k / n), filled.
            self._speeds[head : head + first] = speed
            if wraps:
                self._speeds[: n - first] = speed
            if speed == 0:
                self._last_unusable = self._count - 1
            return
        if len(self._steps) != n:
            # 1.0 .. n (exact as floats; no int-to-float cast a block): blocks keep their size.
            self._steps = np.arange(1, n + 1, dtype=float)
        # start + (speed - start) * steps / n, the same operations in the same order, made in
        # the ring itself where the block does not wrap (no temporary arrays, no copies).
        speeds = np.empty(n) if wraps else self._speeds[head : head + n]
        np.multiply(speed - start, self._steps, out=speeds)
        np.divide(speeds, n, out=speeds)
        np.add(start, speeds, out=speeds)
        if wraps:
            self._speeds[head:] = speeds[:first]
            self._speeds[: n - first] = speeds[first:]
        # Every speed finite and non-zero if all are on one side of zero and within the
        # floats (a NaN fails both: the min and max propagate it); else found one by one.
        low, high = (_minimum(speeds), _maximum(speeds)) if n else (1.0, 1.0)
        if not (0.0 < low and high < math.inf or -math.inf < low and high < 0.0):
            usable = np.isfinite(speeds) & (speeds != 0)
            if not usable.all():
                self._last_unusable = self._count - n + int(np.flatnonzero(~usable)[-1])

    def mark_bad(self):
        """Mark the newest block (appended or refused) faulty: unhealthy for a window."""
        self._last_bad = max(self._count - 1, 0)

    @property
    def healthy(self):
        """No sample in the window is from (or next to) a block with a sensor fault."""
        return self._last_bad < self._count - self.size

    @property
    def full(self):
        return self._count >= self.size

    @property
    def speeds_usable(self):
        """Every sample in the window has a finite, non-zero speed (order tracking needs it)."""
        return self._last_unusable < self._count - self.size

    def contents(self):
        """Return (samples, speeds) of the window, oldest first: new (size,) arrays."""
        head = self._count % self.size
        return (
            np.concatenate((self._samples[head:], self._samples[:head])),
            np.concatenate((self._speeds[head:], self._speeds[:head])),
        )


@dataclass
class Counters:
    cycles: int = 0
    predictions: int = 0
    failures: int = 0
    rejected: dict = field(default_factory=lambda: {'speed': 0, 'load': 0, 'vibration': 0})
    vibration_blocks: int = 0
    vibration_samples: int = 0
    last_rejection: str = ''
    empty_frame_loads: int = 0  #: loads with an empty frame_id taken as frame_id
    skipped_joint_states: int = 0  #: JointState messages without the speed joint
    time_base_changes: int = 0  #: lasting load-stamp steps accepted as a new time base


@dataclass(frozen=True)
class StatusInputs:
    """What the statuses of one instant report about inputs and cycles.

    It holds nothing that depends on a solution.
    """

    state: str  #: input state, as :meth:`MonitorCore.input_state`
    ages: dict  #: {'speed': age [s], 'load': age [s]}
    cycles: int
    rejected: dict  #: input -> rejected messages
    vibration_blocks: int
    vibration_samples: int
    last_rejection: str
    cage_angle: float  #: [rad]
    empty_frame_loads: int = 0
    skipped_joint_states: int = 0
    sensor: str = ''  #: what is wrong with the vibration input ('' if nothing)
    sensor_faults: int = 0  #: vibration blocks with a sensor fault so far
    time_base_changes: int = 0  #: load-stamp steps accepted as a new time base


@dataclass(frozen=True)
class Status:
    """One diagnostic status, ROS-free: ``suffix`` is appended to the node name."""

    suffix: str
    level: int
    message: str
    values: dict


class PendingCycle(NamedTuple):
    """A begun cycle whose inputs are fixed: what :meth:`MonitorCore.finish_cycle` needs solved.

    Solving it is ``model.solve(load, speed, cage_angle, initial=initial)``,
    or one step of ``model.solve_batch``. A named tuple, not a dataclass: one
    is made every cycle, and a tuple is the cheapest immutable record.
    """

    time_ns: int  #: the cycle's time [ns]
    state: str  #: the input state ('ok': only solvable cycles are pending)
    load: Load
    speed: float  #: shaft speed [rad/s]
    cage_angle: float  #: [rad]
    initial: object  #: the warm start (the last converged Solution) when the cycle began, or None


@dataclass(frozen=True)
class CycleResult:
    state: str  #: 'ok', 'missing', 'stale' or 'rejected'
    solution: object = None  #: the Solution, converged or not; None when not solved
    records: dict = (
        None  #: {'ball_states': (names, values), ...} when something is to be published
    )


#: ``tuple.__new__``: a PendingCycle made from its fields without the generated __new__'s
#: keyword handling (a call less every cycle).
_tuple_new = tuple.__new__


def _load_text(load):
    return (
        f'Fx {load.fx:g} N, Fy {load.fy:g} N, Fz {load.fz:g} N, '
        f'Mx {load.mx:g} N m, My {load.my:g} N m'
    )


def _first_ns(seconds):
    """Return the smallest whole number ``d`` of nanoseconds with ``d * 1e-9 >= seconds``.

    For integer times, ``(t - t0) * 1e-9 < seconds`` holds exactly when
    ``t - t0 < d`` (the product grows with ``d``): a test of elapsed seconds
    made as one comparison with a time computed once.
    """
    d = math.ceil(seconds * 1e9)
    while (d - 1) * 1e-9 >= seconds:
        d -= 1
    while d * 1e-9 < seconds:
        d += 1
    return d


def static_load(values, limits, kind=None):
    """
    Return the static load of ``values`` (a Load), or None when ``static_load.enabled`` is off.

    ``kind`` is the bearing kind, as for the load topic (None: angular contact).

    Raises
    ------
    ConfigError
        The static load is one the load topic would reject (naming the
        component at fault where there is one).

    """
    if not values['static_load.enabled']:
        return None
    numbers = [float(values[k]) for k in STATIC_LOAD_KEYS]
    problem = load_problem(numbers[:3], numbers[3:] + [0.0], limits, kind)
    if problem:
        key = 'static_load.force_z_n' if 'thrust' in problem else 'static_load'
        raise ConfigError(key, f'{problem} (the static load {", ".join(map(str, numbers))})')
    return Load(*numbers)


class MonitorCore:
    """The monitor's state and per-cycle logic; times are integer nanoseconds of one clock."""

    def __init__(self, values):
        values = check_settings(values)
        self.model = build_model(values)
        self.values = values
        self._take_times(values)
        self.limits = self._limits(values)
        self.counters = Counters()
        self.speed = None  # (value [rad/s], receipt time [ns]) of the newest accepted message
        self.load = None  # (Load, receipt time [ns])
        self.rejected_at = {
            'speed': None,
            'load': None,
        }  # newest message of that input was bad: when
        self.cage_angle = 0.0
        self.last_cycle_ns = None
        self.previous = None  # last converged Solution: the warm start
        # The model whose nominal cage speed per shaft speed begin_cycle holds (a float).
        self._cage_model, self._cage_factor = None, math.nan
        self.last_solution = None
        self.signature = None
        self.solution_problem = None  # why the last solve is not a result, or None
        self.signature_attempt = None  # (Load, speed) of the last signature job started
        # (reference, values, model, ...) of _moved's last reference: its bounds, made once.
        self._moved_bounds = (None, None, None)
        self.load_stamp = None  # (stamp, stamp - receipt) [ns] of the last accepted stamped load
        self.stamp_candidate = None  # [offset, stamp, loads] of a stamp step being confirmed
        self.signature_failed = False  # that job's sweep did not converge
        self.vibration = VibrationWindow(
            values['vibration_sample_rate_hz'], values['diagnosis.window_s']
        )
        self.diagnosis = None  # the newest Diagnosis
        self.verdict_withdrawn = False  # whether `fault` said 'not assessed' since that Diagnosis
        self._last_diagnosis_ns = None
        self._next_diagnosis_ns = -math.inf  # no diagnosis is due before this cycle time [ns]
        # (values, model, DiagnosisConfig, PassageTimeModel) of the last diagnosis job.
        self._diagnosis_setup = (None, None, None, None)
        # Why the last diagnosis job ran on kinematic orders (no prediction), or None.
        self.diagnosis_fallback = None
        self.sensor_limits = self._sensor_limits(values)
        self.sensor_fault = None  # (reason, receipt time [ns]) of the newest faulty block
        self.sensor_faults = 0  # blocks with a sensor fault
        self.first_sensor_fault = ''  # the first faulty block's reason
        self.last_vibration_ns = None  # receipt time of the newest block, good or bad
        self._arrivals = collections.deque()  # (receipt time [ns], samples) of recent blocks
        self._arrived = 0  # samples in self._arrivals (kept with it, not summed a block)
        self.notices = []  # one-time warnings not yet taken by the caller (take_notices)
        self._noticed = set()
        self.static_load = static_load(values, self.limits, self.model.bearing.kind)
        if self.static_load is not None:
            self.load = (self.static_load, 0)

    def _notice(self, key, text):
        """Queue ``text`` for the caller to log, once per ``key`` over the core's life."""
        if key not in self._noticed:
            self._noticed.add(key)
            self.notices.append(text)

    def take_notices(self):
        """Return the one-time warnings queued since the last call (and forget them)."""
        notices, self.notices = self.notices, []
        return notices

    def _take_times(self, values):
        """Keep what the per-cycle tests need of ``values`` in the form they compare with."""
        self._on_stamps = values['cycle_trigger'] == 'load'
        # (t - last) * 1e-9 < diagnosis.period_s, as t - last < this [ns].
        self._diagnosis_period_ns = _first_ns(values['diagnosis.period_s'])

    @property
    def last_diagnosis_ns(self):
        """The cycle time [ns] of the last diagnosis job started, or None."""
        return self._last_diagnosis_ns

    @last_diagnosis_ns.setter
    def last_diagnosis_ns(self, now_ns):
        self._last_diagnosis_ns = now_ns
        self._next_diagnosis_ns = (
            -math.inf if now_ns is None else now_ns + self._diagnosis_period_ns
        )

    @staticmethod
    def _limits(values):
        return InputLimits(
            max_speed=values['max_speed_rpm'] * RPM,
            max_force=values['max_force_n'],
            max_moment=values['max_moment_nm'],
        )

    @staticmethod
    def _sensor_limits(values):
        return SensorLimits(
            flat_ptp=values['vibration.flat_ptp_mps2'],
            stuck_run=max(
                2, int(round(values['vibration.stuck_s'] * values['vibration_sample_rate_hz']))
            ),
            clip_fraction=values['vibration.clip_fraction'],
            min_rms=values['vibration.min_rms_mps2'],
            max_rms=values['vibration.max_rms_mps2'],
        )

    def reconfigure(self, values):
        """Validate a full new settings dict; returns the prepared model (raises ConfigError)."""
        values = check_settings(values)
        model = build_model(values)
        static_load(values, self._limits(values), model.bearing.kind)
        return model, values

    def apply(self, model, values):
        """Swap in a model prepared by :meth:`reconfigure` (atomically, between cycles)."""
        self.model, self.values = model, values
        self._take_times(values)
        self.last_diagnosis_ns = self.last_diagnosis_ns  # its next due time, for the new period
        self.limits = self._limits(values)
        was_static = self.static_load is not None
        self.static_load = static_load(values, self.limits, model.bearing.kind)
        if self.static_load is not None:
            self.load = (self.static_load, self.load[1] if self.load else 0)
        elif was_static:
            self.load = None  # from now on the load topic's: wait for its first message
        self.sensor_limits = self._sensor_limits(values)
        self.previous = None
        self.signature, self.signature_attempt, self.signature_failed = None, None, False
        if (values['vibration_sample_rate_hz'], values['diagnosis.window_s']) != (
            self.vibration.sample_rate,
            self.vibration.duration,
        ):
            self.vibration = VibrationWindow(
                values['vibration_sample_rate_hz'], values['diagnosis.window_s']
            )

    # --- inputs: each returns None if accepted, else the reason ---------------------
    def _reject(self, which, reason, now_ns):
        self.counters.rejected[which] += 1
        self.counters.last_rejection = f'{which}: {reason}'
        if which in self.rejected_at:
            self.rejected_at[which] = now_ns
        return reason

    def on_speed(self, value, now_ns):
        problem = speed_problem(value, self.limits)
        if problem:
            return self._reject('speed', problem, now_ns)
        self.speed = (float(value), now_ns)
        self.rejected_at['speed'] = None
        return None

    def on_load(self, frame_id, force, moment, now_ns, stamp_ns=None):
        """Take a load at receipt time ``now_ns``.

        ``stamp_ns`` is its header stamp when cycles run on stamps.
        """
        if self.static_load is not None:
            self._notice(
                'static_load',
                'load messages are ignored: static_load.enabled uses the static load '
                f'{_load_text(self.static_load)}',
            )
            return None
        frame = self.values['frame_id']
        if frame_id == '' and self.values['accept_empty_frame_id']:
            self.counters.empty_frame_loads += 1
            self._notice(
                'empty_frame_id',
                f'a load has an empty header.frame_id: taken as {frame!r} (counted; set '
                'accept_empty_frame_id false to reject such loads)',
            )
        elif frame_id != frame:
            why = ' (accept_empty_frame_id is false)' if frame_id == '' else ''
            return self._reject('load', f'frame_id {frame_id!r} is not {frame!r}{why}', now_ns)
        if stamp_ns is not None:
            # Cycles run on the stamps, freshness on receipt times. A constant offset
            # between the two (another machine's clock, a bag played back) is fine; an
            # unset stamp, one that jumps against its receipt or runs backwards is not.
            if stamp_ns <= 0:
                return self._reject('load', 'header.stamp is not set', now_ns)
            # A lasting step (NTP, a restarted rig) becomes the new time base once
            # load_stamp_confirm loads in a row agree on it; until then they are rejected.
            offset = stamp_ns - now_ns
            last = self.load_stamp
            if last is not None:
                jump = (offset - last[1]) * 1e-9
                if abs(jump) > self.values['input_timeout_s'] or stamp_ns < last[0]:
                    if not self._confirm_time_base(stamp_ns, offset):
                        what = (
                            f'header.stamp jumped by {jump:+.3f} s against its receipt time'
                            if abs(jump) > self.values['input_timeout_s']
                            else 'header.stamp went backwards'
                        )
                        agreed = self.stamp_candidate[2]
                        needed = self.values['load_stamp_confirm']
                        return self._reject(
                            'load', f'{what} ({agreed} of {needed} loads confirm it)', now_ns
                        )
                else:
                    self.stamp_candidate = None
            self.load_stamp = (stamp_ns, offset)
        problem = load_problem(
            force, moment, self.limits, None if self.model is None else self.model.bearing.kind
        )
        if problem:
            return self._reject('load', problem, now_ns)
        # load_problem has found every component finite: the Load needs no second check.
        fx, fy, fz = force
        mx, my, _ = moment
        self.load = (Load.of_floats(float(fx), float(fy), float(fz), float(mx), float(my)), now_ns)
        self.rejected_at['load'] = None
        return None

    def on_joint_state(self, names, velocities, now_ns):
        """Take the shaft speed from a JointState: the velocity of the ``speed_joint``.

        A message without that joint is skipped (counted, noticed once): a
        ``joint_states`` topic often carries other joints in other messages.
        Returns None (taken or skipped) or why the speed was rejected.
        """
        joint = self.values['speed_joint']
        names = list(names)
        if not joint:
            return self._reject(
                'speed',
                'a sensor_msgs/JointState speed needs the setting speed_joint '
                f'(joints in the message: {", ".join(names) or "none"})',
                now_ns,
            )
        if joint not in names:
            self.counters.skipped_joint_states += 1
            self._notice(
                'joint_missing',
                f'a JointState without the joint {joint!r} was skipped (joints: '
                f'{", ".join(names) or "none"}); such messages are counted',
            )
            return None
        index = names.index(joint)
        if len(velocities) != len(names):
            return self._reject(
                'speed',
                f'JointState has {len(velocities)} velocities for {len(names)} joints: '
                f'no velocity of {joint!r}',
                now_ns,
            )
        return self.on_speed(float(velocities[index]), now_ns)

    def _confirm_time_base(self, stamp_ns, offset):
        """Count a load that disagrees with the time base; True once the new one is confirmed."""
        timeout_ns = self.values['input_timeout_s'] * 1e9
        candidate = self.stamp_candidate
        if candidate is None or abs(offset - candidate[0]) > timeout_ns or stamp_ns < candidate[1]:
            self.stamp_candidate = [offset, stamp_ns, 1]
        else:
            candidate[0], candidate[1], candidate[2] = offset, stamp_ns, candidate[2] + 1
        if self.stamp_candidate[2] < self.values['load_stamp_confirm']:
            return False
        self.stamp_candidate = None
        self.counters.time_base_changes += 1
        return True

    def on_vibration(self, samples, declared_size, now_ns, checked=None):
        """Take a vibration block; returns why it was refused, or None.

        A block that is well-formed but cannot come from a working sensor
        (:func:`~acbb_ros.monitor.inputs.sensor_problem`, or samples missing
        against ``vibration_sample_rate_hz``) is kept, but marks the window
        unhealthy: no diagnosis until it has slid out (:attr:`sensor_fault`).
        ``checked``: the block's (extremes, sensor problem) as
        :func:`~acbb_ros.monitor.inputs.sensor_problems` gives them with
        :attr:`sensor_limits` (the replay checks a chunk's blocks at once), or
        None: checked here.
        """
        checks = self.values['vibration.checks_enabled']
        self.last_vibration_ns = now_ns
        values = np.asarray(samples, dtype=float)
        # Each block's extremes once, for both checks (two passes, not six).
        extremes = block_extremes(values) if checked is None else checked[0]
        problem = vibration_problem(values, declared_size, self.limits, extremes=extremes)
        if problem:
            if checks:
                self._sensor_fault(problem, now_ns)
            return self._reject('vibration', problem, now_ns)
        self.counters.vibration_blocks += 1
        self.counters.vibration_samples += len(values)
        self.vibration.append(values, self.speed[0] if self.speed else math.nan)
        if checks:
            if checked is None:
                fault = sensor_problem(values, self.sensor_limits, extremes=extremes)
            else:
                fault = checked[1]
            fault = fault or self._missing_samples(len(values), now_ns)
            if fault:
                self._sensor_fault(fault, now_ns)
        return None

    def _sensor_fault(self, reason, now_ns):
        self.sensor_fault = (reason, now_ns)
        self.sensor_faults += 1
        if not self.first_sensor_fault:
            self.first_sensor_fault = reason
        self.vibration.mark_bad()

    def _missing_samples(self, n, now_ns):
        """Compare the samples of the last blocks with the sample rate: why not, or None."""
        arrivals = self._arrivals
        arrivals.append((now_ns, n))
        self._arrived += n
        while now_ns - arrivals[0][0] > MISSING_SPAN_NS:
            self._arrived -= arrivals.popleft()[1]
        span_ns = now_ns - arrivals[0][0]
        if len(arrivals) < 3 or span_ns < MIN_MISSING_SPAN_NS:
            return None
        # The first block's samples were taken before its receipt: not in the span.
        received = self._arrived - arrivals[0][1]
        expected = self.values['vibration_sample_rate_hz'] * span_ns * 1e-9
        short = 1.0 - received / expected
        if abs(short) <= self.values['vibration.missing_fraction']:
            return None
        what = 'missing samples' if short > 0 else 'more samples than the sample rate implies'
        return (
            f'{what}: {received} in {span_ns * 1e-9:.2f} s, {expected:.0f} expected at '
            f'vibration_sample_rate_hz {self.values["vibration_sample_rate_hz"]:g}'
        )

    def sensor_state(self, now_ns):
        """Say what is wrong with the vibration input at ``now_ns`` ('' if nothing known)."""
        if not self.values['vibration.checks_enabled'] or self.last_vibration_ns is None:
            return ''
        age = (now_ns - self.last_vibration_ns) * 1e-9
        if self.values['diagnosis.enabled'] and age > self.values['vibration.timeout_s']:
            return f'no vibration for {age:.1f} s'
        if self.sensor_fault is not None and not self.vibration.healthy:
            reason = self.sensor_fault[0]
            return reason if reason.startswith('vibration') else f'vibration {reason}'
        return ''

    def input_state(self, now_ns):
        """('ok' | 'missing' | 'stale' | 'rejected', {'speed': age [s], 'load': age [s]})."""
        state, speed_age, load_age = self._input_ages(now_ns)
        return state, {'speed': speed_age, 'load': load_age}

    def _input_ages(self, now_ns):
        """(state, speed age [s], load age [s]) of :meth:`input_state`; runs every cycle."""
        if self.static_load is not None:
            self.load = (self.static_load, now_ns)  # given by the settings: always fresh
        speed, load = self.speed, self.load
        speed_age = math.inf if speed is None else (now_ns - speed[1]) * 1e-9
        load_age = math.inf if load is None else (now_ns - load[1]) * 1e-9
        timeout = self.values['input_timeout_s']
        rejected = False  # the newest message of some input was bad
        rejected_at = self.rejected_at
        if rejected_at['speed'] is not None or rejected_at['load'] is not None:
            for t in rejected_at.values():
                if t is not None:
                    if (now_ns - t) * 1e-9 <= timeout:
                        # Say why there is no prediction, not just "stale".
                        return 'rejected', speed_age, load_age
                    rejected = True
        if speed is None or load is None:
            return 'missing', speed_age, load_age
        if speed_age > timeout or load_age > timeout:  # max(speed_age, load_age) > timeout
            return 'stale', speed_age, load_age
        if rejected:
            # The newest message was bad and nothing good came since.
            return 'rejected', speed_age, load_age
        return 'ok', speed_age, load_age

    # --- the cycle -------------------------------------------------------------------
    def cycle(self, now_ns):
        """Advance the cage to ``now_ns`` and solve if the inputs allow it."""
        pending = self.begin_cycle(now_ns)
        if isinstance(pending, CycleResult):
            return pending
        solution = self.model.solve(
            pending.load, pending.speed, pending.cage_angle, initial=pending.initial
        )
        return self.finish_cycle(pending, solution)

    def begin_cycle(self, now_ns, state=None):
        """First half of :meth:`cycle`: count it, move the cage to ``now_ns``, fix what to solve.

        Returns a :class:`PendingCycle` when the inputs allow a solve, else the
        cycle's final :class:`CycleResult` (no solution). Nothing here depends
        on earlier cycles' solutions, so cycles may be begun before the
        earlier ones are finished, provided they are finished in order and
        (see :meth:`would_solve`) no unsolvable cycle is begun in between.
        ``state``: :meth:`cycle_state` at ``now_ns`` if the caller has taken it
        since the last input (else it is taken here).
        """
        self.counters.cycles += 1
        if state is None:
            state = self.cycle_state(now_ns)
        speed = self.speed[0] if self.speed else 0.0
        angle = self.cage_angle
        last = self.last_cycle_ns
        if last is not None:
            dt = (now_ns - last) * 1e-9
            if not dt > 0.0:  # max(0.0, dt), NaN included, without the call
                dt = 0.0
            if self._cage_model is not self.model:  # nominal_cage_speed is (speed / 2) * factor
                self._cage_model = self.model
                self._cage_factor = float(nominal_cage_speed(self.model.bearing, 2.0))
            angle = self.cage_angle = math.fmod(
                angle + speed / 2 * self._cage_factor * dt, _TWO_PI
            )
        self.last_cycle_ns = now_ns
        if state != 'ok':
            self.last_solution = None
            return CycleResult(state)
        return _tuple_new(PendingCycle, (now_ns, state, self.load[0], speed, angle, self.previous))

    def would_solve(self, now_ns):
        """Whether a cycle begun at ``now_ns`` would be solvable (a :class:`PendingCycle`).

        An unsolvable cycle's :meth:`begin_cycle` clears the last solution, so
        a caller holding unfinished cycles finishes them first.
        """
        return self.cycle_state(now_ns) == 'ok'

    def cycle_state(self, now_ns):
        """Return the input state of a cycle at ``now_ns`` ('ok': it would be solved)."""
        return self._input_ages(self.receipt_time(now_ns))[0]

    def receipt_time(self, cycle_ns):
        """Return the receipt-clock time of a cycle at ``cycle_ns`` (for freshness).

        In load-trigger mode cycles run on load stamps while freshness is
        judged on receipt times: the two differ by the stamp offset of the
        current time base (0 on one clock, hours for a bag of another machine,
        a step after an accepted clock step).
        """
        stamp = self.load_stamp
        if stamp is not None and self._on_stamps:
            return cycle_ns - stamp[1]
        return cycle_ns

    def finish_cycle(self, pending, solution, values=None):
        """Second half of :meth:`cycle`: judge ``solution`` of ``pending``, turn it into records.

        A solution that did not converge, or is outside the model, is a
        failure (counted; the next cycle starts cold); a good one becomes the
        warm start and the cycle's records. ``values``, if given, are the
        records' values (ball states, stiffness, displacement) made already
        (:meth:`finish_batch`).
        """
        self.last_solution = solution
        self.solution_problem = (
            'did not converge' if not solution.converged else solution_problem(solution)
        )
        if self.solution_problem:
            self.counters.failures += 1
            self.previous = None  # the next cycle starts cold
            return CycleResult(pending.state, solution)
        self.previous = solution
        self.counters.predictions += 1
        if values is None:
            records = {
                'ball_states': ball_record(solution),
                'stiffness': stiffness_record(solution),
                'displacement': displacement_record(solution),
            }
        else:
            records = {
                'ball_states': (list(_ball_names(len(solution.azimuth))), values[0]),
                'stiffness': (list(STIFFNESS_NAMES), values[1]),
                'displacement': (list(DOF_NAMES), values[2]),
            }
        return CycleResult(pending.state, solution, records)

    def finish_batch(self, pending, batch):
        """Finish the cycles ``pending`` solved as ``batch`` (one step each), lazily, in order.

        Yields what :meth:`finish_cycle` of each cycle with its step's
        Solution would return, one cycle per ``next()`` (so that a caller can
        do what falls between two cycles in between), with the records taken
        as rows of arrays built once for the whole batch (the same values).
        """
        balls, stiffness, displacement = self.batch_records(batch).values()
        rows = zip(pending, batch.steps(), balls[1], stiffness[1], displacement[1], strict=True)
        for cycle, solution, ball_values, stiffness_values, displacement in rows:
            yield self.finish_cycle(cycle, solution, (ball_values, stiffness_values, displacement))

    @staticmethod
    def batch_problems(batch):
        """Why each step of a solved batch is not a prediction (None where it is), in order.

        As :meth:`finish_cycle` judges each step's Solution (``solution_problem``).
        """
        statuses = batch.status
        if SolveStatus.OUTSIDE_MODEL not in statuses and batch.converged.all():
            return [None] * len(statuses)  # the usual batch: every step a prediction
        return [
            (status_problem(status, message) or None) if converged else 'did not converge'
            for converged, status, message in zip(
                batch.converged.tolist(), batch.status, batch.status_message, strict=True
            )
        ]

    @staticmethod
    def batch_records(batch):
        """``{topic: (names, values)}`` of every step of ``batch``; ``values`` has a row per step.

        Row ``k`` holds the values of :meth:`finish_cycle`'s records of step ``k``
        (those of the steps that are predictions are published).
        """
        count, width = batch.azimuth.shape
        balls = np.empty((count, width, len(BALL_QUANTITIES)))  # np.stack's values, one copy each
        for index, quantity in enumerate(BALL_QUANTITIES):
            balls[..., index] = getattr(batch, quantity)
        balls = balls.reshape(count, -1)
        return {
            'ball_states': (_ball_names(batch.azimuth.shape[1]), balls),
            'stiffness': (STIFFNESS_NAMES, batch.stiffness.reshape(count, 25)),
            'displacement': (DOF_NAMES, batch.displacement),
        }

    def finish_steps(self, batch, problems, start, stop):
        """Finish the cycles of steps ``start`` .. ``stop - 1`` of ``batch`` at once.

        The monitor is left as :meth:`finish_cycle` of each step in turn
        leaves it (counters, the last solution and its problem, the warm
        start), with only the last step made a Solution; ``problems`` is
        :meth:`batch_problems` of the batch. The caller publishes the records
        of the steps without a problem (:meth:`batch_records`) and finishes
        the steps of a batch in order, each once.
        """
        if stop <= start:
            return
        failed = sum(p is not None for p in problems[start:stop])
        self.counters.failures += failed
        self.counters.predictions += stop - start - failed
        solution = batch.step(stop - 1)
        self.last_solution = solution
        self.solution_problem = problems[stop - 1]
        self.previous = None if self.solution_problem else solution

    # --- signature ------------------------------------------------------------------
    def signature_job(self):
        """Return a callable computing the signature for the current inputs.

        None if the cached one holds. The node runs it in a worker thread, the
        replay inline; either hands the result to :meth:`accept_signature`.
        """
        if not self.signature_due():
            return None
        load, speed, model, initial = self.load[0], self.speed[0], self.model, self.previous
        reference = self.solve_reference
        self.signature_attempt = (load, speed)
        return lambda: (
            model,
            defect_signature(model, load, speed, initial=initial, reference=reference),
        )

    @property
    def solve_reference(self):
        """The signature's sweep (states over one pitch): where batched solves start, or None."""
        return None if self.signature is None else self.signature.sweep

    def signature_due(self):
        """Whether :meth:`signature_job` would give a job: a defect, inputs, none cached for them.

        None is due while the last attempt (succeeded or not) is for the current
        operating point within the tolerances, so a sweep that does not converge
        is not retried every cycle. Depends on the inputs only, never on a solution.
        """
        if self.model.defect is None or self.load is None or self.speed is None:
            return False
        if self.signature_attempt is None:
            return True
        return self._moved(self.signature_attempt, self.load[0], self.speed[0])

    def _moved(self, reference, load, speed):
        """Whether speed or load left the signature tolerances around ``reference``.

        ``reference`` is (load, speed).
        """
        bounds = self._moved_bounds
        if (
            bounds[0] is not reference
            or bounds[1] is not self.values
            or bounds[2] is not self.model
        ):
            bounds = self._moved_bounds = self._tolerance_bounds(reference)
        _, _, _, ref_speed, speed_bound, fx, fy, fz, force_bound, mx, my, moment_bound = bounds
        # Plain floats, not Load.vector and np.linalg.norm: this runs every cycle.
        if abs(speed - ref_speed) > speed_bound:
            return True
        if math.hypot(load.fx - fx, load.fy - fy, load.fz - fz) > force_bound:
            return True
        return math.hypot(load.mx - mx, load.my - my) > moment_bound

    def _tolerance_bounds(self, reference):
        """Return what :meth:`_moved` compares with for ``reference`` (settings and model)."""
        ref_load, ref_speed = reference
        speed_bound = self.values['signature.speed_tolerance'] * max(abs(ref_speed), 1.0)
        tolerance = self.values['signature.load_tolerance']
        force = max(math.hypot(ref_load.fx, ref_load.fy, ref_load.fz), 1.0)
        # Moments against their own size or the force's moment about the pitch radius [N m].
        moment = max(
            math.hypot(ref_load.mx, ref_load.my), force * self.model.bearing.pitch_diameter / 2
        )
        # The reference's components as they are compared (no attribute lookups a cycle).
        return (
            reference,
            self.values,
            self.model,
            ref_speed,
            speed_bound,
            ref_load.fx,
            ref_load.fy,
            ref_load.fz,
            tolerance * force,
            ref_load.mx,
            ref_load.my,
            tolerance * moment,
        )

    def accept_signature(self, model, signature):
        """Keep a finished signature if it is for the current model; returns its record or None."""
        if model is not self.model:
            return None
        if not signature.converged:
            self.signature_failed = True
            return None
        self.signature, self.signature_failed = signature, False
        return signature_record(signature)

    # --- diagnosis: measured vibration against the prediction ------------------------
    def diagnosis_job(self, now_ns):
        """Return a callable diagnosing the current vibration window, or None if it is not due.

        Due every ``diagnosis.period_s`` once a full window of vibration with a
        known speed is at hand (:meth:`diagnosis_due`). The characteristic orders
        come from the last converged prediction (loaded contact angle); without
        one, from the kinematics at the free contact angle, and the ``fault``
        status then warns so.
        """
        if not self.diagnosis_due(now_ns):
            return None
        samples, speeds = self.vibration.contents()
        self.last_diagnosis_ns = now_ns
        from acbb_ros.diagnosis.fault import (
            DiagnosisConfig,
            FaultOrders,
            PassageTimeModel,
            diagnose,
        )  # only when used (~0.2 s of imports)

        rate, signature, model = self.vibration.sample_rate, self.signature, self.model
        # The configuration and the model's mapping from defect length to passage time (for
        # the size estimate) follow from the settings and the model alone: built once for
        # them (both are frozen), not once a job (~0.1 ms a window).
        setup = self._diagnosis_setup
        if setup[0] is not self.values or setup[1] is not model:
            setup = self._diagnosis_setup = (
                self.values,
                model,
                DiagnosisConfig(line_frequency=self.values['diagnosis.line_frequency_hz']),
                PassageTimeModel.from_model(model) if model.defect is not None else None,
            )
        config, passage = setup[2:]

        if self.previous is not None:
            # The characteristic orders at the loaded contact angle of the last prediction.
            shaft_hz = abs(self.previous.speed) / (2 * math.pi)
            order = FaultOrders.from_frequencies(self.previous.frequencies, shaft_hz)
            self.diagnosis_fallback = None
        else:
            # No prediction (unsupported state, no convergence, no load yet): the
            # kinematic orders at the free contact angle still place the lines.
            order = FaultOrders.from_bearing(self.model.bearing)
            self.diagnosis_fallback = self.solution_problem or 'no converged prediction yet'
        return lambda: (
            model,
            diagnose(
                samples,
                rate,
                speeds,
                order,
                config,
                signature=signature,
                defect_passage_time=passage,
            ),
        )

    def diagnosis_due(self, now_ns):
        """Whether a diagnosis is due at ``now_ns`` given a converged prediction.

        :meth:`diagnosis_job` gives a job exactly when this holds and a
        converged prediction is at hand; this part depends on the settings,
        the vibration window and the last diagnosis only, never on a
        solution, so a caller holding unsolved cycles can tell when it must
        finish them first.
        """
        # All side-effect free: the test that fails most cycles (one diagnosis a period) first:
        # (now_ns - last_diagnosis_ns) * 1e-9 < diagnosis.period_s, as one comparison.
        if now_ns < self._next_diagnosis_ns:
            return False
        if not self.values['diagnosis.enabled'] or not self.vibration.full:
            return False
        if self.values['vibration.checks_enabled'] and (
            not self.vibration.healthy or self.sensor_state(self.receipt_time(now_ns))
        ):
            return False  # a faulty sensor's window is not assessed
        return self.vibration.speeds_usable

    def accept_diagnosis(self, model, diagnosis):
        if model is not self.model:
            return None
        self.diagnosis = diagnosis
        self.verdict_withdrawn = False
        return fault_record(diagnosis)

    def withdrawal_due(self, now_ns):
        """Whether :meth:`withdrawn_verdict` would give a record at ``now_ns``."""
        if self.diagnosis is None or self.verdict_withdrawn:
            return False
        return self.sensor_state(self.receipt_time(now_ns)) != ''  # (a str: bool() without a call)

    def withdrawn_verdict(self, now_ns):
        """Return a ``fault`` record withdrawing the last verdict, once, when the sensor fails.

        ``fault`` is latched (transient local): without this, a subscriber would
        keep the last verdict, say 'ok', while the accelerometer is dead. The
        record has the verdict's names, every value NaN ('not assessed'); it is
        given once per faulty stretch, after a verdict, and ``fault`` carries
        verdicts again with the next diagnosis. None otherwise.
        """
        if not self.withdrawal_due(now_ns):
            return None
        self.verdict_withdrawn = True
        names, values = fault_record(self.diagnosis)
        return names, np.full_like(values, math.nan)

    # --- diagnostics --------------------------------------------------------------
    def status_inputs(self, now_ns):
        """Return the part of :meth:`statuses` at ``now_ns`` that does not depend on solutions.

        Taken when statuses are due and handed to :meth:`statuses` later, once
        the cycles begun before ``now_ns`` are finished, it gives the
        statuses as they would have been at ``now_ns`` with every cycle
        finished at once.
        """
        state, ages = self.input_state(now_ns)
        c = self.counters
        return StatusInputs(
            state,
            ages,
            c.cycles,
            dict(c.rejected),
            c.vibration_blocks,
            c.vibration_samples,
            c.last_rejection,
            self.cage_angle,
            c.empty_frame_loads,
            c.skipped_joint_states,
            self.sensor_state(now_ns),
            self.sensor_faults,
            c.time_base_changes,
        )

    def statuses(self, now_ns, cycle_time_s=float('nan'), inputs=None):
        """Return the diagnostic statuses at ``now_ns``.

        ``inputs`` is from :meth:`status_inputs` if taken earlier.
        """
        c = self.status_inputs(now_ns) if inputs is None else inputs
        state, ages = c.state, c.ages
        level, message = {
            'ok': (OK, 'inputs fresh'),
            'missing': (STALE, 'waiting for speed and load'),
            'stale': (STALE, 'inputs stale'),
            'rejected': (WARN, f'latest input rejected: {c.last_rejection}'),
        }[state]
        if state == 'ok' and c.last_rejection:
            message = f'inputs fresh (last rejection: {c.last_rejection})'
        if c.sensor:
            level = max(level, WARN) if level != STALE else level
            message = f'sensor fault: {c.sensor}; {message}'
        out = [
            Status(
                'inputs',
                level,
                message,
                {
                    'speed_age_s': ages['speed'],
                    'load_age_s': ages['load'],
                    'rejected_speed': c.rejected['speed'],
                    'rejected_load': c.rejected['load'],
                    'rejected_vibration': c.rejected['vibration'],
                    'vibration_blocks': c.vibration_blocks,
                    'vibration_samples': c.vibration_samples,
                    'last_rejection': c.last_rejection,
                    'load_source': (
                        'topic'
                        if self.static_load is None
                        else f'static {_load_text(self.static_load)}'
                    ),
                    'loads_empty_frame_id': c.empty_frame_loads,
                    'skipped_joint_states': c.skipped_joint_states,
                    'sensor_fault': c.sensor,
                    'sensor_fault_blocks': c.sensor_faults,
                    'time_base_changes': c.time_base_changes,
                },
            )
        ]
        s = self.last_solution
        if state != 'ok':
            level, message = STALE, 'no prediction: inputs not usable'
        elif s is not None and self.solution_problem:
            level, message = ERROR, f'no result: {self.solution_problem}'
        else:
            level, message = OK, 'converged'
        out.append(
            Status(
                'solver',
                level,
                message,
                {
                    'converged': None if s is None else bool(s.converged),
                    'status': None if s is None else s.status.value,
                    'reason': None if s is None else s.status_message,
                    'iterations': None if s is None else s.iterations,
                    'residual_norm': None if s is None else s.residual_norm,
                    'cycle_time_ms': cycle_time_s * 1e3,
                    'cycles': c.cycles,
                    'predictions': self.counters.predictions,
                    'failures': self.counters.failures,
                    'cage_angle_deg': math.degrees(c.cage_angle),
                },
            )
        )
        if self.model.defect is not None:
            if self.signature_failed:
                out.append(
                    Status(
                        'signature',
                        WARN,
                        'the signature sweep did not converge at this operating '
                        'point; retried when speed or load move',
                        {},
                    )
                )
            elif self.signature is None:
                out.append(
                    Status('signature', STALE if state != 'ok' else OK, 'not computed yet', {})
                )
            else:
                out.append(
                    Status(
                        'signature',
                        OK,
                        'current',
                        {
                            'bpfo_hz': self.signature.frequencies.bpfo,
                            'pass_frequency_hz': self.signature.pass_frequency,
                        },
                    )
                )
        if self.values['diagnosis.enabled']:
            d = self.diagnosis
            if c.sensor:
                out.append(Status('fault', STALE, f'not assessed: {c.sensor}', {}))
            elif d is None:
                out.append(
                    Status('fault', STALE, 'no diagnosis yet (needs a full vibration window)', {})
                )
            else:
                level, message = {'ok': OK, 'warn': WARN, 'fault': ERROR}[d.level], d.message
                if d.frequency_source != MODEL_FREQUENCIES:
                    # Never a silent "not assessed": say the model gave no frequencies.
                    level = max(level, WARN)
                    message = (
                        f'no model prediction ({self.diagnosis_fallback or "none"}): diagnosed '
                        f'on the kinematic frequencies at the {d.frequency_source}; {message}'
                    )
                indicators = d.indicators()
                out.append(
                    Status(
                        'fault',
                        level,
                        message,
                        {
                            'fault_type': d.fault_type,
                            'indicator': d.indicator,
                            **{f'indicator_{h}': indicators.get(h) for h in FAULT_HYPOTHESES},
                            'dominance': d.dominance,
                            'matched_frequency_hz': d.matched_frequency,
                            'predicted_frequency_hz': d.predicted_frequency,
                            'harmonics_found': d.harmonics_found,
                            'frequency_source': d.frequency_source,
                            'size_estimate_deg': None
                            if d.size_estimate is None
                            else math.degrees(d.size_estimate),
                        },
                    )
                )
        return out
