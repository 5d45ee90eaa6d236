"""The quasi-static solver against docs/model.md §11 (C2-C5) and invariants."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import brentq
from acbb_ros.model import hertz
from acbb_ros.model.bearing import bearing_from_mapping, load_bearing
from acbb_ros.model.options import ModelOptions
from acbb_ros.model.solver import BearingModel, Load, SolveStatus
from acbb_ros.units import RPM

PAPER_LOAD = Load(fx=200.0, fy=200.0, fz=1000.0)  # paper section 4 operating point for b218


def thrust_closed_form(bearing, axial_force):
    """Harris' pure-thrust solution at n = 0 (docs/model.md C2), K at the current angle.

    Returns contact angle [rad], ball load [N], axial displacement [m].
    """
    n, a0, alpha0 = bearing.ball_count, bearing.groove_centre_distance, bearing.free_contact_angle

    def series(alpha):
        c = math.cos(alpha)
        return hertz.series_constant(
            hertz.constant_at(bearing, 'inner', c), hertz.constant_at(bearing, 'outer', c)
        )

    def balance(alpha):
        return (
            axial_force / (n * series(alpha) * a0**1.5)
            - math.sin(alpha) * (math.cos(alpha0) / math.cos(alpha) - 1) ** 1.5
        )

    alpha = brentq(balance, alpha0 + 1e-9, math.radians(89), xtol=1e-15, rtol=1e-15)
    ball_load = axial_force / (n * math.sin(alpha))
    delta_z = a0 * math.cos(alpha0) * math.tan(alpha) - a0 * math.sin(alpha0)
    return alpha, ball_load, delta_z


# docs/model.md C2 tables: Fz [N], alpha [deg], Q [N], delta_z [mm], Kzz [N/mm].
FAG_TABLE = [
    (500, 25.650, 60.8, 0.007304, 105518),
    (1000, 26.014, 120.0, 0.011417, 136954),
    (2000, 26.565, 235.4, 0.017711, 180239),
    (3000, 27.006, 347.7, 0.022790, 213377),
    (4000, 27.385, 457.7, 0.027186, 241534),
    (5000, 27.722, 565.7, 0.031122, 266595),
]
B218_TABLE = [
    (4450, 40.614, 427.3, 0.01456, 4.651e5),
    (8900, 40.962, 848.5, 0.02292, 5.955e5),
    (17800, 41.495, 1679.1, 0.03593, 7.686e5),
    (22250, 41.720, 2089.6, 0.04147, 8.361e5),
]


@pytest.mark.parametrize(
    'name, row', [('fag_b7014ac', r) for r in FAG_TABLE] + [('b218', r) for r in B218_TABLE]
)
def test_pure_thrust_matches_spec_table(name, row):
    fz, alpha_deg, ball_load, delta_mm, kzz = row
    model = BearingModel(load_bearing(name))
    s = model.solve(Load(fz=fz), 0.0)
    assert s.converged
    # The tables print 3 decimals of a degree, 4-5 figures elsewhere: compare at the printed
    # precision.
    assert np.degrees(s.contact_angle_inner) == pytest.approx(alpha_deg, abs=6e-4)
    assert s.force_inner == pytest.approx(ball_load, abs=0.06)
    assert s.displacement[2] * 1e3 == pytest.approx(delta_mm, rel=5e-4)
    assert s.stiffness[2, 2] / 1e3 == pytest.approx(kzz, rel=5e-4)


@pytest.mark.parametrize('name', ['fag_b7014ac', 'b218', 'rpf7039'])
@pytest.mark.parametrize('fz', [300.0, 2000.0, 20000.0])
def test_pure_thrust_closed_form_to_1e6(name, fz):
    bearing = load_bearing(name)
    alpha, ball_load, delta_z = thrust_closed_form(bearing, fz)
    s = BearingModel(bearing).solve(Load(fz=fz), 0.0)
    assert s.converged
    # C2: the full 5-DOF model reproduces the closed form to 1e-6 relative.
    assert s.contact_angle_inner == pytest.approx(np.full(bearing.ball_count, alpha), rel=1e-6)
    assert s.contact_angle_outer == pytest.approx(np.full(bearing.ball_count, alpha), rel=1e-6)
    assert s.force_inner == pytest.approx(np.full(bearing.ball_count, ball_load), rel=1e-6)
    assert s.displacement[2] == pytest.approx(delta_z, rel=1e-6)
    # Kzz = dFz/d(delta_z) of the closed form, by a central difference of +-0.1 % in load
    # (truncation ~1e-7 relative for this smooth curve).
    _, _, z_up = thrust_closed_form(bearing, fz * 1.001)
    _, _, z_dn = thrust_closed_form(bearing, fz * 0.999)
    assert s.stiffness[2, 2] == pytest.approx(0.002 * fz / (z_up - z_dn), rel=1e-6)


def test_pure_axial_invariants_at_speed(b218_model):
    """C5: pure axial load gives Kxx = Kyy, Ktx = Kty, no radial shift or tilt, equal balls."""
    model = b218_model
    s = model.solve(Load(fz=5000.0), 6000 * RPM, cage_angle=0.123)
    assert s.converged
    k = s.stiffness
    scale = np.abs(k).max()
    # Symmetric state: differences are rounding in sums of 16 terms (1e-10 of the largest entry).
    assert abs(k[0, 0] - k[1, 1]) < 1e-10 * scale
    assert abs(k[3, 3] - k[4, 4]) < 1e-10 * scale
    assert np.abs(s.displacement[[0, 1]]).max() < 1e-14  # [m]: exactly symmetric up to rounding
    assert np.abs(s.displacement[[3, 4]]).max() < 1e-12  # [rad]
    for values in (s.force_inner, s.force_outer, s.contact_angle_inner, s.contact_angle_outer):
        assert np.ptp(values) < 1e-9 * np.abs(values).max()
    # Sum Qi sin(ai) = Fz to 1e-8 relative (C5).
    assert np.sum(s.force_inner * np.sin(s.contact_angle_inner)) == pytest.approx(5000.0, rel=1e-8)


def test_speed_trends(b218_model):
    """C3: with speed the inner angle rises, the outer falls; equal at n = 0; the gap
    shrinks with Fz.
    """
    model = b218_model
    gaps = []
    for fz in (2000.0, 8000.0, 20000.0):
        still = model.solve(Load(fz=fz), 0.0)
        fast = model.solve(Load(fz=fz), 10000 * RPM)
        assert still.converged and fast.converged
        np.testing.assert_allclose(still.contact_angle_inner, still.contact_angle_outer, rtol=1e-9)
        np.testing.assert_allclose(still.force_inner, still.force_outer, rtol=1e-9)
        assert (fast.contact_angle_inner > still.contact_angle_inner).all()
        assert (fast.contact_angle_outer < still.contact_angle_outer).all()
        assert (fast.force_outer > fast.force_inner).all()  # the outer race also carries F_c
        gaps.append(np.mean(fast.contact_angle_inner - fast.contact_angle_outer))
    assert gaps[0] > gaps[1] > gaps[2]


def _finite_difference_stiffness(model, solution):
    # Steps of 1e-10 m and 1e-9 rad: ~1e-5 of the deflections, so truncation
    # (~1e-10 relative) and rounding (~1e-16/1e-5 relative... ~1e-9) are both small.
    steps = np.array([1e-10, 1e-10, 1e-10, 1e-9, 1e-9])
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


@pytest.mark.parametrize('rpm', [0, 2000, 10000])
@pytest.mark.parametrize(
    'options',
    [
        ModelOptions(),
        ModelOptions(gyro_sign=-1, include_zp=False),
        ModelOptions(hertz='hamrock_brewe_1983'),
    ],
)
def test_implicit_stiffness_equals_finite_differences(b218, rpm, options):
    """C4: K from the condensed Newton matrix = central differences of F(u), to 1e-6."""
    model = BearingModel(b218, options=options)
    s = model.solve(
        Load(fx=200.0, fy=200.0, fz=1000.0, mx=1.0, my=1.0), rpm * RPM, cage_angle=0.05
    )
    assert s.converged
    k_fd = _finite_difference_stiffness(model, s)
    assert np.abs(s.stiffness - k_fd).max() < 1e-6 * np.abs(s.stiffness).max()
    if rpm == 0:
        # C4: symmetric at n = 0 to 1e-5 of its norm (K_Hertz depends on the angle,
        # so not exactly).
        assert np.linalg.norm(s.stiffness - s.stiffness.T) < 1e-5 * np.linalg.norm(s.stiffness)


def test_moment_sign_convention():
    """§1: Mx = My > 0 with Fx = Fy > 0 gives Kxx > Kyy and Ktyty > Ktxtx; flipping
    M swaps them.
    """
    model = BearingModel(load_bearing('rpf7039'))
    plus = model.solve(Load(fx=500.0, fy=500.0, fz=2000.0, mx=1.0, my=1.0), 0.0)
    minus = model.solve(Load(fx=500.0, fy=500.0, fz=2000.0, mx=-1.0, my=-1.0), 0.0)
    assert plus.converged and minus.converged
    kp, km = np.diag(plus.stiffness), np.diag(minus.stiffness)
    assert kp[0] > kp[1] and kp[4] > kp[3]
    assert km[0] < km[1] and km[4] < km[3]


def test_ring_balance_and_pitch_periodicity(b218):
    """C5: force and moment balance; a healthy bearing repeats after one ball pitch."""
    bearing = b218
    model = BearingModel(bearing)
    load = Load(fx=300.0, fy=-150.0, fz=1500.0, mx=2.0, my=-1.0)
    first = model.solve(load, 2000 * RPM, cage_angle=0.1)
    shifted = model.solve(load, 2000 * RPM, cage_angle=0.1 + 2 * math.pi / bearing.ball_count)
    assert first.converged and shifted.converged
    assert first.residual_norm < 1e-6
    np.testing.assert_allclose(shifted.displacement, first.displacement, rtol=1e-7, atol=1e-13)
    np.testing.assert_allclose(shifted.force_inner, np.roll(first.force_inner, -1), rtol=1e-7)
    # Balance from the reported per-ball outputs: sum of ball forces = external load.
    q, a, phi = first.force_inner, first.contact_angle_inner, first.azimuth
    rp, zp = bearing.inner_groove_locus_radius, bearing.inner_groove_locus_offset
    arm = q * (rp * np.sin(a) - zp * np.cos(a))
    reaction = [
        np.sum(q * np.cos(a) * np.cos(phi)),
        np.sum(q * np.cos(a) * np.sin(phi)),
        np.sum(q * np.sin(a)),
        np.sum(arm * np.sin(phi)),
        -np.sum(arm * np.cos(phi)),
    ]
    # Reported forces are clipped at zero; an open contact carries < 1e-4 N in the solver.
    np.testing.assert_allclose(reaction, load.vector, atol=1e-4)


def test_gyroscopic_option_changes_axial_stiffness(b218):
    """§4: at 2000 rpm under the paper's load the friction direction changes Kzz markedly."""
    bearing = b218
    kzz = {}
    for sign in (1, 0, -1):
        s = BearingModel(bearing, options=ModelOptions(gyro_sign=sign)).solve(
            PAPER_LOAD, 2000 * RPM
        )
        assert s.converged and s.options.gyro_sign == sign
        kzz[sign] = s.stiffness[2, 2]
    assert kzz[1] != kzz[0] != kzz[-1]
    assert max(kzz.values()) / min(kzz.values()) > 1.2


