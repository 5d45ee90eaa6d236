"""Quasi-static 5-DOF equilibrium of an angular-contact ball bearing (docs/model.md §3-§9).

Unknowns: the inner-ring displacement u = (x, y, z, theta_x, theta_y) and, for
every ball j, the position X_j = (X_r, X_z) of its centre relative to the
outer groove centre. The two Hertz deflections follow from X_j and the
geometry exactly (eq. 18), so each ball has two equations, its force balance
E_j(X_j, A_j) = 0 (eqs. 17-19); see :mod:`acbb_ros.model.ball_equations`.

The ball equations and the ring balance F - sum_j T_j r_j(X_j, A_j) = 0
(eq. 22, docs/model.md §7) are solved together by one damped Newton-Raphson iteration. A_j =
(A_r, A_z) are the groove-centre distances of ball j; they depend linearly on
u, A_j = A_j0 + T_j^T u, and T_j also maps the ball's reaction r_j =
(Q_i cos a_i, Q_i sin a_i) to ring forces and moments.

Condensing each ball's linearised equations onto A_j gives its 2x2 reaction
stiffness S_j = dr_j/dA_j, and the 5x5 Newton matrix sum_j T_j S_j T_j^T is at
convergence exactly the bearing stiffness of eqs. (23-24): the stiffness comes
out of the last Newton evaluation without extra work.

The Jacobian of the ball terms is analytic, in real arithmetic, including the
dependence of K_Hertz, F_c and M_g on the contact angles (docs/model.md §6, solver note:
nothing is frozen). ``BearingModel(..., jacobian='complex_step')`` takes it by
complex step instead (exact to rounding, several times slower): the reference
the analytic one is tested against.

Everything is vectorised over a batch of operating states (time steps) and
balls, so a single solve is a batch of one and a sweep is one batch. Array
layout inside: per-ball vectors (2, B, N) with the component first, 2x2
per-ball matrices (2, 2, B, N), ring maps (B, 5, 2, N); results use (B, N, ...).
"""

import enum
import functools
import itertools
import math
import operator
from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np
from acbb_ros.model.lapack import dgesv as _lapack_solve  # scipy imported on first use

from acbb_ros.model.ball_equations import COMPLEX_STEP, OPEN_CONTACT_STIFFNESS, BallEquations  # noqa: F401 (re-exported)
from acbb_ros.model.defect import check_defect_fits, defect_zone, drop_function
from acbb_ros.model.hertz import ContactStiffnessTable, ContactTablePair, series_constant
from acbb_ros.model.kernel import KERNELS, NewtonKernel, resolve as _resolve_kernel
from acbb_ros.model.kinematics import DefectFrequencies, defect_frequency_table, nominal_cage_speed
from acbb_ros.model.options import ModelOptions

DOF_NAMES = ('x', 'y', 'z', 'theta_x', 'theta_y')
JACOBIANS = ('analytic', 'complex_step')


class SolveStatus(enum.Enum):
    """Outcome of one equilibrium solve (``Solution.status``; per step ``Sweep.status``).

    Only ``CONVERGED`` is a prediction. ``OUTSIDE_MODEL`` has converged
    (``converged`` is True) to a state the model does not describe, e.g. an
    angular-contact ball over its groove shoulder; the others have not
    converged. ``status_message`` says why in words.
    """

    CONVERGED = 'converged'
    MAX_ITERATIONS = 'max_iterations'  #: out of Newton iterations, last state reported
    NON_FINITE = 'non_finite'  #: the iteration produced NaN or infinity
    SINGULAR = 'singular'  #: the ring matrix is singular: a load no ball can carry
    OUTSIDE_MODEL = 'outside_model'  #: converged, but outside what the model describes


# The Newton codes of _newton (int8 per batch element), in SolveStatus order.
_STATUS_ORDER = tuple(SolveStatus)
_CONVERGED, _MAX_ITERATIONS, _NON_FINITE, _SINGULAR, _OUTSIDE = range(5)

# Free (singular) ring DOFs, the rule (see BearingModel, "Singular directions"):
# a DOF whose stiffness, scaled to a length (tilts divided by the locus radius
# squared), is at most this fraction of the largest is free. Exact symmetry
# leaves only rounding there (cos 90 deg = 6e-17, squared: 4e-33); the least
# physical stiffness, the geometric Q/A of a lightly loaded ball at 0 deg, is
# above 1e-6 of its Hertz stiffness 1.5 Q/delta for any load above 1e-9 N.
FREE_DOF_RATIO = 1e-12

# --- numerical constants ------------------------------------------------------
# (Those of the ball equations, COMPLEX_STEP, OPEN_CONTACT_STIFFNESS and
# PLACEMENT_THRESHOLD, are in acbb_ros.model.ball_equations.)


@dataclass(frozen=True)
class StepCaps:
    """Largest Newton step per iteration (the paper's step factors h1, h2)."""

    translation: float  #: ring translation [m]
    tilt: float  #: ring tilt [rad]
    ball: float  #: any ball unknown [m]

    def __post_init__(self):
        # 1/cap per ring DOF, for the step factor of every Newton iteration.
        object.__setattr__(
            self, 'ring_scale', 1 / np.array([self.translation] * 3 + [self.tilt] * 2)
        )


# Stribeck's ratio of the most loaded ball's load to F_r / Z (about 4.37 at
# zero clearance, 5 is the usual allowance for clearance): only a starting guess.
STRIBECK_FACTOR = 5.0
# A cold start is far from the solution: small steps keep it from overshooting
# into tension or an inverted contact. A warm start is within a few microns
# except for a ball dropping into the defect (up to the depth H), so it may
# take steps of that size at once.
COLD_CAPS = StepCaps(translation=5e-6, tilt=1e-4, ball=5e-6)
WARM_CAPS = StepCaps(translation=1e-4, tilt=1e-3, ball=1e-4)
# The sweep's starting guess interpolates healthy states solved at this many
# cage angles over one ball pitch (x N balls samples of ball state per turn).
REFERENCE_SAMPLES = 8
# Convergence: the paper's 1e-8 mm on every length, 1e-10 rad on tilts, and
# force residuals far below anything measurable.
LENGTH_TOLERANCE = 1e-11  # [m]
TILT_TOLERANCE = 1e-10  # [rad]
FORCE_TOLERANCE = 1e-6  # [N]; moments use the same number in N m
RELATIVE_FORCE_TOLERANCE = 1e-10  # of the largest contact force, for heavy loads
MAX_ITERATIONS = 200
# Cold start at speed: continue from zero speed in this many steps (docs/model.md §9.2)
# when the direct attempt fails.
SPEED_CONTINUATION_STEPS = 4
DEPTH_CONTINUATION_STEPS = 4
# A tiny ridge on the 5x5 Newton matrix keeps it invertible at a poor start
# (all balls unloaded); relative to its largest diagonal term.
RING_MATRIX_RIDGE = 1e-12
# A reference sweep (one pitch or more of converged steps at one load and
# speed) is used as a table of starting states over the cage phase only if no
# two of its steps are further apart in phase than this fraction of a ball
# pitch (0.25 deg for 16 balls): linear interpolation across such a gap errs by
# about gap^2/8 times the curvature of the drop profile, Ro^2/Rb ~ 0.5 m/rad^2
# for b218, i.e. ~1 um at worst, the size of today's warm-start error; within
# the smooth parts it errs by nanometres.
PHASE_TABLE_MAX_GAP = 1 / 90
# How far beyond the defect zone [rad] a ball is still a candidate for the zone's own test
# (BearingModel._geometry): far above the rounding of a wrapped azimuth (~1e-15 rad), so
# that no ball the test takes is missed, and far below a ball pitch, so that few are extra.
ZONE_CANDIDATE_MARGIN = 1e-6
# The anchor correction of a reference start (BearingModel._phase_start) is
# scaled by the square of the step's load change relative to the anchor's,
# that ratio capped at this: beyond it the anchor's miss, which also holds
# the phase interpolation error at its own phase, is a poor guide.
ANCHOR_SCALE_LIMIT = 2.0
# A model keeps the phase tables of this many references (the newest first), and a
# reference start uses the one of them at the reference's speed nearest the steps'
# mean load: the start misses by the square of the load change (~1e-4 m times the
# relative change squared on the rig bearing). A monitor's load that swings makes a new
# signature each time it leaves the signature tolerance of the last, near the one
# before (the rig bag: 0.25 % from it instead of 5 % from the last; most of its sweeps
# then take two evaluations a step instead of three). Two: four saved another 2 % of
# the batches' evaluations there, at 0.46 MB more a model and table (360 steps of 16
# balls; the ring maps are shared).
PHASE_TABLES_KEPT = 2
# A sweep of at least this many steps spanning more than one ball pitch solves
# its first pitch first and starts the other steps from it (the state is
# periodic in the cage angle with one pitch): a coarser sweep gains nothing.
SELF_REFERENCE_MIN_STEPS = 200
# ... taking from the first pitch every k-th step, k such that they lie about this
# fraction of a pitch apart (0.05 deg for 16 balls): a finer sweep is started
# from them by interpolation, within ~1e-8 m (b218: 3600 steps of 0.01 deg in
# 0.11 s instead of 0.19 s with every step of the first pitch solved first).
HEAD_PHASE_STEP = 1 / 450
# Accept a state one undamped Newton step after an evaluation whose step was
# already within the length tolerances, once a residual-only evaluation there
# is within the force tolerances (see BearingModel._verify_step).
VERIFY_LAST_STEP = True


@dataclass(frozen=True)
class Load:
    """External load on the inner ring: forces [N] and radial-axis moments [N m]."""

    fx: float = 0.0
    fy: float = 0.0
    fz: float = 0.0
    mx: float = 0.0
    my: float = 0.0

    def __post_init__(self):
        for name in ('fx', 'fy', 'fz', 'mx', 'my'):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not math.isfinite(value)
            ):
                raise ValueError(f'load {name} must be a finite number, got {value!r}')

    @classmethod
    def of_floats(cls, fx, fy, fz, mx, my):
        """Return the Load of five finite Python floats, built without its checks.

        The same object as ``Load(fx, fy, fz, mx, my)`` at a third of its cost,
        for a caller that has checked the values already (the monitor's load
        topic, every cycle). Raises nothing; do not pass anything else.
        """
        load = object.__new__(cls)
        # Stored in its __dict__ one by one: no keyword dict to build (this runs every cycle).
        fields = load.__dict__
        fields['fx'], fields['fy'], fields['fz'], fields['mx'], fields['my'] = fx, fy, fz, mx, my
        return load

    @property
    def vector(self):
        return np.array([self.fx, self.fy, self.fz, self.mx, self.my], dtype=float)

    def as_dict(self):
        return {name: getattr(self, name) for name in ('fx', 'fy', 'fz', 'mx', 'my')}


