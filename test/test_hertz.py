"""Hertz constants against docs/model.md §5 (check C1)."""

import math

import numpy as np
import pytest
from acbb_ros.model import hertz
from acbb_ros.model.bearing import load_bearing
from acbb_ros.units import MM

# F(rho), kappa, delta*, K exact [N/mm^1.5], closed-form deviations BH77, HB83 [%].
SPEC_TABLE = [
    ('b218', 'inner', 0.10813, 0.92620, 8.155, 0.6335, 1.2965e6, 1.05, 0.43),
    ('b218', 'outer', 0.08321, 0.90409, 6.897, 0.6734, 1.3486e6, 0.41, -0.50),
    ('rpf7039', 'inner', 0.14281, 0.94645, 9.969, 0.5868, 1.2563e6, 1.99, 1.70),
    ('rpf7039', 'outer', 0.10158, 0.87429, 5.778, 0.7161, 1.1051e6, -0.13, -1.37),
    ('fag_b7014ac', 'inner', 0.19028, 0.92543, 8.102, 0.6351, 9.667e5, 1.02, 0.39),
    ('fag_b7014ac', 'outer', 0.14912, 0.90484, 6.933, 0.6722, 1.0028e6, 0.42, -0.48),
]
N_PER_MM15 = 1e3**1.5  # N/m^1.5 per N/mm^1.5


@pytest.mark.parametrize(
    'name, race, sum_rho, f_rho, kappa, delta_star, k_exact, bh77, hb83', SPEC_TABLE
)
def test_exact_route_matches_spec_table(
    name, race, sum_rho, f_rho, kappa, delta_star, k_exact, bh77, hb83
):
    bearing = load_bearing(name)
    groove = bearing.inner_groove_radius if race == 'inner' else bearing.outer_groove_radius
    c = math.cos(bearing.free_contact_angle)
    s, f, r_x, r_y = hertz.curvatures(
        bearing.ball_diameter, bearing.pitch_diameter, groove, c, race
    )
    # The table prints 4-5 significant figures: compare at half a unit of the last printed digit.
    assert s * MM == pytest.approx(sum_rho, abs=5e-6)
    assert f == pytest.approx(f_rho, abs=5e-6)
    k = hertz.ellipticity(f)
    assert k == pytest.approx(kappa, abs=1e-3)  # §5 rounds kappa to 3 decimals (6.9325 -> 6.933)
    assert hertz.dimensionless_deflection(k) == pytest.approx(delta_star, abs=5e-5)
    # C1: exact route to 1e-4 relative (the table's K has 5 significant figures).
    assert hertz.constant_at(bearing, race, c) / N_PER_MM15 == pytest.approx(k_exact, rel=1e-4)


@pytest.mark.parametrize(
    'name, race, sum_rho, f_rho, kappa, delta_star, k_exact, bh77, hb83', SPEC_TABLE
)
def test_closed_forms_within_spec(
    name, race, sum_rho, f_rho, kappa, delta_star, k_exact, bh77, hb83
):
    bearing = load_bearing(name)
    c = math.cos(bearing.free_contact_angle)
    exact = hertz.constant_at(bearing, race, c)
    for route, percent in (('brewe_hamrock_1977', bh77), ('hamrock_brewe_1983', hb83)):
        deviation = 100 * (hertz.constant_at(bearing, race, c, route) / exact - 1)
        assert abs(deviation) < 2.5  # C1: closed forms within 2.5 % of exact
        assert deviation == pytest.approx(
            percent, abs=0.006
        )  # the table's percentages, 2 decimals


def test_harris_constant_for_steel():
    # Harris: K = 2.15e5 sum_rho^-1/2 delta*^-3/2 [N, mm] for E = 2.075e5 MPa, nu = 0.3
    # (docs/model.md §5); 2.1345e5 for E = 2.06e5. Three printed figures: 0.3 % tolerance.
    for modulus, harris in ((2.075e11, 2.15e5), (2.06e11, 2.1345e5)):
        eta_per_mpa = 2 * (1 - 0.3**2) / modulus * 1e6
        constant = 4 * math.sqrt(2) / (3 * eta_per_mpa)  # N/mm^2 with sum_rho in 1/mm
        assert constant == pytest.approx(harris, rel=3e-3)


def test_series_constant_b218(b218):
    # docs/model.md §5: Kn = 4.674e5 N/mm^1.5 for b218 (4 figures).
    b = b218
    c = math.cos(b.free_contact_angle)
    kn = hertz.series_constant(hertz.constant_at(b, 'inner', c), hertz.constant_at(b, 'outer', c))
    assert kn / N_PER_MM15 == pytest.approx(4.674e5, rel=1e-4)


@pytest.mark.parametrize('route', ['exact', 'brewe_hamrock_1977', 'hamrock_brewe_1983'])
@pytest.mark.parametrize('race', ['inner', 'outer'])
def test_table_reproduces_route(b218, route, race):
    bearing = b218
    table = hertz.ContactStiffnessTable(bearing, race, route)
    for alpha in np.radians([0.5, 10, 25, 40, 55, 70, 85]):
        # The fit is checked to 1e-12: far below any physical effect, well above rounding.
        assert table(math.cos(alpha)) == pytest.approx(
            hertz.constant_at(bearing, race, math.cos(alpha), route), rel=1e-12
        )


def test_table_accepts_complex_argument(b218):
    table = hertz.ContactStiffnessTable(b218, 'inner')
    c, step = 0.7, 1e-30
    derivative = (table(c + 1j * step)).imag / step
    central = (table(c + 1e-6) - table(c - 1e-6)) / 2e-6
    # Central difference with h = 1e-6 on a smooth function: error ~ h^2 |K'''| ~ 1e-9 relative.
    assert derivative == pytest.approx(central, rel=1e-7)
