"""Deep-groove (radial) ball bearings: catalogue, clearance, closed forms, invariants, statuses."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import quad

from acbb_ros.errors import ConfigError
from acbb_ros.model import hertz
from acbb_ros.model.bearing import (
    bearing_from_mapping,
    free_contact_angle_from_clearance,
    load_bearing,
)
from acbb_ros.model.defect import Defect
from acbb_ros.model.kinematics import defect_frequencies
from acbb_ros.model.solver import BearingModel, Load, SolveStatus
from acbb_ros.monitor.inputs import InputLimits, load_problem, solution_problem
from acbb_ros.units import INCH, MM, RPM

DEEP_GROOVE = ('6203', '6205', '6206', 'mfpt')


def _mapping(name, **changes):
    mapping = load_bearing(name).to_mapping()
    mapping.update(changes)
    return {k: v for k, v in mapping.items() if v is not None}


def _finite_difference_stiffness(model, solution):
    # Steps of 1e-10 m and 1e-8 rad: ~1e-5 of the deflections. Not 1e-9 rad: a small
    # bearing's tilt stiffness can be a few N m/rad, so 1e-9 rad changes the moment by
    # ~1e-9 N m, under the ball equations' residual tolerance; the balls are then not
    # re-equilibrated and the difference is the frozen-ball stiffness (2x the condensed
    # one for a 3 mm, 5-ball, zero-play bearing at zero thrust, found by hypothesis).
    steps = np.array([1e-10, 1e-10, 1e-10, 1e-8, 1e-8])
    k = np.zeros((5, 5))
    for j, step in enumerate(steps):
        plus, minus = solution.displacement.copy(), solution.displacement.copy()
        plus[j] += step
        minus[j] -= step
        r_plus = model.reaction(plus, solution.speed, solution.cage_angle, solution.ball_state)
        r_minus = model.reaction(minus, solution.speed, solution.cage_angle, solution.ball_state)
        assert r_plus[2] and r_minus[2]
        k[:, j] = (r_plus[0] - r_minus[0]) / (2 * step)
    return k


# --- catalogue ----------------------------------------------------------------------------------
@pytest.mark.parametrize('name', DEEP_GROOVE)
def test_bundled_deep_groove_bearings(name):
    b = load_bearing(name)
    assert b.kind == 'deep_groove' and b.deep_groove
    assert b.free_contact_angle == 0.0 and b.diametral_clearance == 0.0
    assert b.nominal_contact_angle == 0.0 and b.inner_groove_locus_offset == 0.0


def test_mfpt_bearing_is_the_published_one():
    b = load_bearing('mfpt')
    assert b.ball_count == 8
    assert b.ball_diameter == pytest.approx(0.235 * INCH, rel=1e-12)
    assert b.pitch_diameter == pytest.approx(1.245 * INCH, rel=1e-12)


def test_mfpt_fault_factors_at_zero_contact_angle():
    """MFPT published factors: BPFO 3.245, BPFI 4.755 x shaft (to their 4 digits)."""
    shaft_hz = 25.0
    f = defect_frequencies(load_bearing('mfpt'), 2 * math.pi * shaft_hz, 0.0)
    assert f.bpfo / shaft_hz == pytest.approx(3.245, abs=5e-4)
    assert f.bpfi / shaft_hz == pytest.approx(4.755, abs=5e-4)
    # ... and the solver's loaded angle under a radial load is 0, so its frequencies are those.
    s = BearingModel(load_bearing('mfpt')).solve(Load(fx=1000.0), 2 * math.pi * shaft_hz)
    assert s.status is SolveStatus.CONVERGED
    assert s.frequencies.bpfo / shaft_hz == pytest.approx(3.245, abs=5e-4)
    assert s.frequencies.bpfi / shaft_hz == pytest.approx(4.755, abs=5e-4)


def test_cwru_6205_factors():
    """CWRU's published 6205 factors BPFO 3.5848, BPFI 5.4152 x shaft (their 5 digits)."""
    f = defect_frequencies(load_bearing('6205'), 2 * math.pi, 0.0)
    assert f.bpfo == pytest.approx(3.5848, abs=5e-4)
    assert f.bpfi == pytest.approx(5.4152, abs=5e-4)