def test_paper_operating_point(b218_model):
    """§7 note: b218 at 2000 rpm under the paper's load shifts ~78 um radially and tilts
    1-2 mrad.
    """
    s = b218_model.solve(PAPER_LOAD, 2000 * RPM)
    assert s.converged
    assert s.displacement[0] * 1e3 == pytest.approx(0.078, abs=0.001)
    assert s.displacement[1] * 1e3 == pytest.approx(0.078, abs=0.001)
    assert 1e-3 < abs(s.displacement[3]) < 2e-3 and 1e-3 < abs(s.displacement[4]) < 2e-3


def test_impossible_load_is_reported_not_raised(b218_model):
    """A pull on the ring (Fz < 0) cannot be carried by one ACBB row: not converged,
    no exception.
    """
    s = b218_model.solve(Load(fx=100.0, fz=-500.0), 2000 * RPM)
    assert not s.converged
    assert s.iterations > 0


def test_warm_start_reproduces_cold_solution(b218_model):
    model = b218_model
    cold = model.solve(PAPER_LOAD, 2000 * RPM, cage_angle=0.2)
    warm = model.solve(PAPER_LOAD, 2000 * RPM, cage_angle=0.2, initial=cold)
    assert warm.converged and warm.iterations <= 2
    np.testing.assert_allclose(warm.displacement, cold.displacement, rtol=1e-9, atol=1e-15)


