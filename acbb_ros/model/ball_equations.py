"""The equations of one ball between its grooves, and their Jacobian (docs/model.md §4-§6, §8).

Formulation
-----------
The unknowns of a ball are the two coordinates X = (X_r, X_z) of its centre
relative to the outer groove centre. The Hertz deflections follow from the
geometry, which is eq. (18) solved exactly rather than carried as two more
equations:

    w_o = X,       rho_o = |w_o|,  delta_o = rho_o - (r_o - D/2)
    w_i = A - X,   rho_i = |w_i|,  delta_i = rho_i - (r_i - D/2)

with A = (A_r, A_z) the groove-centre distances of eq. (14). The contact
normals are n_k = w_k / rho_k = (cos a_k, sin a_k) (eq. 17). What remains is
the force balance of eq. (19), two equations in newtons,

    E(X, A) = P_o - P_i - F_c e_r - 2 G m_o = 0,

where P_k = Q_k n_k is the contact force vector, m = (-sin a, cos a) the
direction in which n turns as a grows, and G = M_g / D (outer-raceway control,
lambda_o = 2, lambda_i = 0). The ball's reaction on the inner ring is r = P_i
(eq. 22). Solving E = 0 for X at given A is the same problem as eqs. (17-19):
the ball state (X_r, X_z, delta_i, delta_o) of the results is X with the two
deflections above.

Jacobian
--------
Everything is differentiated by hand, in real arithmetic, and nothing is
frozen: K_Hertz, F_c and M_g depend on the contact angles and their slopes
are included (docs/model.md §6, solver note). With d a = m . dw / rho, one contact gives

    dP/dw = Q_rho n n^T + (Q_a / rho) n m^T + (Q / rho) m m^T,
    Q_rho = 1.5 K delta^0.5,   Q_a = -sin a K'(cos a) delta^1.5,

and the kinematic terms add rank-one parts along m_k / rho_k (see
:meth:`BallEquations.linearise`). :meth:`BallEquations.linearise_complex_step`
differentiates :meth:`BallEquations.terms` (written once, for real or complex
arguments, with the kinematics of :func:`~acbb_ros.model.kinematics.outer_control_speeds`)
by complex step instead: it is the reference the analytic Jacobian is tested
against (test/test_ball_jacobian.py), and the solver can run on it.

Array layout
------------
Vectors carry their components on a leading axis and 2x2 matrices on two:
X, A, E, r are (2, ...) [r, z]; Jacobian blocks are (2, 2, ...) [row, column];
``...`` is any batch shape, (B, N) in the solver. The squared shaft speed
``omega_sq`` [rad^2/s^2] is a float, or an array that broadcasts against
``...`` ((B, 1) in the solver: one speed per batch element, the same for all
its balls). Per-contact quantities are
stacked (inner, outer) on one more axis so that both contacts are evaluated
by the same array operations: a solve of 1 x 16 balls is bound by the number
of numpy calls, not by arithmetic.
"""

from typing import NamedTuple

import numpy as np

from acbb_ros.model.kinematics import outer_control_orbit, outer_control_speeds

# A contact that has opened carries no load. Below zero deflection the force is
# continued by a very weak linear spring instead of zero, so that a ball that
# has lost both contacts (possible only at zero speed) still has a regular
# Jacobian. 1 N/m makes a 10 um gap carry 1e-5 N: far below any load here.
OPEN_CONTACT_STIFFNESS = 1.0  # [N/m]
# A ball of a starting guess is re-placed in the current grooves
# (BallEquations.place) only where its stale centre would change the inner
# deflection by more than this fraction of the guess's: after a defect drop or
# a large ring step. Small changes (the next 0.1 deg step, finite-difference
# steps) are better left to Newton: near the line of centres the exact
# placement turns a groove change dA into a sideways move of order
# sqrt(dA rho), far beyond the linear response.
PLACEMENT_THRESHOLD = 0.5
# m = (-sin a, cos a) = n[::-1] * _ROTATION (n = (cos a, sin a) on the leading axis).
_ROTATION = np.array([-1.0, 1.0]).reshape(2, 1, 1, 1)
# Complex-step size [m]: any value far below the unknowns (1e-5 m) gives exact
# derivatives because no difference of nearby values is ever formed.
COMPLEX_STEP = 1e-30