# --- clearance and the free contact angle ----------------------------------------------------
def test_clearance_relation_is_the_geometry():
    """cos a0 = 1 - Pd/(2 (fi + fo - 1) D): the centred rings pushed apart until both close."""
    d, fi, fo, pd = 7.94, 0.52, 0.53, 0.02
    a0 = (fi + fo - 1) * d
    alpha = free_contact_angle_from_clearance(pd, fi, fo, d)
    # Centred: the groove centres are A0 - Pd/2 apart radially; the axial shift that
    # makes their distance A0 sets the angle.
    shift = math.sqrt(a0**2 - (a0 - pd / 2) ** 2)
    assert math.atan2(shift, a0 - pd / 2) == pytest.approx(alpha, rel=1e-12)
    assert free_contact_angle_from_clearance(0.0, fi, fo, d) == 0.0


def test_yaml_clearance_gives_the_angle_and_the_model_finds_it_under_light_thrust():
    pd = 0.015  # mm, a C3-like play for a 6205
    b = bearing_from_mapping(
        _mapping('6205', diametral_clearance_mm=pd, free_contact_angle_deg=None)
    )
    fi, fo = b.inner_groove_radius / b.ball_diameter, b.outer_groove_radius / b.ball_diameter
    expected = free_contact_angle_from_clearance(pd, fi, fo, b.ball_diameter / MM)
    assert b.free_contact_angle == pytest.approx(expected, rel=1e-12)
    assert math.degrees(b.free_contact_angle) == pytest.approx(11.15, abs=0.01)
    s = BearingModel(b).solve(Load(fz=1e-3), 0.0)
    assert s.status is SolveStatus.CONVERGED
    # 1 mN of thrust on 9 balls compresses each by ~1e-9 m: the angle is a0 to 0.01 deg.
    assert math.degrees(s.loaded_contact_angle) == pytest.approx(
        math.degrees(b.free_contact_angle), abs=0.01
    )
    # A given angle alone fixes the clearance; the round trip keeps both.
    again = bearing_from_mapping(b.to_mapping(), name=b.name)
    assert again == b


@pytest.mark.parametrize(
    ('changes', 'key', 'match'),
    [
        ({'diametral_clearance_mm': -0.01}, 'diametral_clearance_mm', 'negative'),
        ({'diametral_clearance_mm': 1.0}, 'diametral_clearance_mm', 'fall out'),
        (
            {'diametral_clearance_mm': 0.015, 'free_contact_angle_deg': 5.0},
            'free_contact_angle_deg',
            'disagrees',
        ),
        ({'free_contact_angle_deg': -1.0}, 'free_contact_angle_deg', r'\[0, 90\)'),
        ({'shoulder_contact_angle_deg': 95.0}, 'shoulder_contact_angle_deg', '90'),
        ({'inner_clearance_mm': 0.01}, 'inner_clearance_mm', 'only for kind angular_contact'),
        ({'kind': 'roller'}, 'kind', 'must be one of'),
    ],
)
def test_deep_groove_keys_are_validated(changes, key, match):
    with pytest.raises(ConfigError, match=match) as info:
        bearing_from_mapping(_mapping('6205', **changes))
    assert info.value.key == key


def test_angular_contact_rejects_zero_angle_and_deep_groove_keys():
    with pytest.raises(ConfigError, match='deep_groove') as info:
        bearing_from_mapping(_mapping('b218', free_contact_angle_deg=0.0))
    assert info.value.key == 'free_contact_angle_deg'
    with pytest.raises(ConfigError, match='only for kind deep_groove') as info:
        bearing_from_mapping(_mapping('b218', diametral_clearance_mm=0.01))
    assert info.value.key == 'diametral_clearance_mm'


