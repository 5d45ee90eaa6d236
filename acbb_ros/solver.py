"""Quasi-static 5-DOF equilibrium of an angular-contact ball bearing (spec 3-9).

Unknowns: the inner-ring displacement u = (x, y, z, theta_x, theta_y) and, for
every ball j, x_j = (X_r, X_z, delta_i, delta_o): the ball centre relative to
the outer groove centre and the two Hertz deflections.

Ball equations g_j(x_j, A_j) = 0 (spec 17-19) and the ring balance
F - sum_j T_j r_j(x_j, A_j) = 0 (spec 22) are solved together by one damped
Newton-Raphson iteration. A_j = (A_r, A_z) are the groove-centre distances of
ball j; they depend linearly on u, A_j = A_j0 + T_j^T u, and T_j also maps the
ball's reaction r_j = (Q_i cos a_i, Q_i sin a_i) to ring forces and moments.

Condensing each ball's linearised equations onto A_j gives its 2x2 reaction
stiffness S_j = dr_j/dA_j, and the 5x5 Newton matrix sum_j T_j S_j T_j^T is at
convergence exactly the bearing stiffness of eqs. (23-24): the stiffness comes
out of the last Newton evaluation without extra work.

Derivatives are taken by complex step: every ball term is evaluated once per
unknown with an imaginary perturbation, which gives the Jacobian exact to
rounding (no truncation error), including the dependence of K_Hertz, F_c and
M_g on the contact angles (spec 6, solver note: nothing is frozen).

Everything is vectorised over a batch of operating states (time steps) and
balls, so a single solve is a batch of one and a sweep is one batch.
"""

import math
from dataclasses import dataclass

import numpy as np

from .defect import defect_drop
from .hertz import ContactStiffnessTable, series_constant
from .kinematics import DefectFrequencies, defect_frequencies, nominal_cage_speed, outer_control_speeds
from .options import ModelOptions

DOF_NAMES = ('x', 'y', 'z', 'theta_x', 'theta_y')

# --- numerical constants ------------------------------------------------------
# Complex-step size [m]: any value far below the unknowns (1e-5 m) gives exact
# derivatives because no difference of nearby values is ever formed.
COMPLEX_STEP = 1e-30
# The geometric equations (18) are differences of squared distances [m^2];
# dividing by 2 rho (so they read as distances) and multiplying by a stiffness
# of the order of a ball's contact stiffness puts all four ball equations in
# newtons, so that partial pivoting in the 4x4 solves sees rows of one size.
GEOMETRY_ROW_SCALE = 1e9  # [N/m]
# A contact that has opened carries no load. Below zero deflection the force is
# continued by a very weak linear spring instead of zero, so that a ball that
# has lost both contacts (possible only at zero speed) still has a regular
# Jacobian. 1 N/m makes a 10 um gap carry 1e-5 N: far below any load here.
OPEN_CONTACT_STIFFNESS = 1.0  # [N/m]


@dataclass(frozen=True)
class StepCaps:
    """Largest Newton step per iteration (the paper's step factors h1, h2)."""

    translation: float  #: ring translation [m]
    tilt: float         #: ring tilt [rad]
    ball: float         #: any ball unknown [m]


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
LENGTH_TOLERANCE = 1e-11      # [m]
TILT_TOLERANCE = 1e-10        # [rad]
FORCE_TOLERANCE = 1e-6        # [N]; moments use the same number in N m
RELATIVE_FORCE_TOLERANCE = 1e-10  # of the largest contact force, for heavy loads
MAX_ITERATIONS = 200
# Cold start at speed: continue from zero speed in this many steps (spec 9.2)
# when the direct attempt fails.
SPEED_CONTINUATION_STEPS = 4
DEPTH_CONTINUATION_STEPS = 4
# A tiny ridge on the 5x5 Newton matrix keeps it invertible at a poor start
# (all balls unloaded); relative to its largest diagonal term.
RING_MATRIX_RIDGE = 1e-12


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
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f'load {name} must be a finite number, got {value!r}')

    @property
    def vector(self):
        return np.array([self.fx, self.fy, self.fz, self.mx, self.my], dtype=float)

    def as_dict(self):
        return {name: getattr(self, name) for name in ('fx', 'fy', 'fz', 'mx', 'my')}