class BallLinearisation(NamedTuple):
    """Values and first derivatives of the ball terms at one state (layout: module docstring)."""

    residual: np.ndarray  #: E (2, ...) [N]
    reaction: np.ndarray  #: r = Q_i n_i (2, ...) [N]
    residual_x: np.ndarray  #: dE/dX (2, 2, ...) [N/m]
    residual_a: np.ndarray  #: dE/dA (2, 2, ...) [N/m]
    reaction_x: np.ndarray  #: dr/dX (2, 2, ...) [N/m]
    reaction_a: np.ndarray  #: dr/dA (2, 2, ...) [N/m]
    deflection: np.ndarray  #: (delta_i, delta_o) (2, ...) [m]
    normal: np.ndarray  #: contact normals n (2 components, 2 contacts (i, o), ...)
    load: np.ndarray  #: contact loads Q (2, ...) (i, o) [N]; the weak spring's where open


class BallEquations:
    """The per-ball equations of one bearing at one set of modelling options.

    Parameters
    ----------
    inner_free, outer_free : float
        r_i - D/2 and r_o - D/2 [m]: groove-centre-to-ball-centre distances at
        zero deflection.
    tables : hertz.ContactTablePair
        K_Hertz(cos a) of the inner and outer contacts.
    diameter_ratio : float
        gamma' = D / Dm.
    centrifugal_coefficient : float
        F_c / omega_m^2 = m Dm / 2 [kg m].
    gyro_coefficient : float
        M_g / (D omega_R omega_m sin beta) = gyro_sign J / D [kg m]; 0 drops
        the gyroscopic moment.
    """

    def __init__(
        self,
        inner_free,
        outer_free,
        tables,
        diameter_ratio,
        centrifugal_coefficient,
        gyro_coefficient,
    ):
        self.free = np.array([inner_free, outer_free])
        self._free_3d = self.free.reshape(2, 1, 1)  # for the solver's (contact, B, N) arrays
        self.tables = tables
        self.diameter_ratio = diameter_ratio
        self.centrifugal_coefficient = centrifugal_coefficient
        self.gyro_coefficient = gyro_coefficient

    def place(self, x, deflection, a):
        """Ball centres X (2, ...) with deflections ``deflection`` (2, ...) in grooves A (2, ...).

        The centre lies where the circles |X| = rho_o and |A - X| = rho_i meet,
        on the side of the line of centres where ``x`` lies: a starting point
        that keeps a guess's contact state when the grooves have moved under
        it (a defect drop), which Newton from the stale X would see as an
        opened (or crushed) contact. Where the circles do not meet, the
        centre is put on the line of centres. Balls whose stale centre
        changes delta_i by less than PLACEMENT_THRESHOLD of its guessed value
        keep ``x``.
        """
        gap = a - x
        change = np.hypot(gap[0], gap[1]) - (self.free[0] + deflection[0])  # in delta_i
        moved = np.abs(change) > PLACEMENT_THRESHOLD * np.abs(deflection[0])
        if not np.count_nonzero(moved):
            return x.copy()
        rho_i = self.free[0] + deflection[0]
        rho_o = self.free[1] + deflection[1]
        distance = np.hypot(a[0], a[1])
        along = (distance * distance + rho_o * rho_o - rho_i * rho_i) / (2 * distance)
        # across^2 = rho_o^2 - along^2, factored so that nothing cancels: a
        # loaded ball lies close to the line of centres, and the plain
        # difference of squares would lose half the digits (~3e-12 m).
        slack = rho_i + rho_o - distance
        across_sq = slack * (rho_i + distance - rho_o) / (2 * distance) * (rho_o + along)
        across = np.sqrt(np.maximum(across_sq, 0.0))
        # Unit vectors along the line of centres and across it.
        er, ez = a[0] / distance, a[1] / distance
        across = np.copysign(across, ez * x[0] - er * x[1])
        return np.where(moved, np.stack([along * er + across * ez, along * ez - across * er]), x)

    def residual(self, x, a, omega_sq):
        """E, r, the deflections, the loads (2, ...) and the normals (2, 2, ...) at X, A.

        Values only: the same numbers as :meth:`linearise` gives (and
        :meth:`terms`, to rounding), at a fraction of the cost: for checking
        a state. Real.
        """
        w = np.empty((2, 2) + x.shape[1:])
        np.subtract(a, x, out=w[:, 0])
        w[:, 1] = x
        rho = np.hypot(w[0], w[1])
        n = w / rho
        delta = rho - self._free_column(rho.ndim)
        k = self.tables.value(n[0])
        if np.minimum.reduce(delta, axis=None) > 0:  # every contact closed
            q = k * delta * np.sqrt(delta)
        else:
            q = _contact_force(k, delta)
        force = q * n
        residual = force[:, 1] - force[:, 0]
        if _turning(omega_sq) and (
            self.centrifugal_coefficient != 0 or self.gyro_coefficient != 0
        ):
            (ci, co), (si, so) = n
            orbit = (1 - self.diameter_ratio * ci) / (1 + ci * co + si * so)
            a_scale = self.centrifugal_coefficient * omega_sq
            b_so = (-2 * self.gyro_coefficient * omega_sq / self.diameter_ratio) * so
            orbit_sq = orbit * orbit
            residual[0] -= orbit_sq * (a_scale - b_so * so)
            residual[1] -= orbit_sq * (b_so * co)
        return residual, force[:, 0], delta, q, n

    def contact_state(self, x, deflection, a):
        """Contact angles atan2(sin, cos) [rad] and loads Q [N] (2, ...) = (inner, outer).

        For reports. ``deflection`` is the ball state's (consistent with X
        and A); an open contact carries nothing (no weak spring here).
        """
        w = np.empty((2, 2) + x.shape[1:])
        np.subtract(a, x, out=w[:, 0])
        w[:, 1] = x
        angles = np.arctan2(w[1], w[0])
        k = self.tables.value(w[0] / (self.free.reshape((2,) + (1,) * (x.ndim - 1)) + deflection))
        closed = np.maximum(deflection, 0.0)
        return angles, k * closed * np.sqrt(closed)

    # --- values (real or complex): the reference -----------------------------------------
    def terms(self, x, a, omega_sq):
        """E (2, ...), r (2, ...) and the deflections (2, ...) at X, A (2, ...), real or complex.

        A direct transcription of the module docstring's equations, with the
        kinematics of eq. (21) as written in docs/model.md §6 (tan beta, omega_R).
        """
        xr, xz = x
        ui, vi = a[0] - xr, a[1] - xz
        rho_i = np.sqrt(ui * ui + vi * vi)
        rho_o = np.sqrt(xr * xr + xz * xz)
        di, do = rho_i - self.free[0], rho_o - self.free[1]
        cos_i, sin_i = ui / rho_i, vi / rho_i
        cos_o, sin_o = xr / rho_o, xz / rho_o
        q_i = _contact_force(self.tables.inner(cos_i), di)
        q_o = _contact_force(self.tables.outer(cos_o), do)
        orbit, spin, sin_pitch = outer_control_speeds(
            cos_i, sin_i, cos_o, sin_o, self.diameter_ratio
        )
        centrifugal = self.centrifugal_coefficient * omega_sq * orbit**2
        gyro = (
            self.gyro_coefficient * omega_sq * spin * orbit * sin_pitch
        )  # G = M_g / D [N], signed
        residual = np.stack(
            [
                q_o * cos_o - q_i * cos_i - centrifugal + 2 * gyro * sin_o,
                q_o * sin_o - q_i * sin_i - 2 * gyro * cos_o,
            ]
        )
        return residual, np.stack([q_i * cos_i, q_i * sin_i]), np.stack([di, do])

    def linearise_complex_step(self, x, a, omega_sq):
        """:class:`BallLinearisation` with the derivatives of :meth:`terms` by complex step."""
        shape = np.shape(x)[1:]
        variables = np.concatenate([x, a]).astype(complex)  # (4, ...)
        direction = np.eye(4).reshape((4, 4) + (1,) * len(shape))
        perturbed = (
            variables[:, None] + (1j * COMPLEX_STEP) * direction
        )  # (variable, direction, ...)
        residual, reaction, deflection = self.terms(perturbed[:2], perturbed[2:], omega_sq)
        d_residual = residual.imag / COMPLEX_STEP  # (output, direction, ...)
        d_reaction = reaction.imag / COMPLEX_STEP
        rho = np.stack([np.hypot(a[0] - x[0], a[1] - x[1]), np.hypot(x[0], x[1])])
        normal = np.stack([np.stack([a[0] - x[0], x[0]]), np.stack([a[1] - x[1], x[1]])]) / rho
        load = np.stack(
            [
                _contact_force(self.tables.inner(normal[0, 0]), deflection[0, 0].real),
                _contact_force(self.tables.outer(normal[0, 1]), deflection[1, 0].real),
            ]
        )
        return BallLinearisation(
            residual[:, 0].real,
            reaction[:, 0].real,
            d_residual[:, :2],
            d_residual[:, 2:],
            d_reaction[:, :2],
            d_reaction[:, 2:],
            deflection[:, 0].real,
            normal,
            load,
        )

    # --- values and the analytic Jacobian ---------------------------------------------------
    def linearise(self, x, a, omega_sq):
        """:class:`BallLinearisation` at X, A (2, ...) (real), derivatives by hand.

        Notation: k indexes the contact (inner, outer), n = (c, s), m = (-s, c).
        Vectors of both contacts are stacked as (component, contact, ...).
        (Written for few array operations: a solve of 1 x 16 balls is bound
        by their number, not by arithmetic.)
        """
        # w[component, contact]: the groove-centre-to-ball-centre vectors.
        w = np.empty((2, 2) + x.shape[1:])
        np.subtract(a, x, out=w[:, 0])
        w[:, 1] = x
        rho = np.hypot(w[0], w[1])  # (contact, ...)
        inv_rho = 1 / rho
        n = w * inv_rho
        c, s = n[0], n[1]
        delta = rho - self._free_column(rho.ndim)
        k, k_slope = self.tables.value_and_slope(c)  # K, dK/d(cos a)

        # Q = K delta^1.5 and its partial derivatives along rho and along a.
        if np.minimum.reduce(delta, axis=None) > 0:  # the usual case: every contact closed
            root = np.sqrt(delta)
            d15 = delta * root
            q = k * d15
            q_rho = (1.5 * root) * k
        else:
            closed = delta > 0
            root = np.sqrt(np.where(closed, delta, 0.0))
            d15 = delta * root
            q = np.where(closed, k * d15, OPEN_CONTACT_STIFFNESS * delta)
            q_rho = np.where(closed, 1.5 * k * root, OPEN_CONTACT_STIFFNESS)
        q_a = (-s * d15) * k_slope  # Q_a (dc/da = -s)

        # dP/dw = Q_rho n n^T + (Q_a n + Q m) (m/rho)^T, per contact.
        m = n[::-1] * (
            _ROTATION if n.ndim == 4 else _ROTATION.reshape((2,) + (1,) * (n.ndim - 1))
        )  # (-s, c)
        m_rho = m * inv_rho  # da/dw
        force = q * n  # P
        jac = q_rho * (n[:, None] * n[None]) + (q_a * n + q * m)[:, None] * m_rho[None]

        residual = force[:, 1] - force[:, 0]  # P_o - P_i
        jac_inner = jac[:, :, 0]
        reaction_x = d_inner = -jac_inner  # dr/dX = dE/dw_i without the kinematics
        d_outer = jac[:, :, 1]  # dE/dw_o
        if _turning(omega_sq) and (
            self.centrifugal_coefficient != 0 or self.gyro_coefficient != 0
        ):
            correction = self._kinematic_terms(residual, c, s, omega_sq)[:, None] * m_rho[None]
            d_inner = d_inner - correction[:, :, 0]  # - V_k (m_k/rho_k)^T
            d_outer = d_outer - correction[:, :, 1]
        return BallLinearisation(
            residual, force[:, 0], d_outer - d_inner, d_inner, reaction_x, jac_inner, delta, n, q
        )

    def _free_column(self, ndim):
        """Return the zero-deflection lengths (r_i - D/2, r_o - D/2).

        Shaped (2, 1, ...) for ``ndim`` dimensions.
        """
        if ndim == 3:
            return self._free_3d
        return self.free.reshape((2,) + (1,) * (ndim - 1))

    def _kinematic_terms(self, residual, c, s, omega_sq):
        """Add -F_c e_r - 2 G m_o to E (in place); return its slopes V (component, contact, ...).

        F_c and G depend on the contact angles only, through the orbital speed
        (:func:`~acbb_ros.model.kinematics.outer_control_orbit`): F_c = a o^2 and,
        under outer-raceway control, G = b o^2 sin a_o with b = -c_G / gamma'
        (c_G the gyro coefficient), o = omega_m / omega. With the vector
        u = a e_r + 2 b sin(a_o) m_o the force term is -o^2 u, and its slopes
        along the contact angles are

            V_i = 2 o o_i u,
            V_o = 2 o o_o u + 2 b o^2 (cos a_o m_o - sin a_o n_o)
                = 2 o o_o u + 2 b o^2 (-sin 2a_o, cos 2a_o),

        (dm_o/da_o = -n_o), which enter dE/dw_k as -V_k (m_k/rho_k)^T.
        """
        ci, co, si, so = c[0], c[1], s[0], s[1]
        orbit, orbit_i, orbit_o = outer_control_orbit(ci, si, co, so, self.diameter_ratio)
        a = self.centrifugal_coefficient * omega_sq
        b = -self.gyro_coefficient * omega_sq / self.diameter_ratio
        orbit_sq = orbit * orbit
        u = np.empty((2,) + orbit.shape)
        b_so = (2 * b) * so
        np.subtract(a, b_so * so, out=u[0])
        np.multiply(b_so, co, out=u[1])
        residual -= orbit_sq * u
        two_orbit = 2 * orbit
        slopes = np.empty((2, 2) + orbit.shape)
        np.multiply(two_orbit * orbit_i, u, out=slopes[:, 0])
        np.multiply(two_orbit * orbit_o, u, out=slopes[:, 1])
        turn = (2 * b) * orbit_sq
        slopes[0, 1] -= turn * (2 * so * co)
        slopes[1, 1] += turn * (co - so) * (co + so)
        return slopes


def _turning(omega_sq):
    """Whether the kinematic terms are needed.

    omega^2 is a float or an array of per-step values.
    """
    if type(omega_sq) is float:  # a single speed: the cheap test of the common case
        return omega_sq != 0
    return bool(np.any(omega_sq))


def _contact_force(stiffness, deflection):
    """Q = K delta^1.5 for a closed contact, the weak spring for an open one (real or complex)."""
    closed = np.real(deflection) > 0
    if np.all(closed):
        return stiffness * deflection * np.sqrt(deflection)
    root = np.sqrt(np.where(closed, deflection, 0.0))
    return np.where(closed, stiffness * deflection * root, OPEN_CONTACT_STIFFNESS * deflection)
