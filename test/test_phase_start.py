"""Starting solves from a reference sweep over one ball pitch (docs/model.md §9.2).

The start must not change what is solved: with and without a reference the
same steps converge to the same states, within the solver's tolerance. Those
tolerances (steps below 1e-11 m, residuals below 1e-6 N on contact forces of
~100 N) let two converged states differ by ~1e-11 m in displacement; the
stiffness is the Newton matrix of the last evaluation, taken within 1e-11 m
of the state, and moves by ~dK/du * 1e-11 m ~ 1e-7 of its largest term (K
~ 1e8 N/m varying over deflections of ~1e-5 m): 1e-6 leaves margin, while
a wrong state (another ball in the defect, a wrong slot) moves it by percent.
"""

import numpy as np
import pytest

from acbb_ros.model import solver
from acbb_ros.model.signature import defect_signature
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.units import RPM

SPEED = 2000 * RPM
DISPLACEMENT = 1e-10  # [m] and [rad]: ten times the length tolerance
STIFFNESS = 1e-6  # of the largest term (see the module docstring)


@pytest.fixture(scope='module')
def model(b218, fig14):
    return BearingModel(b218, fig14)


def _same(a, b):
    np.testing.assert_allclose(a.displacement, b.displacement, rtol=0, atol=DISPLACEMENT)
    scale = np.abs(b.stiffness).max()
    np.testing.assert_allclose(a.stiffness, b.stiffness, rtol=0, atol=STIFFNESS * scale)
    np.testing.assert_allclose(a.force_inner, b.force_inner, rtol=1e-8, atol=1e-8)


def test_batch_from_a_signature_equals_the_batch_without(model, paper_load):
    signature = defect_signature(model, paper_load, SPEED)
    rng = np.random.default_rng(1)
    count = 64
    # Cage angles anywhere (many pitches away from the signature's), loads within 3 %.
    cage = rng.uniform(0, 2 * np.pi, count)
    loads = np.array([200.0, 200.0, 1000.0, 0.0, 0.0]) * (
        1 + 0.03 * rng.uniform(-1, 1, (count, 1))
    )
    loads[:, 3:] = 0.0
    plain = model.solve_batch(loads, SPEED, cage)
    started = model.solve_batch(loads, SPEED, cage, reference=signature.sweep)
    assert plain.all_converged and started.all_converged
    _same(started, plain)
    # The reference start is the better one: fewer Newton evaluations.
    assert started.iterations.mean() < plain.iterations.mean()


def test_long_sweep_from_its_first_pitch_equals_the_plain_sweep(model, paper_load, monkeypatch):
    cage = np.radians(np.arange(450) * 0.1)  # two pitches: the first is solved first
    started = model.sweep(paper_load, SPEED, cage)
    monkeypatch.setattr(solver, 'SELF_REFERENCE_MIN_STEPS', 10**9)
    plain = model.sweep(paper_load, SPEED, cage)
    assert plain.all_converged and started.all_converged
    _same(started, plain)
    assert started.iterations.mean() < plain.iterations.mean()
    # Steps one pitch (225 steps) apart are the same state with the balls renumbered.
    np.testing.assert_allclose(
        started.force_inner[225:], np.roll(started.force_inner[:225], -1, axis=1), atol=1e-6
    )


def test_an_unusable_reference_is_ignored(model, paper_load):
    coarse = model.sweep(paper_load, SPEED, np.radians([0.0, 5.0, 10.0]))  # gaps > 0.25 deg
    assert model._phase_table(coarse) is None
    cage = np.radians([1.0, 2.0])
    with_it = model.solve_batch([paper_load] * 2, SPEED, cage, reference=coarse)
    without = model.solve_batch([paper_load] * 2, SPEED, cage)
    _same(with_it, without)
    np.testing.assert_array_equal(with_it.iterations, without.iterations)
    other = BearingModel(model.bearing, model.defect, solver.ModelOptions(include_zp=False))
    assert model._phase_table(other.sweep(paper_load, SPEED, np.radians([0.0]))) is None


