"""
``bearing_rig``: a simulated test rig publishing what the bearing monitor reads.

Topics (relative names, so ``-r __ns:=/rig1`` moves them all):

==============  ===========================  ===========================================
``speed``       std_msgs/Float64             inner-ring angular speed [rad/s], signed
``load``        geometry_msgs/WrenchStamped  force [N], torque [N m] on the inner ring,
                                             bearing frame (z along the axis),
                                             ``header.frame_id`` = ``frame_id``,
                                             stamp from the node clock
``vibration``   std_msgs/Float64MultiArray   blocks of ``vibration_block_size``
                                             acceleration samples [m/s^2] at
                                             ``vibration_sample_rate_hz``;
                                             ``layout.dim[0]`` = ('samples', n, n)
==============  ===========================  ===========================================

``speed`` and ``load`` go out at ``rate_hz``. The vibration stream is locked
to the node clock: a timer publishes every block that is due since the start
(``floor(t fs)`` samples at elapsed time t), so blocks neither drift nor get
lost when a tick comes late. The samples come from
:class:`acbb_ros.vibration.OuterRaceFaultSignal`, driven sample by sample by
the same speed profile that ``speed`` reports, with the ball-pass order
(BPFO / shaft frequency) from :class:`acbb_ros.solver.BearingModel` at the
current operating point. That order is re-solved only when the speed or the
load has moved by more than ``ORDER_RESOLVE_TOLERANCE`` since the last solve
(a warm-started solve takes ~3 ms, a cold one ~20 ms).

The order is that of the loaded *healthy* bearing: a single spall changes the
load of one ball during a small part of its passage, and so the mean contact
angle that sets BPFO hardly moves (b218 at the paper's point: 0.03 % with a
ball in the fig14 defect). The defect file is still loaded and validated, so
a wrong path is caught at start-up.

Parameters: see :data:`PARAMETERS` (name, default, unit, range) and
``config/rig.yaml``. Parameters marked dynamic (speed profile and load) may be
changed at run time (``AsyncParameterClient`` or ``ros2 param set``); a change
is checked by the same validator as the start-up values and rejected with a
reason if impossible; a change of the speed profile restarts the ramp. The
others are read-only. An impossible value at start-up (or an unknown
parameter) makes the process print ``ERROR: bearing_rig: <parameter>: ...``
and exit with status 1.

This module is the rig's pure part: the schema, the validator
(:func:`rig_settings_from_mapping`), the speed and load profiles and the
:class:`OrderTracker`. The node is :class:`acbb_ros.ros.rig_node.BearingRig`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from acbb_ros.model.defect import effective_angular_length
from acbb_ros.errors import ConfigError
from acbb_ros.schema import Schema, Setting
from acbb_ros.model.kinematics import defect_frequencies
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.sim.vibration import MAX_SPALL_PITCH_FRACTION, FaultSignalConfig
from acbb_ros.units import RPM

NODE_NAME = 'bearing_rig'
SPEED_PROFILES = ('steady', 'ramp')

#: Re-solve the bearing model when the speed or the load (forces and moments
#: separately, as vector norms) has moved by more than this fraction since
#: the last solve. The ball-pass order changes by 0.3 % from 500 to 3000 rpm
#: and by 0.01 % for a 5 % load change (b218), so 1 % steps keep the order
#: within ~1e-4 of its exact value.
ORDER_RESOLVE_TOLERANCE = 0.01
#: Absolute floors of those thresholds, so that a speed or load near zero
#: does not trigger a solve at every block: 1 rad/s (~10 rpm), 1 N, 1 N m.
SPEED_RESOLVE_FLOOR = 1.0
FORCE_RESOLVE_FLOOR = 1.0
MOMENT_RESOLVE_FLOOR = 1.0
#: At most this many vibration blocks are published per timer tick (catching
#: up after a late tick); a backlog beyond ``MAX_BACKLOG_S`` is dropped with
#: a warning (the stream then continues, shifted, rather than bursting).
MAX_BLOCKS_PER_TICK = 5
MAX_BACKLOG_S = 1.0
#: Keep this many impact times of the signal generator (memory bound of a
#: rig that runs for days).
IMPACT_HISTORY = 10000
#: Depth of the publishers' history (reliable, volatile: the ROS default).
QOS_DEPTH = 10
#: Largest accepted magnitudes: far beyond the b218's ratings, but they keep
#: a typo (an extra zero or three) from reaching the solver.
MAX_SPEED_RPM = 50000.0
MAX_FORCE = 1.0e6  # [N]
MAX_MOMENT = 1.0e5  # [N m]
MAX_SEED = 2**63 - 1


# --- the parameter schema ---------------------------------------------------------------
def _p(*args, dynamic=False, **kwargs):
    # Rig parameters are read-only unless marked dynamic (speed profile and load),
    # and no string of the rig may be empty.
    return Setting(*args, dynamic=dynamic, allow_empty=False, **kwargs)


PARAMETERS = Schema(
    [
        _p(
            'bearing',
            'b218',
            'bundled bearing name (b218, rpf7039, fag_b7014ac) or path of a bearing YAML',
        ),
        _p(
            'defect_enabled', True, 'false: a healthy bearing (no defect impacts in the vibration)'
        ),
        _p(
            'defect',
            'fig14',
            'bundled defect name (config/defects/<name>.yaml) or path of a defect YAML',
        ),
        _p('frame_id', 'bearing', 'header.frame_id of the load messages'),
        _p('rate_hz', 100.0, 'publication rate of speed and load [Hz]', 0.1, 1000.0),
        _p('vibration_sample_rate_hz', 20000.0, 'accelerometer sample rate [Hz]', 100.0, 1.0e6),
        _p('vibration_block_size', 1000, 'samples per vibration message [-]', 1, 1000000),
        _p(
            'speed_profile',
            'steady',
            "'steady' (speed_rpm) or 'ramp' (ramp_start_rpm to ramp_end_rpm "
            'over ramp_duration_s, then held)',
            choices=SPEED_PROFILES,
            dynamic=True,
        ),
        _p(
            'speed_rpm',
            2000.0,
            'inner-ring speed of the steady profile [rpm], signed',
            -MAX_SPEED_RPM,
            MAX_SPEED_RPM,
            dynamic=True,
        ),
        _p(
            'ramp_start_rpm',
            500.0,
            'speed at the start of the ramp [rpm], signed',
            -MAX_SPEED_RPM,
            MAX_SPEED_RPM,
            dynamic=True,
        ),
        _p(
            'ramp_end_rpm',
            3000.0,
            'speed at the end of the ramp and after it [rpm], signed',
            -MAX_SPEED_RPM,
            MAX_SPEED_RPM,
            dynamic=True,
        ),
        _p(
            'ramp_duration_s',
            10.0,
            'duration of the ramp [s]',
            0.0,
            1.0e6,
            positive=True,
            dynamic=True,
        ),
        _p(
            'force_x',
            200.0,
            'radial force on the inner ring along x [N]',
            -MAX_FORCE,
            MAX_FORCE,
            dynamic=True,
        ),
        _p(
            'force_y',
            200.0,
            'radial force on the inner ring along y [N]',
            -MAX_FORCE,
            MAX_FORCE,
            dynamic=True,
        ),
        _p(
            'force_z',
            1000.0,
            'axial force on the inner ring [N]',
            -MAX_FORCE,
            MAX_FORCE,
            dynamic=True,
        ),
        _p(
            'moment_x',
            0.0,
            'moment on the inner ring about x [N m]',
            -MAX_MOMENT,
            MAX_MOMENT,
            dynamic=True,
        ),
        _p(
            'moment_y',
            0.0,
            'moment on the inner ring about y [N m]',
            -MAX_MOMENT,
            MAX_MOMENT,
            dynamic=True,
        ),
        _p(
            'load_variation',
            0.05,
            'relative amplitude of a slow sinusoidal variation of the whole load [-]',
            0.0,
            1.0,
            dynamic=True,
        ),
        _p(
            'load_variation_period_s',
            10.0,
            'period of that variation [s]',
            0.0,
            1.0e6,
            positive=True,
            dynamic=True,
        ),
        _p(
            'resonance_hz',
            4000.0,
            'structural resonance excited by the impacts [Hz], below half the sample rate',
            0.0,
            5.0e5,
            positive=True,
        ),
        _p('damping_ratio', 0.05, 'damping ratio of the resonance [-]', 0.0, 1.0, positive=True),
        _p(
            'impulse_amplitude',
            5.0,
            'envelope amplitude of one impact ring-down [m/s^2]',
            0.0,
            1.0e6,
        ),
        _p(
            'amplitude_jitter',
            0.0,
            'relative rms of the random impact-to-impact amplitude spread [-]',
            0.0,
            1.0,
        ),
        _p(
            'slip_jitter',
            0.01,
            'relative rms of each inter-impact interval (ball slip) [-]',
            0.0,
            0.2,
        ),
        _p(
            'unbalance_amplitude',
            0.2,
            'amplitude of the 1x shaft-rate component at 2000 rpm, '
            'scaling with speed squared [m/s^2]',
            0.0,
            1.0e6,
        ),
        _p(
            'noise_rms',
            0.5,
            'standard deviation of the broadband Gaussian noise [m/s^2]',
            0.0,
            1.0e6,
        ),
        _p('seed', 1, 'seed of the vibration signal (slip, noise) [-]', 0, MAX_SEED),
        _p(
            'duration_s', 0.0, 'run time before a clean exit [s]; 0 runs until stopped', 0.0, 1.0e9
        ),
    ]
)


# --- the validated settings ---------------------------------------------------------------
@dataclass(frozen=True)
class SpeedProfile:
    """Inner-ring speed against time [rad/s]: steady, or a linear ramp then held."""

    kind: str  #: 'steady' or 'ramp'
    speed: float  #: steady speed [rad/s]
    ramp_start: float  #: [rad/s]
    ramp_end: float  #: [rad/s]
    ramp_duration: float  #: [s], > 0

    def at(self, time):
        """Speed [rad/s] at ``time`` [s] since the profile started (float or array)."""
        t = np.asarray(time, dtype=float)
        if self.kind == 'steady':
            value = np.full(t.shape, self.speed)
        else:
            fraction = np.clip(t / self.ramp_duration, 0.0, 1.0)
            value = self.ramp_start + (self.ramp_end - self.ramp_start) * fraction
        return float(value) if value.ndim == 0 else value


@dataclass(frozen=True)
class LoadProfile:
    """Load on the inner ring against time: the nominal load times 1 + v sin(2 pi t / T)."""

    nominal: Load
    variation: float  #: v [-]
    period: float  #: T [s]

    def at(self, time):
        """Return the load at ``time`` [s] since start."""
        scale = 1.0 + self.variation * math.sin(2 * math.pi * time / self.period)
        n = self.nominal
        return Load(n.fx * scale, n.fy * scale, n.fz * scale, n.mx * scale, n.my * scale)


@dataclass(frozen=True)
class RigSettings:
    """Every parameter of the rig, validated, in SI units."""

    values: Mapping[str, object] = field(repr=False)  #: the raw parameter values, by name
    speed: SpeedProfile
    load: LoadProfile
    signal: FaultSignalConfig
    rate: float  #: speed/load publication rate [Hz]
    block_size: int  #: samples per vibration message [-]
    duration: float  #: [s], 0 = forever
    seed: int
    frame_id: str
    bearing: str  #: name or path, as given
    defect: str  #: name or path, as given
    defect_enabled: bool


def rig_settings_from_mapping(mapping):
    """
    Validate a full or partial set of rig parameters and convert them to SI.

    Parameters
    ----------
    mapping : collections.abc.Mapping
        Parameter name -> value, as in ``config/rig.yaml``'s
        ``ros__parameters``; missing names take their defaults.

    Returns
    -------
    RigSettings

    Raises
    ------
    ConfigError
        For an unknown name or an impossible value; ``key`` names the
        parameter.

    """
    unknown = sorted(str(name) for name in mapping if name not in PARAMETERS)
    if unknown:
        raise ConfigError(unknown[0], PARAMETERS.unknown_message(unknown[0]))
    values = {
        spec.name: spec.check(mapping.get(spec.name, spec.default), strict=True)
        for spec in PARAMETERS
    }
    v = values
    try:
        signal = FaultSignalConfig(
            sample_rate=v['vibration_sample_rate_hz'],
            resonance_frequency=v['resonance_hz'],
            damping_ratio=v['damping_ratio'],
            impulse_amplitude=v['impulse_amplitude'],
            slip_jitter=v['slip_jitter'],
            amplitude_jitter=v['amplitude_jitter'],
            unbalance_amplitude=v['unbalance_amplitude'],
            unbalance_reference_speed=2000.0 * RPM,
            noise_rms=v['noise_rms'],
            defect_enabled=v['defect_enabled'],
        )
    except ValueError as exc:
        # Only a relation between two parameters can fail here (each was
        # checked alone above): the resonance against the Nyquist frequency.
        raise ConfigError(
            'resonance_hz',
            f'must be below vibration_sample_rate_hz / 2 = '
            f'{v["vibration_sample_rate_hz"] / 2:g} Hz, got '
            f'{v["resonance_hz"]!r}',
        ) from exc
    return RigSettings(
        values=values,
        speed=SpeedProfile(
            v['speed_profile'],
            v['speed_rpm'] * RPM,
            v['ramp_start_rpm'] * RPM,
            v['ramp_end_rpm'] * RPM,
            v['ramp_duration_s'],
        ),
        load=LoadProfile(
            Load(v['force_x'], v['force_y'], v['force_z'], v['moment_x'], v['moment_y']),
            v['load_variation'],
            v['load_variation_period_s'],
        ),
        signal=signal,
        rate=v['rate_hz'],
        block_size=v['vibration_block_size'],
        duration=v['duration_s'],
        seed=v['seed'],
        frame_id=v['frame_id'],
        bearing=v['bearing'],
        defect=v['defect'],
        defect_enabled=v['defect_enabled'],
    )


def spall_signal(signal, bearing, defect):
    """Return the signal configuration with the spall's entry event as well as its exit.

    A ball meets the spall's leading edge, then strikes its trailing edge a
    passage time theta_eff / omega_c later: a fraction theta_eff N / (2 pi) of
    the ball-pass period, fixed by the defect geometry. Defects too long for
    the generator (half a pitch or more) keep the exit impacts only.
    """
    if defect is None or not signal.defect_enabled:
        return signal
    fraction = (
        effective_angular_length(defect, bearing.outer_raceway_radius)
        * bearing.ball_count
        / (2 * math.pi)
    )
    if not 0 < fraction < MAX_SPALL_PITCH_FRACTION:
        return signal
    return dataclasses.replace(signal, spall_pitch_fraction=fraction)


# --- the ball-pass order ------------------------------------------------------------------
def bpfo_order(bearing, contact_angle):
    """BPFO / shaft frequency [-] at a contact angle [rad]: BPFO in Hz at 1 rev/s."""
    return float(defect_frequencies(bearing, 2 * math.pi, contact_angle).bpfo)


class OrderTracker:
    """
    The ball-pass order at the current operating point, re-solved only when needed.

    Parameters
    ----------
    bearing : acbb_ros.bearing.Bearing
    options : acbb_ros.options.ModelOptions, optional

    Attributes
    ----------
    order : float
        The current BPFO / shaft frequency [-]. Before any converged solve it
        is the order at the free contact angle.
    solves, failures : int
        Solves made and how many of them did not converge (a failed solve
        keeps the previous order: the model reports, the rig carries on).

    """

    def __init__(self, bearing, options=None):
        self.bearing = bearing
        self._model = BearingModel(bearing, None, options)
        self.order = bpfo_order(bearing, bearing.nominal_contact_angle)
        self.solves = 0
        self.failures = 0
        self.last_solution = None
        self._point = None  # (speed, load) of the last solve

    def needs_solve(self, speed, load):
        """Return True when (speed [rad/s], load) is beyond the tolerance from the last solve."""
        if self._point is None:
            return True
        last_speed, last_load = self._point
        tol = ORDER_RESOLVE_TOLERANCE
        if abs(speed - last_speed) > tol * max(abs(last_speed), SPEED_RESOLVE_FLOOR / tol):
            return True
        change = load.vector - last_load.vector
        last = last_load.vector
        return bool(
            np.linalg.norm(change[:3])
            > tol * max(np.linalg.norm(last[:3]), FORCE_RESOLVE_FLOOR / tol)
            or np.linalg.norm(change[3:])
            > tol * max(np.linalg.norm(last[3:]), MOMENT_RESOLVE_FLOOR / tol)
        )

    def update(self, speed, load):
        """
        Return the order at (speed [rad/s], load), solving the model if needed.

        Returns
        -------
        (float, bool or None)
            The order, and whether a solve converged (None: no solve needed).

        """
        if not self.needs_solve(speed, load):
            return self.order, None
        self._point = (speed, load)
        self.solves += 1
        solution = self._model.solve(load, speed, 0.0, initial=self.last_solution)
        if not solution.converged:
            self.failures += 1
            return self.order, False
        self.last_solution = solution
        self.order = bpfo_order(self.bearing, solution.loaded_contact_angle)
        return self.order, True
