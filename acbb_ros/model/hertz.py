"""Hertz point contact of a ball on a raceway: Q = K * delta**1.5 (docs/model.md §5).

K depends on the contact angle through gamma = D cos(alpha) / Dm. The solver
needs K and dK/dalpha at every ball and every Newton iteration, so each route
is sampled once per bearing and stored as a Chebyshev series in c = cos(alpha):
evaluating it is a few multiply-adds, works on complex arguments (the solver
differentiates by complex step) and matches the route it was fitted to within
1e-12 relative.
"""

import math

import numpy as np
from numpy.polynomial import chebyshev

# The complete elliptic integrals and the root search are written here with
# numpy alone: scipy.optimize and scipy.special cost ~0.4 s of imports, more
# than a whole `acbb sweep` otherwise takes (issue 11).

#: AGM steps for K(m) and E(m): the arithmetic-geometric mean converges
#: quadratically, so 1 - m >= 1e-18 (kappa above the bracket's 1 + 1e-9) is
#: at machine precision after at most 7 steps; 10 leaves a margin.
_AGM_STEPS = 10


def ellipk(m):
    """Complete elliptic integral of the first kind K(m), parameter m < 1 (AGM)."""
    a, g = 1.0, math.sqrt(1.0 - m)
    for _ in range(_AGM_STEPS):
        a, g = 0.5 * (a + g), math.sqrt(a * g)
    return math.pi / (2.0 * a)


def ellipe(m):
    """Complete elliptic integral of the second kind E(m), parameter m < 1 (AGM).

    E = K * (1 - sum 2^(n-1) c_n^2) with c_0^2 = m and c_(n+1) = (a_n - g_n) / 2.
    """
    a, g = 1.0, math.sqrt(1.0 - m)
    total, weight = 0.5 * m, 0.5
    for _ in range(_AGM_STEPS):
        c = 0.5 * (a - g)
        a, g = 0.5 * (a + g), math.sqrt(a * g)
        weight *= 2.0
        total += weight * c * c
    return math.pi / (2.0 * a) * (1.0 - total)


#: Iteration cap of :func:`_brent_root`: Brent's method falls back to
#: bisection, which halves the 200-wide bracket to 1e-14 in ~54 steps.
_ROOT_ITERATIONS = 200


def _brent_root(f, a, b, xtol, rtol):
    """Root of ``f`` in [a, b], where its sign changes, by Brent's method."""
    fa, fb = f(a), f(b)
    if fa * fb > 0:
        raise ValueError(f'no sign change of the function on [{a}, {b}]')
    c, fc, d, e = a, fa, b - a, b - a
    for _ in range(_ROOT_ITERATIONS):
        if fb * fc > 0:
            c, fc, d, e = a, fa, b - a, b - a
        if abs(fc) < abs(fb):
            a, b, c = b, c, b
            fa, fb, fc = fb, fc, fb
        tol = 2.0 * rtol * abs(b) + 0.5 * xtol
        m = 0.5 * (c - b)
        if abs(m) <= tol or fb == 0.0:
            return b
        if abs(e) >= tol and abs(fa) > abs(fb):
            s = fb / fa
            if a == c:  # secant
                p, q = 2.0 * m * s, 1.0 - s
            else:  # inverse quadratic
                q, r = fa / fc, fb / fc
                p = s * (2.0 * m * q * (q - r) - (b - a) * (r - 1.0))
                q = (q - 1.0) * (r - 1.0) * (s - 1.0)
            if p > 0:
                q = -q
            p = abs(p)
            if 2.0 * p < min(3.0 * m * q - abs(tol * q), abs(e * q)):
                e, d = d, p / q
            else:
                d = e = m
        else:
            d = e = m
        a, fa = b, fb
        b += d if abs(d) > tol else math.copysign(tol, m)
        fb = f(b)
    return b


# Bracket for the ellipticity kappa = a/b: just above a circle to a very
# slender ellipse; ball-bearing contacts lie between about 5 and 12.
_KAPPA_BRACKET = (1 + 1e-9, 200.0)
# Degree of the K(cos alpha) tables: K is smooth in cos alpha; degree 10
# reproduces the sampled route to 1e-14 relative on cos alpha in [0.05, 1]
# (tested), and a low degree keeps the solver's inner loop short.
_TABLE_DEGREE = 10
# ContactTablePair evaluates batches of up to this many angles per contact by
# a matrix product with the powers of t (fewest array operations), larger ones
# by Horner's rule in place (least memory traffic); the cross-over measured on
# the development machine is between 256 and 512 (batches of 16 to 32 balls x 16).
_MATRIX_EVALUATION_LIMIT = 384


