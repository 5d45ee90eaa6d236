"""The compiled Newton kernel against the numpy code it transcribes (acbb_ros.model.kernel).

Two levels:

* every stage (linearisation, both condensations, the ring solve, the residual-only
  check) on the same random states, to rounding: the C code evaluates the same formulas
  in nearly the same order; what differs is the order of a few sums (BLAS in numpy's
  matrix products) and the Hertz series (Horner's rule there, numpy's product with the
  powers of t for small batches). That is a few ulps of the largest term of a field;
  ``ROUNDING`` = 1e-12 of the field's largest magnitude leaves a factor > 100 for the
  accumulation over 16 balls and 5x5 products and is far below anything the solver
  resolves (its relative force tolerance is 1e-10);
* whole solves (solve, solve_batch, sweep with and without a reference): the same
  statuses and iteration counts, states within the solver's tolerances.

The states cover closed and open contacts, zero speed (balls with room), defect drops,
angular-contact and deep-groove bearings, the gyroscopic options and per-step loads and
speeds. Every test runs the compiled kernel; the library must be built (tools/setup-env).
"""

import pickle
import shutil
import warnings

import numpy as np
import pytest

from acbb_ros.model import kernel as kernel_module
from acbb_ros.model.bearing import load_bearing
from acbb_ros.model.defect import load_defect
from acbb_ros.model.lapack import dgesv
from acbb_ros.model.options import ModelOptions
from acbb_ros.model.solver import (
    LENGTH_TOLERANCE,
    RING_MATRIX_RIDGE,
    TILT_TOLERANCE,
    BearingModel,
    Load,
    _condense,
    _condense_balls,
    _to_grooves,
    _to_ring_pair,
)
from acbb_ros.units import RPM

#: Agreement of two evaluations of one formula: of the field's largest magnitude (module doc).
ROUNDING = 1e-12
#: Whole solves: both stop within the tolerances of the same root, after the same steps (up
#: to rounding), so their states agree far closer than the tolerance; one tolerance is
#: the bound a different last step could make (a state is accepted within it).
STATE_LENGTH = LENGTH_TOLERANCE  # [m]
STATE_TILT = TILT_TOLERANCE  # [rad]
#: Stiffness: the Newton matrix at states within a tolerance of each other; the Hertz
#: stiffness changes by ~1.5 dx / delta ~ 1e-11 / 1e-6 between them: 1e-5 relative margin.
STIFFNESS_RELATIVE = 1e-5


def _bearings():
    b218 = load_bearing('b218')
    return {
        'b218 fig14': BearingModel(b218, load_defect('fig14'), kernel='compiled'),
        'b218 gyro -1, closed-form Hertz': BearingModel(
            b218,
            load_defect('fig14'),
            ModelOptions(gyro_sign=-1, hertz='hamrock_brewe_1983'),
            kernel='compiled',
        ),
        '6205 deep groove': BearingModel(load_bearing('6205'), None, kernel='compiled'),
    }


MODELS = _bearings()
LOADS = {
    'b218 fig14': Load(fx=200.0, fy=200.0, fz=1000.0),
    'b218 gyro -1, closed-form Hertz': Load(fx=500.0, fz=2000.0, mx=5.0),
    '6205 deep groove': Load(fx=800.0, fz=100.0),
}


def _numpy_twin(model):
    return BearingModel(
        model.bearing, model.defect, model.options, jacobian=model.jacobian, kernel='numpy'
    )


def _close(actual, expected, scale=None, what=''):
    """Elementwise within ROUNDING of the field's largest magnitude (NaN where NaN)."""
    expected = np.asarray(expected)
    scale = np.nanmax(np.abs(expected)) if scale is None else scale
    np.testing.assert_allclose(actual, expected, rtol=0, atol=ROUNDING * scale, err_msg=what)