# --- closed form: the rigid-ring Hertz (Stribeck) distribution -------------------------------
def _jr(epsilon):
    """Radial integral Jr(eps) = 1/(2 pi) int (1 - (1 - cos psi)/(2 eps))^1.5 cos psi dpsi."""
    limit = math.acos(1 - 2 * epsilon) if epsilon < 1 else math.pi
    value, _ = quad(
        lambda psi: (1 - (1 - math.cos(psi)) / (2 * epsilon)) ** 1.5 * math.cos(psi), 0, limit
    )
    return value / math.pi  # the integrand is even: 2 int_0 / (2 pi)


def test_jr_integral_is_the_tabulated_value():
    # Harris & Kotzalas tabulate Jr(0.5) = 0.2288: Q_max = F_r / (Z Jr) = 4.37 F_r / Z.
    assert _jr(0.5) == pytest.approx(0.2288, abs=5e-5)
    assert 1 / _jr(0.5) == pytest.approx(4.37, abs=5e-3)


def _stribeck_case(bearing, fr, cage):
    """Solve F_r along x; return the solution, Q_0, the Stribeck shape and eps.

    The ring moves by dr in the direction psi_d (off x by a little when the
    balls are not symmetric about the load): ball j closes by
    dr cos(psi_j - psi_d) - Pd/2, so Q_j = Q_0 (1 - (1 - cos(psi_j - psi_d))/(2 eps))^1.5
    with Q_0 = K (dr - Pd/2)^1.5 and eps = (1 - Pd/(2 dr))/2.
    """
    model = BearingModel(bearing)
    s = model.solve(Load(fx=fr), 0.0, cage_angle=cage)
    assert s.status is SolveStatus.CONVERGED
    dr = math.hypot(s.displacement[0], s.displacement[1])
    direction = math.atan2(s.displacement[1], s.displacement[0])
    gap = bearing.diametral_clearance / 2
    epsilon = 0.5 * (1 - gap / dr)
    k = hertz.series_constant(
        hertz.constant_at(bearing, 'inner', 1.0), hertz.constant_at(bearing, 'outer', 1.0)
    )
    q0 = k * (dr - gap) ** 1.5
    psi = s.azimuth - direction
    shape = np.clip(1 - (1 - np.cos(psi)) / (2 * epsilon), 0, None) ** 1.5
    return s, q0, shape, epsilon


@pytest.mark.parametrize('clearance_mm', [0.0, 0.010])
@pytest.mark.parametrize('name', DEEP_GROOVE)
def test_pure_radial_load_follows_stribeck(name, clearance_mm):
    """Rigid rings, zero speed: Q_j = Q_0 (1 - (1 - cos psi_j)/(2 eps))^1.5 with eps from dr.

    At zero thrust the loaded balls sit at exactly 0 deg, where K_Hertz is one
    constant, so the distribution is exact; the residual is the solver's
    tolerances (relative force 1e-10, lengths 1e-11 m of ~1e-5 m).
    """
    bearing = bearing_from_mapping(
        _mapping(name, diametral_clearance_mm=clearance_mm, free_contact_angle_deg=None),
        name=name,
    )
    worst = 0.0
    for cage in (0.0, 0.1, 0.3):
        s, q0, shape, epsilon = _stribeck_case(bearing, 2000.0, cage)
        worst = max(worst, np.abs(s.force_inner - q0 * shape).max() / q0)
        np.testing.assert_allclose(s.contact_angle_inner[s.force_inner > 0], 0.0, atol=1e-12)
        # Reported forces are clipped at zero; in the solver an open contact's weak
        # spring carries up to ~1e-5 N (1 N/m over a ~10 um gap).
        assert np.sum(s.force_inner * np.cos(s.azimuth)) == pytest.approx(2000.0, abs=1e-4)
        if clearance_mm == 0:
            assert epsilon == pytest.approx(0.5, abs=1e-12)
    print(f'{name} Pd={clearance_mm} mm: max |Q - Stribeck| / Q_0 = {worst:.2e}')
    assert worst < 1e-8