def test_ball_sensitivities_predict_the_balls_of_a_moved_ring(model, paper_load):
    sweep = model.sweep(paper_load, SPEED, np.radians(np.arange(8) * 0.05))
    assert sweep.ball_sensitivity.shape == (8, model.bearing.ball_count, 2, 2)
    assert np.isfinite(sweep.ball_sensitivity).all()
    step = sweep.step(3)
    du = np.array([2e-8, -1e-8, 3e-8, 1e-7, -2e-7])  # [m, rad]: a small ring move
    _, balls, converged = model.reaction(
        step.displacement + du, SPEED, step.cage_angle, ball_guess=step.ball_state
    )
    assert converged
    maps = model._ring_maps(step.azimuth[None])
    d_grooves = solver._to_grooves(maps, du[None])[:, 0].T  # (N, 2)
    predicted = np.einsum('nij,nj->ni', sweep.ball_sensitivity[3], d_grooves)
    moved = balls[:, :2] - step.ball_state[:, :2]
    # Linear in the move: the neglected second-order part is about (groove move ~2e-7 m) /
    # (deflection ~1e-5 m) ~ 2e-2 of the first-order one (here 1.3e-3); a transposed or
    # sign-flipped sensitivity misses by the whole move.
    np.testing.assert_allclose(predicted, moved, rtol=0, atol=2e-2 * np.abs(moved).max())


def test_sweeps_of_the_same_cage_angles_share_one_read_only_geometry(model, paper_load):
    # Every signature sweeps the same pitch: its geometry is made once (_sweep_geometry).
    cage = model.defect.center_azimuth + np.radians(np.arange(40) * 0.5 - 10)
    first = model.sweep(paper_load, SPEED, cage)
    again = model.sweep(Load(fx=150.0, fz=900.0), SPEED, cage.copy())
    assert again.azimuth is first.azimuth and not again.azimuth.flags.writeable
    assert not again.defect_drop.flags.writeable
    # Served only for the same cage angles: others get their own azimuths and drops.
    other = model.sweep(paper_load, SPEED, cage + 1e-3)
    np.testing.assert_array_equal(other.azimuth, model.ball_azimuths(cage + 1e-3))
    np.testing.assert_array_equal(other.defect_drop, model.defect_drop(other.azimuth))
    np.testing.assert_array_equal(first.azimuth, model.ball_azimuths(cage))
    assert np.count_nonzero(first.defect_drop) and np.count_nonzero(other.defect_drop)
    # And what a shared geometry gives is what a fresh one does (a fresh model's).
    fresh = BearingModel(model.bearing, model.defect).sweep(Load(fx=150.0, fz=900.0), SPEED, cage)
    np.testing.assert_array_equal(again.displacement, fresh.displacement)
    np.testing.assert_array_equal(again.stiffness, fresh.stiffness)


def test_phase_table_closes_the_circle_by_slot(model, paper_load):
    # The table holds the reference's rows sorted by cage phase, each ball by its slot
    # (j + m for a row m pitches on), with the last row repeated one pitch before and the
    # first one pitch after, their slots shifted by a ball: checked here against a gather
    # written out row by row.
    sweep = defect_signature(model, paper_load, SPEED).sweep
    table = model._build_phase_table(sweep)
    n = model.bearing.ball_count
    pitch = 2 * np.pi / n
    turns = np.floor(sweep.cage_angle / pitch)
    order = np.argsort(sweep.cage_angle - turns * pitch, kind='stable')
    inner = slice(1, -1)

    def inverse(matrix):  # as the table's maker inverts: the kernel's LU, or numpy's
        if model._kernel is None:
            return np.linalg.inv(matrix)
        return model._kernel.invert(matrix[None])[0]

    np.testing.assert_array_equal(table.phase[inner], np.sort(sweep.cage_angle - turns * pitch))
    assert table.phase[0] == table.phase[-2] - pitch and table.phase[-1] == table.phase[1] + pitch
    for index, row in enumerate(order, start=1):
        slots = (np.arange(n) - int(turns[row])) % n  # slot j holds ball j - m
        np.testing.assert_array_equal(table.balls[index], sweep.ball_state[row, slots])
        np.testing.assert_array_equal(table.sensitivity[index], sweep.ball_sensitivity[row, slots])
        np.testing.assert_array_equal(table.ring[index], sweep.displacement[row])
        np.testing.assert_array_equal(table.compliance[index], inverse(sweep.stiffness[row]))
    for name in ('balls', 'sensitivity'):  # one pitch before: slot j holds the last's j - 1
        rows = getattr(table, name)
        np.testing.assert_array_equal(rows[0], np.roll(rows[-2], 1, axis=0))
        np.testing.assert_array_equal(rows[-1], np.roll(rows[1], -1, axis=0))
    for name in ('ring', 'compliance'):
        rows = getattr(table, name)
        np.testing.assert_array_equal(rows[0], rows[-2])
        np.testing.assert_array_equal(rows[-1], rows[1])