@dataclass(frozen=True)
class Sweep:
    """Equilibrium states for a batch of cage angles (leading axis T; N balls).

    A single solve is a Sweep of one step; :meth:`step` returns a
    :class:`Solution` view of one step. :meth:`BearingModel.sweep` solves one
    load and speed at many cage angles; :meth:`BearingModel.solve_batch` gives
    every step its own load and speed (``loads``, ``speeds``).
    """

    cage_angle: np.ndarray  #: (T,) cage angle of each step [rad]
    time: np.ndarray  #: (T,) [s] at the nominal cage speed; NaN at zero speed
    converged: np.ndarray  #: (T,) bool: Newton converged (``status`` says more)
    iterations: np.ndarray  #: (T,) int: Newton evaluations (Jacobian and residual-only) [-]
    residual_norm: np.ndarray  #: (T,) Euclidean norm of the ring residual [N, N m mixed]
    displacement: np.ndarray  #: (T, 5) x, y, z [m], theta_x, theta_y [rad] of the inner ring
    #: (T, 5, 5) dF/du [N/m, N/rad, N m/m, N m/rad]; exact zeros in the rows and
    #: columns of ``free_dofs``; NaN where not converged
    stiffness: np.ndarray
    azimuth: np.ndarray  #: (T, N) ball azimuths [rad]
    contact_angle_inner: np.ndarray  #: (T, N) [rad]
    contact_angle_outer: np.ndarray  #: (T, N) [rad]
    force_inner: np.ndarray  #: (T, N) inner contact loads Q_i [N] (0 where open)
    force_outer: np.ndarray  #: (T, N) outer contact loads Q_o [N] (0 where open)
    defect_drop: np.ndarray  #: (T, N) [m]
    ball_state: np.ndarray  #: (T, N, 4) X_r, X_z, delta_i, delta_o [m], for warm starts
    loaded_contact_angle: np.ndarray  #: (T,) load-weighted mean contact angle [rad]
    load: Optional[Load]  #: the load of every step; None if the steps' loads differ
    speed: float  #: inner-ring speed of every step [rad/s]; NaN if the steps' speeds differ
    options: ModelOptions  #: the modelling options solved with
    frequencies: np.ndarray  #: (T, 4) FTF, BPFO, BPFI, BSF [Hz] at each step's loaded angle
    loads: tuple  #: (T,) the Load of each step
    speeds: np.ndarray  #: (T,) inner-ring speed of each step [rad/s]
    status: tuple  #: (T,) SolveStatus of each step
    status_message: tuple  #: (T,) str: each step's status in words
    #: (T, 5) bool: ring DOFs with no stiffness (pinned, see BearingModel), in DOF_NAMES order
    free_dofs: np.ndarray
    #: (T, N, 2, 2) dX/dA of each ball at its last Newton evaluation [-] (for starting
    #: other solves from this one, see BearingModel.solve_batch ``reference``); NaN where
    #: unknown (a step solved again on its own)
    ball_sensitivity: Optional[np.ndarray] = None

    def __len__(self):
        return len(self.cage_angle)

    @property
    def all_converged(self):
        return bool(np.all(self.converged))

    def step(self, index):
        """Step ``index`` as a :class:`Solution` (a row of :meth:`steps`, built alone)."""
        # The frozen instances' dicts filled directly, as steps() does (a third of the
        # cost of their __init__; a replay makes one per batch, the monitor's warm start).
        loaded = self.loaded_contact_angle[index].item()
        ftf, bpfo, bpfi, bsf = self.frequencies[index].tolist()
        frequencies = object.__new__(DefectFrequencies)
        frequencies.__dict__.update(
            {'ftf': ftf, 'bpfo': bpfo, 'bpfi': bpfi, 'bsf': bsf, 'contact_angle': loaded}
        )
        solution = object.__new__(Solution)
        solution.__dict__.update(
            {
                'cage_angle': self.cage_angle[index].item(),
                'time': self.time[index].item(),
                'converged': self.converged[index].item(),
                'iterations': self.iterations[index].item(),
                'residual_norm': self.residual_norm[index].item(),
                'loaded_contact_angle': loaded,
                'displacement': self.displacement[index],
                'stiffness': self.stiffness[index],
                'azimuth': self.azimuth[index],
                'contact_angle_inner': self.contact_angle_inner[index],
                'contact_angle_outer': self.contact_angle_outer[index],
                'force_inner': self.force_inner[index],
                'force_outer': self.force_outer[index],
                'defect_drop': self.defect_drop[index],
                'ball_state': self.ball_state[index],
                'frequencies': frequencies,
                'load': self.loads[index],
                'speed': self.speeds[index].item(),
                'options': self.options,
                'status': self.status[index],
                'status_message': self.status_message[index],
                'free_dofs': _dof_names(self.free_dofs[index]),
            }
        )
        return solution

    def steps(self):
        """Every step as a :class:`Solution`.

        The values of ``[self.step(i) for i in range(len(self))]``, built
        column by column, ~4x faster than step by step (a replay turns every
        step of its batches into a Solution).
        """
        # The free-DOF names of every row at once, by the row's 5 flags as a number.
        free = [
            _DOF_NAMES_BY_CODE[code]
            for code in (self.free_dofs.astype(np.intp) @ _DOF_CODE_WEIGHTS).tolist()
        ]
        rows = zip(
            *(getattr(self, name).tolist() for name in _PER_STEP_SCALARS),
            *(getattr(self, name) for name in _PER_STEP_ARRAYS),
            self.frequencies.tolist(),
            self.loads,
            self.speeds.tolist(),
            self.status,
            self.status_message,
            free,
            strict=True,
        )
        options = self.options
        out = []
        # Every field is given, and neither class checks anything on construction:
        # filling the instances' dicts directly builds the same frozen objects as
        # their __init__, without one object.__setattr__ per field (~2x faster); one
        # dict display per instance, fields in the order of _PER_STEP_SCALARS and
        # _PER_STEP_ARRAYS, then the rest (as the Solution's own fields are set).
        new = object.__new__
        append = out.append
        for (
            cage_angle,
            time,
            converged,
            iterations,
            residual_norm,
            loaded_contact_angle,
            displacement,
            stiffness,
            azimuth,
            contact_angle_inner,
            contact_angle_outer,
            force_inner,
            force_outer,
            drop,
            ball_state,
            (ftf, bpfo, bpfi, bsf),
            load,
            speed,
            status,
            message,
            free_dofs,
        ) in rows:
            frequencies = new(DefectFrequencies)
            frequencies.__dict__.update(
                {
                    'ftf': ftf,
                    'bpfo': bpfo,
                    'bpfi': bpfi,
                    'bsf': bsf,
                    'contact_angle': loaded_contact_angle,
                }
            )
            solution = new(Solution)
            solution.__dict__.update(
                {
                    'cage_angle': cage_angle,
                    'time': time,
                    'converged': converged,
                    'iterations': iterations,
                    'residual_norm': residual_norm,
                    'loaded_contact_angle': loaded_contact_angle,
                    'displacement': displacement,
                    'stiffness': stiffness,
                    'azimuth': azimuth,
                    'contact_angle_inner': contact_angle_inner,
                    'contact_angle_outer': contact_angle_outer,
                    'force_inner': force_inner,
                    'force_outer': force_outer,
                    'defect_drop': drop,
                    'ball_state': ball_state,
                    'frequencies': frequencies,
                    'load': load,
                    'speed': speed,
                    'options': options,
                    'status': status,
                    'status_message': message,
                    'free_dofs': free_dofs,
                }
            )
            append(solution)
        return out


# The per-step fields of a Sweep: scalars per step (returned as Python numbers) and arrays.
_PER_STEP_SCALARS = (
    'cage_angle',
    'time',
    'converged',
    'iterations',
    'residual_norm',
    'loaded_contact_angle',
)
_PER_STEP_ARRAYS = (
    'displacement',
    'stiffness',
    'azimuth',
    'contact_angle_inner',
    'contact_angle_outer',
    'force_inner',
    'force_outer',
    'defect_drop',
    'ball_state',
)


@dataclass(frozen=True)
class Solution:
    """One equilibrium state (per-ball arrays have shape (N,), N balls)."""

    converged: bool  #: Newton converged (``status`` says whether it is a prediction)
    iterations: int  #: Newton evaluations (Jacobian and residual-only) [-]
    residual_norm: float  #: Euclidean norm of the ring residual [N, N m mixed]
    displacement: np.ndarray  #: (5,) x, y, z [m], theta_x, theta_y [rad] of the inner ring
    #: (5, 5) dF/du [N/m, N/rad, N m/m, N m/rad]; exact zeros in the rows and
    #: columns of ``free_dofs``; NaN if not converged
    stiffness: np.ndarray
    azimuth: np.ndarray  #: (N,) ball azimuths [rad]
    contact_angle_inner: np.ndarray  #: (N,) [rad]
    contact_angle_outer: np.ndarray  #: (N,) [rad]
    force_inner: np.ndarray  #: (N,) inner contact loads Q_i [N] (0 where open)
    force_outer: np.ndarray  #: (N,) outer contact loads Q_o [N] (0 where open)
    defect_drop: np.ndarray  #: (N,) drop of each ball into the defect [m]
    ball_state: np.ndarray  #: (N, 4) X_r, X_z, delta_i, delta_o [m], for warm starts
    loaded_contact_angle: float  #: load-weighted mean contact angle [rad]
    frequencies: DefectFrequencies  #: FTF, BPFO, BPFI, BSF [Hz] at the loaded angle
    cage_angle: float  #: [rad]
    time: float  #: cage angle over the nominal cage speed [s]; NaN at zero speed
    load: Load  #: the load solved for [N, N m]
    speed: float  #: inner-ring speed [rad/s]
    options: ModelOptions  #: the modelling options solved with
    status: SolveStatus = SolveStatus.CONVERGED  #: the outcome (see SolveStatus)
    status_message: str = 'converged'  #: the outcome in words
    free_dofs: tuple = ()  #: names (DOF_NAMES) of the ring DOFs with no stiffness, pinned


