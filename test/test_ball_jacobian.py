"""The analytic ball Jacobian against its complex-step reference, and the solver's fast paths.

acbb_ros.model.ball_equations differentiates the per-ball equations by hand; the
complex-step route differentiates the same equations (written once, with the
kinematics of eq. 21 as printed in docs/model.md §6) exactly to rounding. They must agree to
rounding; 1e-9 of each block's largest entry leaves a wide margin over the
~1e-13 seen, and is far below anything a missing term (a slope of K_Hertz,
F_c or M_g: 1e-4 to 1e-1 of a block) would give.
"""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from acbb_ros.model import hertz
from acbb_ros.model.ball_equations import BallLinearisation
from acbb_ros.model.bearing import load_bearing, read_yaml
from acbb_ros.model.defect import defect_from_mapping
from acbb_ros.model.kinematics import (
    defect_frequencies,
    defect_frequency_table,
    outer_control_orbit,
    outer_control_speeds,
)
from acbb_ros.model.options import ModelOptions
from acbb_ros.paths import config_dir
from acbb_ros.model.solver import BearingModel, Load, Sweep, _to_grooves
from acbb_ros.units import RPM

PAPER_LOAD = Load(fx=200.0, fy=200.0, fz=1000.0)
JACOBIAN_TOLERANCE = 1e-9


def _fig14_defect():
    return defect_from_mapping(read_yaml(config_dir() / 'defects' / 'fig14.yaml'))


def _state(model, speed, load=PAPER_LOAD, cage=0.05, spread=1e-7, seed=0):
    """Ball centres X and grooves A (2, 1, N) near the equilibrium, randomly displaced by
    ``spread`` [m].
    """
    s = model.solve(load, speed, cage)
    assert s.converged
    geometry = model._geometry(s.azimuth[None])
    grooves = geometry.offsets(1.0) + _to_grooves(geometry.maps, s.displacement[None])
    x = s.ball_state[None, :, :2].transpose(2, 0, 1)
    x = x + np.random.default_rng(seed).normal(0.0, spread, x.shape)
    return x, grooves


def _assert_same_linearisation(analytic, reference):
    for name in BallLinearisation._fields:
        a, b = getattr(analytic, name), getattr(reference, name)
        scale = np.abs(b).max()
        assert np.abs(a - b).max() <= JACOBIAN_TOLERANCE * scale, name


@pytest.mark.parametrize('rpm', [0, 2000, 10000])
@pytest.mark.parametrize(
    'options',
    [
        ModelOptions(),
        ModelOptions(gyro_sign=-1, include_zp=False),
        ModelOptions(gyro_sign=0),
        ModelOptions(hertz='brewe_hamrock_1977'),
    ],
)
@pytest.mark.parametrize('name', ['b218', 'fag_b7014ac', 'rpf7039'])
def test_analytic_jacobian_equals_complex_step(name, options, rpm):
    model = BearingModel(load_bearing(name), options=options)
    x, grooves = _state(model, rpm * RPM)
    omega_sq = (rpm * RPM) ** 2
    _assert_same_linearisation(
        model._balls.linearise(x, grooves, omega_sq),
        model._balls.linearise_complex_step(x, grooves, omega_sq),
    )


def test_analytic_jacobian_with_open_contacts(b218_model):
    """Balls pulled apart by 2 um: the weak open-contact spring is differentiated alike."""
    model = b218_model
    x, grooves = _state(model, 2000 * RPM)
    normal = x / np.hypot(x[0], x[1])
    x_open = x - 4e-6 * normal  # away from the outer race, towards the inner
    for state in (x_open, x + 2e-6 * normal):
        analytic = model._balls.linearise(state, grooves, (2000 * RPM) ** 2)
        assert (analytic.deflection <= 0).any()
        _assert_same_linearisation(
            analytic, model._balls.linearise_complex_step(state, grooves, (2000 * RPM) ** 2)
        )


@settings(max_examples=30, deadline=None)
@given(
    spread=st.floats(1e-9, 2e-6),
    seed=st.integers(0, 1000),
    rpm=st.floats(0.0, 15000.0),
    gyro=st.sampled_from([1, 0, -1]),
)
def test_analytic_jacobian_equals_complex_step_anywhere_near_equilibrium(spread, seed, rpm, gyro):
    model = _B218_MODELS[gyro]
    x, grooves = _B218_STATE
    x = x + np.random.default_rng(seed).normal(0.0, spread, x.shape)
    omega_sq = (rpm * RPM) ** 2
    _assert_same_linearisation(
        model._balls.linearise(x, grooves, omega_sq),
        model._balls.linearise_complex_step(x, grooves, omega_sq),
    )


_B218_MODELS = {
    sign: BearingModel(load_bearing('b218'), options=ModelOptions(gyro_sign=sign))
    for sign in (1, 0, -1)
}
_B218_STATE = _state(_B218_MODELS[1], 2000 * RPM, spread=0.0)