def _random_states(model, load, speed, rng, batch=24, spread=2e-6):
    """Ball centres and grooves (2, B, N) around solved states, some far off (open contacts).

    The cage angles cover the defect (drops) where the model has one.
    """
    centre = model.defect.center_azimuth if model.defect is not None else 0.0
    cage = centre + rng.uniform(-0.2, 0.2, batch)
    sweep = _numpy_twin(model).sweep(load, speed, np.sort(cage))
    assert sweep.all_converged
    geometry = model._geometry(model.ball_azimuths(sweep.cage_angle))
    ring = sweep.displacement + rng.normal(0, 1, (batch, 5)) * ([spread] * 3 + [spread * 30] * 2)
    grooves = geometry.offsets(1.0) + _to_grooves(geometry.maps, ring)
    x = sweep.ball_state[..., :2].transpose(2, 0, 1).copy()
    x += rng.normal(0, spread, x.shape)
    # A few balls pulled well inwards and outwards: one or both contacts open, or crushed.
    pulled = rng.random(x.shape[1:]) < 0.15
    x[:, pulled] *= 1 + rng.choice([-0.5, 0.5], pulled.sum()) * 0.01
    return x, grooves, geometry, ring, sweep


@pytest.fixture(scope='module')
def rng():
    return np.random.default_rng(20261215)


def test_the_library_is_built_and_loads():
    library, reason = kernel_module.load_library()
    assert library is not None, reason
    assert kernel_module.resolve('compiled') == 'compiled'
    for model in MODELS.values():
        assert model.kernel == 'compiled' and model._kernel is not None


@pytest.mark.parametrize('name', MODELS)
@pytest.mark.parametrize('speed_rpm', [0.0, 2000.0, 'per step'])
def test_linearisation_condensation_and_residual_agree_to_rounding(name, speed_rpm, rng):
    model = MODELS[name]
    x, grooves, geometry, _, _ = _random_states(model, LOADS[name], 1500 * RPM, rng)
    batch = x.shape[1]
    if speed_rpm == 'per step':  # (B, 1) as the solver's per-step speeds; some at rest
        omega_sq = (rng.uniform(0, 3000, (batch, 1)) * RPM) ** 2
        omega_sq[::5] = 0.0
    else:
        omega_sq = float(speed_rpm * RPM) ** 2
    closed = np.minimum.reduce(
        np.stack([np.hypot(*(grooves - x)), np.hypot(*x)]) - model._balls.free.reshape(2, 1, 1)
    )
    assert (closed <= 0).any() and (closed > 0).any()  # both kinds of ball are covered
    balls = model._balls
    expected = balls.linearise(x, grooves, omega_sq)
    actual = model._kernel.linearise(x, grooves, omega_sq)
    force = np.abs(expected.load).max()
    for field in expected._fields:
        _close(getattr(actual, field), getattr(expected, field), what=field)
    _close(actual.residual, expected.residual, force, 'residual')
    # The condensation (resting: the zero-speed rule for singular balls), on the same input.
    for resting in (False, True):
        for value, reference, field in zip(
            model._kernel.condense_balls(expected, resting),
            _condense_balls(expected, resting),
            ('w_g', 'm_a', 'stiffness', 'reduced reaction'),
            strict=True,
        ):
            _close(value, reference, what=field)
    # The ring condensation: sum_j T_j S_j T_j^T and sum_j T_j r_j of both reaction fields.
    _, _, stiffness, reduced = _condense_balls(expected)
    k, total, rhs = model._kernel.condense_ring(
        geometry.maps, stiffness, expected.reaction, reduced
    )
    total_expected, rhs_expected = _to_ring_pair(geometry.maps, expected.reaction, reduced)
    _close(k, _condense(geometry.maps, stiffness), what='k')
    _close(total, total_expected, what='total')
    _close(rhs, rhs_expected, what='rhs')
    # The residual-only evaluation (BallEquations.residual / _verify_step).
    for value, reference, field in zip(
        model._kernel.residual(x, grooves, omega_sq),
        balls.residual(x, grooves, omega_sq),
        ('residual', 'reaction', 'deflection', 'load', 'normal'),
        strict=True,
    ):
        _close(value, reference, force if field == 'residual' else None, field)