class BearingModel:
    """The bearing, its defect and the modelling options: built once, solved often.

    Parameters
    ----------
    bearing : Bearing
    defect : Defect or None
        Outer-raceway defect; None for a healthy bearing.
    options : ModelOptions
    jacobian : {'analytic', 'complex_step'}
        How the ball terms are differentiated: by hand (default) or by complex
        step (the slower reference, for verification).
    kernel : {'auto', 'compiled', 'numpy'}
        Who does the Newton iterations' arithmetic (docs/model.md §9.8,
        :mod:`acbb_ros.model.kernel`): 'auto' (default) the compiled kernel
        if its library loads, else numpy with one warning saying why;
        'compiled' the kernel or :class:`~acbb_ros.model.kernel.KernelUnavailable`;
        'numpy' the numpy code, the reference. The environment variable
        ``ACBB_KERNEL`` replaces 'auto'. The kernel has the analytic Jacobian
        only: with ``jacobian='complex_step'`` 'auto' means numpy. The
        resolved choice ('compiled' or 'numpy') is the attribute ``kernel``.

    Notes
    -----
    Bearing kinds. Both kinds share the equations; they differ in the
    reference state u = 0 and in what counts as physical. An angular-contact
    bearing's reference has every ball touching at alpha0; its balls must stay
    at contact angles in (0, 90) deg (a contact at or below 0 is over the
    groove shoulder). A deep-groove bearing's reference has the rings centred
    (groove centres in one radial plane, Pd/2 apart less than A0); a contact
    angle of either sign is physical, up to its shoulder limit if the bearing
    gives one. A converged state outside these ranges has status
    ``OUTSIDE_MODEL``.

    Singular directions, the rule. The reported stiffness is the tangent of
    the true contact law: a ball with an open contact (which the iteration
    carries on a weak regularising spring, ``OPEN_CONTACT_STIFFNESS``)
    contributes exactly nothing to it. A ring DOF is *free* when its stiffness
    is at most ``FREE_DOF_RATIO`` of the largest (lengths: tilts over the
    locus radius squared), or when no inner contact carries load at all
    (then every DOF is free). Free DOFs get exact zeros in their stiffness rows
    and columns and are listed in ``free_dofs``; the stiffness of the other
    DOFs is not modified. A load of exactly zero (an idle machine) pins the
    ring at u = 0: its equilibrium is not unique (the ring floats in the
    clearance, or touches with zero Hertz stiffness), the balls are solved in
    the pinned ring and the reaction there is zero. A nonzero load along a
    direction no ball supports has no equilibrium: it is reported
    (``SINGULAR``, ``NON_FINITE`` or ``MAX_ITERATIONS``), not raised.
    """

    def __init__(self, bearing, defect=None, options=None, *, jacobian='analytic', kernel='auto'):
        if jacobian not in JACOBIANS:
            raise ValueError(f'jacobian must be one of {", ".join(JACOBIANS)}, got {jacobian!r}')
        if kernel not in KERNELS:
            raise ValueError(f'kernel must be one of {", ".join(KERNELS)}, got {kernel!r}')
        if jacobian != 'analytic' and kernel == 'compiled':
            raise ValueError("kernel='compiled' has the analytic Jacobian only")
        if defect is not None:
            check_defect_fits(defect, bearing)  # ConfigError naming the defect key
        self.bearing = bearing
        self.defect = defect
        self.options = options or ModelOptions()
        self.jacobian = jacobian
        b = bearing
        self._k_inner = ContactStiffnessTable(b, 'inner', self.options.hertz)
        self._k_outer = ContactStiffnessTable(b, 'outer', self.options.hertz)
        self._inner_free = b.inner_groove_radius - b.ball_radius  # rho_i at zero deflection [m]
        self._outer_free = b.outer_groove_radius - b.ball_radius
        self._rp = b.inner_groove_locus_radius
        self._zp = b.inner_groove_locus_offset if self.options.include_zp else 0.0
        # Groove-centre distances of the reference state u = 0: touching at
        # alpha0 (angular contact) or rings centred with the clearance (deep groove).
        a0, reference = b.groove_centre_distance, b.nominal_contact_angle
        self._reference_angle = reference
        self._a_radial0 = a0 * math.cos(reference) - b.radial_gap
        self._a_axial0 = a0 * math.sin(reference)
        # Scale of the tilt DOFs in the free-DOF rule: K_tilt / rp^2 is in N/m.
        self._dof_scale = np.array([1.0, 1.0, 1.0, self._rp**-2, self._rp**-2])
        # A load in N, its moments over the inner groove locus radius (see _phase_table).
        self._load_scale = np.array([1.0, 1.0, 1.0, 1 / self._rp, 1 / self._rp])
        # The ring maps' tilt entries per (sin, cos) of a ball's azimuth (see _ring_maps).
        self._tilt_factors = np.array([[-self._zp, self._rp], [self._zp, -self._rp]])[..., None]
        self._tilt_factors.setflags(write=False)  # shared by every thread's solves
        self._diameter_ratio = b.ball_diameter / b.pitch_diameter
        self._centrifugal_coefficient = (
            0.5 * b.ball_mass * b.pitch_diameter
        )  # F_c / omega_m^2 [kg m]
        self._gyro_coefficient = (
            self.options.gyro_sign * b.ball_inertia / b.ball_diameter
        )  # M_g/(D w_R w_m sin b)
        self._balls = BallEquations(
            self._inner_free,
            self._outer_free,
            ContactTablePair(self._k_inner, self._k_outer),
            self._diameter_ratio,
            self._centrifugal_coefficient,
            self._gyro_coefficient,
        )
        self._linearise = (
            self._balls.linearise if jacobian == 'analytic' else self._balls.linearise_complex_step
        )
        self.kernel = 'numpy' if jacobian != 'analytic' else _resolve_kernel(kernel)
        self._kernel = None
        if self.kernel == 'compiled':
            self._kernel = NewtonKernel(
                self._balls,
                b.groove_centre_distance,
                {
                    'open_stiffness': OPEN_CONTACT_STIFFNESS,
                    'force_tolerance': FORCE_TOLERANCE,
                    'relative_force_tolerance': RELATIVE_FORCE_TOLERANCE,
                    'inverse_length_tolerance': 1 / LENGTH_TOLERANCE,
                    'ring_tolerance_scale': _RING_TOLERANCE_SCALE,
                    'ridge': RING_MATRIX_RIDGE,
                    'verify': VERIFY_LAST_STEP,
                },
            )
        cos0 = math.cos(reference)
        self._series_constant0 = series_constant(self._k_inner(cos0), self._k_outer(cos0))
        self._pitch_offsets = 2 * np.pi * np.arange(b.ball_count) / b.ball_count
        # Azimuths (start, end) [rad] outside which the drop is zero, or None.
        self._defect_zone = None if defect is None else defect_zone(defect, b.outer_raceway_radius)
        # (centre, half length + ZONE_CANDIDATE_MARGIN) [rad] of the zone (see _geometry).
        self._zone_reach = None
        if self._defect_zone is not None:
            start, end = self._defect_zone
            self._zone_reach = (0.5 * (start + end), 0.5 * (end - start) + ZONE_CANDIDATE_MARGIN)
        # h(azimuth) of the defect (defect.defect_drop with this bearing's radii), or None.
        self._drop = None
        if defect is not None:
            self._drop = drop_function(
                defect,
                ball_radius=b.ball_radius,
                outer_raceway_radius=b.outer_raceway_radius,
                outer_groove_radius=b.outer_groove_radius,
                law=self.options.drop_law,
            )
        # The last PHASE_TABLES_KEPT _PhaseTables built (or None), the newest first, with
        # their speeds (and the newest with its reference Sweep): see _phase_table. Replaced,
        # never changed in place (a signature job may run in another thread).
        self._tables = ()
        self._maps_of_phases = None  # (phases' bytes, their ring maps): see _table_maps
        self._last_table_order = None  # (cage angles' and rows' bytes, order): _table_order
        self._last_sweep_geometry = None  # (cage angles' bytes, _Geometry): _sweep_geometry
        self._healthy_twin = None  # this bearing without the defect (_healthy_solution)

    # --- geometry ---------------------------------------------------------------
    def ball_azimuths(self, cage_angle):
        """phi_j = cage angle + 2 pi (j-1)/N, ball 1 at azimuth 0 at cage angle 0 (eq. 16)."""
        return np.asarray(cage_angle, dtype=float)[..., None] + self._pitch_offsets

    def defect_drop(self, azimuth):
        if self.defect is None:
            return np.zeros(np.shape(azimuth))
        return self._drop(azimuth)

    def _geometry(self, azimuth):
        """Return the per-solve constants of a batch of ball azimuths (B, N).

        These are the ring maps and the defect drop.
        """
        zone = self._defect_zone
        drop = np.zeros(azimuth.shape)  # no ball over the defect: the usual case
        if zone is not None:
            # The candidates first, by the distance to the zone's centre wrapped to [-pi, pi]
            # (rint, as defect._track_coordinate: ~5x cheaper than np.mod on every ball), then
            # the zone's own test on those few: the same balls as that test on all.
            centre, reach = self._zone_reach
            near = np.subtract(azimuth, centre).reshape(-1)
            turns = np.multiply(near, 1 / (2 * np.pi))
            np.rint(turns, out=turns)
            turns *= 2 * np.pi
            near -= turns
            candidates = np.flatnonzero(np.abs(near, out=near) < reach)
            if candidates.size:
                flat = azimuth.reshape(-1)
                chosen = np.take(flat, candidates)
                inside = candidates[np.mod(chosen - zone[0], 2 * np.pi) < zone[1] - zone[0]]
                if inside.size:  # the drop of the balls over it (0 elsewhere)
                    drop.reshape(-1)[inside] = self.defect_drop(np.take(flat, inside))
        return _Geometry(azimuth, self._ring_maps(azimuth), drop, self)

    def _sweep_geometry(self, cage_angles):
        """:meth:`_geometry` of the ball azimuths at ``cage_angles`` (T,), cached for the last.

        Every signature sweeps the same cage angles (one pitch about the
        defect). The cached arrays are read-only: the sweeps share them.
        """
        key = cage_angles.tobytes()
        cached = self._last_sweep_geometry
        if cached is None or cached[0] != key:
            geometry = self._geometry(self.ball_azimuths(cage_angles))
            for array in (geometry.azimuth, geometry.maps, geometry.drop):
                array.setflags(write=False)
            cached = self._last_sweep_geometry = (key, geometry)
        return cached[1]

    def _ring_maps(self, azimuth):
        """T (B, 5, 2, N): for ball j, columns dA_r/du and dA_z/du (§8 chain rule)."""
        # Every entry written once, in place (a third of the cost of temporaries and copies).
        maps = np.empty((azimuth.shape[0], 5, 2, azimuth.shape[1]))
        np.cos(azimuth, out=maps[:, 0, 0])
        np.sin(azimuth, out=maps[:, 1, 0])
        maps[:, 2, 0] = maps[:, :2, 1] = 0.0
        maps[:, 2, 1] = 1.0
        # The tilt rows in one product: (sin, cos) (B, 2, 1, N) times their factors (2, 2, 1),
        # theta_x: (-zp sin, rp sin), theta_y: (zp cos, -rp cos).
        np.multiply(maps[:, 1::-1, 0, None], self._tilt_factors, out=maps[:, 3:])
        return maps

    def _groove_offsets(self, drop, drop_fraction=1.0):
        """A_j0 (2, B, N): groove-centre distances at u = 0 with ``drop_fraction`` of the drop.

        ``drop_fraction`` scales the drop (0 = healthy), for continuation.
        """
        offsets = np.empty((2,) + drop.shape)
        if self.options.drop_direction == 'radial':
            offsets[0] = self._a_radial0 - drop_fraction * drop
            offsets[1] = self._a_axial0
        else:  # along the nominal contact normal (that of the reference state)
            alpha0 = self._reference_angle
            offsets[0] = self._a_radial0 - drop_fraction * math.cos(alpha0) * drop
            offsets[1] = self._a_axial0 - drop_fraction * math.sin(alpha0) * drop
        return offsets

    # --- per-ball physics -------------------------------------------------------------
    def _initial_balls(self, grooves, omega_sq):
        """Collinear zero-speed guess (§9.3), pushed outward by the centrifugal force.

        grooves (2, B, N) -> ball states (B, N, 4).
        """
        a_r, a_z = grooves
        distance = np.hypot(a_r, a_z)
        cos_a, sin_a = a_r / distance, a_z / distance
        approach = (distance - self.bearing.groove_centre_distance) / 2
        centrifugal = (
            self._centrifugal_coefficient
            * omega_sq
            * ((1 - self._diameter_ratio * cos_a) / 2) ** 2
        )
        outer_extra = (centrifugal / self._k_outer(cos_a)) ** (2 / 3)
        delta_o = approach + outer_extra / 2
        delta_i = approach - outer_extra / 2
        rho_o = self._outer_free + delta_o
        return np.stack([rho_o * cos_a, rho_o * sin_a, delta_i, delta_o], -1)

    def _initial_ring(self, load):
        """Return a starting ring displacement (§9.2).

        Angular contact: a thrust guess that loads every ball a little. Deep
        groove: the ring moved along the load, through the clearance and by a
        Hertz approach of its most loaded ball (Stribeck's Q_max ~ 5 F / Z),
        and axially and in tilt far enough for the thrust and the moment.
        """
        b = self.bearing
        if not b.deep_groove:
            alpha0 = b.free_contact_angle
            radial = math.hypot(load.fx, load.fy)
            per_ball = (
                max(load.fz, 0.0) / (b.ball_count * math.sin(alpha0))
                + 2 * radial / (b.ball_count * math.cos(alpha0))
                + 1.0
            )
            approach = (per_ball / self._series_constant0) ** (2 / 3)
            return np.array([0.0, 0.0, approach / math.sin(alpha0), 0.0, 0.0])
        z_count, k = b.ball_count, self._series_constant0
        a0, gap = b.groove_centre_distance, b.radial_gap
        ring = np.zeros(5)
        radial = math.hypot(load.fx, load.fy)
        if radial > 0:
            reach = gap + (STRIBECK_FACTOR * radial / z_count / k) ** (2 / 3)
            ring[0], ring[1] = reach * load.fx / radial, reach * load.fy / radial
        moment = math.hypot(load.mx, load.my)
        for value, per_ball, into in (
            (load.fz, abs(load.fz) / z_count, None),
            (moment, 2 * moment / (z_count * self._rp), (load.mx, load.my)),
        ):
            if value == 0:
                continue
            # Axial travel that closes the clearance (angle alpha0) and then
            # carries per_ball at the angle a with Q sin a = K (A0 a^2 / 2)^1.5 a
            # (small angles, the contact closing by A0 a^2 / 2).
            angle = max(b.free_contact_angle, (per_ball / (k * (a0 / 2) ** 1.5)) ** 0.25)
            approach = (per_ball / (math.sin(angle) * k)) ** (2 / 3)
            travel = (a0 + approach) * math.sin(angle)
            if into is None:
                ring[2] = math.copysign(travel, value)
            else:  # tilt about the moment's axis: A_z = rp (theta_x sin phi - theta_y cos phi)
                ring[3], ring[4] = (
                    travel / self._rp * into[0] / value,
                    travel / self._rp * into[1] / value,
                )
        return ring

    def _verify_step(
        self,
        check,
        state,
        dx,
        du,
        offsets,
        maps,
        load_vector,
        omega_sq,
        force_scale,
        fixed_ring,
        still=None,
    ):
        """Residual check after the last Newton step, for the batch elements in ``check`` (B,).

        Returns which elements pass (B,) and the state tuple (x, u,
        deflection, ring residual norm, reaction, contact loads, normals) with
        the stepped state substituted where they pass.
        """
        every = np.count_nonzero(check) == len(check)
        rows = np.arange(len(check)) if every else np.flatnonzero(check)
        pick = slice(None) if every else rows
        x_new = state[0][:, pick] + dx[:, pick]
        u_new = state[1][pick] + du[pick]
        maps_new = maps if every else maps[rows]
        if load_vector.ndim == 2:  # per-step loads (B, 5) and speeds (B, 1)
            load_vector = load_vector[pick]
        if not isinstance(omega_sq, float):
            omega_sq = omega_sq[pick]
        grooves = (offsets if every else offsets[:, rows]) + _to_grooves(maps_new, u_new)
        residual, reactions, deflection_new, load_new, normal_new = self._balls.residual(
            x_new, grooves, omega_sq
        )
        if still is not None:  # balls with room at zero speed carry nothing (_newton)
            free = np.hypot(grooves[0], grooves[1]) < self.bearing.groove_centre_distance
            if isinstance(still, np.ndarray):
                free &= still[pick, None]
            residual[:, free] = 0.0
            reactions[:, free] = 0.0
        total_new = _to_ring(maps_new, reactions)
        ring_residual = load_vector - total_new
        norm_new = np.sqrt(np.add.reduce(ring_residual * ring_residual, -1))
        scale = force_scale[pick]
        size = _largest(residual, (0, 2)) / scale
        if isinstance(fixed_ring, np.ndarray):  # pinned elements: no ring residual
            size = np.maximum(size, np.where(fixed_ring[pick], 0.0, norm_new / scale))
        elif not fixed_ring:
            size = np.maximum(size, norm_new / scale)
        ok = size <= 1
        if every and np.count_nonzero(ok) == len(ok):
            return ok, (x_new, u_new, deflection_new, norm_new, total_new, load_new, normal_new)
        passed = np.zeros(len(check), bool)
        passed[rows[ok]] = True
        if not np.count_nonzero(ok):
            return passed, state
        x, u, deflection, ring_norm, total, load, normal = (array.copy() for array in state)
        where = rows[ok]
        x[:, where], u[where], deflection[:, where] = (
            x_new[:, ok],
            u_new[ok],
            deflection_new[:, ok],
        )
        ring_norm[where], total[where] = norm_new[ok], total_new[ok]
        load[:, where], normal[:, :, where] = load_new[:, ok], normal_new[:, :, ok]
        return passed, (x, u, deflection, ring_norm, total, load, normal)

    def _centre_free_balls(self, x, grooves, still=None):
        """At zero speed, place every ball that has room between its grooves (in place).

        A ball whose groove centres are closer than A0 (|A| < A0) carries no
        load at zero speed, and any position in which neither contact is
        compressed is an equilibrium. Newton may wander into one where the
        ball touches both races off the line of centres, at the kink of the
        Hertz law, where F(u) is not smooth. The ball is placed on the line
        of centres, dividing it in the ratio of the free lengths
        (r_o - D/2) : (r_i - D/2), so that each gap is its share of
        |A| - A0 and both groove centres stay well away from the ball centre
        (equal gaps would put the inner groove centre on the ball's when the
        gap reaches 2 (r_i - D/2), e.g. a loose ball opposite a radial load
        in a close-conforming deep groove). Both positions are the limit of
        the loaded state as its load goes to zero. The solver takes such a
        ball's force, reaction and stiffness as exactly zero (the true law),
        not the regularising weak spring's. ``still`` (B,) bool, if given,
        limits this to the batch elements at zero speed (the others are left
        alone). Returns the mask (B, N) of the balls placed, or None.
        """
        distance = np.hypot(grooves[0], grooves[1])
        free = distance < self.bearing.groove_centre_distance
        if still is not None:
            free &= still[:, None]
        if not free.any():
            return None
        scale = self._outer_free / self.bearing.groove_centre_distance
        x[:, free] = scale * grooves[:, free]
        return free

    # --- the Newton iteration -----------------------------------------------------------
    def _newton(
        self,
        load_vector,
        omega,
        geometry,
        ring,
        balls,
        *,
        caps=COLD_CAPS,
        fixed_ring=False,
        drop_fraction=1.0,
        sensitivity=None,
        placed=False,
    ):
        """Damped Newton on a batch. ring (B, 5) and balls (B, N, 4) are updated in place.

        ``load_vector`` is one load (5,) for the whole batch or one per
        element (B, 5) [N, N m]; ``omega`` one shaft speed or one per element
        (B,) [rad/s]. The start is the guess's deflections placed in the current grooves
        (:meth:`BallEquations.place`); the deflections written back follow
        from the geometry. Returns converged (B,), evaluations (B,) (Jacobian
        evaluations plus residual-only checks), stiffness (B, 5, 5), residual
        norm (B,), reaction (B, 5), the contact angles and loads (2, B, N)
        (inner, outer) of the final state, and the status codes (B,) int8
        (_CONVERGED, _MAX_ITERATIONS, _NON_FINITE or _SINGULAR).

        An element whose load is exactly zero is pinned at u = 0 (see the
        class notes): its ring is not stepped, only its balls are solved.
        The returned stiffness leaves out the balls with an open contact.
        ``sensitivity`` (B, N, 2, 2), if given, receives each element's dX/dA
        (-M_a of the condensation) at its last evaluation (NaN where out of
        iterations).

        ``placed``: the start's deflections are those of its centres in its
        grooves (a phase-table start, :meth:`_phase_start`), so the placement
        would keep every centre: it is skipped.

        With the compiled kernel (``kernel``), :meth:`_newton_compiled` does the
        same iteration.
        """
        if self._kernel is not None:
            return self._newton_compiled(
                load_vector,
                omega,
                geometry,
                ring,
                balls,
                caps=caps,
                fixed_ring=fixed_ring,
                drop_fraction=drop_fraction,
                sensitivity=sensitivity,
                placed=placed,
            )
        batch = ring.shape[0]
        load_vector = np.asarray(load_vector, dtype=float)
        per_step_load = load_vector.ndim == 2
        fixed_ring, pinned = _pin_idle(load_vector, ring, fixed_ring)
        codes = np.full(batch, _MAX_ITERATIONS, np.int8)
        if np.ndim(omega) == 0:
            omega_sq = float(omega) ** 2
            # The elements at zero speed (see _centre_free_balls): None for none,
            # slice(None) for all, else a (B,) mask.
            still = None if omega_sq else slice(None)
        else:
            # (B, 1): broadcasts over the balls of each element in the ball terms.
            omega_sq = np.square(np.asarray(omega, dtype=float)).reshape(batch, 1)
            still = omega_sq[:, 0] == 0
            if not np.count_nonzero(still):
                still = None
        converged = np.zeros(batch, bool)
        evaluations = np.zeros(batch, int)
        stiffness = np.full((batch, 5, 5), np.nan)
        residual_norm = np.full(batch, np.nan)
        reaction = np.full((batch, 5), np.nan)
        contact_angle = np.full(
            (2,) + balls.shape[:2], np.nan
        )  # (inner, outer) of the final state
        contact_load = np.full((2,) + balls.shape[:2], np.nan)
        checks = np.zeros(batch, int)  # residual-only evaluations (see _verify_step)
        # The active part of the batch; shrunk only when some steps finish.
        active = np.arange(batch)
        maps = geometry.maps
        offsets = geometry.offsets(drop_fraction)
        u = ring.copy()
        if placed:
            x = balls[..., :2].transpose(2, 0, 1).copy()
        else:
            x = self._balls.place(
                balls[..., :2].transpose(2, 0, 1),
                balls[..., 2:].transpose(2, 0, 1),
                offsets + _to_grooves(maps, u),
            )  # (2, B, N)
        ridge = _RIDGE
        cap_scale = caps.ring_scale
        for iteration in range(1, MAX_ITERATIONS + 1):
            grooves = offsets + _to_grooves(maps, u)
            free_balls = None
            if still is not None:
                free_balls = self._centre_free_balls(
                    x, grooves, None if isinstance(still, slice) else still
                )
            lin = self._linearise(x, grooves, omega_sq)
            if free_balls is not None:  # exactly nothing from a ball with room (true law)
                lin.residual[:, free_balls] = 0.0
                lin.reaction[:, free_balls] = 0.0
            # Condense each ball onto its groove-centre distances:
            # dX = -(w_g + M_a dA), S = dr/dA along the ball's equilibrium.
            w_g, m_a, ball_stiffness, r_star = _condense_balls(lin, still is not None)
            if free_balls is not None:
                w_g[:, free_balls] = 0.0
                m_a[:, :, free_balls] = 0.0
                ball_stiffness[:, :, free_balls] = 0.0
                r_star[:, free_balls] = 0.0
            total, rhs = _to_ring_pair(maps, lin.reaction, r_star)
            ring_residual = load_vector - total
            k = _condense(maps, ball_stiffness)
            if fixed_ring:
                du = np.zeros_like(u)
            else:
                scale = _largest(k.reshape(-1, 25)[:, ::6], -1)  # largest diagonal term
                du = _solve_ring(k + scale[:, None, None] * ridge, load_vector - rhs)
                if pinned is not None:
                    du[pinned] = 0.0
            d_grooves = _to_grooves(maps, du)
            # Steps of the four ball unknowns (X_r, X_z, delta_i, delta_o):
            # the deflections follow the geometry, d delta = n . dw.
            steps = np.empty((4,) + x.shape[1:])
            dx = steps[:2]
            np.add(w_g, _matvec(m_a, d_grooves), out=dx)
            np.negative(dx, out=dx)
            n = lin.normal
            inner = n[:, 0] * (d_grooves - dx)
            outer = n[:, 1] * dx
            np.add(inner[0], inner[1], out=steps[2])
            np.add(outer[0], outer[1], out=steps[3])

            # Convergence, per batch element: every criterion scaled to 1 at its tolerance.
            # (ufunc reductions called directly: the ndarray methods add a
            # Python layer that costs as much as the reduction of 32 numbers.)
            force_scale = np.maximum(
                FORCE_TOLERANCE, RELATIVE_FORCE_TOLERANCE * _largest(lin.reaction, (0, 2))
            )
            ball_step = _largest(steps, (0, 2))
            ring_norm = np.sqrt(
                np.add.reduce(ring_residual * ring_residual, -1)
            )  # what is reported
            step_size = ball_step * (1 / LENGTH_TOLERANCE)
            residual_size = _largest(lin.residual, (0, 2)) / force_scale
            if not fixed_ring:
                ring_step = _largest(du * _RING_TOLERANCE_SCALE, -1)
                ring_size = ring_norm / force_scale
                if pinned is not None:
                    ring_size = np.where(pinned, 0.0, ring_size)
                step_size = np.maximum(step_size, ring_step)
                residual_size = np.maximum(residual_size, ring_size)
            done = (step_size <= 1) & (residual_size <= 1)
            finished = done | ~np.isfinite(step_size + residual_size)
            state = (x, u, lin.deflection, ring_norm, total, lin.load, lin.normal)
            # The step is within the length tolerances but the residual is not
            # yet within the force tolerance: take the (undamped) step and check
            # the residual there, which is much cheaper than a full evaluation.
            # If it passes, that state is the solution: its residual is
            # measured, and the Newton matrix of this evaluation, taken within
            # the length tolerance of it, is its stiffness, as for a state
            # accepted directly.
            check = ~finished & (step_size <= 1) & VERIFY_LAST_STEP
            if np.count_nonzero(check):
                verified, state = self._verify_step(
                    check,
                    state,
                    dx,
                    du,
                    offsets,
                    maps,
                    load_vector,
                    omega_sq,
                    force_scale,
                    fixed_ring if pinned is None else pinned,
                    still,
                )
                checks[active[check]] += 1
                done |= verified
                finished |= verified
            count = np.count_nonzero(finished)
            if count:
                # Where every step of the whole batch ends here (a single
                # solve), plain slices replace the index arrays.
                everything = count == batch
                idx = slice(None) if everything else active[finished]
                rows = slice(None) if everything else finished
                x_end, u_end, deflection_end, norm_end, total_end, load_end, normal_end = state
                converged[active[done]] = True
                if count == np.count_nonzero(done):
                    codes[idx] = _CONVERGED
                else:
                    codes[idx] = np.where(
                        done[rows],
                        _CONVERGED,
                        np.where(np.isfinite(du[rows]).all(-1), _NON_FINITE, _SINGULAR),
                    )
                contact_angle[:, idx] = np.arctan2(normal_end[1], normal_end[0])[:, rows]
                contact_load[:, idx] = np.maximum(
                    load_end[:, rows], 0.0
                )  # an open contact carries 0
                evaluations[idx] = iteration + checks[idx]
                stiffness[idx] = _closed_stiffness(k, maps, ball_stiffness, lin.deflection, rows)
                if sensitivity is not None:
                    sensitivity[idx] = -m_a[:, :, rows].transpose(2, 3, 0, 1)
                residual_norm[idx] = norm_end[rows]
                reaction[idx] = total_end[rows]
                ring[idx] = u_end[rows]
                balls[idx, :, :2] = x_end[:, rows].transpose(1, 2, 0)
                balls[idx, :, 2:] = deflection_end[:, rows].transpose(1, 2, 0)
                if everything:
                    active = active[:0]
                    break
                keep = ~finished
                active = active[keep]
                if active.size == 0:
                    break
                maps, offsets, x, u = maps[keep], offsets[:, keep], x[:, keep], u[keep]
                du, dx, ball_step = du[keep], dx[:, keep], ball_step[keep]
                if per_step_load:
                    load_vector = load_vector[keep]
                if pinned is not None:
                    pinned = pinned[keep]
                if not isinstance(omega_sq, float):
                    omega_sq = omega_sq[keep]
                    still = still[keep] if isinstance(still, np.ndarray) else None
            # Step factor min(1, cap/|step|) over the ring and ball caps (docs/model.md §9.4).
            limit = np.maximum(ball_step * (1 / caps.ball), _largest(du * cap_scale, -1))
            factor = 1 / np.maximum(limit, 1.0)
            u = u + factor[:, None] * du
            x = x + factor[:, None] * dx
        if active.size:  # out of iterations: report the last state, not converged
            evaluations[active] = MAX_ITERATIONS + checks[active]
            if sensitivity is not None:
                sensitivity[active] = np.nan
            grooves = offsets + _to_grooves(maps, u)
            _, reactions, deflection = self._balls.terms(x, grooves, omega_sq)
            total = _to_ring(maps, reactions)
            residual_norm[active] = np.linalg.norm(load_vector - total, axis=-1)
            reaction[active] = total
            ring[active] = u
            balls[active, :, :2] = x.transpose(1, 2, 0)
            balls[active, :, 2:] = deflection.transpose(1, 2, 0)
            contact_angle[:, active], contact_load[:, active] = self._balls.contact_state(
                x, deflection, grooves
            )
        return (
            converged,
            evaluations,
            stiffness,
            residual_norm,
            reaction,
            (contact_angle, contact_load),
            codes,
        )

    def _newton_compiled(
        self,
        load_vector,
        omega,
        geometry,
        ring,
        balls,
        *,
        caps,
        fixed_ring,
        drop_fraction,
        sensitivity,
        placed=False,
    ):
        """:meth:`_newton` by the compiled kernel: the same iteration, inputs and results.

        ``acbb_newton`` in _newton_kernel.c iterates every element of the
        batch to its end, each on its own: the batch elements are independent,
        and the active set of :meth:`_newton` only skips the finished ones.
        Here: the set-up (pinned elements, speeds, the placed start) and an
        element out of iterations, as in :meth:`_newton`.
        """
        batch, count = balls.shape[:2]
        load_vector = np.ascontiguousarray(load_vector, dtype=float)
        fixed_ring, pinned = _pin_idle(load_vector, ring, fixed_ring)
        if pinned is not None:
            pinned = pinned.view(np.uint8)  # as the kernel takes it
        # omega^2 as the kernel takes it, one (1,) or one per element (B,), and as the
        # ball terms take it (a float or (B, 1)); `still` (B,) uint8: the elements at zero
        # speed, None for none (see _centre_free_balls).
        if np.ndim(omega) == 0:
            omega_sq = float(omega) ** 2
            speeds = np.array([omega_sq])
            still = None if omega_sq else np.ones(batch, np.uint8)
        else:
            speeds = np.square(np.asarray(omega, dtype=float)).reshape(batch)
            omega_sq = speeds.reshape(batch, 1)
            still = (speeds == 0).view(np.uint8)
            if not np.count_nonzero(still):
                still = None
        maps = np.ascontiguousarray(geometry.maps)
        offsets = np.ascontiguousarray(geometry.offsets(drop_fraction))
        # The kernel steps the ring in place: the caller's array itself where it can take it
        # (the usual case: a start made for this solve), else a copy written back at the end.
        own_ring = _takes(ring, (batch, 5))
        u = ring if own_ring else np.array(ring, dtype=float, order='C')
        # The kernel's ball unknowns x and deflections (2, B, N) as the halves of one block
        # (4, B, N): the balls (B, N, 4) are written back from it by one copy, not two.
        state = np.empty((4, batch, count))
        x, deflection = state[:2], state[2:]
        if placed:
            np.copyto(x, balls[..., :2].transpose(2, 0, 1))
        else:
            x[...] = self._balls.place(
                balls[..., :2].transpose(2, 0, 1),
                balls[..., 2:].transpose(2, 0, 1),
                offsets + _to_grooves(maps, u),
            )
        # x (2, B, N): the start, then each element's final state. The kernel writes codes
        # and evaluations of every element and the rest of every element that finished;
        # those out of iterations are filled below (NaN stiffness, their last state), so no
        # output needs filling first. The sensitivity goes straight to the caller's array.
        direct = sensitivity is None or _takes(sensitivity, (batch, count, 2, 2))
        results = {
            'codes': np.empty(batch, np.int8),
            'evaluations': np.empty(batch, np.int64),
            'stiffness': np.empty((batch, 5, 5)),
            'residual_norm': np.empty(batch),
            'reaction': np.empty((batch, 5)),
            'contact_angle': np.empty((2, batch, count)),
            'contact_load': np.empty((2, batch, count)),
            'deflection': deflection,
            'sensitivity': sensitivity if direct else np.empty((batch, count, 2, 2)),
        }
        self._kernel.newton(
            x,
            u,
            offsets,
            maps,
            load_vector,
            speeds,
            still,
            still is not None,
            fixed_ring,
            pinned,
            caps,
            MAX_ITERATIONS,
            results,
        )
        codes = results['codes']
        contact_angle, contact_load = results['contact_angle'], results['contact_load']
        residual_norm, reaction = results['residual_norm'], results['reaction']
        if not direct:
            sensitivity[...] = results['sensitivity']
        active = np.flatnonzero(codes == _MAX_ITERATIONS)
        if active.size:  # out of iterations: report the last state, not converged
            results['stiffness'][active] = np.nan
            if sensitivity is not None:
                sensitivity[active] = np.nan
            rows_x, rows_u = x[:, active], u[active]
            rows_maps = maps[active]
            grooves = offsets[:, active] + _to_grooves(rows_maps, rows_u)
            speed_rows = omega_sq if isinstance(omega_sq, float) else omega_sq[active]
            _, reactions, rows_deflection = self._balls.terms(rows_x, grooves, speed_rows)
            total = _to_ring(rows_maps, reactions)
            rows_load = load_vector if load_vector.ndim == 1 else load_vector[active]
            residual_norm[active] = np.linalg.norm(rows_load - total, axis=-1)
            reaction[active] = total
            deflection[:, active] = rows_deflection
            contact_angle[:, active], contact_load[:, active] = self._balls.contact_state(
                rows_x, rows_deflection, grooves
            )
        if not own_ring:
            ring[...] = u
        balls[...] = state.transpose(1, 2, 0)
        return (
            codes == _CONVERGED,
            results['evaluations'].astype(int, copy=False),
            results['stiffness'],
            residual_norm,
            reaction,
            (contact_angle, contact_load),
            codes,
        )

    # --- public entry points ------------------------------------------------------------
    def sweep(self, load, speed, cage_angles, initial=None, reference=None):
        """Equilibrium at every cage angle (T,) [rad] for one load and speed [rad/s].

        All steps are solved as one batch. Each starts from the healthy state
        interpolated to its cage angle (see :meth:`_healthy_guess`), or from
        ``reference`` (see :meth:`solve_batch`) when it is given and usable; a
        sweep of at least SELF_REFERENCE_MIN_STEPS steps over more than one
        ball pitch solves its first pitch that way (every step, or every k-th
        of a finer sweep, HEAD_PHASE_STEP) and starts every step from it.
        Steps that fail are retried one by one from a converged neighbour.
        ``iterations`` counts the evaluations from the start each step was
        given (and those of a retry).
        """
        cage_angles = np.atleast_1d(np.asarray(cage_angles, dtype=float))
        geometry = self._sweep_geometry(cage_angles)
        start = None
        if reference is not None:
            start = self._phase_start(
                reference, cage_angles, load.vector, geometry, _anchor(initial)
            )
        if start is None and len(cage_angles) >= SELF_REFERENCE_MIN_STEPS:
            pitch = 2 * np.pi / len(self._pitch_offsets)
            head = np.flatnonzero(cage_angles - np.minimum.reduce(cage_angles) < pitch)
            # (Fewer steps in the first pitch than 1 / PHASE_TABLE_MAX_GAP cannot make a table.)
            if len(head) < len(cage_angles) and len(head) * PHASE_TABLE_MAX_GAP >= 1:
                spacing = np.median(np.diff(np.sort(cage_angles[head])))
                stride = max(1, int(HEAD_PHASE_STEP * pitch / spacing)) if spacing > 0 else 1
                first = self.sweep(load, speed, cage_angles[head[::stride]], initial)
                start = self._phase_start(first, cage_angles, load.vector, geometry)
        if start is None:
            ring, balls = self._healthy_guess(load, speed, cage_angles, initial)
        else:
            ring, balls = start
        sensitivity = np.empty(balls.shape[:2] + (2, 2))
        status = self._newton(
            load.vector,
            speed,
            geometry,
            ring,
            balls,
            caps=WARM_CAPS,
            sensitivity=sensitivity,
            placed=start is not None,
        )
        result = self._package(
            load, speed, cage_angles, geometry, ring, balls, status, sensitivity=sensitivity
        )
        failed = np.flatnonzero(~result.converged)
        if failed.size == 0 or failed.size == len(cage_angles):
            return result
        converged = status[0]
        for index in failed:
            good = np.flatnonzero(converged)
            neighbour = good[np.argmin(np.abs(good - index))]
            retry = self.solve(load, speed, cage_angles[index], initial=result.step(neighbour))
            _adopt_retry(index, retry, ring, balls, status, sensitivity)
        return self._package(
            load, speed, cage_angles, geometry, ring, balls, status, sensitivity=sensitivity
        )

    def solve_batch(self, loads, speeds, cage_angles, initial=None, reference=None):
        """Equilibrium of T operating states, each with its own load, speed and cage angle.

        The steps are independent. All steps are solved as one batch, the
        way :meth:`sweep` solves its cage angles, and each step equals
        :meth:`solve` at its inputs to the solver's tolerance.

        Parameters
        ----------
        loads : sequence of T Load, or array_like (T, 5)
            Each step's load (fx, fy, fz [N], mx, my [N m]).
        speeds : float or array_like (T,)
            Each step's inner-ring speed [rad/s] (a float: the same for all).
        cage_angles : array_like (T,)
            Each step's cage angle [rad].
        initial : Solution or sequence of T Solution, optional
            Warm start for every step: its ring displacement and its ball
            states interpolated to the step's ball azimuths (as
            :meth:`solve` does); a sequence gives each step its own (steps
            of independent monitors of one bearing, solved together). Without
            one, the steps start from the healthy bearing's state at the
            steps' median load and speed (as :meth:`sweep` does).
        reference : Sweep, optional
            Converged states of this model at one load and speed whose cage
            angles cover a ball pitch densely (an earlier signature sweep,
            :data:`PHASE_TABLE_MAX_GAP`): every step then starts from them
            instead, interpolated over the cage phase (the state is periodic
            with one pitch) and corrected linearly for the step's load (its
            stiffness and ``ball_sensitivity``). Only a start: the solution is
            the same to the solver's tolerance. Ignored when not usable. The
            model keeps its last references' tables (PHASE_TABLES_KEPT) and
            starts from the one at this reference's speed nearest the steps'
            mean load.

        Returns
        -------
        Sweep
            ``loads`` and ``speeds`` hold each step's; ``load`` and ``speed``
            are the common ones, None and NaN where the steps differ. A step
            that fails from the batch's start is retried on its own (by
            :meth:`solve`, from the nearest converged step, or from
            ``initial`` and then cold if none converged); one that still
            fails is reported in ``converged``, not raised.

        Raises
        ------
        ValueError
            The inputs do not have one value per step, or a load is not finite.
        """
        cage_angles = np.atleast_1d(np.asarray(cage_angles, dtype=float))
        if cage_angles.ndim != 1 or not len(cage_angles):
            raise ValueError(
                f'cage_angles must be a non-empty 1-D array, got shape {cage_angles.shape}'
            )
        count = len(cage_angles)
        step_loads, vectors = _step_loads(loads, count)
        speeds = np.asarray(speeds, dtype=float)
        if speeds.ndim == 0:
            speeds = np.full(count, float(speeds))
        if speeds.shape != (count,):
            raise ValueError(
                f'speeds must have one value per cage angle ({count}), got shape {speeds.shape}'
            )
        if not np.isfinite(speeds).all():
            raise ValueError('speeds must be finite')
        same_load = bool((vectors == vectors[0]).all())
        same_speed = bool((speeds == speeds[0]).all())
        common = (
            step_loads[0] if same_load else None,
            speeds[0].item() if same_speed else math.nan,
        )
        azimuth = self.ball_azimuths(cage_angles)
        geometry = self._geometry(azimuth)
        start = None
        if reference is not None:
            start = self._phase_start(reference, cage_angles, vectors, geometry, _anchor(initial))
        starts = None  # one warm start per step
        if isinstance(initial, Solution):
            if start is None:
                ring = np.tile(np.asarray(initial.displacement, dtype=float), (count, 1))
                balls = self._warm_balls(initial, azimuth)
        elif initial is not None:
            starts = list(initial)
            if len(starts) != count or not all(isinstance(s, Solution) for s in starts):
                raise ValueError(
                    f'initial must be one Solution or one per cage angle ({count}), '
                    f'got {len(starts)} items'
                )
            if start is None:
                ring = np.array([s.displacement for s in starts], dtype=float)
                balls = np.concatenate(
                    [self._warm_balls(s, azimuth[i : i + 1]) for i, s in enumerate(starts)]
                )
        elif start is None:
            reference_load = common[0] if same_load else Load(*np.median(vectors, axis=0).tolist())
            reference_speed = common[1] if same_speed else float(np.median(speeds))
            ring, balls = self._healthy_guess(reference_load, reference_speed, cage_angles, None)
        if start is not None:
            ring, balls = start
        sensitivity = np.empty(balls.shape[:2] + (2, 2))
        status = self._newton(
            vectors,
            speeds,
            geometry,
            ring,
            balls,
            caps=WARM_CAPS,
            sensitivity=sensitivity,
            placed=start is not None,
        )
        # The arrays are updated in place by the retries: packaged once before them (their
        # starts) and once after.
        package = functools.partial(
            self._package,
            *common,
            cage_angles,
            geometry,
            ring,
            balls,
            status,
            steps=(step_loads, speeds),
            sensitivity=sensitivity,
            idle=~np.logical_or.reduce(vectors, -1),  # (what _is_zero says of each step's Load)
        )
        converged = status[0]
        failed = np.flatnonzero(~converged)
        if failed.size:
            result = package()
            for index in failed:
                good = np.flatnonzero(converged)  # including the steps retried with success so far
                if good.size:
                    start = result.step(good[np.argmin(np.abs(good - index))])
                else:
                    start = initial if starts is None else starts[index]
                retry = self.solve(
                    step_loads[index],
                    speeds[index].item(),
                    cage_angles[index].item(),
                    initial=start,
                )
                _adopt_retry(index, retry, ring, balls, status, sensitivity)
        return package()

    def _phase_table(self, reference, loads=None):
        """Return the :class:`_PhaseTable` to start from for ``reference``, None if not usable.

        The reference's own table (built once, cached), unless ``loads`` (T,
        5) or (5,) [N, N m], the steps' loads, are given and one of the last
        PHASE_TABLES_KEPT tables, at the reference's speed, is nearer their
        mean load (see PHASE_TABLES_KEPT): the start's error grows as the
        square of the load change.
        """
        tables = self._tables  # ((reference or None, speed, table), ...), the newest first
        if tables and tables[0][0] is reference:
            table = tables[0][2]
        else:
            table = self._build_phase_table(reference)
            # Only the newest holds its reference (to be found again): the older ones are
            # tables only, not the sweeps they came from.
            older = tuple((None, speed, known) for _, speed, known in tables)
            entry = (reference, getattr(reference, 'speed', math.nan), table)
            tables = self._tables = (entry,) + older[: PHASE_TABLES_KEPT - 1]
        if table is None or loads is None or len(tables) < 2:
            return table
        # The load change in N, the moments over the groove locus radius.
        scale = self._load_scale
        mean = np.add.reduce(np.reshape(loads, (-1, 5)), 0) * (scale / (loads.size // 5))
        nearest, change = table, mean - scale * table.load
        distance = change @ change
        speed = tables[0][1]
        for _, other_speed, other in tables[1:]:
            if other is None or other_speed != speed:
                continue
            change = mean - scale * other.load
            if change @ change < distance:
                nearest, distance = other, change @ change
        return nearest

    def _build_phase_table(self, reference):
        """Sort a reference's converged states by cage phase over one pitch (see _PhaseTable)."""
        n = self.bearing.ball_count
        if (
            not isinstance(reference, Sweep)
            or reference.load is None
            or not math.isfinite(reference.speed)
            or reference.ball_sensitivity is None
            or reference.options != self.options
            or reference.azimuth.shape[1] != n
        ):
            return None
        statuses = reference.status
        if statuses.count(SolveStatus.CONVERGED) == len(statuses):  # the usual case, at C speed
            converged = None
        else:
            converged = np.flatnonzero([s is SolveStatus.CONVERGED for s in statuses])
            if converged.size < 2:
                return None
        order = self._table_order(reference.cage_angle, converged)
        if order is None:
            return None
        phase, rows, pick = order
        # Gathered with the circle closed (see _table_order): M + 2 rows.
        balls = np.take(reference.ball_state.reshape(-1, 4), pick, axis=0).reshape(-1, n, 4)
        sensitivity = np.take(reference.ball_sensitivity.reshape(-1, 2, 2), pick, axis=0)
        sensitivity = sensitivity.reshape(-1, n, 2, 2)
        if not np.isfinite(sensitivity).all():  # a step solved again on its own: none known
            sensitivity = np.where(np.isfinite(sensitivity), sensitivity, 0.0)
        # The linear response to a load change dF of each row: du = K^-1 dF and, by slot,
        # dX = (dX/dA) T^T du, T at the row's own ball azimuths (phase + slot pitches).
        stiffness = np.take(reference.stiffness, rows, axis=0)  # (each inverted on its own)
        if self._kernel is not None:  # the same LU, compiled: ~0.4 us a matrix, numpy 0.75
            compliance = self._kernel.invert(stiffness)
        else:
            try:
                compliance = np.linalg.inv(stiffness)
            except np.linalg.LinAlgError:  # some singular (free DOFs): those rows give none
                compliance = np.zeros_like(stiffness)
                for index, matrix in enumerate(stiffness):
                    _, _, inverse, info = _lapack_solve(matrix, np.eye(5))
                    if info == 0:
                        compliance[index] = inverse
        compliance[~np.isfinite(compliance).all(axis=(1, 2))] = 0.0
        maps = self._table_maps(phase)  # (M + 2, 5, 2, N) by slot
        response = None
        if self._kernel is None:  # (the kernel forms the product per step: cheaper)
            # dA/dF = T^T K^-1 by slot, as one (2N x 5) product per row.
            count = len(phase)
            grooves = (maps.reshape(count, 5, 2 * n).transpose(0, 2, 1) @ compliance).reshape(
                count, 2, n, 5
            )
            # dX/dF = (dX/dA) (dA/dF) by slot, the load component first: (M, 5, N, 2), as
            # the two terms of the 2x2 product (einsum takes ten times as long).
            response = np.ascontiguousarray(
                grooves[:, 0].transpose(0, 2, 1)[..., None] * sensitivity[:, None, :, :, 0]
                + grooves[:, 1].transpose(0, 2, 1)[..., None] * sensitivity[:, None, :, :, 1]
            )
        return _PhaseTable(
            phase=phase,
            ring=np.take(reference.displacement, rows, axis=0),
            balls=balls,
            compliance=compliance,
            maps=maps,
            sensitivity=sensitivity,
            ball_response=response,
            load=reference.load.vector,
        )

    def _table_order(self, cage_angles, converged):
        """Return a phase table's order of the reference rows, or None if they leave a gap.

        ``cage_angles`` (T,) are the reference's and ``converged`` the indices
        of its converged rows (None: all). Returns (phase, rows,
        pick) of M + 2 rows: the rows' distinct cage phases in [0, pitch)
        sorted, with the last one pitch before and the first one pitch after
        added (the circle closed); the reference's rows in that order (the
        last, all, the first); and the flat indices (row, ball) (M + 2) N of
        the rows' balls by slot, those of the added rows shifted by a ball
        (one pitch on, ball j sits where ball j + 1 did). Cached for the last:
        every signature sweeps the same cage angles, so the replay's references
        share it.
        """
        key = (cage_angles.tobytes(), None if converged is None else converged.tobytes())
        cached = self._last_table_order
        if cached is not None and cached[0] == key:
            return cached[1]
        n = self.bearing.ball_count
        rows = np.arange(len(cage_angles)) if converged is None else converged
        order = None
        if rows.size >= 2:
            pitch = 2 * np.pi / n
            cage = cage_angles[rows]
            turns = np.floor(cage / pitch)
            phase, first = np.unique(cage - turns * pitch, return_index=True)
            rows, turns = rows[first], turns[first].astype(int)
            if np.max(np.diff(phase, append=phase[0] + pitch)) <= PHASE_TABLE_MAX_GAP * pitch:
                # Ball j of a step at cage angle c = phase + m pitch sits where ball j + m
                # would at the phase alone: store the balls by that slot, (j + m) mod N.
                pick = rows[:, None] * n + (np.arange(n) - turns[:, None]) % n
                # Close the circle: one pitch on, ball j sits where ball j + 1 did (the row
                # before holds the last row's slot j - 1, the row after the first's j + 1).
                phase = np.concatenate([phase[-1:] - pitch, phase, phase[:1] + pitch])
                rows = np.concatenate([rows[-1:], rows, rows[:1]])
                ends = (np.roll(pick[-1], 1), np.roll(pick[0], -1))
                order = (phase, rows, np.concatenate([ends[0], pick.reshape(-1), ends[1]]))
        self._last_table_order = (key, order)
        return order

    def _table_maps(self, phase):
        """T (M, 5, 2, N) at the ball azimuths of cage phases (M,): of a phase table, by slot.

        Cached for the last phases: the signatures, the usual references, sweep
        the same cage angles every time.
        """
        key = phase.tobytes()
        cached = self._maps_of_phases
        if cached is None or cached[0] != key:
            cached = self._maps_of_phases = (
                key,
                self._ring_maps(phase[:, None] + self._pitch_offsets),
            )
        return cached[1]

    def _phase_start(self, reference, cage_angles, loads, geometry, anchor=None):
        """Return a starting ring (T, 5) and balls (T, N, 4) from a reference Sweep, or None.

        The reference's states interpolated linearly over the cage phase (one
        pitch periodic), then moved by one linear step for the difference
        between the steps' loads (T, 5) or (5,) [N, N m] and the reference's:
        du = K^-1 dF with the stiffness of the nearest reference step, dX =
        (dX/dA) T^T du with its ball sensitivities (and its T, within half a
        table step of the step's). ``anchor``, a converged Solution near the
        steps' loads (the previous cycle's), then moves every start by what
        this prediction misses at the anchor, ring and balls by slot: the
        second-order part of the load change, which varies little over the
        phase. The deflections follow from the geometry.
        """
        table = self._phase_table(reference, loads)
        if table is None:
            return None
        if self._kernel is not None:  # the same arithmetic, compiled (docs/model.md §9.8)
            return self._kernel.phase_start(
                table,
                cage_angles,
                loads,
                anchor,
                geometry,
                ANCHOR_SCALE_LIMIT,
                (self._inner_free, self._outer_free),
            )
        n = self.bearing.ball_count
        pitch = 2 * np.pi / n
        count = len(cage_angles)
        if anchor is not None:
            # The anchor's own prediction is one more row of the same computation.
            cage_angles = np.append(cage_angles, float(anchor.cage_angle))
            loads = np.vstack([np.broadcast_to(loads, (count, 5)), anchor.load.vector])
        turns = np.floor(cage_angles / pitch)
        phase = cage_angles - turns * pitch
        lower = np.searchsorted(table.phase, phase, side='right') - 1
        np.minimum(np.maximum(lower, 0, out=lower), len(table.phase) - 2, out=lower)
        upper = lower + 1
        weight = (phase - table.phase[lower]) / (table.phase[upper] - table.phase[lower])
        ring = table.ring[lower] + weight[:, None] * (table.ring[upper] - table.ring[lower])
        by_slot = table.balls[lower] + weight[:, None, None] * (
            table.balls[upper] - table.balls[lower]
        )
        change = loads - table.load
        if np.count_nonzero(change):
            nearest = np.where(weight < 0.5, lower, upper)
            change = np.broadcast_to(change, ring.shape)  # (T, 5)
            # (Products summed by one reduction over the load's axis, not a stacked matmul
            # of 5-vectors: for these sizes several times cheaper.)
            ring += np.add.reduce(table.compliance[nearest] * change[:, None], -1)
            by_slot[..., :2] += np.add.reduce(
                table.ball_response[nearest] * change[:, :, None, None], 1
            )
        if anchor is not None:
            base_ring, base_slots, anchor_turns = ring[-1], by_slot[-1], int(turns[-1])
            ring, by_slot, turns, loads = ring[:-1], by_slot[:-1], turns[:-1], loads[:-1]
            # What the linear prediction misses grows as the square of the load change:
            # scaled by s^2, s the step's load change along the anchor's (at most
            # ANCHOR_SCALE_LIMIT, where the anchor says little about the step).
            along = anchor.load.vector - table.load
            size = float(along @ along)
            scale = np.ones(count)
            if size > 0:
                reach = np.clip(
                    (loads - table.load) @ along / size, -ANCHOR_SCALE_LIMIT, ANCHOR_SCALE_LIMIT
                )
                scale = reach * reach
            ring += scale[:, None] * (anchor.displacement - base_ring)
            slot_of_ball = (np.arange(n) + anchor_turns) % n  # the anchor's ball j: slot j + m
            by_slot[:, slot_of_ball, :2] += scale[:, None, None] * (
                anchor.ball_state[:, :2] - base_slots[slot_of_ball, :2]
            )
        slots = (np.arange(n) + turns.astype(int)[:, None]) % n  # ball j sits at slot j + m
        balls = by_slot[np.arange(len(slots))[:, None], slots]
        grooves = geometry.offsets(1.0) + _to_grooves(geometry.maps, ring)
        x = balls[..., :2].transpose(2, 0, 1)
        balls[..., 2] = np.hypot(grooves[0] - x[0], grooves[1] - x[1]) - self._inner_free
        balls[..., 3] = np.hypot(x[0], x[1]) - self._outer_free
        return ring, balls

    def _healthy_guess(self, load, speed, cage_angles, initial):
        """Ring and ball states of the healthy bearing interpolated to ``cage_angles``.

        The healthy state is periodic in the cage angle with one ball pitch,
        and every ball's state is a function of its azimuth. Solving
        REFERENCE_SAMPLES cage angles over one pitch gives REFERENCE_SAMPLES * N
        samples of ball state against azimuth; linear interpolation of those is
        within a fraction of a micron of the healthy solution, and the balls
        in the defect then move by at most the drop.
        """
        n = self.bearing.ball_count
        pitch = 2 * np.pi / n
        samples = np.arange(REFERENCE_SAMPLES) * pitch / REFERENCE_SAMPLES
        if initial is None:
            reference = self._healthy_solution(load, speed)
        else:
            reference = initial
        sample_azimuth = self.ball_azimuths(samples)
        ring = np.tile(reference.displacement, (REFERENCE_SAMPLES, 1))
        balls = _periodic_interpolation(sample_azimuth, reference.azimuth, reference.ball_state)
        converged = self._newton(
            load.vector,
            speed,
            self._geometry(sample_azimuth),
            ring,
            balls,
            caps=WARM_CAPS,
            drop_fraction=0.0,
        )[0]
        if not converged.all():  # keep the single healthy state rather than a bad one
            ring[:] = reference.displacement
            balls = _periodic_interpolation(
                sample_azimuth, reference.azimuth, reference.ball_state
            )
        ring_guess = _periodic_interpolation(
            np.mod(cage_angles, pitch), samples, ring, period=pitch
        )
        ball_guess = _periodic_interpolation(
            self.ball_azimuths(cage_angles), sample_azimuth.ravel(), balls.reshape(-1, 4)
        )
        return ring_guess, ball_guess

    def _healthy_solution(self, load, speed):
        if self.defect is None:
            return self.solve(load, speed, 0.0)
        twin = self._healthy_twin  # built on the first cold start (its Hertz tables: ~2 ms)
        if twin is None:
            twin = self._healthy_twin = BearingModel(
                self.bearing, None, self.options, jacobian=self.jacobian, kernel=self.kernel
            )
        return twin.solve(load, speed, 0.0)

    def solve(self, load, speed, cage_angle=0.0, initial=None):
        """Equilibrium at one cage angle [rad]; warm-started from ``initial`` if given.

        A cold start that fails is retried by continuation from zero speed.
        """
        cage_angle = float(cage_angle)
        azimuth = self.ball_azimuths(np.array([cage_angle]))
        geometry = self._geometry(azimuth)
        if initial is not None:
            ring = np.array(initial.displacement, dtype=float)[None]
            balls = self._warm_balls(initial, azimuth)
            status = self._newton(load.vector, speed, geometry, ring, balls, caps=WARM_CAPS)
            if status[0][0]:
                return self._solution(load, speed, cage_angle, geometry, ring, balls, status)
        ring, balls, status = self._cold(load, speed, geometry)
        return self._solution(load, speed, cage_angle, geometry, ring, balls, status)

    def _warm_balls(self, initial, azimuth):
        """Ball states of ``initial`` carried to the balls' new azimuths (1, N) -> (1, N, 4).

        Between two calls the cage may have turned by any angle (a 100 Hz
        monitor at 2000 rpm: 55 deg per cycle, 0.1 deg in a fine sweep); every
        ball's state is a smooth function of its azimuth, so interpolating the
        previous states over azimuth is a much closer start than keeping them
        per ball. The previous balls are one pitch apart, and cubic Lagrange
        interpolation through the four around each new azimuth is ~4x closer
        than linear interpolation (~1e-8 m instead of 4e-8 m after a 0.1 deg
        step at the paper's operating point).
        """
        values = np.asarray(initial.ball_state, dtype=float)
        count = len(values)
        position = np.mod((azimuth - initial.azimuth[0]) * (count / (2 * np.pi)), count)
        base = np.floor(position)
        weights = np.power.outer(position - base, _CUBIC_POWERS) @ _CUBIC_WEIGHTS  # (1, N, 4)
        nodes = base.astype(int)[..., None] + _CUBIC_NODES
        return np.add.reduce(weights[..., None] * values.take(nodes, axis=0, mode='wrap'), -2)

    def _cold(self, load, speed, geometry):
        """Cold start: the healthy bearing first, then the defect (docs/model.md §9.2).

        Each stage is tried directly and, if that fails, by continuation: in
        speed from zero for the healthy bearing, in defect depth for the drop.
        """
        ring = self._initial_ring(load)[None].copy()
        stages = [
            [(speed, 0.0)],
            [(f * speed, 0.0) for f in np.linspace(0, 1, SPEED_CONTINUATION_STEPS + 1)],
        ]
        if self.defect is not None:
            stages += [
                [(speed, 1.0)],
                [(speed, f) for f in np.linspace(0, 1, DEPTH_CONTINUATION_STEPS + 1)[1:]],
            ]
        evaluations = np.zeros(1, int)
        healthy = None
        status = None  # of the last attempt; each continuation stage follows its direct attempt
        for index, path in enumerate(stages):
            if index % 2 == 0:  # a direct attempt: from the healthy state if there is one
                if healthy is not None:
                    ring, balls = healthy[0].copy(), healthy[1].copy()
                else:
                    grooves = geometry.offsets(0.0) + _to_grooves(geometry.maps, ring)
                    balls = self._initial_balls(grooves, float(speed) ** 2)
                caps = WARM_CAPS if healthy is not None else COLD_CAPS
            elif status[0][0]:
                continue  # the direct attempt of this stage worked
            else:  # continuation: restart this stage from its beginning
                if healthy is not None:
                    ring, balls = healthy[0].copy(), healthy[1].copy()
                else:
                    ring = self._initial_ring(load)[None].copy()
                    grooves = geometry.offsets(0.0) + _to_grooves(geometry.maps, ring)
                    balls = self._initial_balls(grooves, 0.0)
            for omega, fraction in path:
                status = self._newton(
                    load.vector, omega, geometry, ring, balls, caps=caps, drop_fraction=fraction
                )
                evaluations += status[1]
                if not status[0][0]:
                    break
            if index == 1 or (index == 0 and status[0][0]):
                if not status[0][0]:
                    break  # the healthy bearing does not converge: report that
                healthy = (ring.copy(), balls.copy())
        return ring, balls, (status[0], evaluations) + tuple(status[2:])

    def reaction(self, displacement, speed, cage_angle=0.0, ball_guess=None):
        """Bearing reaction F(u) (5,) at a prescribed ring displacement [m, rad].

        Solves only the ball equations; used for finite-difference checks.
        """
        azimuth = self.ball_azimuths(np.array([float(cage_angle)]))
        geometry = self._geometry(azimuth)
        ring = np.asarray(displacement, dtype=float)[None].copy()
        if ball_guess is None:
            grooves = geometry.offsets(1.0) + _to_grooves(geometry.maps, ring)
            balls = self._initial_balls(grooves, float(speed) ** 2)
        else:
            balls = np.array(ball_guess, dtype=float)[None].copy()
        converged, _, _, _, reaction, _, _ = self._newton(
            np.zeros(5), speed, geometry, ring, balls, fixed_ring=True
        )
        return reaction[0], balls[0], bool(converged[0])

    # --- results ------------------------------------------------------------------------
    def _loaded_angle(self, angles, loads):
        """Load-weighted mean contact angle (B,) [rad] of angles and loads (2, B, N).

        It is the reference state's angle if unloaded (alpha0; 0 for deep groove).
        """
        weight = loads[0] + loads[1]
        total_weight = np.add.reduce(weight, -1)
        weighted = np.add.reduce(weight * (angles[0] + angles[1]), -1)
        loaded = total_weight > 0
        if np.count_nonzero(loaded) == len(loaded):  # the usual batch: every state loaded
            return weighted / (2 * total_weight)
        return np.where(
            loaded, weighted / (2 * np.where(loaded, total_weight, 1)), self._reference_angle
        )

    def _package(
        self,
        load,
        speed,
        cage_angles,
        geometry,
        ring,
        balls,
        status,
        steps=None,
        sensitivity=None,
        idle=None,
    ):
        """Return the :class:`Sweep` of a solved batch.

        ``load`` and ``speed`` are those of every step (a sweep), or, with
        ``steps`` = (loads (T,) of Load, speeds (T,) [rad/s]) given, what the
        steps have in common (None and NaN where they differ). ``idle`` (T,)
        bool, if given: which steps' loads are zero (else found from the loads).
        """
        converged, evaluations, stiffness, residual_norm, _, (angles, forces), codes = status
        loaded = self._loaded_angle(angles, forces)
        if steps is None:
            idle = np.full(len(cage_angles), _is_zero(load))
        elif idle is None:
            idle = np.array([_is_zero(step) for step in steps[0]])
        judged, messages, free, stiffness = self._judge(codes, angles, forces, stiffness, idle)
        if steps is None:
            cage_speed = nominal_cage_speed(self.bearing, speed)
            time = (
                cage_angles / cage_speed if cage_speed != 0 else np.full(len(cage_angles), np.nan)
            )
            loads, speeds = (load,) * len(cage_angles), np.full(len(cage_angles), float(speed))
        else:
            loads, speeds = steps
            cage_speed = nominal_cage_speed(self.bearing, speeds)
            moving = cage_speed != 0
            time = np.full(len(cage_angles), np.nan)
            np.divide(cage_angles, cage_speed, out=time, where=moving)
        # Every field given, none checked on construction: the frozen instance's dict filled
        # directly (as Sweep.steps builds its Solutions), not one object.__setattr__ a field
        # (~7 us a batch against ~0.5). test_solver checks that every field is set.
        sweep = object.__new__(Sweep)
        sweep.__dict__.update(
            {
                'cage_angle': cage_angles,
                'time': time,
                'converged': converged,
                'iterations': evaluations,
                'residual_norm': residual_norm,
                'displacement': ring,
                'stiffness': stiffness,
                'azimuth': geometry.azimuth,
                'contact_angle_inner': angles[0],
                'contact_angle_outer': angles[1],
                'force_inner': forces[0],
                'force_outer': forces[1],
                'defect_drop': geometry.drop,
                'ball_state': balls,
                'loaded_contact_angle': loaded,
                'load': load,
                'speed': float(speed),
                'options': self.options,
                'frequencies': defect_frequency_table(
                    self.bearing, speeds if steps is not None else speed, loaded
                ),
                'loads': loads,
                'speeds': speeds,
                'status': judged,
                'status_message': messages,
                'free_dofs': free,
                'ball_sensitivity': sensitivity,
            }
        )
        return sweep

    def _solution(self, load, speed, cage_angle, geometry, ring, balls, status):
        """Return the :class:`Solution` of a batch of one.

        The same as ``_package(...).step(0)``, built directly.
        """
        converged, evaluations, stiffness, residual_norm, _, (angles, forces), codes = status
        loaded = self._loaded_angle(angles, forces).item()
        judged, messages, free, stiffness = self._judge(
            codes, angles, forces, stiffness, np.array([_is_zero(load)])
        )
        cage_speed = nominal_cage_speed(self.bearing, speed)
        ftf, bpfo, bpfi, bsf = defect_frequency_table(self.bearing, speed, np.array([loaded]))[0]
        return Solution(
            converged=converged.item(),
            iterations=evaluations.item(),
            residual_norm=residual_norm.item(),
            displacement=ring[0],
            stiffness=stiffness[0],
            azimuth=geometry.azimuth[0],
            contact_angle_inner=angles[0, 0],
            contact_angle_outer=angles[1, 0],
            force_inner=forces[0, 0],
            force_outer=forces[1, 0],
            defect_drop=geometry.drop[0],
            ball_state=balls[0],
            loaded_contact_angle=loaded,
            frequencies=DefectFrequencies(ftf, bpfo, bpfi, bsf, loaded),
            cage_angle=cage_angle,
            time=float(cage_angle / cage_speed) if cage_speed != 0 else math.nan,
            load=load,
            speed=float(speed),
            options=self.options,
            status=judged[0],
            status_message=messages[0],
            free_dofs=_dof_names(free[0]),
        )

    def _judge(self, codes, angles, forces, stiffness, idle):
        """Status, message and free DOFs of a solved batch; the stiffness with the free zeroed.

        codes (B,) from :meth:`_newton`, angles and forces (2, B, N) (inner,
        outer), stiffness (B, 5, 5), idle (B,) bool: zero load (ring pinned).
        Returns (status (B,) tuple of SolveStatus, messages (B,) tuple of str,
        free (B, 5) bool, stiffness).
        """
        batch = len(codes)
        # The usual case in few numpy calls: every step converged, loaded, every
        # angle inside the kind's range (tested over all balls, loaded or not),
        # no free DOF, no idle step.
        # (A positive scaled diagonal implies a closed contact; the idle and
        # unloaded cases, K = 0, fail the test and take the full path.)
        scaled = stiffness.reshape(batch, 25)[:, ::6] * self._dof_scale
        if (
            not np.count_nonzero(codes)
            and not np.count_nonzero(idle)
            and self._angles_inside(angles)
            and np.count_nonzero(
                np.minimum.reduce(scaled, -1) > FREE_DOF_RATIO * np.maximum.reduce(scaled, -1)
            )
            == batch
        ):
            return (
                (SolveStatus.CONVERGED,) * batch,
                ('converged',) * batch,
                np.zeros((batch, 5), bool),
                stiffness,
            )
        good = codes == _CONVERGED
        scaled = np.abs(scaled)  # |K_ii| in N/m, the diagonal of each 5x5 by a strided view
        free = scaled <= FREE_DOF_RATIO * np.maximum.reduce(scaled, -1)[:, None]
        unloaded = np.add.reduce(forces[0], -1) <= FORCE_TOLERANCE  # no inner contact loaded
        free |= unloaded[:, None]
        free &= good[:, None]
        # A pinned (idle) ring whose balls still press on it is not in equilibrium.
        wedged = idle & ~unloaded
        flagged = good & (self._bad_states(angles, forces) | wedged)
        outside = self._outside_model(angles, forces) if flagged.any() else [None] * batch
        if free.any():
            stiffness = stiffness.copy()
            rows, dofs = np.nonzero(free)
            stiffness[rows, dofs, :] = 0.0
            stiffness[rows, :, dofs] = 0.0
        status, messages = [], []
        for index, code in enumerate(codes.tolist()):
            reason = outside[index]
            if code == _CONVERGED and wedged[index]:
                reason = (
                    'idle (zero load) but the balls press on the ring pinned at u = 0 '
                    f'({np.add.reduce(forces[0, index]):.3g} N in total, e.g. wedged by their '
                    'centrifugal force): the ring would float, not a pinned equilibrium'
                )
            if code == _CONVERGED and reason:
                status.append(SolveStatus.OUTSIDE_MODEL)
                messages.append(reason)
                continue
            status.append(_STATUS_ORDER[code])
            if code == _CONVERGED:
                names = _dof_names(free[index])
                messages.append(
                    f'converged; free DOFs (no stiffness, pinned): {", ".join(names)}'
                    if names
                    else 'converged'
                )
            else:
                messages.append(_STATUS_MESSAGES[code])
        return tuple(status), tuple(messages), free, stiffness

    def _angles_inside(self, angles):
        """Whether every contact angle (2, B, N) lies in the kind's physical range."""
        low, high = np.minimum.reduce(angles, axis=None), np.maximum.reduce(angles, axis=None)
        if self.bearing.deep_groove:
            bound = self.bearing.shoulder_contact_angle
            return max(-low, high) < (bound if math.isfinite(bound) else np.pi / 2)
        return low > 0 and high < np.pi / 2

    def _bad_states(self, angles, forces):
        """(B,) bool: some ball loaded against the inner ring at a non-physical angle.

        The vectorised test of :meth:`_outside_model` (angles, forces (2, B, N)).
        """
        b = self.bearing
        if b.deep_groove:
            bound = b.shoulder_contact_angle if math.isfinite(b.shoulder_contact_angle) else None
            bad = np.maximum.reduce(np.abs(angles), axis=0) >= (
                np.pi / 2 if bound is None else bound
            )
        else:
            bad = (np.minimum.reduce(angles, axis=0) <= 0) | (
                np.maximum.reduce(angles, axis=0) >= np.pi / 2
            )
        bad &= forces[0] > 0
        return np.logical_or.reduce(bad, axis=-1)

    def _outside_model(self, angles, forces):
        """Why each state of a batch is outside the model, or None (list of B).

        Only balls loaded against the inner ring count: a ball whose inner
        contact has opened is held on the outer race by its centrifugal force
        alone, at an outer angle of about zero (§4), which is fine.
        """
        b = self.bearing
        loaded = forces[0] > 0  # (B, N)
        if b.deep_groove:
            limit = b.shoulder_contact_angle if math.isfinite(b.shoulder_contact_angle) else None
            bound = np.pi / 2 if limit is None else limit
            bad = loaded[None] & (np.abs(angles) >= bound)
        else:
            bad = loaded[None] & ((angles <= 0) | (angles >= np.pi / 2))
        reasons = [None] * angles.shape[1]
        for index in np.flatnonzero(bad.any(axis=(0, 2))).tolist():
            contact = 0 if bad[0, index].any() else 1
            name = ('contact_angle_inner', 'contact_angle_outer')[contact]
            values = angles[contact, index][bad[contact, index]]
            worst = values[np.argmax(np.abs(values - np.pi / 4))]
            if b.deep_groove:
                reasons[index] = (
                    f'{name} {np.degrees(worst):.1f} deg beyond '
                    + (
                        f'the shoulder limit {np.degrees(limit):.1f} deg'
                        if limit is not None
                        else '90 deg'
                    )
                    + ': the ball rides over the groove shoulder'
                )
            else:
                reasons[index] = (
                    f'{name} {np.degrees(worst):.1f} deg outside (0, 90): '
                    'the ball is over the groove shoulder '
                    '(thrust too small for the radial load or moment?)'
                )
        return reasons


_STATUS_MESSAGES = {
    _MAX_ITERATIONS: f'not converged in {MAX_ITERATIONS} Newton iterations (last state reported)',
    _NON_FINITE: 'not converged: the Newton iteration produced a non-finite value',
    _SINGULAR: (
        'not converged: the ring stiffness matrix is singular '
        '(a load along a direction that no loaded ball supports)'
    ),
}


class _PhaseTable(NamedTuple):
    """A reference sweep's converged states by cage phase: one pitch and a step more each side.

    Balls are stored by slot (see BearingModel._build_phase_table); the first
    and last rows repeat the last and first states one pitch away.
    """

    phase: np.ndarray  #: (M + 2,) increasing cage phase in [-pitch, 2 pitch) [rad]
    ring: np.ndarray  #: (M + 2, 5) [m, rad]
    balls: np.ndarray  #: (M + 2, N, 4) ball states by slot [m]
    compliance: np.ndarray  #: (M + 2, 5, 5) du/dF = K^-1 (0 where K is singular)
    maps: np.ndarray  #: (M + 2, 5, 2, N) T at the rows' ball azimuths, by slot
    #: (M + 2, N, 2, 2) dX/dA by slot (0 where unknown)
    sensitivity: np.ndarray
    #: (M + 2, 5, N, 2) dX/dF = (dX/dA) T^T K^-1 by slot, the load component first; None
    #: for a model with the compiled kernel (which forms the product per step)
    ball_response: np.ndarray
    load: np.ndarray  #: (5,) the reference's load [N, N m]


def _anchor(initial):
    """Return ``initial`` if it is one converged Solution (an anchor), else None."""
    if isinstance(initial, Solution) and initial.status is SolveStatus.CONVERGED:
        return initial
    return None


class _Geometry:
    """What a batch of ball azimuths fixes for a whole solve: ring maps, drop, groove offsets."""

    def __init__(self, azimuth, maps, drop, model):
        self.azimuth = azimuth  #: (B, N) [rad]
        self.maps = maps  #: T (B, 5, 2, N)
        self.drop = drop  #: defect drop h (B, N) [m]
        self._model = model
        self._offsets = {}

    def offsets(self, drop_fraction):
        """A_j0 (2, B, N) with ``drop_fraction`` of the defect drop (cached)."""
        if drop_fraction not in self._offsets:
            self._offsets[drop_fraction] = self._model._groove_offsets(self.drop, drop_fraction)
        return self._offsets[drop_fraction]


# Cubic Lagrange weights through nodes -1, 0, 1, 2 at t in [0, 1), as the
# coefficients of 1, t, t^2, t^3 (rows) for each node (columns).
_CUBIC_WEIGHTS = np.array(
    [
        [0, 1, 0, 0],
        [-1 / 3, -1 / 2, 1, -1 / 6],
        [1 / 2, -1, 1 / 2, 0],
        [-1 / 6, 1 / 2, -1 / 2, 1 / 6],
    ]
)
_RIDGE = RING_MATRIX_RIDGE * np.eye(5)
_CUBIC_POWERS = np.arange(4)
_CUBIC_NODES = np.arange(-1, 3)
# Convergence tolerances and their reciprocals per ring DOF (translations, tilts).
_RING_TOLERANCE_SCALE = 1 / np.array([LENGTH_TOLERANCE] * 3 + [TILT_TOLERANCE] * 2)


#: A Load's components as a tuple (fx, fy, fz, mx, my).
_LOAD_COMPONENTS = operator.attrgetter('fx', 'fy', 'fz', 'mx', 'my')


def _step_loads(loads, count):
    """Return the loads of solve_batch as (tuple of T Load, (T, 5) array).

    ``loads`` are T Load objects or (T, 5) [N, N m].
    """
    if isinstance(loads, Load):
        raise ValueError(
            'loads must have one Load per step (a sequence or a (T, 5) array), got a single Load'
        )
    if not isinstance(loads, np.ndarray):
        loads = list(loads)
    if isinstance(loads, list) and all(map(isinstance, loads, itertools.repeat(Load))):
        step_loads = tuple(loads)
        vectors = np.fromiter(
            itertools.chain.from_iterable(map(_LOAD_COMPONENTS, step_loads)),
            float,
            count=5 * len(step_loads),
        ).reshape(-1, 5)
    else:
        vectors = np.array(loads, dtype=float)
        if vectors.ndim != 2 or vectors.shape[1] != 5:
            raise ValueError(
                'loads must be Load objects or an array of shape (T, 5), '
                f'got shape {vectors.shape}'
            )
        step_loads = tuple(Load(*row) for row in vectors.tolist())  # validates: finite numbers
    if len(step_loads) != count:
        raise ValueError(
            f'loads must have one value per cage angle ({count}), got {len(step_loads)}'
        )
    return step_loads, vectors


def _takes(array, shape):
    """Whether the kernel can write ``array`` itself: writable C-contiguous float64 ``shape``."""
    return (
        type(array) is np.ndarray
        and array.shape == shape
        and array.dtype == np.float64
        and array.flags.c_contiguous
        and array.flags.writeable
    )


def _adopt_retry(index, retry, ring, balls, status, sensitivity):
    """Write a step solved again on its own into a batch's state and status, in place.

    ``retry`` is that step's Solution (which has no ball sensitivity: NaN).
    """
    sensitivity[index] = np.nan
    converged, evaluations, stiffness, residual_norm, _, (angles, contact_loads), codes = status
    ring[index], balls[index] = retry.displacement, retry.ball_state
    converged[index] = retry.converged
    codes[index] = _CONVERGED if retry.converged else _STATUS_ORDER.index(retry.status)
    evaluations[index] += retry.iterations
    stiffness[index], residual_norm[index] = retry.stiffness, retry.residual_norm
    angles[:, index] = retry.contact_angle_inner, retry.contact_angle_outer
    contact_loads[:, index] = retry.force_inner, retry.force_outer


def _closed_stiffness(k, maps, ball_stiffness, deflection, rows):
    """Newton matrix ``k[rows]`` without the balls that have an open contact (B', 5, 5).

    Those balls carry only the regularising weak spring; the true tangent of
    their contribution is zero.
    """
    open_balls = np.minimum.reduce(deflection[:, rows], axis=0) <= 0  # (B', N)
    if not open_balls.any():
        return k[rows]
    closed = ~open_balls
    return _condense(maps[rows], ball_stiffness[:, :, rows] * closed)


def _pin_idle(load_vector, ring, fixed_ring):
    """Pin the elements with zero load at u = 0 (``ring`` (B, 5) in place; see BearingModel).

    ``load_vector`` is one load (5,) or one per element (B, 5). Returns
    (fixed_ring, pinned): fixed_ring True where every element is idle (or it
    was given True), else pinned, the (B,) bool mask of the idle elements
    where only some are, or None.
    """
    if fixed_ring:
        return True, None
    if load_vector.ndim == 1:
        if not load_vector.any():
            ring[:] = 0.0
            return True, None
        return False, None
    idle = ~np.logical_or.reduce(load_vector, -1)  # (what .any(-1) calls, without its wrapper)
    count = np.count_nonzero(idle)
    if count == len(idle):
        ring[:] = 0.0
        return True, None
    if count:
        ring[idle] = 0.0
        return False, idle
    return False, None


def _is_zero(load):
    """Whether every component of a Load is exactly zero (an idle machine)."""
    return not (load.fx or load.fy or load.fz or load.mx or load.my)


def _dof_names(free):
    """DOF names (tuple) of a (5,) free-DOF mask (array or sequence of bool)."""
    # One bytes key per mask: a per-flag bool() conversion cost more than the rest of
    # building a step's Solution.
    if type(free) is np.ndarray:
        return _dof_names_of(free.astype(bool, copy=False).tobytes())
    if all(type(flag) is bool for flag in free):
        return _dof_names_of(bytes(free))
    return _dof_names_of(bytes(bool(flag) for flag in free))


#: 2^k for DOF k: a free-DOF mask (5,) as one number (Sweep.steps).
_DOF_CODE_WEIGHTS = 1 << np.arange(5)


@functools.lru_cache(maxsize=32)
def _dof_names_of(free):
    """DOF names (tuple) of a free-DOF mask as 5 bytes of 0/1 (32 possible: cached)."""
    return tuple(name for name, flag in zip(DOF_NAMES, free, strict=True) if flag)


def _to_grooves(maps, ring):
    """T_j^T u: groove-centre distance changes (2, B, N) of ring displacements (B, 5)."""
    batch, _, _, balls = maps.shape
    flat = (ring[:, None, :] @ maps.reshape(batch, 5, 2 * balls)).reshape(batch, 2, balls)
    return flat.transpose(1, 0, 2)


def _to_ring(maps, reactions):
    """sum_j T_j r_j: ring forces and moments (B, 5) of ball reactions (2, B, N)."""
    batch, _, _, balls = maps.shape
    flat = reactions.transpose(1, 0, 2).reshape(batch, 2 * balls, 1)
    return (maps.reshape(batch, 5, 2 * balls) @ flat)[..., 0]


def _condense(maps, ball_stiffness):
    """sum_j T_j S_j T_j^T (B, 5, 5) of the ball stiffnesses S (2, 2, B, N)."""
    batch, _, _, balls = maps.shape
    # (T_j S_j)[a, l] = sum_k T_j[a, k] S_j[k, l], for all balls at once.
    products = maps[:, :, :, None, :] * ball_stiffness.transpose(2, 0, 1, 3)[:, None]
    weighted = products[:, :, 0] + products[:, :, 1]
    return weighted.reshape(batch, 5, 2 * balls) @ maps.reshape(batch, 5, 2 * balls).transpose(
        0, 2, 1
    )


def _to_ring_pair(maps, first, second):
    """_to_ring of two reaction fields (2, B, N) at once."""
    batch, _, _, balls = maps.shape
    stacked = np.empty((batch, 2, balls, 2))
    stacked[..., 0] = first.transpose(1, 0, 2)
    stacked[..., 1] = second.transpose(1, 0, 2)
    both = maps.reshape(batch, 5, 2 * balls) @ stacked.reshape(batch, 2 * balls, 2)
    return both[..., 0], both[..., 1]


def _condense_balls(lin, resting=False):
    """Solve each ball's linearised equations for its groove-centre distances.

    With H = dE/dX: w_g = H^-1 E and M_a = H^-1 dE/dA (closed-form 2x2
    solves), the ball stiffness S = dr/dA - dr/dX M_a and the reaction
    r* = r - dr/dX w_g that the ring sees once the ball has followed.

    ``resting`` (some balls at zero speed): a ball that exactly touches both
    races with zero deflection, on the line of centres, has no stiffness
    across that line and a singular H (it is in neutral equilibrium, E = 0);
    it takes no step (w_g = M_a = 0) instead of 0/0. At speed the centrifugal
    force always loads the outer contact, so the check is skipped there.
    """
    h = lin.residual_x
    a, b, c, d = h[0, 0], h[0, 1], h[1, 0], h[1, 1]
    rhs = np.empty((2, 3) + a.shape)
    rhs[:, 0] = lin.residual
    rhs[:, 1:] = lin.residual_a
    solved = np.empty_like(rhs)
    np.subtract(d * rhs[0], b * rhs[1], out=solved[0])  # adj(H) rhs
    np.subtract(a * rhs[1], c * rhs[0], out=solved[1])
    determinant = a * d - b * c
    if resting:
        determinant = np.where(determinant == 0, np.inf, determinant)
    solved /= determinant
    products = lin.reaction_x[:, :, None] * solved[None]
    reduced = products[:, 0] + products[:, 1]
    return (
        solved[:, 0],
        solved[:, 1:],
        lin.reaction_a - reduced[:, 1:],
        lin.reaction - reduced[:, 0],
    )


def _solve_ring(matrix, rhs):
    """Solve the ring systems matrix (B, 5, 5) du = rhs (B, 5); NaN where a matrix is singular.

    A batch of one goes to LAPACK directly: numpy's solve wraps every call in
    error-state handling that costs more than the 5x5 solve itself.
    """
    if len(matrix) == 1:
        _, _, solution, info = _lapack_solve(matrix[0], rhs[0])
        return solution[None] if info == 0 else np.full_like(rhs, np.nan)
    try:
        return np.linalg.solve(matrix, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:  # some matrix singular: solve one by one, NaN for those
        return np.stack(
            [_solve_ring(m[None], r[None])[0] for m, r in zip(matrix, rhs, strict=True)]
        )


def _largest(values, axis):
    """Max |values| over ``axis``."""
    return np.maximum.reduce(np.abs(values), axis=axis)


def _matvec(matrix, vector):
    """Products of 2x2 fields (2, 2, ...) with 2-vector fields (2, ...)."""
    products = matrix * vector[None]
    return products[:, 0] + products[:, 1]


def _periodic_interpolation(query, sample_points, sample_values, period=2 * np.pi):
    """Linear interpolation of values sampled at angles, periodic in ``period``.

    query (...,), sample_points (S,), sample_values (S, ...) -> (..., ...).
    """
    points = np.mod(np.ravel(sample_points), period)
    order = np.argsort(points)
    points = points[order]
    values = np.asarray(sample_values)[order]
    # Close the circle: the first sample again one period later.
    points = np.append(points, points[0] + period)
    values = np.concatenate([values, values[:1]])
    q = np.mod(query, period)
    q = np.where(q < points[0], q + period, q)
    upper = np.clip(np.searchsorted(points, q, side='right'), 1, len(points) - 1)
    lower = upper - 1
    weight = (q - points[lower]) / (points[upper] - points[lower])
    weight = weight.reshape(weight.shape + (1,) * (values.ndim - 1))
    return (1 - weight) * values[lower] + weight * values[upper]


#: The free-DOF names of each of the 32 masks, by their number (see _DOF_CODE_WEIGHTS).
_DOF_NAMES_BY_CODE = tuple(
    tuple(name for k, name in enumerate(DOF_NAMES) if code >> k & 1) for code in range(32)
)