def test_frequencies_at_free_angle(b218):
    """§6: b218 at 2000 rpm with alpha0: FTF 14.401, BPFO 230.42, BPFI 302.91, BSF 92.20 Hz."""
    from acbb_ros.model.kinematics import defect_frequencies

    b = b218
    f = defect_frequencies(b, 2000 * RPM, b.free_contact_angle)
    assert (f.ftf, f.bpfo, f.bpfi, f.bsf) == pytest.approx(
        (14.401, 230.42, 302.91, 92.20), abs=0.006
    )


def test_speed_sanity_limits():
    """§6: alpha_i = alpha_o, gamma' -> 0 gives omega_m/omega -> 1/2 and
    omega_R/omega -> -Dm/(2D).
    """
    from acbb_ros.model.kinematics import outer_control_speeds

    c, s = math.cos(0.6), math.sin(0.6)
    g = 1e-7
    orbit, spin, sin_pitch = outer_control_speeds(c, s, c, s, g)
    assert orbit == pytest.approx(0.5, rel=1e-6)
    assert spin == pytest.approx(-1 / (2 * g), rel=1e-6)
    assert sin_pitch == pytest.approx(s, rel=1e-6)


# --- property tests over valid bearings and loads ---------------------------------
bearings = st.builds(
    # fill: fraction of the pitch circle occupied by balls (real bearings: 0.6-0.9).
    lambda d, fill, dm_ratio, alpha, fi, fo: bearing_from_mapping(
        {
            'ball_diameter_mm': d,
            'ball_count': max(3, int(fill * math.pi * dm_ratio)),
            'pitch_diameter_mm': d * dm_ratio,
            'free_contact_angle_deg': alpha,
            'inner_groove_radius_mm': fi * d,
            'outer_groove_radius_mm': fo * d,
            'elastic_modulus_mpa': 2.08e5,
            'poisson_ratio': 0.3,
            'density_kg_m3': 7850.0,
        }
    ),
    d=st.floats(5.0, 30.0),
    fill=st.floats(0.55, 0.85),
    dm_ratio=st.floats(4.5, 8.0),
    alpha=st.floats(15.0, 40.0),
    fi=st.floats(0.51, 0.56),
    fo=st.floats(0.51, 0.56),
)