def test_stribeck_cage_average_is_jr_and_qmax_is_4_37():
    """Averaged over the cage angle, F_r / (Z Q_0) is the integral Jr(0.5) = 0.2288.

    The average of sum_j f(psi + 2 pi j / Z) over one pitch is Z / (2 pi) int f,
    exactly; 64 uniform samples of this periodic function, which has a
    1.5-power kink at the edge of the load zone, integrate it to ~1e-4.
    """
    bearing = load_bearing('6205')
    z = bearing.ball_count
    k = hertz.series_constant(
        hertz.constant_at(bearing, 'inner', 1.0), hertz.constant_at(bearing, 'outer', 1.0)
    )
    pitch = 2 * math.pi / z
    cages = pitch * np.arange(64) / 64
    sweep = BearingModel(bearing).sweep(Load(fx=2000.0), 0.0, cages)
    assert sweep.all_converged
    q0 = k * np.hypot(sweep.displacement[:, 0], sweep.displacement[:, 1]) ** 1.5
    ratio = 2000.0 / (z * q0)
    print(f'cage-averaged Fr/(Z Q0) = {ratio.mean():.6f}, Jr(0.5) = {_jr(0.5):.6f}')
    # The 1.5-power kink at the load-zone edge limits the uniform rule: measured 1.4e-4.
    assert ratio.mean() == pytest.approx(_jr(0.5), rel=5e-4)
    # The discrete Q_max at any cage angle is within the pitch's ripple of 4.37 F_r / Z.
    q_max = sweep.force_inner.max(axis=1)
    assert q_max.mean() * z / 2000.0 == pytest.approx(4.37, rel=0.03)


# --- invariants ---------------------------------------------------------------------------------
def _reaction_from_outputs(bearing, s):
    q, a, phi = s.force_inner, s.contact_angle_inner, s.azimuth
    rp, zp = bearing.inner_groove_locus_radius, bearing.inner_groove_locus_offset
    arm = q * (rp * np.sin(a) - zp * np.cos(a))
    return np.array(
        [
            np.sum(q * np.cos(a) * np.cos(phi)),
            np.sum(q * np.cos(a) * np.sin(phi)),
            np.sum(q * np.sin(a)),
            np.sum(arm * np.sin(phi)),
            -np.sum(arm * np.cos(phi)),
        ]
    )