def curvatures(ball_diameter, pitch_diameter, groove_radius, cos_alpha, race):
    """Curvature sum and difference of a ball on the inner or outer race.

    Parameters
    ----------
    ball_diameter, pitch_diameter, groove_radius : float
        D, Dm and the race's groove radius [m].
    cos_alpha : float
        Cosine of the contact angle.
    race : {'inner', 'outer'}
        Which race the ball touches.

    Returns
    -------
    sum_rho : float
        Curvature sum [1/m].
    f_rho : float
        Curvature difference F(rho) [-].
    r_x, r_y : float
        Effective radii in the rolling and transverse directions [m].
    """
    d = ball_diameter
    gamma = d * cos_alpha / pitch_diameter
    if race == 'inner':
        rho_race_rolling = (2 / d) * gamma / (1 - gamma)
    elif race == 'outer':
        rho_race_rolling = -(2 / d) * gamma / (1 + gamma)
    else:
        raise ValueError(f'race must be inner or outer, got {race!r}')
    rho_race_transverse = -1 / groove_radius
    sum_rho = 4 / d + rho_race_rolling + rho_race_transverse
    f_rho = (rho_race_rolling - rho_race_transverse) / sum_rho
    r_x = 1 / (2 / d + rho_race_rolling)
    r_y = 1 / (2 / d + rho_race_transverse)
    return sum_rho, f_rho, r_x, r_y


def _curvature_difference(kappa):
    m = 1 - 1 / kappa**2
    e, k = ellipe(m), ellipk(m)
    return ((kappa**2 + 1) * e - 2 * k) / ((kappa**2 - 1) * e)


def ellipticity(f_rho):
    """Ellipticity kappa = a/b solving F(rho) = [(k^2+1)E(m) - 2K(m)] / [(k^2-1)E(m)].

    Here m = 1 - 1/k^2.
    """
    return _brent_root(
        lambda kappa: _curvature_difference(kappa) - f_rho, *_KAPPA_BRACKET, xtol=1e-14, rtol=1e-15
    )


def dimensionless_deflection(kappa):
    """delta* = (2K(m)/pi) * [pi / (2 kappa^2 E(m))]^(1/3)."""
    m = 1 - 1 / kappa**2
    return (2 * ellipk(m) / math.pi) * (math.pi / (2 * kappa**2 * ellipe(m))) ** (1 / 3)


def contact_constant(sum_rho, f_rho, r_x, r_y, elastic_modulus, poisson_ratio, route='exact'):
    """Load-deflection constant K [N/m^1.5] of one steel-on-steel contact."""
    eta = (
        2 * (1 - poisson_ratio**2) / elastic_modulus
    )  # sum of (1-nu^2)/E of the two bodies [1/Pa]
    if route == 'exact':
        delta_star = dimensionless_deflection(ellipticity(f_rho))
        return (4 * math.sqrt(2) / (3 * eta)) * sum_rho**-0.5 * delta_star**-1.5
    ratio = r_y / r_x
    if route == 'brewe_hamrock_1977':
        k = 1.0339 * ratio**0.6360
        e = 1.0003 + 0.5968 / ratio
        f = 1.5277 + 0.6023 * math.log(ratio)
    elif route == 'hamrock_brewe_1983':
        k = ratio ** (2 / math.pi)
        e = 1 + (math.pi / 2 - 1) / ratio
        f = math.pi / 2 + (math.pi / 2 - 1) * math.log(ratio)
    else:
        raise ValueError(f'unknown Hertz route {route!r}')
    e_prime = 2 / eta
    radius = 1 / sum_rho
    return math.pi * k * e_prime * math.sqrt(2 * e * radius / 9) / f**1.5


def constant_at(bearing, race, cos_alpha, route='exact'):
    """K [N/m^1.5] of the inner or outer contact of ``bearing`` at one angle."""
    groove = bearing.inner_groove_radius if race == 'inner' else bearing.outer_groove_radius
    geometry = curvatures(bearing.ball_diameter, bearing.pitch_diameter, groove, cos_alpha, race)
    return contact_constant(*geometry, bearing.elastic_modulus, bearing.poisson_ratio, route)