@settings(max_examples=25, deadline=None)
@given(
    bearing=bearings,
    axial=st.floats(200.0, 5000.0),
    radial=st.floats(0.0, 0.5),
    direction=st.floats(0.0, 2 * math.pi),
    cage=st.floats(0.0, 2 * math.pi),
)
def test_properties_at_rest(bearing, axial, radial, direction, cage):
    """At n = 0: balance, K symmetric positive definite, K = finite differences, over bearings and
    loads.
    """
    fr = radial * axial
    load = Load(fx=fr * math.cos(direction), fy=fr * math.sin(direction), fz=axial)
    model = BearingModel(bearing)
    s = model.solve(load, 0.0, cage_angle=cage)
    assert s.converged
    assert s.residual_norm < 1e-5
    k = s.stiffness
    # Symmetric up to the small non-conservative part that K_Hertz's dependence on
    # the current contact angle adds (docs/model.md §5 [FLAG]): ~1e-6 for the paper's cases
    # (checked to 1e-5 in the C4 test), up to ~1e-5 for a small, heavily radially
    # loaded bearing drawn here.
    assert np.linalg.norm(k - k.T) < 1e-4 * np.linalg.norm(k)
    # Positive definite in the scaled sense (translations in um, tilts in mrad).
    scale = np.array([1e-6, 1e-6, 1e-6, 1e-3, 1e-3])
    assert np.linalg.eigvalsh((k + k.T) / 2 * np.outer(scale, scale)).min() > 0
    assert np.abs(k - _finite_difference_stiffness(model, s)).max() < 1e-6 * np.abs(k).max()


@settings(max_examples=15, deadline=None)
@given(bearing=bearings, axial=st.floats(500.0, 5000.0), rpm=st.floats(500.0, 8000.0))
def test_pure_thrust_at_speed_is_balanced(bearing, axial, rpm):
    model = BearingModel(bearing)
    s = model.solve(Load(fz=axial), rpm * RPM)
    if not s.converged:
        _assert_past_the_branch_end(model, Load(fz=axial), rpm)
        return
    assert np.sum(s.force_inner * np.sin(s.contact_angle_inner)) == pytest.approx(axial, rel=1e-8)