@pytest.mark.parametrize('rpm', [0.0, 3000.0])
def test_balance_symmetry_and_pitch_periodicity(rpm):
    bearing = load_bearing('6205')
    model = BearingModel(bearing)
    load = Load(fx=800.0, fy=-300.0, fz=150.0, mx=0.5, my=-0.3)
    first = model.solve(load, rpm * RPM, cage_angle=0.1)
    shifted = model.solve(load, rpm * RPM, cage_angle=0.1 + 2 * math.pi / bearing.ball_count)
    assert first.status is SolveStatus.CONVERGED and shifted.status is SolveStatus.CONVERGED
    # Reported forces are clipped at zero; an open contact carries < 1e-4 N in the solver.
    np.testing.assert_allclose(_reaction_from_outputs(bearing, first), load.vector, atol=1e-4)
    np.testing.assert_allclose(shifted.displacement, first.displacement, rtol=1e-7, atol=1e-13)
    np.testing.assert_allclose(shifted.force_inner, np.roll(first.force_inner, -1), rtol=1e-7)
    # Pure radial load along x, ball 1 on the x axis: mirror symmetric about the x axis.
    s = model.solve(Load(fx=800.0), rpm * RPM, cage_angle=0.0)
    assert s.status is SolveStatus.CONVERGED
    np.testing.assert_allclose(s.displacement[1:], 0.0, atol=1e-15)
    mirrored = np.roll(s.force_inner[::-1], 1)  # ball j <-> ball -j
    np.testing.assert_allclose(s.force_inner, mirrored, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize('rpm', [0.0, 3000.0])
def test_thrust_of_either_sign_mirrors(rpm):
    model = BearingModel(load_bearing('6205'))
    plus = model.solve(Load(fx=500.0, fz=300.0), rpm * RPM)
    minus = model.solve(Load(fx=500.0, fz=-300.0), rpm * RPM)
    assert plus.status is SolveStatus.CONVERGED and minus.status is SolveStatus.CONVERGED
    # Mirror z -> -z: displacement z and theta_y change sign (tilt about y moves z at x).
    np.testing.assert_allclose(
        minus.displacement * [1, 1, -1, -1, -1], plus.displacement, rtol=1e-7, atol=1e-13
    )
    np.testing.assert_allclose(minus.contact_angle_inner, -plus.contact_angle_inner, atol=1e-9)
    np.testing.assert_allclose(minus.force_inner, plus.force_inner, rtol=1e-7, atol=1e-9)
    assert solution_problem(minus) is None  # a negative angle is physical in a deep groove


@pytest.mark.parametrize('rpm', [0.0, 3000.0])
@pytest.mark.parametrize(
    'load', [Load(fx=1000.0), Load(fx=500.0, fy=200.0, fz=-200.0, mx=0.3), Load(fz=400.0)]
)
def test_stiffness_equals_finite_differences(rpm, load):
    """K from the condensed Newton matrix = central differences of F(u), to 1e-6 (as C4)."""
    model = BearingModel(load_bearing('6205'))
    s = model.solve(load, rpm * RPM, cage_angle=0.05)
    assert s.status is SolveStatus.CONVERGED and s.free_dofs == ()
    k_fd = _finite_difference_stiffness(model, s)
    error = np.abs(s.stiffness - k_fd).max() / np.abs(s.stiffness).max()
    print(f'{load.as_dict()} {rpm} rpm: max |K - K_fd| / max |K| = {error:.2e}')
    assert error < 1e-6
    # At zero thrust and alpha = 0 the axial stiffness is the geometric sum Q / A: not zero.
    assert s.stiffness[2, 2] > 0


# --- idle, singular and non-physical states ----------------------------------------------------
@pytest.mark.parametrize(
    ('name', 'rpm'),
    [('6205', 0.0), ('6205', 3000.0), ('mfpt', 0.0), ('mfpt', 3000.0), ('b218', 0.0)],
)
def test_zero_load_pins_the_ring_with_every_dof_free(name, rpm):
    model = BearingModel(load_bearing(name))
    s = model.solve(Load(), rpm * RPM)
    assert s.status is SolveStatus.CONVERGED and s.converged
    assert s.free_dofs == ('x', 'y', 'z', 'theta_x', 'theta_y')
    assert 'free DOFs' in s.status_message
    assert (s.displacement == 0).all()
    assert (s.stiffness == 0).all()  # exact zeros, no NaN
    # At rest the balls touch with zero load: rounding of |A| - A0 leaves < 1e-12 N.
    assert (s.force_inner < 1e-12).all()


def test_idle_angular_contact_at_speed_is_not_a_pinned_equilibrium():
    """At speed the centrifugal force wedges an ACBB's balls against the pinned inner ring.

    The ring would float off; pinned at u = 0 it is not in equilibrium, and the
    state says so rather than pass as converged.
    """
    s = BearingModel(load_bearing('b218')).solve(Load(), 3000 * RPM)
    assert s.converged and s.status is SolveStatus.OUTSIDE_MODEL
    assert 'idle' in s.status_message


def test_acbb_negative_or_missing_thrust_is_reported_not_raised():
    model = BearingModel(load_bearing('b218'))
    for load in (Load(fz=-1000.0), Load(fx=1000.0)):
        s = model.solve(load, 2000 * RPM)
        assert s.status is not SolveStatus.CONVERGED
        assert s.status_message


def test_outside_model_for_an_acbb_over_its_shoulder():
    # test_monitor's case: 2 kN m on 500 N of thrust puts balls over the groove shoulder.
    s = BearingModel(load_bearing('b218')).solve(Load(fz=500.0, mx=2000.0), 2000 * RPM)
    assert s.converged and s.status is SolveStatus.OUTSIDE_MODEL
    assert 'groove shoulder' in solution_problem(s)


def test_deep_groove_shoulder_limit():
    bearing = bearing_from_mapping(_mapping('6205', shoulder_contact_angle_deg=10.0))
    s = BearingModel(bearing).solve(Load(fz=-2000.0), 0.0)
    assert s.converged and s.status is SolveStatus.OUTSIDE_MODEL
    assert 'shoulder limit 10.0' in solution_problem(s)
    assert BearingModel(bearing).solve(Load(fx=1000.0), 0.0).status is SolveStatus.CONVERGED


def test_load_problem_by_kind():
    limits = InputLimits()
    assert load_problem((1000.0, 0.0, 0.0), (0.0, 0.0, 0.0), limits, 'deep_groove') is None
    assert load_problem((0.0, 0.0, -500.0), (0.0, 0.0, 0.0), limits, 'deep_groove') is None
    assert load_problem((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), limits, 'angular_contact') is None
    assert 'positive thrust' in load_problem((0, 0, -1.0), (0, 0, 0), limits, 'angular_contact')
    assert 'positive thrust' in load_problem((100.0, 0, 0), (0, 0, 0), limits, 'angular_contact')
    assert load_problem((0, 0, 0), (0, 0, 0), limits, 'deep_groove') is None


def test_sweep_and_batch_carry_status_per_step():
    model = BearingModel(load_bearing('6205'))
    loads = [Load(fx=500.0), Load(), Load(fz=-300.0)]
    batch = model.solve_batch(loads, 0.0, [0.0, 0.2, 0.4])
    assert batch.status == (SolveStatus.CONVERGED,) * 3
    assert batch.free_dofs[1].all() and not batch.free_dofs[0].any()
    assert (batch.displacement[1] == 0).all() and (batch.stiffness[1] == 0).all()
    steps = batch.steps()
    assert [s.status for s in steps] == list(batch.status)
    assert steps[1].free_dofs == batch.step(1).free_dofs == ('x', 'y', 'z', 'theta_x', 'theta_y')


# --- the defect on a deep-groove bearing -------------------------------------------------------
def test_outer_race_defect_on_a_deep_groove_bearing():
    bearing = load_bearing('6205')
    defect = Defect(
        center_azimuth=0.0, axial_width=1.0 * MM, angular_length=math.radians(4.0), depth=20e-6
    )
    model = BearingModel(bearing, defect)
    cages = np.radians(np.linspace(-6, 6, 49))
    sweep = model.sweep(Load(fx=1000.0), 1800 * RPM, cages)
    assert all(s is SolveStatus.CONVERGED for s in sweep.status)
    inside = sweep.defect_drop[:, 0] > 0
    assert inside.any() and not inside.all()
    healthy = BearingModel(bearing).solve(Load(fx=1000.0), 1800 * RPM)
    # The ball in the defect unloads; the others take up the load (radial stiffness drops).
    assert sweep.force_inner[inside, 0].min() < 0.5 * healthy.force_inner[0]
    assert sweep.stiffness[inside, 0, 0].min() < healthy.stiffness[0, 0]


@pytest.mark.parametrize(
    ('changes', 'key'),
    [
        ({'axial_width': 9e-3}, 'axial_width_mm'),
        ({'offset': 5e-3}, 'offset_mm'),
        ({'depth': 5e-3}, 'depth_mm'),
        ({'angular_length': math.radians(50.0)}, 'angular_length_deg'),
    ],
)
def test_a_defect_that_does_not_fit_the_bearing_names_its_key(changes, key):
    fields = dict(
        center_azimuth=0.0, axial_width=1e-3, angular_length=math.radians(4.0), depth=20e-6
    )
    fields.update(changes)
    with pytest.raises(ConfigError) as info:
        BearingModel(load_bearing('6205'), Defect(**fields))
    assert info.value.key == key


# --- property tests over random deep-groove geometries and loads ------------------------------
deep_groove_bearings = st.builds(
    lambda d, fill, dm_ratio, fi, fo, play: bearing_from_mapping(
        {
            'kind': 'deep_groove',
            'ball_diameter_mm': d,
            'ball_count': max(3, int(fill * math.pi * dm_ratio)),
            'pitch_diameter_mm': d * dm_ratio,
            'inner_groove_radius_mm': fi * d,
            'outer_groove_radius_mm': fo * d,
            'diametral_clearance_mm': play * d,
            'elastic_modulus_mpa': 2.08e5,
            'poisson_ratio': 0.3,
            'density_kg_m3': 7850.0,
        }
    ),
    d=st.floats(3.0, 25.0),
    fill=st.floats(0.5, 0.8),
    dm_ratio=st.floats(3.5, 7.0),
    fi=st.floats(0.505, 0.54),
    fo=st.floats(0.51, 0.56),
    play=st.floats(0.0, 5e-4),  # Pd/D: normal (CN) plays are a few 1e-4 D
)


@settings(max_examples=30, deadline=None)
@given(
    bearing=deep_groove_bearings,
    # Radial load as a fraction of the basic static load rating (ISO 76: C0r = f0 Z D^2 cos a,
    # f0 ~ 12.3 N/mm^2 for radial ball bearings): a fixed range in newtons would put a 3 mm
    # ball under ten times its rating, where the ball rides over the shoulder (reported as
    # OUTSIDE_MODEL, correctly) instead of solving inside the model.
    load_fraction=st.floats(0.05, 1.0),
    thrust=st.floats(-0.5, 0.5),
    direction=st.floats(0.0, 2 * math.pi),
    # Cage angle relative to the load direction, kept off 0: with zero play and
    # zero thrust a ball exactly at +-90 deg from the load touches with zero
    # deflection, at the kink of Q ~ delta^1.5, where a central difference of
    # step h is off by ~K h^0.5 (the solve itself is fine there: tested below).
    offset=st.floats(0.003, 0.3),
)
def test_properties_of_deep_groove_solves(bearing, load_fraction, thrust, direction, offset):
    """At n = 0: converged, balanced, K = finite differences, over geometries and loads."""
    static_rating = 12.3e6 * bearing.ball_count * bearing.ball_diameter**2  # [N], D in m
    radial = load_fraction * static_rating
    cage = direction + offset
    load = Load(
        fx=radial * math.cos(direction), fy=radial * math.sin(direction), fz=thrust * radial
    )
    model = BearingModel(bearing)
    s = model.solve(load, 0.0, cage_angle=cage)
    assert s.status is SolveStatus.CONVERGED, s.status_message
    assert s.residual_norm < 1e-5
    np.testing.assert_allclose(
        _reaction_from_outputs(bearing, s), load.vector, atol=1e-4 + 1e-9 * radial
    )
    k = s.stiffness
    assert np.isfinite(k).all()
    k_fd = _finite_difference_stiffness(model, s)
    # 1e-5 rather than C4's 1e-6: a ball at the edge of the load zone, a few nm
    # from contact, has Q ~ delta^1.5 whose curvature ~ delta^-0.5 makes the
    # central difference's truncation error largest there.
    assert np.abs(k - k_fd).max() < 1e-5 * np.abs(k).max()


@pytest.mark.parametrize(('balls', 'inner_conformity'), [(8, 0.53125), (6, 0.505)])
@pytest.mark.parametrize('aligned', [0.0, 1.0])
def test_balls_exactly_at_the_load_zone_edge_and_loose_balls(balls, inner_conformity, aligned):
    """Zero play, zero speed, load and cage aligned: balls at exactly +-90 deg touch at zero
    deflection, and the ball opposite the load has a gap of twice r_i - D/2 (fi = 0.505).

    These once stalled at a ring residual of 1e-5 N (the regularising spring
    of the loose balls; their equal-gap placement put the inner groove centre
    on the ball centre); loose balls now carry exactly nothing.
    """
    bearing = bearing_from_mapping(
        {
            'kind': 'deep_groove',
            'ball_diameter_mm': 3.0,
            'ball_count': balls,
            'pitch_diameter_mm': 12.0,
            'inner_groove_radius_mm': inner_conformity * 3.0,
            'outer_groove_radius_mm': 1.59375,
            'elastic_modulus_mpa': 2.08e5,
            'poisson_ratio': 0.3,
            'density_kg_m3': 7850.0,
        }
    )
    load = Load(fx=1482.0 * math.cos(aligned), fy=1482.0 * math.sin(aligned))
    s = BearingModel(bearing).solve(load, 0.0, cage_angle=aligned)
    assert s.status is SolveStatus.CONVERGED, s.status_message
    assert s.residual_norm < 1e-9  # the solver's force tolerance is 1e-6 N
    np.testing.assert_allclose(_reaction_from_outputs(bearing, s), load.vector, atol=1e-9)


# --- the command line ---------------------------------------------------------------------------
def test_cli_solves_a_deep_groove_bearing_and_reports_the_status(capsys):
    from acbb_ros.cli.main import EXIT_OK, main

    argv = ['solve', '--bearing', 'mfpt', '--fx', '1000', '--speed-rpm', '1800']
    assert main(argv + ['--json']) == EXIT_OK
    result = json.loads(capsys.readouterr().out)
    assert result['status'] == 'converged' and result['free_dofs'] == []
    assert result['frequencies']['bpfo'] / 30.0 == pytest.approx(3.245, abs=5e-4)
    assert main(['solve', '--bearing', 'mfpt', '--json']) == EXIT_OK  # idle machine
    idle = json.loads(capsys.readouterr().out)
    assert idle['free_dofs'] == ['x', 'y', 'z', 'theta_x', 'theta_y']
    assert all(v == 0.0 for row in idle['stiffness'] for v in row)
    assert main(argv) == EXIT_OK
    assert 'status converged: converged' in capsys.readouterr().out


def test_signature_of_a_deep_groove_bearing():
    """One ball passage of the 6205 with a spall: periodic at BPFO of the 0 deg kinematics."""
    from acbb_ros.model.signature import defect_signature

    bearing = load_bearing('6205')
    defect = Defect(
        center_azimuth=math.pi, axial_width=1.0 * MM, angular_length=math.radians(3.0), depth=20e-6
    )
    speed = 1800 * RPM
    signature = defect_signature(BearingModel(bearing, defect), Load(fx=1000.0), speed, steps=90)
    assert signature.converged
    bpfo = defect_frequencies(bearing, speed, 0.0).bpfo
    assert signature.pass_frequency == pytest.approx(bpfo, rel=1e-12)
    assert signature.frequencies.bpfo == pytest.approx(bpfo, rel=1e-9)  # loaded angle 0
    assert signature.stiffness_harmonics[0, 0] > 0  # the defect modulates Kxx at BPFO


@pytest.mark.parametrize('rpm', [0.0, 1800.0])
def test_defect_offset_of_either_sign_under_radial_load(rpm):
    """A spall offset by +L or -L from the groove bottom: the same passage under a radial load.

    The deep groove is symmetric about its bottom (the nominal track at 0 deg) and a radial
    load keeps the balls there, so the drop and the loads do not depend on the sign of L.
    """
    bearing = load_bearing('6205')
    cages = np.radians(np.linspace(-3, 3, 13))
    sweeps = []
    for offset in (0.3e-3, -0.3e-3):
        defect = Defect(
            center_azimuth=0.0,
            axial_width=1.0 * MM,
            angular_length=math.radians(4.0),
            depth=20e-6,
            offset=offset,
        )
        sweeps.append(BearingModel(bearing, defect).sweep(Load(fx=1000.0), rpm * RPM, cages))
    plus, minus = sweeps
    assert plus.all_converged and minus.all_converged
    assert plus.defect_drop[:, 0].max() > 0
    np.testing.assert_allclose(minus.defect_drop, plus.defect_drop, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(minus.force_inner, plus.force_inner, rtol=1e-9, atol=1e-9)