def test_ring_solve_is_the_ridge_regularised_lu_solve(rng):
    model = MODELS['b218 fig14']
    x, grooves, geometry, _, _ = _random_states(model, LOADS['b218 fig14'], 2000 * RPM, rng)
    lin = model._balls.linearise(x, grooves, (2000 * RPM) ** 2)
    _, _, stiffness, reduced = _condense_balls(lin)
    k = _condense(geometry.maps, stiffness)
    rhs = rng.normal(0, 100, (len(k), 5))
    k[3] = 0.0  # singular: a NaN step, as _solve_ring gives
    du = model._kernel.solve_ring(k, rhs, RING_MATRIX_RIDGE)
    assert np.isnan(du[3]).all()
    good = np.arange(len(k)) != 3
    scale = np.abs(np.diagonal(k, axis1=1, axis2=2)).max(-1)
    matrix = k + scale[:, None, None] * RING_MATRIX_RIDGE * np.eye(5)
    expected = np.linalg.solve(matrix[good], rhs[good][..., None])[..., 0]
    # The matrices mix N/m and N m/rad (condition ~1e6): compare the residuals of the
    # solves, which LU with partial pivoting makes a few ulps of |A| |x|.
    residual = np.einsum('bij,bj->bi', matrix[good], du[good]) - rhs[good]
    bound = np.abs(matrix[good]).max((1, 2)) * np.abs(du[good]).max(1)
    assert (np.abs(residual).max(1) <= ROUNDING * bound).all()
    np.testing.assert_allclose(du[good], expected, rtol=1e-9, atol=0)