def _assert_past_the_branch_end(model, load, rpm):
    """A pure-thrust solve that fails must lie beyond the end of the branch from rest.

    As the centrifugal force of a light thrust grows with speed, the inner
    contact angle climbs towards 90 deg, and the branch from rest ends at a
    finite speed in one of two ways: at a fold, where the axial stiffness
    falls to zero and the branch turns back (e.g. 18 balls of 21 mm, 500 N:
    at 1575.98 rpm, 80 deg), or where the angle reaches 90 deg, the end of
    what the model describes (18 balls of 22 mm, 500 N: 1793 rpm). Beyond
    either the solver must report, not converge. Walked up from rest with
    warm starts, the branch must end before ``rpm``, in one of those two
    ways: a branch that reaches ``rpm`` is one the cold solve missed, and
    one that ends elsewhere is a solver failure.
    """
    previous = rest = model.solve(load, 0.0)
    assert rest.status is SolveStatus.CONVERGED
    reached, failed = 0.0, None
    for speed in np.linspace(0.0, rpm, 101)[1:]:  # steps of 1 % of rpm
        step = model.solve(load, speed * RPM, initial=previous)
        if step.status is not SolveStatus.CONVERGED:
            failed = speed
            break
        previous, reached = step, speed
    assert failed is not None, f'the branch from rest reaches {rpm} rpm: the cold solve missed it'
    stepped = previous
    for _ in range(20):  # bisect the last step to 1e-6 of it
        speed = (reached + failed) / 2
        step = model.solve(load, speed * RPM, initial=previous)
        if step.status is SolveStatus.CONVERGED:
            previous, reached = step, speed
        else:
            failed = speed
    # Near a fold the stiffness goes as the square root of the distance to it:
    # within 1e-6 of a step of the end, ~1e-3 of its value at the last whole
    # step (unless that step itself fell within 1.6e-5 of a step of the fold).
    at_fold = previous.stiffness[2, 2] < 0.25 * stepped.stiffness[2, 2]
    # At the 90 deg end the angle moves ~0.03 deg per rpm: 1e-6 of a step is
    # far closer than 0.1 deg.
    inner_angle = np.degrees(np.max(previous.contact_angle_inner))
    assert at_fold or inner_angle > 89.9, (
        f'the branch ends at {reached:.3f} rpm at {inner_angle:.2f} deg with K_zz '
        f'{previous.stiffness[2, 2]:.3g} N/m ({stepped.stiffness[2, 2]:.3g} one step before): '
        'a solver failure, neither a fold nor the end of the model'
    )


# --- solve_batch: many operating states in one batched Newton ----------------------
def _fig14_model():
    from acbb_ros.model.defect import Defect

    fig14 = Defect(
        center_azimuth=math.radians(270.0),
        axial_width=3e-3,
        angular_length=math.radians(4.0),
        depth=0.05e-3,
        offset=0.0,
        deflection=0.0,
    )
    return BearingModel(load_bearing('b218'), fig14)


def _monitor_like_steps(count, seed):
    """Loads +-10 % about the paper's, 1500-2500 rpm and one step at rest, cage angles that put a
    ball on the defect.
    """
    rng = np.random.default_rng(seed)
    scale = 1 + 0.1 * rng.uniform(-1, 1, size=(count, 3))
    loads = [
        Load(fx=200.0 * a, fy=200.0 * b, fz=1000.0 * c, mx=float(m), my=-float(m))
        for (a, b, c), m in zip(scale, rng.uniform(-2, 2, count), strict=True)
    ]
    speeds = rng.uniform(1500, 2500, count) * RPM
    speeds[3] = 0.0
    # Ball 3 sits at 45 deg at cage angle 0: 225 deg puts it on the defect centre, 223.3 on its
    # entry ramp.
    cages = np.concatenate(
        [np.radians([225.0, 223.3, 250.0]), rng.uniform(0, 2 * math.pi, count - 3)]
    )
    return loads, speeds, cages