def test_residual_only_evaluation_matches(b218_model):
    """BallEquations.residual (for checking a state) gives the values of linearise and terms."""
    model = b218_model
    x, grooves = _state(model, 6000 * RPM)
    omega_sq = (6000 * RPM) ** 2
    residual, reaction, deflection, load, normal = model._balls.residual(x, grooves, omega_sq)
    full = model._balls.linearise(x, grooves, omega_sq)
    reference = model._balls.terms(x, grooves, omega_sq)
    # Forces of ~100 N: the routes round differently (hypot vs sqrt, the K series
    # summed in another order, the two kinematic forms): ~1e-12 N, ~1e-13 relative.
    np.testing.assert_allclose(residual, full.residual, rtol=0, atol=1e-9)
    np.testing.assert_allclose(residual, reference[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(reaction, reference[1], rtol=1e-12)
    np.testing.assert_array_equal(deflection, full.deflection)
    np.testing.assert_allclose(load, full.load, rtol=1e-13)
    np.testing.assert_allclose(normal, full.normal, rtol=1e-15)


def test_kinematics_closed_form():
    """omega_R omega_m sin(beta) = -omega^2 o^2 sin(a_o)/gamma' (outer control), and do/da by
    complex step.
    """
    h = 1e-30
    for ai, ao, g in [(0.8, 0.6, 0.2), (0.45, 0.42, 0.1), (1.2, 0.3, 0.25), (0.7, 0.7, 1e-3)]:
        ci, si, co, so = math.cos(ai), math.sin(ai), math.cos(ao), math.sin(ao)
        orbit, spin, sin_pitch = outer_control_speeds(ci, si, co, so, g)
        o, o_i, o_o = outer_control_orbit(ci, si, co, so, g)
        assert o == pytest.approx(orbit, rel=1e-14)
        assert spin * orbit * sin_pitch == pytest.approx(-(orbit**2) * so / g, rel=1e-13)
        di = outer_control_orbit(np.cos(ai + 1j * h), np.sin(ai + 1j * h), co, so, g)[0].imag / h
        do = outer_control_orbit(ci, si, np.cos(ao + 1j * h), np.sin(ao + 1j * h), g)[0].imag / h
        assert o_i == pytest.approx(di, rel=1e-13)
        assert o_o == pytest.approx(do, rel=1e-13, abs=1e-15)


@pytest.mark.parametrize('shape', [(2, 1, 16), (2, 3600, 16)])  # the matrix and the Horner paths
def test_stacked_contact_tables(b218, shape):
    bearing = b218
    inner, outer = (
        hertz.ContactStiffnessTable(bearing, 'inner'),
        hertz.ContactStiffnessTable(bearing, 'outer'),
    )
    pair = hertz.ContactTablePair(inner, outer)
    c = np.random.default_rng(3).uniform(0.05, 1.0, shape)
    value, slope = pair.value_and_slope(c)
    h = 1e-30
    for k, table in enumerate((inner, outer)):
        # The same series, summed in another order: rounding only.
        np.testing.assert_allclose(value[k], table(c[k]), rtol=1e-13)
        np.testing.assert_allclose(slope[k], table(c[k] + 1j * h).imag / h, rtol=1e-12)
    np.testing.assert_allclose(pair.value(c), value, rtol=1e-15)


def test_solver_on_complex_step_reference_gives_the_same_solution(b218):
    """The whole solve on the complex-step Jacobian: same state and stiffness (§11 C4 level)."""
    bearing, defect = b218, _fig14_defect()
    analytic = BearingModel(bearing, defect)
    reference = BearingModel(bearing, defect, jacobian='complex_step')
    for cage in (0.05, math.radians(270.3)):
        a = analytic.solve(PAPER_LOAD, 2000 * RPM, cage)
        b = reference.solve(PAPER_LOAD, 2000 * RPM, cage)
        assert a.converged and b.converged
        # Both converge to the tolerances (1e-11 m): states agree far below them.
        np.testing.assert_allclose(a.displacement, b.displacement, rtol=1e-9, atol=1e-15)
        assert np.abs(a.stiffness - b.stiffness).max() < 1e-7 * np.abs(b.stiffness).max()


def test_unknown_jacobian_route_is_rejected(b218):
    with pytest.raises(ValueError, match='jacobian'):
        BearingModel(b218, jacobian='finite_difference')


def test_placement_keeps_guessed_deflections(b218_model):
    """place(): balls whose grooves moved far keep their deflections; the others keep X."""
    model = b218_model
    s = model.solve(PAPER_LOAD, 2000 * RPM)
    geometry = model._geometry(s.azimuth[None])
    grooves = geometry.offsets(1.0) + _to_grooves(geometry.maps, s.displacement[None])
    x = s.ball_state[None, :, :2].transpose(2, 0, 1)
    deflection = s.ball_state[None, :, 2:].transpose(2, 0, 1)
    moved = grooves.copy()
    moved[0, 0, 3] -= 30e-6  # a 30 um defect drop under ball 3
    moved[0, 0, 5] -= 1e-10  # a tiny change under ball 5
    placed = model._balls.place(x, deflection, moved)
    rho_o = np.hypot(placed[0], placed[1])
    rho_i = np.hypot(moved[0] - placed[0], moved[1] - placed[1])
    assert rho_o[0, 3] - model._outer_free == pytest.approx(deflection[1, 0, 3], abs=1e-15)
    assert rho_i[0, 3] - model._inner_free == pytest.approx(deflection[0, 0, 3], abs=1e-15)
    untouched = np.arange(16) != 3
    np.testing.assert_array_equal(placed[:, :, untouched], x[:, :, untouched])


def test_single_solve_is_the_one_step_sweep(b218):
    """solve() builds its Solution directly; it must equal Sweep.step(0) of the same state, types
    included.
    """
    model = BearingModel(b218, _fig14_defect())
    for cage in (0.1, math.radians(270.5)):
        s = model.solve(PAPER_LOAD, 2000 * RPM, cage)
        geometry = model._geometry(s.azimuth[None])
        ring, balls = s.displacement[None].copy(), s.ball_state[None].copy()
        status = model._newton(PAPER_LOAD.vector, 2000 * RPM, geometry, ring, balls)
        direct = model._solution(PAPER_LOAD, 2000 * RPM, cage, geometry, ring, balls, status)
        swept = model._package(
            PAPER_LOAD, 2000 * RPM, np.array([cage]), geometry, ring, balls, status
        )
        assert isinstance(swept, Sweep)
        expected = swept.step(0)
        for field in dataclasses.fields(direct):
            a, b = getattr(direct, field.name), getattr(expected, field.name)
            assert type(a) is type(b), field.name
            if isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b)
            else:
                assert a == b, field.name


def test_reported_contacts_follow_from_the_ball_state(b218):
    """Angles and loads reported from the last evaluation equal those computed from ball_state."""
    model = BearingModel(b218, _fig14_defect())
    sweep = model.sweep(PAPER_LOAD, 2000 * RPM, np.radians(np.arange(0, 360, 2.5)))
    geometry = model._geometry(sweep.azimuth)
    grooves = geometry.offsets(1.0) + _to_grooves(geometry.maps, sweep.displacement)
    angles, loads = model._balls.contact_state(
        sweep.ball_state[..., :2].transpose(2, 0, 1),
        sweep.ball_state[..., 2:].transpose(2, 0, 1),
        grooves,
    )
    # The same quantities by two roundings (n = w/rho then atan2, K summed two ways).
    np.testing.assert_allclose(sweep.contact_angle_inner, angles[0], rtol=1e-13)
    np.testing.assert_allclose(sweep.contact_angle_outer, angles[1], rtol=1e-13)
    np.testing.assert_allclose(sweep.force_inner, loads[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sweep.force_outer, loads[1], rtol=1e-12, atol=1e-12)


def test_frequency_table_matches_defect_frequencies(b218):
    bearing = b218
    angles = np.linspace(0.3, 0.9, 7)
    expected = np.stack(defect_frequencies(bearing, 2000 * RPM, angles).as_tuple(), -1)
    np.testing.assert_array_equal(defect_frequency_table(bearing, 2000 * RPM, angles), expected)


def test_warm_start_interpolation(b218_model):
    """Cubic interpolation of the previous ball states over azimuth: exact at the same azimuths,
    exact for cubic trends in the ball index, and periodic."""
    model = b218_model
    s = model.solve(PAPER_LOAD, 2000 * RPM, 0.3)
    same = model._warm_balls(s, s.azimuth[None])
    np.testing.assert_allclose(same[0], s.ball_state, rtol=1e-14, atol=1e-20)
    pitch = 2 * np.pi / 16
    shifted = model._warm_balls(s, s.azimuth[None] + 3 * pitch)  # a whole number of pitches
    np.testing.assert_allclose(
        shifted[0], np.roll(s.ball_state, -3, axis=0), rtol=1e-13, atol=1e-20
    )

    class Previous:  # states that are a cubic in the ball index (no wrap used)
        azimuth = s.azimuth
        ball_state = np.stack([np.arange(16.0) ** p for p in range(4)], -1)

    between = model._warm_balls(Previous, (s.azimuth + 0.37 * pitch)[None])[0]
    j = np.arange(16.0) + 0.37
    interior = slice(1, 14)  # nodes j-1 .. j+2 inside 0..15
    np.testing.assert_allclose(
        between[interior], np.stack([j**p for p in range(4)], -1)[interior], rtol=1e-12
    )