@dataclass(frozen=True)
class Sweep:
    """Equilibrium states for a batch of cage angles (leading axis T; N balls).

    A single solve is a Sweep of one step; :meth:`step` returns a
    :class:`Solution` view of one step.
    """

    cage_angle: np.ndarray          #: (T,) [rad]
    time: np.ndarray                #: (T,) [s] at the nominal cage speed; NaN at zero speed
    converged: np.ndarray           #: (T,) bool
    iterations: np.ndarray          #: (T,) Newton evaluations
    residual_norm: np.ndarray       #: (T,) norm of the ring residual [N, N m]
    displacement: np.ndarray        #: (T, 5) x, y, z [m], theta_x, theta_y [rad]
    stiffness: np.ndarray           #: (T, 5, 5) dF/du [N/m, N/rad, N m/m, N m/rad]
    azimuth: np.ndarray             #: (T, N) [rad]
    contact_angle_inner: np.ndarray  #: (T, N) [rad]
    contact_angle_outer: np.ndarray  #: (T, N) [rad]
    force_inner: np.ndarray         #: (T, N) [N]
    force_outer: np.ndarray         #: (T, N) [N]
    defect_drop: np.ndarray         #: (T, N) [m]
    ball_state: np.ndarray          #: (T, N, 4) X_r, X_z, delta_i, delta_o [m], for warm starts
    loaded_contact_angle: np.ndarray  #: (T,) load-weighted mean contact angle [rad]
    load: Load
    speed: float                    #: inner-ring speed [rad/s]
    options: ModelOptions
    frequencies: np.ndarray         #: (T, 4) FTF, BPFO, BPFI, BSF [Hz] at each step's loaded angle

    def __len__(self):
        return len(self.cage_angle)

    @property
    def all_converged(self):
        return bool(np.all(self.converged))

    def step(self, index):
        per_step = {name: getattr(self, name)[index] for name in _PER_STEP}
        per_step = {k: (v.item() if np.ndim(v) == 0 else v) for k, v in per_step.items()}
        ftf, bpfo, bpfi, bsf = self.frequencies[index]
        return Solution(**per_step, load=self.load, speed=self.speed, options=self.options,
                        frequencies=DefectFrequencies(ftf, bpfo, bpfi, bsf, per_step['loaded_contact_angle']))


_PER_STEP = ('cage_angle', 'time', 'converged', 'iterations', 'residual_norm', 'displacement', 'stiffness',
             'azimuth', 'contact_angle_inner', 'contact_angle_outer', 'force_inner', 'force_outer',
             'defect_drop', 'ball_state', 'loaded_contact_angle')


@dataclass(frozen=True)
class Solution:
    """One equilibrium state (per-ball arrays have shape (N,))."""

    converged: bool
    iterations: int
    residual_norm: float
    displacement: np.ndarray
    stiffness: np.ndarray
    azimuth: np.ndarray
    contact_angle_inner: np.ndarray
    contact_angle_outer: np.ndarray
    force_inner: np.ndarray
    force_outer: np.ndarray
    defect_drop: np.ndarray
    ball_state: np.ndarray
    loaded_contact_angle: float
    frequencies: DefectFrequencies
    cage_angle: float
    time: float
    load: Load
    speed: float
    options: ModelOptions