def _assert_same_state(batch_step, single, tolerance, context):
    assert batch_step.converged and single.converged, context
    for name in (
        'displacement',
        'stiffness',
        'force_inner',
        'force_outer',
        'contact_angle_inner',
        'contact_angle_outer',
    ):
        a, b = getattr(batch_step, name), getattr(single, name)
        assert np.abs(a - b).max() <= tolerance * np.abs(b).max(), (context, name)
    np.testing.assert_array_equal(batch_step.defect_drop, single.defect_drop)  # pure geometry
    np.testing.assert_array_equal(batch_step.azimuth, single.azimuth)
    assert batch_step.load == single.load and batch_step.speed == single.speed
    assert batch_step.cage_angle == single.cage_angle
    assert batch_step.time == single.time or (
        math.isnan(batch_step.time) and math.isnan(single.time)
    )


def test_solve_batch_equals_warm_solves_at_each_steps_inputs():
    """Per-step loads and speeds (one at rest, balls on the defect) from one warm start = solve()
    from it.
    """
    model = _fig14_model()
    loads, speeds, cages = _monitor_like_steps(12, seed=3)
    initial = model.solve(PAPER_LOAD, 2000 * RPM, 0.4)
    batch = model.solve_batch(loads, speeds, cages, initial=initial)
    assert batch.all_converged and batch.load is None and math.isnan(batch.speed)
    assert batch.loads == tuple(loads) and np.array_equal(batch.speeds, speeds)
    # The same start and the same Newton iterates: the batch differs only by the rounding of its
    # batched products and solves (1e-9 relative leaves room for that, far below the tolerances).
    for index, step in enumerate(batch.steps()):
        single = model.solve(loads[index], speeds[index], cages[index], initial=initial)
        _assert_same_state(step, single, 1e-9, index)
        assert step.iterations == single.iterations, index
        frequencies = single.frequencies
        assert step.frequencies.bpfo == pytest.approx(frequencies.bpfo, rel=1e-12)
        assert step.frequencies.contact_angle == pytest.approx(
            frequencies.contact_angle, rel=1e-12
        )


def test_solve_batch_with_one_warm_start_per_step_equals_their_warm_solves():
    """Each step from its own start (monitors of one host solved together) = solve() from it.

    The starts are solutions at other loads, speeds and cage angles, so each
    step's start differs; with the same start the Newton iterates are the
    same (1e-9 relative: the rounding of the batched products, as above).
    """
    model = _fig14_model()
    loads, speeds, cages = _monitor_like_steps(6, seed=11)
    starts = [
        model.solve(load, speed, cage + 0.3)
        for load, speed, cage in zip(loads[::-1], speeds[::-1], cages, strict=True)
    ]
    batch = model.solve_batch(loads, speeds, cages, initial=starts)
    assert batch.all_converged
    for index, step in enumerate(batch.steps()):
        single = model.solve(loads[index], speeds[index], cages[index], initial=starts[index])
        _assert_same_state(step, single, 1e-9, index)
        assert step.iterations == single.iterations, index
    with pytest.raises(ValueError, match='one per cage angle'):
        model.solve_batch(loads, speeds, cages, initial=starts[:-1])


def test_solve_batch_without_initial_equals_cold_solves():
    """From the healthy guess (no initial) against cold solves: two starts, one solution to
    solver tolerance.

    The solver stops within 1e-11 m (a step) of the root, on deflections of
    ~1e-5 m; the stiffness, taken at the last evaluation, moves with
    delta^0.5, so two converged states can differ by ~1e-11/1e-5/2 = 5e-7 of
    it (1e-6 allows for that), their displacements and forces by far less.
    """
    model = _fig14_model()
    loads, speeds, cages = _monitor_like_steps(8, seed=5)
    batch = model.solve_batch(
        np.array([load.vector for load in loads]), speeds, cages
    )  # loads as (T, 5)
    assert batch.all_converged and batch.loads == tuple(loads)
    for index, step in enumerate(batch.steps()):
        cold = model.solve(loads[index], speeds[index], cages[index])
        _assert_same_state(step, cold, 1e-6, index)
        assert (
            np.abs(step.displacement - cold.displacement).max()
            < 1e-8 * np.abs(cold.displacement).max()
        )