def test_the_table_of_the_reference_nearest_the_loads_is_used(b218, fig14, paper_load):
    # A model keeps the tables of its last references (PHASE_TABLES_KEPT) and starts from
    # the one at the reference's speed nearest the steps' mean load: a monitor's load that
    # swings makes each new signature near an earlier one, not near the last.
    model = BearingModel(b218, fig14)
    near = defect_signature(model, paper_load, SPEED).sweep
    far = defect_signature(model, Load(fx=210.0, fz=1050.0), SPEED, reference=near).sweep
    rng = np.random.default_rng(2)
    count = 64
    cage = rng.uniform(0, 2 * np.pi, count)
    loads = paper_load.vector * (1 + 0.002 * rng.uniform(-1, 1, (count, 1)))
    # (A model that knows only `far` starts from it.)
    alone = BearingModel(b218, fig14).solve_batch(loads, SPEED, cage, reference=far)
    kept = model.solve_batch(loads, SPEED, cage, reference=far)
    assert alone.all_converged and kept.all_converged
    _same(kept, alone)
    # The steps are 0.2 % from `near` and 5 % from `far`: about 2 evaluations a step from
    # `near`, 7 from `far` (no anchor here); the same table would give the same counts.
    assert kept.iterations.mean() < alone.iterations.mean() - 1
    (newest, _, far_table), (older, _, near_table) = model._tables
    assert newest is far and older is None  # only the newest holds its sweep
    np.testing.assert_array_equal(near_table.load, near.load.vector)
    assert model._phase_table(far, loads) is near_table
    assert model._phase_table(far, far.load.vector) is far_table
    # Never another speed's table (the start does not correct for speed), even the nearer.
    other = defect_signature(model, Load(fx=210.0, fz=1050.0), 1.1 * SPEED).sweep
    own = model._phase_table(other)
    assert len(model._tables) == solver.PHASE_TABLES_KEPT == 2
    assert model._tables[1][2] is far_table
    assert model._phase_table(other, far.load.vector * 0.999) is own
    # An unusable reference takes a place too (its table None).
    coarse = model.sweep(paper_load, SPEED, np.radians([0.0, 5.0]))
    assert model._phase_table(coarse, loads) is None
    assert model._tables[0][2] is None and model._tables[1][2] is own


def test_the_kernel_keeps_the_arguments_of_the_tables_a_model_keeps(b218, fig14, paper_load):
    # Batches alternate between the model's kept tables (the nearer of two): the kernel
    # checks each table's arrays once and keeps them while either is in use, no more.
    from acbb_ros.model import kernel

    model = BearingModel(b218, fig14, kernel='compiled')
    assert kernel.TABLES_CACHED >= solver.PHASE_TABLES_KEPT
    near = defect_signature(model, paper_load, SPEED).sweep
    far = defect_signature(model, Load(fx=210.0, fz=1050.0), SPEED, reference=near).sweep
    near_table, far_table = model._phase_table(near), model._phase_table(far)
    assert [entry[2] for entry in model._tables] == [far_table, near_table]
    n = b218.ball_count
    first = [model._kernel._table_arguments(t, n) for t in (near_table, far_table)]
    again = [model._kernel._table_arguments(t, n) for t in (far_table, near_table)]
    assert again[0] is first[1] and again[1] is first[0]  # both kept, not checked again
    assert first[0][3][0] is near_table.phase  # the table's own (contiguous) arrays
    # A third table pushes out the one least recently used.
    other = defect_signature(model, Load(fx=190.0, fz=950.0), SPEED, reference=far).sweep
    third = model._phase_table(other)
    last = model._kernel._table_cache[0][0]
    model._kernel._table_arguments(third, n)
    cached = [entry[0] for entry in model._kernel._table_cache]
    assert len(cached) == kernel.TABLES_CACHED and cached[0] is third and cached[1] is last