class ContactStiffnessTable:
    """K(cos alpha) of one contact as a Chebyshev series on cos alpha in [0, 1]."""

    def __init__(self, bearing, race, route='exact'):
        nodes = chebyshev.chebpts2(_TABLE_DEGREE + 1)  # in [-1, 1], endpoints included
        cos_alpha = (nodes + 1) / 2
        values = np.array([constant_at(bearing, race, c, route) for c in cos_alpha])
        self.scale = float(values.mean())
        # Fitted in the Chebyshev basis (well conditioned), evaluated as a
        # power series in t = 2c - 1 by Horner's rule (fewest array operations).
        self._power = chebyshev.cheb2poly(
            chebyshev.chebfit(nodes, values / self.scale, _TABLE_DEGREE)
        )[::-1]
        self.race = race
        self.route = route

    def __call__(self, cos_alpha):
        """K [N/m^1.5]; real or complex ``cos_alpha`` of any shape."""
        t = 2 * cos_alpha - 1
        result = self._power[0]
        for coefficient in self._power[1:]:
            result = result * t + coefficient
        return self.scale * result

    @property
    def power_coefficients(self):
        """K / scale as a power series in t = 2 cos(alpha) - 1, highest power first."""
        return self._power.copy()


class ContactTablePair:
    """The inner and outer K(cos alpha) tables of one bearing, evaluated together.

    The solver needs K and dK/d(cos alpha) of both contacts of every ball at
    every Newton evaluation. For small batches both series and their slopes
    come out of one batched matrix product of the coefficients with the
    powers of t = 2c - 1 (built by one cumulative product): about eight array
    operations whatever the degree, where Horner's rule needs four per
    degree, and a solve of 1 x 16 balls is bound by the number of array
    operations. Large batches are bound by memory traffic instead and use
    Horner's rule in place.
    """

    def __init__(self, inner, outer):
        self.inner, self.outer = inner, outer
        power = np.stack(
            [inner.power_coefficients * inner.scale, outer.power_coefficients * outer.scale]
        )[:, ::-1]  # (contact, power), lowest first
        self.degree = power.shape[1] - 1
        slope = np.zeros_like(power)
        slope[:, :-1] = 2 * power[:, 1:] * np.arange(1, self.degree + 1)  # dK/dc = 2 dK/dt
        self._coefficients = np.stack([power, slope], 1)  # (contact, value/slope, power)

    @property
    def coefficients(self):
        """Return K and dK/dc as power series in t = 2c - 1: (contact, value/slope, power).

        Lowest power first.
        """
        return self._coefficients.copy()

    def value(self, cos_alpha):
        """K [N/m^1.5] of ``cos_alpha`` (2, ...) = (inner, outer), real."""
        return self._evaluate(cos_alpha, 1)[0]

    def value_and_slope(self, cos_alpha):
        """K and dK/d(cos alpha) [N/m^1.5] of ``cos_alpha`` (2, ...) = (inner, outer), real."""
        return self._evaluate(cos_alpha, 2)

    def _evaluate(self, cos_alpha, rows):
        """Return the first ``rows`` of (K, dK/dc), each shaped like ``cos_alpha``."""
        shape = cos_alpha.shape
        t = (2 * cos_alpha - 1).reshape(2, -1)
        if t.shape[1] > _MATRIX_EVALUATION_LIMIT:
            results = [self._horner(t, row) for row in range(rows)]
        else:
            results = (self._coefficients[:, :rows] @ self._powers(t)).transpose(1, 0, 2)
        return tuple(result.reshape(shape) for result in results)

    def _powers(self, t):
        """(2, degree + 1, M): t^0 .. t^degree of t (2, M), by one cumulative product."""
        powers = np.empty((2, self.degree + 1, t.shape[1]))
        powers[:, 0] = 1.0
        powers[:, 1:] = t[:, None]
        np.multiply.accumulate(powers[:, 1:], axis=1, out=powers[:, 1:])
        return powers

    def _horner(self, t, row):
        """Row ``row`` (0: K, 1: dK/dc) of t (2, M) by Horner's rule, in place."""
        coefficients = self._coefficients[:, row]
        top = self.degree - row  # the slope has one degree less
        result = np.full_like(t, 0.0)
        result += coefficients[:, top : top + 1]
        for k in range(top - 1, -1, -1):
            result *= t
            result += coefficients[:, k : k + 1]
        return result


def series_constant(k_inner, k_outer):
    """Kn of the inner and outer contacts in series: (Ki^-2/3 + Ko^-2/3)^-3/2."""
    return (k_inner ** (-2 / 3) + k_outer ** (-2 / 3)) ** -1.5