def test_solve_batch_reports_a_step_that_does_not_converge():
    """A load without thrust in the middle of a batch: that step is retried, reported, not raised;
    the rest solve.
    """
    model = _fig14_model()
    loads, speeds, cages = _monitor_like_steps(6, seed=8)
    # A radial load without thrust at rest: no physical equilibrium (it needs Fz >= Fr
    # tan(alpha0)). Newton either does not converge or finds one with balls over the groove
    # shoulder (status OUTSIDE_MODEL, which the monitor rejects): no prediction either way.
    loads[4], speeds[4] = Load(fx=100.0), 0.0
    initial = model.solve(PAPER_LOAD, 2000 * RPM, 0.0)
    batch = model.solve_batch(loads, speeds, cages, initial=initial)
    predictions = [status is SolveStatus.CONVERGED for status in batch.status]
    assert predictions == [True, True, True, True, False, True]
    assert batch.status[4] in (SolveStatus.OUTSIDE_MODEL, SolveStatus.MAX_ITERATIONS)
    assert batch.iterations[4] > 0
    for index, step in enumerate(batch.steps()):
        single = model.solve(loads[index], speeds[index], cages[index], initial=initial)
        assert (step.status is SolveStatus.CONVERGED) == (single.status is SolveStatus.CONVERGED)
        if index != 4:
            _assert_same_state(step, single, 1e-9, index)


def test_solve_batch_of_one_load_and_speed_is_the_sweep():
    """Every step with the sweep's load and speed, no initial: the sweep's start and iterates,
    bit for bit.
    """
    model = _fig14_model()
    cages = np.radians(np.linspace(220.0, 252.0, 17))
    sweep = model.sweep(PAPER_LOAD, 2000 * RPM, cages)
    batch = model.solve_batch([PAPER_LOAD] * len(cages), np.full(len(cages), 2000 * RPM), cages)
    assert batch.load == sweep.load and batch.speed == sweep.speed
    for name in (
        'displacement',
        'stiffness',
        'ball_state',
        'force_inner',
        'contact_angle_outer',
        'iterations',
        'time',
        'frequencies',
        'loaded_contact_angle',
    ):
        np.testing.assert_array_equal(getattr(batch, name), getattr(sweep, name), err_msg=name)


def test_sweep_steps_are_its_step_views():
    sweep = _fig14_model().sweep(PAPER_LOAD, 2000 * RPM, np.radians([224.0, 225.0, 300.0]))
    for index, solution in enumerate(sweep.steps()):
        view = sweep.step(index)
        for name in ('displacement', 'stiffness', 'ball_state', 'force_inner', 'defect_drop'):
            np.testing.assert_array_equal(getattr(solution, name), getattr(view, name))
        for name in (
            'converged',
            'iterations',
            'residual_norm',
            'cage_angle',
            'time',
            'load',
            'speed',
            'frequencies',
            'loaded_contact_angle',
            'options',
        ):
            assert getattr(solution, name) == getattr(view, name), name
        # Both fill the frozen instances' dicts directly: every field is there, as the
        # dataclass's own __init__ (through dataclasses.replace) sets it.
        rebuilt = dataclasses.replace(view)
        assert view.__dict__.keys() == rebuilt.__dict__.keys() == solution.__dict__.keys()
        for field in dataclasses.fields(rebuilt):
            value, expected = getattr(view, field.name), getattr(rebuilt, field.name)
            if isinstance(expected, np.ndarray):
                np.testing.assert_array_equal(value, expected, err_msg=field.name)
            else:
                assert value == expected and type(value) is type(expected), field.name


def test_solve_batch_rejects_inputs_without_one_value_per_step(b218_model):
    model = b218_model
    with pytest.raises(ValueError, match='one value per cage angle'):
        model.solve_batch([PAPER_LOAD] * 2, [0.0, 0.0, 0.0], [0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match='loads must have one value per cage angle'):
        model.solve_batch([PAPER_LOAD] * 2, 0.0, [0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match=r'shape \(T, 5\)'):
        model.solve_batch(np.zeros((3, 4)), 0.0, [0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match='single Load'):
        model.solve_batch(PAPER_LOAD, 0.0, [0.0])
    with pytest.raises(ValueError, match='load fz must be a finite number'):
        model.solve_batch(np.array([[0.0, 0.0, np.nan, 0.0, 0.0]]), 0.0, [0.0])
    with pytest.raises(ValueError, match='non-empty'):
        model.solve_batch([], 0.0, [])


def test_load_of_floats_is_the_checked_load():
    """Load.of_floats (unchecked, for the monitor's load topic) builds the same frozen Load."""
    fast, checked = (
        Load.of_floats(1.5, -2.0, 300.0, 0.25, -4.0),
        Load(1.5, -2.0, 300.0, 0.25, -4.0),
    )
    assert fast == checked and hash(fast) == hash(checked) and repr(fast) == repr(checked)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.fx = 0.0