class BearingModel:
    """The bearing, its defect and the modelling options: built once, solved often.

    Parameters
    ----------
    bearing : Bearing
    defect : Defect or None
        Outer-raceway defect; None for a healthy bearing.
    options : ModelOptions
    """

    def __init__(self, bearing, defect=None, options=None):
        self.bearing = bearing
        self.defect = defect
        self.options = options or ModelOptions()
        b = bearing
        self._k_inner = ContactStiffnessTable(b, 'inner', self.options.hertz)
        self._k_outer = ContactStiffnessTable(b, 'outer', self.options.hertz)
        self._inner_free = b.inner_groove_radius - b.ball_radius   # rho_i at zero deflection [m]
        self._outer_free = b.outer_groove_radius - b.ball_radius
        self._inner_row_scale = GEOMETRY_ROW_SCALE / (2 * self._inner_free)
        self._outer_row_scale = GEOMETRY_ROW_SCALE / (2 * self._outer_free)
        self._rp = b.inner_groove_locus_radius
        self._zp = b.inner_groove_locus_offset if self.options.include_zp else 0.0
        a0, alpha0 = b.groove_centre_distance, b.free_contact_angle
        self._a_radial0 = a0 * math.cos(alpha0) - b.inner_clearance - b.outer_clearance
        self._a_axial0 = a0 * math.sin(alpha0)
        self._diameter_ratio = b.ball_diameter / b.pitch_diameter
        self._centrifugal_coefficient = 0.5 * b.ball_mass * b.pitch_diameter      # F_c / omega_m^2 [kg m]
        self._gyro_coefficient = self.options.gyro_sign * b.ball_inertia / b.ball_diameter  # M_g/(D w_R w_m sin b)
        cos0 = math.cos(alpha0)
        self._series_constant0 = series_constant(self._k_inner(cos0), self._k_outer(cos0))

    # --- geometry ---------------------------------------------------------------
    def ball_azimuths(self, cage_angle):
        """phi_j = cage angle + 2 pi (j-1)/N, ball 1 at azimuth 0 at cage angle 0 (spec 16)."""
        n = self.bearing.ball_count
        return np.asarray(cage_angle, dtype=float)[..., None] + 2 * np.pi * np.arange(n) / n

    def defect_drop(self, azimuth):
        if self.defect is None:
            return np.zeros(np.shape(azimuth))
        b = self.bearing
        return defect_drop(azimuth, self.defect, ball_radius=b.ball_radius,
                           outer_raceway_radius=b.outer_raceway_radius,
                           outer_groove_radius=b.outer_groove_radius, law=self.options.drop_law)

    def _ring_maps(self, azimuth):
        """T_j (..., N, 5, 2): columns dA_r/du and dA_z/du (spec 8 chain rule)."""
        c, s = np.cos(azimuth), np.sin(azimuth)
        zero, one = np.zeros_like(c), np.ones_like(c)
        radial = np.stack([c, s, zero, -self._zp * s, self._zp * c], -1)
        axial = np.stack([zero, zero, one, self._rp * s, -self._rp * c], -1)
        return np.stack([radial, axial], -1)

    def _groove_offsets(self, azimuth, drop_fraction=1.0):
        """A_j0 (..., N, 2): groove-centre distances at u = 0, with the defect drop.

        ``drop_fraction`` scales the drop (0 = healthy), for continuation.
        """
        drop = drop_fraction * self.defect_drop(azimuth)
        if self.options.drop_direction == 'radial':
            radial, axial = self._a_radial0 - drop, np.full_like(drop, self._a_axial0)
        else:  # along the nominal contact normal
            alpha0 = self.bearing.free_contact_angle
            radial = self._a_radial0 - drop * math.cos(alpha0)
            axial = self._a_axial0 - drop * math.sin(alpha0)
        return np.stack([radial, axial], -1), drop

    # --- per-ball physics -------------------------------------------------------------
    def _contact_force(self, stiffness, deflection):
        closed = np.real(deflection) > 0
        if closed.all():
            return stiffness * deflection * np.sqrt(deflection)
        root = np.sqrt(np.where(closed, deflection, 0.0))
        return np.where(closed, stiffness * deflection * root, OPEN_CONTACT_STIFFNESS * deflection)

    def _ball_terms(self, variables, omega_sq):
        """Residuals of one ball (eqs. 18-19) and its reaction on the inner ring.

        ``variables`` (..., 6): X_r, X_z, delta_i, delta_o, A_r, A_z [m], real
        or complex. Returns (..., 6): Eq1..Eq4 [N] and F_r, F_z [N].
        """
        xr, xz, di, do, ar, az = np.moveaxis(variables, -1, 0)
        rho_i = self._inner_free + di
        rho_o = self._outer_free + do
        ui, vi = ar - xr, az - xz
        cos_i, sin_i = ui / rho_i, vi / rho_i
        cos_o, sin_o = xr / rho_o, xz / rho_o
        q_i = self._contact_force(self._k_inner(cos_i), di)
        q_o = self._contact_force(self._k_outer(cos_o), do)
        orbit, spin, sin_pitch = outer_control_speeds(cos_i, sin_i, cos_o, sin_o, self._diameter_ratio)
        centrifugal = self._centrifugal_coefficient * omega_sq * orbit ** 2
        gyro = self._gyro_coefficient * omega_sq * spin * orbit * sin_pitch   # M_g / D [N], signed
        # Outer-raceway control: lambda_o = 2, lambda_i = 0 (spec 4).
        return np.stack([
            self._inner_row_scale * (ui ** 2 + vi ** 2 - rho_i ** 2),
            self._outer_row_scale * (xr ** 2 + xz ** 2 - rho_o ** 2),
            q_o * cos_o - q_i * cos_i - centrifugal + 2 * gyro * sin_o,
            q_o * sin_o - q_i * sin_i - 2 * gyro * cos_o,
            q_i * cos_i,
            q_i * sin_i,
        ], -1)

    def _linearise(self, ball_state, grooves, omega_sq):
        """Values (..., 6) and Jacobian (..., 6, 6) of the ball terms by complex step."""
        variables = np.concatenate([ball_state, grooves], -1)
        perturbed = variables[None] + (1j * COMPLEX_STEP) * np.eye(6)[:, None, None, :]
        out = self._ball_terms(perturbed, omega_sq)                 # (direction, B, N, output)
        values = out[0].real
        jacobian = np.moveaxis(out.imag / COMPLEX_STEP, 0, -1)      # (B, N, output, direction)
        return values, jacobian

    def _initial_balls(self, grooves, omega_sq):
        """Collinear zero-speed guess (spec 9.3), pushed outward by the centrifugal force."""
        a_r, a_z = grooves[..., 0], grooves[..., 1]
        distance = np.hypot(a_r, a_z)
        cos_a, sin_a = a_r / distance, a_z / distance
        approach = (distance - self.bearing.groove_centre_distance) / 2
        centrifugal = self._centrifugal_coefficient * omega_sq * ((1 - self._diameter_ratio * cos_a) / 2) ** 2
        outer_extra = (centrifugal / self._k_outer(cos_a)) ** (2 / 3)
        delta_o = approach + outer_extra / 2
        delta_i = approach - outer_extra / 2
        rho_o = self._outer_free + delta_o
        return np.stack([rho_o * cos_a, rho_o * sin_a, delta_i, delta_o], -1)

    def _initial_ring(self, load):
        """A displacement that loads every ball a little: a thrust guess (spec 9.2)."""
        b = self.bearing
        alpha0 = b.free_contact_angle
        radial = math.hypot(load.fx, load.fy)
        per_ball = (max(load.fz, 0.0) / (b.ball_count * math.sin(alpha0))
                    + 2 * radial / (b.ball_count * math.cos(alpha0)) + 1.0)
        approach = (per_ball / self._series_constant0) ** (2 / 3)
        return np.array([0.0, 0.0, approach / math.sin(alpha0), 0.0, 0.0])

    # --- the Newton iteration -----------------------------------------------------------
    def _newton(self, load_vector, omega, azimuth, ring, balls, *, caps=COLD_CAPS, fixed_ring=False,
                drop_fraction=1.0):
        """Damped Newton on a batch. ring (B, 5) and balls (B, N, 4) are updated in place.

        Returns converged (B,), evaluations (B,), stiffness (B, 5, 5),
        residual norm (B,), reaction (B, 5).
        """
        batch = azimuth.shape[0]
        maps = self._ring_maps(azimuth)                          # (B, N, 5, 2)
        offsets, _ = self._groove_offsets(azimuth, drop_fraction)  # (B, N, 2)
        omega_sq = float(omega) ** 2
        converged = np.zeros(batch, bool)
        failed = np.zeros(batch, bool)
        evaluations = np.zeros(batch, int)
        stiffness = np.full((batch, 5, 5), np.nan)
        residual_norm = np.full(batch, np.nan)
        reaction = np.full((batch, 5), np.nan)
        active = np.arange(batch)
        for _ in range(MAX_ITERATIONS):
            t = maps[active]
            u = ring[active]
            x = balls[active]
            grooves = offsets[active] + _to_grooves(t, u)
            values, jac = self._linearise(x, grooves, omega_sq)
            evaluations[active] += 1
            g, r = values[..., :4], values[..., 4:]
            g_x, g_a = jac[..., :4, :4], jac[..., :4, 4:]
            r_x, r_a = jac[..., 4:, :4], jac[..., 4:, 4:]
            total = _to_ring(t, r)
            ring_residual = load_vector - total
            # Condense each ball onto its groove-centre distances.
            solved = np.linalg.solve(g_x, np.concatenate([g[..., None], g_a], -1))
            w_g, w_a = solved[..., 0], solved[..., 1:]
            ball_stiffness = r_a - r_x @ w_a                     # S_j = dr_j/dA_j (B, N, 2, 2)
            r_star = r - np.einsum('bnij,bnj->bni', r_x, w_g)
            k = _condense(t, ball_stiffness)
            if fixed_ring:
                du = np.zeros_like(u)
            else:
                rhs = load_vector - _to_ring(t, r_star)
                ridge = RING_MATRIX_RIDGE * np.abs(np.diagonal(k, axis1=1, axis2=2)).max(-1)
                du = np.linalg.solve(k + ridge[:, None, None] * np.eye(5), rhs[..., None])[..., 0]
            dx = -(w_g + np.einsum('bnij,bnj->bni', w_a, _to_grooves(t, du)))

            force_scale = np.maximum(FORCE_TOLERANCE,
                                     RELATIVE_FORCE_TOLERANCE * np.abs(r).max(axis=(1, 2)))
            ball_ok = (np.abs(g[..., 2:]).max(axis=(1, 2)) <= force_scale) & \
                      (np.abs(dx).max(axis=(1, 2)) <= LENGTH_TOLERANCE)
            ring_ok = fixed_ring | ((np.abs(ring_residual).max(-1) <= force_scale)
                                    & (np.abs(du[:, :3]).max(-1) <= LENGTH_TOLERANCE)
                                    & (np.abs(du[:, 3:]).max(-1) <= TILT_TOLERANCE))
            done = ball_ok & ring_ok
            bad = ~np.isfinite(du).all(-1) | ~np.isfinite(dx).all(axis=(1, 2))
            finished = done | bad
            idx = active[finished]
            converged[active[done]] = True
            failed[active[bad]] = True
            stiffness[idx] = k[finished]
            residual_norm[idx] = np.linalg.norm(ring_residual[finished], axis=-1)
            reaction[idx] = total[finished]

            keep = ~finished
            du, dx = du[keep], dx[keep]
            factor = np.minimum.reduce([
                np.ones(len(du)),
                caps.translation / np.maximum(np.abs(du[:, :3]).max(-1), 1e-300),
                caps.tilt / np.maximum(np.abs(du[:, 3:]).max(-1), 1e-300),
                caps.ball / np.maximum(np.abs(dx).max(axis=(1, 2)), 1e-300),
            ])
            active = active[keep]
            ring[active] = u[keep] + factor[:, None] * du
            balls[active] = x[keep] + factor[:, None, None] * dx
            if active.size == 0:
                break
        if active.size:   # out of iterations: report the last state, not converged
            t = maps[active]
            grooves = offsets[active] + _to_grooves(t, ring[active])
            values = self._ball_terms(np.concatenate([balls[active], grooves], -1), omega_sq)
            total = _to_ring(t, values[..., 4:])
            residual_norm[active] = np.linalg.norm(load_vector - total, axis=-1)
            reaction[active] = total
        return converged, evaluations, stiffness, residual_norm, reaction

    # --- public entry points ------------------------------------------------------------
    def sweep(self, load, speed, cage_angles, initial=None):
        """Equilibrium at every cage angle (T,) [rad] for one load and speed [rad/s].

        All steps are solved as one batch. Each starts from the healthy state
        interpolated to its cage angle (see :meth:`_healthy_guess`); steps that
        fail from there are retried one by one from a converged neighbour.
        """
        cage_angles = np.atleast_1d(np.asarray(cage_angles, dtype=float))
        azimuth = self.ball_azimuths(cage_angles)
        ring, balls = self._healthy_guess(load, speed, cage_angles, initial)
        status = self._newton(load.vector, speed, azimuth, ring, balls, caps=WARM_CAPS)
        result = self._package(load, speed, cage_angles, azimuth, ring, balls, status)
        failed = np.flatnonzero(~result.converged)
        if failed.size == 0 or failed.size == len(cage_angles):
            return result
        converged, evaluations, stiffness, residual_norm, _ = status
        for index in failed:
            good = np.flatnonzero(converged)
            neighbour = good[np.argmin(np.abs(good - index))]
            retry = self.solve(load, speed, cage_angles[index], initial=result.step(neighbour))
            ring[index], balls[index] = retry.displacement, retry.ball_state
            converged[index] = retry.converged
            evaluations[index] += retry.iterations
            stiffness[index], residual_norm[index] = retry.stiffness, retry.residual_norm
        return self._package(load, speed, cage_angles, azimuth, ring, balls, status)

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
        converged = self._newton(load.vector, speed, sample_azimuth, ring, balls, caps=WARM_CAPS,
                                 drop_fraction=0.0)[0]
        if not converged.all():      # keep the single healthy state rather than a bad one
            ring[:] = reference.displacement
            balls = _periodic_interpolation(sample_azimuth, reference.azimuth, reference.ball_state)
        ring_guess = _periodic_interpolation(np.mod(cage_angles, pitch), samples, ring, period=pitch)
        ball_guess = _periodic_interpolation(self.ball_azimuths(cage_angles), sample_azimuth.ravel(),
                                             balls.reshape(-1, 4))
        return ring_guess, ball_guess

    def _healthy_solution(self, load, speed):
        if self.defect is None:
            return self.solve(load, speed, 0.0)
        return BearingModel(self.bearing, None, self.options).solve(load, speed, 0.0)

    def solve(self, load, speed, cage_angle=0.0, initial=None):
        """Equilibrium at one cage angle [rad]; warm-started from ``initial`` if given.

        A cold start that fails is retried by continuation from zero speed.
        """
        cage = np.array([float(cage_angle)])
        azimuth = self.ball_azimuths(cage)
        if initial is not None:
            ring = np.array(initial.displacement, dtype=float)[None].copy()
            balls = self._warm_balls(initial, azimuth)
            status = self._newton(load.vector, speed, azimuth, ring, balls, caps=WARM_CAPS)
            if status[0][0]:
                return self._package(load, speed, cage, azimuth, ring, balls, status).step(0)
        ring, balls, status = self._cold(load, speed, azimuth)
        return self._package(load, speed, cage, azimuth, ring, balls, status).step(0)

    def _warm_balls(self, initial, azimuth):
        """Ball states of ``initial`` carried to the balls' new azimuths.

        Between two calls the cage may have turned by more than a ball pitch
        (a 100 Hz monitor at 2000 rpm: 55 deg per cycle); every ball's state is
        a smooth function of its azimuth, so interpolating the previous states
        over azimuth is a much closer start than keeping them per ball.
        """
        if np.array_equal(np.asarray(initial.azimuth), azimuth[0]):
            return np.array(initial.ball_state, dtype=float)[None].copy()
        return _periodic_interpolation(azimuth, initial.azimuth, initial.ball_state)

    def _cold(self, load, speed, azimuth):
        """Cold start: the healthy bearing first, then the defect (spec 9.2).

        Each stage is tried directly and, if that fails, by continuation: in
        speed from zero for the healthy bearing, in defect depth for the drop.
        """
        maps = self._ring_maps(azimuth)
        ring = self._initial_ring(load)[None].copy()
        stages = [[(speed, 0.0)],
                  [(f * speed, 0.0) for f in np.linspace(0, 1, SPEED_CONTINUATION_STEPS + 1)]]
        if self.defect is not None:
            stages += [[(speed, 1.0)],
                       [(speed, f) for f in np.linspace(0, 1, DEPTH_CONTINUATION_STEPS + 1)[1:]]]
        evaluations = np.zeros(1, int)
        healthy = None
        for index, path in enumerate(stages):
            if index % 2 == 0:      # a direct attempt: from the healthy state if there is one
                if healthy is not None:
                    ring, balls = healthy[0].copy(), healthy[1].copy()
                else:
                    offsets, _ = self._groove_offsets(azimuth, 0.0)
                    balls = self._initial_balls(offsets + _to_grooves(maps, ring), float(speed) ** 2)
                caps = WARM_CAPS if healthy is not None else COLD_CAPS
            elif status[0][0]:
                continue            # the direct attempt of this stage worked
            else:                   # continuation: restart this stage from its beginning
                if healthy is not None:
                    ring, balls = healthy[0].copy(), healthy[1].copy()
                else:
                    ring = self._initial_ring(load)[None].copy()
                    offsets, _ = self._groove_offsets(azimuth, 0.0)
                    balls = self._initial_balls(offsets + _to_grooves(maps, ring), 0.0)
            for omega, fraction in path:
                status = self._newton(load.vector, omega, azimuth, ring, balls, caps=caps,
                                      drop_fraction=fraction)
                evaluations += status[1]
                if not status[0][0]:
                    break
            if index == 1 or (index == 0 and status[0][0]):
                if not status[0][0]:
                    break           # the healthy bearing does not converge: report that
                healthy = (ring.copy(), balls.copy())
        return ring, balls, (status[0], evaluations) + tuple(status[2:])

    def reaction(self, displacement, speed, cage_angle=0.0, ball_guess=None):
        """Bearing reaction F(u) (5,) at a prescribed ring displacement [m, rad].

        Solves only the ball equations; used for finite-difference checks.
        """
        azimuth = self.ball_azimuths(np.array([float(cage_angle)]))
        ring = np.asarray(displacement, dtype=float)[None].copy()
        if ball_guess is None:
            offsets, _ = self._groove_offsets(azimuth)
            grooves = offsets + _to_grooves(self._ring_maps(azimuth), ring)
            balls = self._initial_balls(grooves, float(speed) ** 2)
        else:
            balls = np.array(ball_guess, dtype=float)[None].copy()
        converged, _, _, _, reaction = self._newton(np.zeros(5), speed, azimuth, ring, balls, fixed_ring=True)
        return reaction[0], balls[0], bool(converged[0])

    # --- results ------------------------------------------------------------------------
    def _package(self, load, speed, cage_angles, azimuth, ring, balls, status):
        converged, evaluations, stiffness, residual_norm, _ = status
        offsets, drop = self._groove_offsets(azimuth)
        grooves = offsets + _to_grooves(self._ring_maps(azimuth), ring)
        xr, xz, di, do = np.moveaxis(balls, -1, 0)
        rho_i, rho_o = self._inner_free + di, self._outer_free + do
        ui, vi = grooves[..., 0] - xr, grooves[..., 1] - xz
        angle_inner = np.arctan2(vi, ui)
        angle_outer = np.arctan2(xz, xr)
        force_inner = self._k_inner(ui / rho_i) * np.maximum(di, 0) ** 1.5
        force_outer = self._k_outer(xr / rho_o) * np.maximum(do, 0) ** 1.5
        weight = force_inner + force_outer
        mean_angle = (angle_inner + angle_outer) / 2
        total_weight = weight.sum(-1)
        loaded = np.where(total_weight > 0,
                          (weight * mean_angle).sum(-1) / np.where(total_weight > 0, total_weight, 1),
                          self.bearing.free_contact_angle)
        cage_speed = nominal_cage_speed(self.bearing, speed)
        time = cage_angles / cage_speed if cage_speed != 0 else np.full(len(cage_angles), np.nan)
        return Sweep(
            cage_angle=cage_angles, time=time, converged=converged, iterations=evaluations,
            residual_norm=residual_norm, displacement=ring, stiffness=stiffness, azimuth=azimuth,
            contact_angle_inner=angle_inner, contact_angle_outer=angle_outer,
            force_inner=force_inner, force_outer=force_outer, defect_drop=drop, ball_state=balls,
            loaded_contact_angle=loaded, load=load, speed=float(speed), options=self.options,
            frequencies=np.stack(defect_frequencies(self.bearing, speed, loaded).as_tuple(), -1),
        )


def _to_grooves(maps, ring):
    """T_j^T u: groove-centre distance changes (B, N, 2) of ring displacements (B, 5)."""
    return (ring[:, None, None, :] @ maps)[..., 0, :]


def _to_ring(maps, reactions):
    """sum_j T_j r_j: ring forces and moments (B, 5) of ball reactions (B, N, 2)."""
    return (maps @ reactions[..., None])[..., 0].sum(1)


def _condense(maps, ball_stiffness):
    """sum_j T_j S_j T_j^T (B, 5, 5) as one batched matrix product over balls."""
    batch, balls = maps.shape[:2]
    weighted = (maps @ ball_stiffness).transpose(0, 2, 1, 3).reshape(batch, 5, 2 * balls)
    flat = maps.transpose(0, 2, 1, 3).reshape(batch, 5, 2 * balls)
    return weighted @ flat.transpose(0, 2, 1)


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