def test_table_inverse_is_numpys_inverse_to_rounding(rng):
    # The phase table's compliance (_build_phase_table): the reference's Newton matrices
    # inverted, a singular one (free DOFs) giving zeros as numpy's per-matrix fallback does.
    model = MODELS['b218 fig14']
    load = LOADS['b218 fig14']
    pitch = 2 * np.pi / model.bearing.ball_count
    sweep = model.sweep(load, 2000 * RPM, pitch * np.arange(40) / 40)
    stiffness = sweep.stiffness.copy()
    stiffness[7] = 0.0
    stiffness[11, 2] = stiffness[11, 3] * 2.0  # rows dependent: an exactly zero pivot
    stiffness[11, :, 2] = stiffness[11, :, 3] * 2.0
    stiffness[11, 2, 2] = stiffness[11, 3, 3] * 4.0
    inverse = model._kernel.invert(stiffness)
    good = np.ones(len(stiffness), bool)
    good[[7, 11]] = False
    assert not inverse[~good].any()
    for singular in stiffness[~good]:  # as LAPACK finds them
        assert dgesv(singular, np.eye(5))[3] != 0
    expected = np.linalg.inv(stiffness[good])
    # The matrices mix N/m and N m/rad (condition ~1e6): LU makes K X - I a few ulps of
    # |K| |X| (as in the ring solve above), and X agrees with LAPACK's to ~1e-10 relative.
    residual = stiffness[good] @ inverse[good] - np.eye(5)
    bound = np.abs(stiffness[good]).max((1, 2)) * np.abs(inverse[good]).max((1, 2))
    assert (np.abs(residual).max((1, 2)) <= ROUNDING * bound).all()
    for got, want in zip(inverse[good], expected, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())
    # And the table of a sweep holds what numpy's table does.
    twin = _numpy_twin(model)
    reference = twin.sweep(load, 2000 * RPM, pitch * np.arange(120) / 120)
    compiled, numpy_table = model._build_phase_table(reference), twin._build_phase_table(reference)
    for got, want in zip(compiled.compliance, numpy_table.compliance, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


def _assert_same_solutions(compiled, reference, exact_iterations=True):
    assert [s.value for s in compiled.status] == [s.value for s in reference.status]
    if exact_iterations:
        np.testing.assert_array_equal(compiled.iterations, reference.iterations)
    ok = np.asarray(compiled.converged)
    assert ok.any()
    np.testing.assert_allclose(
        compiled.displacement[ok, :3], reference.displacement[ok, :3], rtol=0, atol=STATE_LENGTH
    )
    np.testing.assert_allclose(
        compiled.displacement[ok, 3:], reference.displacement[ok, 3:], rtol=0, atol=STATE_TILT
    )
    np.testing.assert_allclose(
        compiled.ball_state[ok], reference.ball_state[ok], rtol=0, atol=STATE_LENGTH
    )
    scale = np.abs(reference.force_inner[ok]).max()
    # Loads: the Hertz stiffness (~1e8 N/m) times the state tolerance.
    for field in ('force_inner', 'force_outer'):
        # An open contact carries exactly nothing in both (not the weak spring's force).
        np.testing.assert_array_equal(
            getattr(compiled, field)[ok] == 0, getattr(reference, field)[ok] == 0
        )
        assert (getattr(compiled, field)[ok] >= 0).all()
        np.testing.assert_allclose(
            getattr(compiled, field)[ok],
            getattr(reference, field)[ok],
            rtol=1e-6,
            atol=1e-6 * scale,
        )
    stiffness = np.abs(reference.stiffness[ok]).max()
    np.testing.assert_allclose(
        compiled.stiffness[ok],
        reference.stiffness[ok],
        rtol=STIFFNESS_RELATIVE,
        atol=STIFFNESS_RELATIVE * stiffness,
    )
    assert compiled.free_dofs.tolist() == reference.free_dofs.tolist()
    if compiled.ball_sensitivity is not None:
        finite = np.isfinite(reference.ball_sensitivity)
        np.testing.assert_array_equal(np.isfinite(compiled.ball_sensitivity), finite)
        np.testing.assert_allclose(
            compiled.ball_sensitivity[finite], reference.ball_sensitivity[finite], atol=1e-6
        )


@pytest.mark.parametrize('name', MODELS)
def test_solve_agrees_with_numpy_cold_and_warm(name):
    model = MODELS[name]
    twin = _numpy_twin(model)
    load = LOADS[name]
    for speed in (0.0, 2500 * RPM):
        cold = model.solve(load, speed, 0.3)
        cold_reference = twin.solve(load, speed, 0.3)
        assert cold.status == cold_reference.status and cold.converged
        assert cold.iterations == cold_reference.iterations
        np.testing.assert_allclose(
            cold.displacement[:3], cold_reference.displacement[:3], atol=STATE_LENGTH
        )
        np.testing.assert_allclose(cold.ball_state, cold_reference.ball_state, atol=STATE_LENGTH)
        warm = model.solve(load, speed, 0.31, initial=cold)
        warm_reference = twin.solve(load, speed, 0.31, initial=cold_reference)
        assert warm.iterations == warm_reference.iterations
        np.testing.assert_allclose(warm.ball_state, warm_reference.ball_state, atol=STATE_LENGTH)


@pytest.mark.parametrize('name', MODELS)
def test_solve_batch_with_per_step_loads_and_speeds_agrees_with_numpy(name, rng):
    model = MODELS[name]
    twin = _numpy_twin(model)
    base = LOADS[name].vector
    count = 40
    loads = base * rng.uniform(0.6, 1.4, (count, 1))
    loads[7] = 0.0  # an idle step: its ring is pinned at u = 0
    speeds = rng.uniform(500, 3000, count) * RPM
    speeds[::9] = 0.0  # steps at rest: balls with room
    centre = model.defect.center_azimuth if model.defect is not None else 0.0
    cage = centre + rng.uniform(-0.3, 0.3, count)  # balls over the defect
    initial = twin.solve(LOADS[name], 1500 * RPM, 0.0)
    compiled = model.solve_batch(loads, speeds, cage, initial=initial)
    reference = twin.solve_batch(loads, speeds, cage, initial=initial)
    _assert_same_solutions(compiled, reference)
    assert (compiled.defect_drop > 0).any() or model.defect is None


@pytest.mark.parametrize('name', ['b218 fig14', 'b218 gyro -1, closed-form Hertz'])
def test_sweep_with_and_without_reference_agrees_with_numpy(name, rng):
    model = MODELS[name]
    twin = _numpy_twin(model)
    load = LOADS[name]
    pitch = 2 * np.pi / model.bearing.ball_count
    cage = model.defect.center_azimuth - pitch / 2 + pitch * np.arange(120) / 120
    compiled = model.sweep(load, 2000 * RPM, cage)
    reference = twin.sweep(load, 2000 * RPM, cage)
    _assert_same_solutions(compiled, reference)
    # From that sweep as the reference (a signature's): a nearby load, and solve_batch too.
    nearby = Load(**{k: v * 1.05 for k, v in load.as_dict().items()})
    compiled_next = model.sweep(nearby, 2100 * RPM, cage, reference=compiled)
    reference_next = twin.sweep(nearby, 2100 * RPM, cage, reference=reference)
    _assert_same_solutions(compiled_next, reference_next)
    steps = rng.uniform(0, 2 * np.pi, 30)
    loads = [
        Load(**{k: v * f for k, v in load.as_dict().items()}) for f in rng.uniform(0.9, 1.1, 30)
    ]
    batch = model.solve_batch(loads, 2000 * RPM, steps, reference=compiled)
    batch_reference = twin.solve_batch(loads, 2000 * RPM, steps, reference=reference)
    _assert_same_solutions(batch, batch_reference)


def test_reference_start_agrees_with_numpy_to_rounding(rng):
    # BearingModel._phase_start: the phase table's interpolation, the linear load step and
    # the anchor's correction, compiled (acbb_phase_start) and in numpy, for steps at cage
    # angles of any sign and turn (ball slots wrap), with and without an anchor, with
    # per-step loads, one load, and the reference's own load (no load step).
    model = MODELS['b218 fig14']
    twin = _numpy_twin(model)
    load = LOADS['b218 fig14']
    pitch = 2 * np.pi / model.bearing.ball_count
    cage = model.defect.center_azimuth - pitch / 2 + pitch * np.arange(120) / 120
    reference = twin.sweep(load, 2000 * RPM, cage)
    model._tables = twin._tables = ()  # this reference's table only (none kept nearer)
    assert model._phase_table(reference) is not None  # usable (PHASE_TABLE_MAX_GAP)
    steps = rng.uniform(-20, 20, 60)
    geometry = model._geometry(model.ball_azimuths(steps))
    loads = load.vector * rng.uniform(0.8, 1.2, (60, 1))
    anchor = twin.solve(Load(*loads[0]), 2000 * RPM, steps[0])
    for anchor_given in (None, anchor):
        for step_loads in (loads, loads[3], load.vector):
            ring, balls = model._phase_start(reference, steps, step_loads, geometry, anchor_given)
            ring_expected, balls_expected = twin._phase_start(
                reference, steps, step_loads, geometry, anchor_given
            )
            assert ring.shape == ring_expected.shape and balls.shape == balls_expected.shape
            # Lengths of ~1e-4 m, sums of a few terms in another order: a few ulps.
            _close(ring[:, :3], ring_expected[:, :3], what='ring translation')
            _close(ring[:, 3:], ring_expected[:, 3:], what='ring tilt')
            _close(balls[..., :2], balls_expected[..., :2], what='ball centres')
            # Deflections: differences of lengths ~1e-3 m (rho - free): to 1e-12 of those.
            _close(
                balls[..., 2:], balls_expected[..., 2:], model.bearing.ball_diameter, 'deflection'
            )


def test_reports_the_same_failures_as_numpy():
    model = MODELS['b218 fig14']
    twin = _numpy_twin(model)
    # A radial load with no thrust: no equilibrium an angular-contact bearing can reach.
    for load in (Load(fx=5000.0), Load(fz=-1000.0)):
        compiled, reference = model.solve(load, 0.0), twin.solve(load, 0.0)
        assert compiled.status == reference.status and not compiled.converged
        assert compiled.iterations == reference.iterations


def test_array_addresses_are_those_numpy_gives():
    # kernel._address takes them by the buffer protocol, falling back for what exports none.
    assert kernel_module.load_library()[0] is not None  # (it sets _address's helpers)
    base = np.arange(40.0)
    read_only = np.arange(8.0)
    read_only.setflags(write=False)
    arrays = [base, base[8:], base.reshape(5, 8)[2:], read_only, np.empty(0), np.zeros(3, np.int8)]
    arrays.append(np.frombuffer(bytes(16)))  # read-only memory
    for array in arrays:
        assert kernel_module._address(array) == array.ctypes.data


def test_a_model_with_the_kernel_pickles():
    model = MODELS['b218 fig14']
    copy = pickle.loads(pickle.dumps(model))
    assert copy.kernel == 'compiled'
    load = LOADS['b218 fig14']
    np.testing.assert_array_equal(
        copy.solve(load, 2000 * RPM).displacement, model.solve(load, 2000 * RPM).displacement
    )


# --- the choice and the fallback --------------------------------------------------------------
def test_the_environment_variable_replaces_auto(monkeypatch):
    monkeypatch.setenv(kernel_module.ENVIRONMENT_VARIABLE, 'numpy')
    assert kernel_module.resolve('auto') == 'numpy'
    assert kernel_module.resolve('compiled') == 'compiled'  # an explicit choice wins
    model = BearingModel(load_bearing('b218'))
    assert model.kernel == 'numpy' and model._kernel is None
    monkeypatch.setenv(kernel_module.ENVIRONMENT_VARIABLE, 'fast')
    with pytest.raises(ValueError, match='ACBB_KERNEL'):
        kernel_module.resolve('auto')
    with pytest.raises(ValueError, match='kernel must be one of'):
        BearingModel(load_bearing('b218'), kernel='fortran')
    with pytest.raises(ValueError, match='analytic Jacobian only'):
        BearingModel(load_bearing('b218'), jacobian='complex_step', kernel='compiled')
    monkeypatch.delenv(kernel_module.ENVIRONMENT_VARIABLE)
    assert BearingModel(load_bearing('b218'), jacobian='complex_step').kernel == 'numpy'


@pytest.fixture
def without_library(monkeypatch, tmp_path):
    """The kernel module looking for its library in an empty folder (as if not built)."""
    monkeypatch.delenv(kernel_module.ENVIRONMENT_VARIABLE, raising=False)
    monkeypatch.setattr(kernel_module, '_library_folder', lambda: tmp_path)
    kernel_module.load_library.cache_clear()
    kernel_module._warn_fallback.cache_clear()
    yield tmp_path
    kernel_module.load_library.cache_clear()
    kernel_module._warn_fallback.cache_clear()


def test_a_missing_library_falls_back_to_numpy_saying_so_once(without_library):
    with pytest.warns(RuntimeWarning, match='not available, solving with numpy.*not built'):
        model = BearingModel(load_bearing('b218'), load_defect('fig14'))
    assert model.kernel == 'numpy'
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # said once, not for every model
        assert BearingModel(load_bearing('b218')).kernel == 'numpy'
        assert BearingModel(load_bearing('b218'), kernel='numpy').kernel == 'numpy'
    with pytest.raises(kernel_module.KernelUnavailable, match='not built'):
        BearingModel(load_bearing('b218'), kernel='compiled')
    # ... and the numpy path solves on its own.
    solution = model.solve(LOADS['b218 fig14'], 2000 * RPM)
    assert solution.converged


def test_a_library_built_from_another_source_is_refused(without_library):
    built = kernel_module.library_path(kernel_module.Path(kernel_module.__file__).parent)
    assert built is not None, 'the library is not built (tools/setup-env)'
    shutil.copy2(built, without_library / built.name)
    source = kernel_module.Path(kernel_module.__file__).parent / kernel_module.SOURCE_NAME
    if source.is_file():  # a source checkout: the library must be this source's build
        (without_library / source.name).write_bytes(source.read_bytes())
        assert kernel_module.load_library()[0] is not None
        kernel_module.load_library.cache_clear()
    (without_library / kernel_module.SOURCE_NAME).write_bytes(b'/* edited since */\n')
    library, reason = kernel_module.load_library()
    assert library is None and 'stale' in reason
