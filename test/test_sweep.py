"""Time sweeps past the defect: the paper's findings (docs/model.md C7) and sweep invariants.

The case is the paper's: b218 at 2000 rpm, Fx = Fy = 200 N, Fz = 1000 N, the
defect centred at 270 deg. Ball 3 sits at azimuth 45 deg at cage angle 0, so it
crosses the defect centre at cage angle 225 deg; only the cage angles that carry
ball 3 across the defect are swept (the next ball arrives 22.5 deg later).

"Deviation" is always ball 3's value in the defective bearing minus its value in
the healthy bearing at the same cage angle. The model is quasi-static, so the
state at a cage angle depends only on the drops at that angle: the deviation is
exactly zero while no ball is over the defect, and two defects that give the
same drops at an angle give the same state there.
"""

import functools
import math

import numpy as np
import pytest

from acbb_ros.model.bearing import load_bearing
from acbb_ros.model.defect import Defect
from acbb_ros.model.options import ModelOptions
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.units import MM, RPM

B218 = load_bearing('b218')
SPEED = 2000 * RPM
PAPER_LOAD = Load(fx=200.0, fy=200.0, fz=1000.0)
BALL = 2  # index of ball 3
CENTRE_DEG = 270.0 - 360.0 * BALL / 16  # cage angle with ball 3 at the defect centre: 225 deg
PITCH_DEG = 360.0 / 16
RO = B218.outer_raceway_radius
RB = B218.ball_radius
DEFAULT_OPTIONS = ModelOptions()
# at a ring residual of 1e-6 N on contact forces of ~100 N and steps below
# 1e-11 m on deflections of ~3e-6 m, so states agree to ~1e-8 relative at worst.
SAME_STATE = 1e-8


def make_defect(a_mm, theta_b_deg, depth_mm, offset_mm=0.0, deflection_deg=0.0):
    return Defect(
        center_azimuth=math.radians(270.0),
        axial_width=a_mm * MM,
        angular_length=math.radians(theta_b_deg),
        depth=depth_mm * MM,
        offset=offset_mm * MM,
        deflection=math.radians(deflection_deg),
    )


def cage_grid(half_deg, step_deg):
    """Cage angles [deg] from CENTRE - half to CENTRE + half, step apart."""
    count = int(round(2 * half_deg / step_deg)) + 1
    return np.linspace(CENTRE_DEG - half_deg, CENTRE_DEG + half_deg, count)


@functools.lru_cache(maxsize=None)
def healthy(half_deg, step_deg, options=DEFAULT_OPTIONS):
    sweep = BearingModel(B218, None, options).sweep(
        PAPER_LOAD, SPEED, np.radians(cage_grid(half_deg, step_deg))
    )
    assert sweep.all_converged
    return sweep


def passage(defect, half_deg, step_deg, options=DEFAULT_OPTIONS):
    """(cage angles [deg], healthy sweep, defective sweep); every step must converge."""
    cage = cage_grid(half_deg, step_deg)
    sweep = BearingModel(B218, defect, options).sweep(PAPER_LOAD, SPEED, np.radians(cage))
    assert sweep.all_converged, f'{int((~sweep.converged).sum())} steps did not converge'
    return cage, healthy(half_deg, step_deg, options), sweep


def deviation(sweep, reference, name, ball=BALL):
    return getattr(sweep, name)[:, ball] - getattr(reference, name)[:, ball]


def peak(values):
    """The signed value of largest magnitude."""
    return values[np.argmax(np.abs(values))]


def sagitta(distance):
    return RB - math.sqrt(RB**2 - distance**2)


def relative(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b))


# --- Λ/V mutations ---------------------------------------------------------------------------

FIG14 = dict(a_mm=3.0, theta_b_deg=4.0, depth_mm=0.05)  # config/defects/fig14.yaml


def test_mutation_only_while_ball_3_is_over_the_defect():
    cage, h, s = passage(make_defect(**FIG14), half_deg=3.0, step_deg=0.02)
    drop = s.defect_drop[:, BALL]
    # A foot exactly on the rim (here 223.0 and 227.0 deg) has a drop of ~1e-29 m,
    # below the rounding of the groove-centre distance: count the ball over the
    # defect from 1 pm (which still changes Q_i by ~1e-4 N).
    over = drop > 1e-12
    outside = drop == 0
    # Precondition: ball 3 crosses the whole defect, and no other ball comes near it.
    assert (
        outside[0] and outside[-1] and over.sum() > 150 and (over | outside).sum() >= len(cage) - 2
    )
    assert np.all(np.delete(s.defect_drop, BALL, axis=1) == 0)
    assert np.all(np.diff(np.flatnonzero(over)) == 1)  # one contiguous passage
    # Outside the defect: the same state as the healthy bearing (quasi-static, no history).
    for name in (
        'displacement',
        'stiffness',
        'force_inner',
        'force_outer',
        'contact_angle_inner',
        'contact_angle_outer',
    ):
        assert relative(getattr(s, name)[outside], getattr(h, name)[outside]) < SAME_STATE, name
    # Inside: every step deviates, always the same way. The ball drops radially
    # outward into the spall: it unloads (forces fall, V), its inner contact turns
    # axial (inner angle rises, Λ) and its outer contact radial (outer angle falls, V).
    d_qi, d_qo = deviation(s, h, 'force_inner'), deviation(s, h, 'force_outer')
    d_ai, d_ao = deviation(s, h, 'contact_angle_inner'), deviation(s, h, 'contact_angle_outer')
    assert np.all(d_qi[over] < 0) and np.all(d_qo[over] < 0)
    assert np.all(d_ai[over] > 0) and np.all(d_ao[over] < 0)
    # Sizes on the platform (h = H = 50 um): ball 3 loses ~34 of its ~76 N at the
    # inner contact; its inner angle turns by ~10 deg, its outer by ~-6 deg.
    assert -40 < peak(d_qi) < -25 and -40 < peak(d_qo) < -25
    assert 5 < math.degrees(peak(d_ai)) < 15 and -10 < math.degrees(peak(d_ao)) < -2


def _ramps_and_platform(drop, depth):
    platform = drop >= depth * (1 - 1e-12)
    inside = np.flatnonzero(drop > 1e-12)  # not the feet exactly on the rim
    first, last = np.flatnonzero(platform)[[0, -1]]
    return inside[inside < first], np.arange(first, last + 1), inside[inside > last]


def test_depth_limited_mutation_is_a_trapezoid():
    # a = 3 mm bridges at 101.7 um > H = 50 um: the ball rides a platform at h = H
    # (docs/model.md §10.2 eqs. 4-5) between two sagitta ramps of length theta_a = 0.817 deg.
    cage, h, s = passage(make_defect(**FIG14), half_deg=3.0, step_deg=0.02)
    drop = s.defect_drop[:, BALL]
    entry, platform, leaving = _ramps_and_platform(drop, 0.05 * MM)
    assert np.ptp(cage[platform]) == pytest.approx(4.0 - 2 * 0.817, abs=0.05)
    for name, sign in (
        ('force_inner', -1),
        ('contact_angle_inner', 1),
        ('force_outer', -1),
        ('contact_angle_outer', -1),
    ):
        d = sign * deviation(s, h, name)
        # The mutation deepens strictly along the entry ramp and recedes strictly along the exit
        # ramp ...
        assert np.all(np.diff(d[np.append(entry, platform[0])]) > 0), name
        assert np.all(np.diff(d[np.insert(leaving, 0, platform[-1])]) < 0), name
        # ... and is nearly flat on the platform: it varies there only because the
        # healthy load of ball 3 changes with its azimuth (Q_i 76.9 -> 74.9 N across
        # the platform, and the deviation 34.5 -> 33.2 N).
        on_platform = d[platform]
        assert on_platform.min() > 0.9 * on_platform.max(), name
        # The ramps are far steeper than the platform drift.
        ramp_rise = d[platform[0]] - d[entry[0]]
        assert abs(on_platform[-1] - on_platform[0]) < 0.1 * ramp_rise, name


def test_short_defect_mutation_is_a_cusp():
    # theta_b = 0.5 deg: the edge drop peaks at sagitta(Ro * 0.25 deg) = 4.67 um < H and < h_a,
    # a pure Λ/V cusp (docs/model.md §10.2, eq. 2), extreme at the defect centre.
    cage, h, s = passage(
        make_defect(a_mm=3.0, theta_b_deg=0.5, depth_mm=0.05), half_deg=0.5, step_deg=0.01
    )
    drop = s.defect_drop[:, BALL]
    assert drop.max() == pytest.approx(sagitta(RO * math.radians(0.25)), rel=1e-3)
    assert drop.max() == pytest.approx(4.67e-6, abs=0.01e-6)
    centre = int(np.argmin(np.abs(cage - CENTRE_DEG)))
    inside = np.flatnonzero(drop > 0)
    for name, sign in (('force_inner', -1), ('contact_angle_inner', 1)):
        d = sign * deviation(s, h, name)
        assert np.argmax(d) == centre, name
        assert np.all(np.diff(d[inside[0] : centre + 1]) > 0), name
        assert np.all(np.diff(d[centre : inside[-1] + 1]) < 0), name


# --- peaks against H, a, theta_b, L --------------------------------------------------------------

PEAK_FIELDS = ('force_inner', 'force_outer', 'contact_angle_inner', 'contact_angle_outer')


def peaks(s, h):
    return {name: abs(peak(deviation(s, h, name))) for name in PEAK_FIELDS}


def test_peaks_grow_with_depth():
    # a = 3 mm: depth-limited for all these H (h_a = 101.7 um), so the platform sits at H.
    results = []
    for depth_mm in (0.01, 0.03, 0.05, 0.08):
        cage, h, s = passage(make_defect(3.0, 4.0, depth_mm), half_deg=2.5, step_deg=0.05)
        assert s.defect_drop[:, BALL].max() == pytest.approx(depth_mm * MM, rel=1e-12)
        results.append(peaks(s, h))
    for name in PEAK_FIELDS:
        values = [r[name] for r in results]
        assert all(np.diff(values) > 0), (name, values)
    # H = 10 um already costs ball 3 ~14 N of its ~77 N; 80 um ~39 N (not yet unloaded).
    assert 10 < results[0]['force_inner'] < 20 and 30 < results[-1]['force_inner'] < 50


def test_peaks_grow_with_width():
    # H = 0.2 mm is never reached: the width limits, h_a = sagitta(a/2) (docs/model.md §10.5:
    # 0.5 mm -> 2.81 um, 1 -> 11.25 um, 2 -> 45.1 um; half a unit of the printed digit).
    results = []
    for a_mm, h_a_um, printed in ((0.5, 2.81, 0.005), (1.0, 11.25, 0.005), (2.0, 45.1, 0.05)):
        cage, h, s = passage(make_defect(a_mm, 4.0, 0.2), half_deg=2.5, step_deg=0.05)
        assert s.defect_drop[:, BALL].max() * 1e6 == pytest.approx(h_a_um, abs=printed)
        results.append(peaks(s, h))
    for name in PEAK_FIELDS:
        values = [r[name] for r in results]
        assert all(np.diff(values) > 0), (name, values)


def _response_platform(cage, d, centre):
    """Cage span [deg] of the flat top of deviation ``d`` around index ``centre``.

    A grid segment is flat when its slope is below 10 % of the steepest ramp
    slope: the sagitta ramps are at their steepest (d/Rb) where they meet the
    platform, so the boundary is sharp, while the drift along the platform is
    ~1 % of that slope.
    """
    slope = np.abs(np.diff(d) / np.diff(cage))
    flat = slope < 0.1 * slope.max()
    lo = hi = centre
    while lo > 0 and flat[lo - 1]:
        lo -= 1
    while hi < len(flat) and flat[hi]:
        hi += 1
    return cage[hi] - cage[lo]


def test_peaks_grow_then_saturate_with_angular_length():
    # docs/model.md §10.5, Fig. 18 (a = 1 mm, H = 0.1 mm): the peak grows with theta_b until the
    # width-limited 11.25 um is reached (theta_b = 0.78 deg), then stays; the platform
    # lengthens: 0.23, 1.23, 3.23, 5.22 deg for theta_b = 1, 2, 4, 6 deg.
    step = 0.01
    h_a = sagitta(0.5 * MM)
    centre_states, peak_forces = {}, {}
    for theta_b, platform_deg in ((0.5, None), (1.0, 0.23), (2.0, 1.23), (4.0, 3.23), (6.0, 5.22)):
        cage, h, s = passage(
            make_defect(1.0, theta_b, 0.1), half_deg=theta_b / 2 + 0.3, step_deg=step
        )
        centre = int(np.argmin(np.abs(cage - CENTRE_DEG)))
        d_qi = -deviation(s, h, 'force_inner')
        peak_forces[theta_b] = d_qi.max()
        centre_states[theta_b] = s.step(centre)
        drop = s.defect_drop[:, BALL]
        if platform_deg is None:
            assert drop.max() < 0.5 * h_a
            continue
        assert drop.max() == pytest.approx(h_a, rel=1e-12)
        geometric = np.ptp(cage[drop >= h_a * (1 - 1e-12)])
        response = _response_platform(cage, d_qi, centre)
        # docs/model.md rounds to 0.01 deg; the grid is 0.01 deg and either estimate may
        # lose a grid step at each end of the platform.
        assert geometric == pytest.approx(platform_deg, abs=0.03), theta_b
        assert response == pytest.approx(platform_deg, abs=0.03), theta_b
    # Growth: at 0.5 deg the ball reaches 4.67 of the 11.25 um; the response is about half.
    assert peak_forces[0.5] < 0.6 * peak_forces[1.0]
    # Saturation: at the centre every theta_b >= 1 deg drops ball 3 by h_a and no other
    # ball, so the state there is the same one.
    reference = centre_states[1.0]
    for theta_b in (2.0, 4.0, 6.0):
        state = centre_states[theta_b]
        assert relative(state.displacement, reference.displacement) < SAME_STATE
        assert relative(state.force_inner, reference.force_inner) < SAME_STATE
        assert relative(state.stiffness, reference.stiffness) < SAME_STATE
    # The peak over the passage still creeps up (~5 %): a longer platform starts at a
    # smaller cage angle, where ball 3 carries more load (its healthy Q_i falls by
    # ~0.9 N per degree here) and loses more of it to the same drop.
    assert peak_forces[6.0] == pytest.approx(peak_forces[1.0], rel=0.06)
    assert peak_forces[1.0] <= peak_forces[2.0] <= peak_forces[4.0] <= peak_forces[6.0]


def test_peaks_shrink_with_offset_and_vanish_at_half_width():
    # docs/model.md §10.5, Fig. 20 (a = 1 mm, H = 0.05 mm, theta_b = 6 deg): the width-limited
    # drop is sagitta(a/2 - |L|): 11.25, 7.20, 2.81, 0.45, 0.11, 0 um.
    previous = None
    for offset_mm, drop_um in ((0.0, 11.25), (0.1, 7.20), (0.25, 2.81), (0.4, 0.45), (0.45, 0.11)):
        cage, h, s = passage(
            make_defect(1.0, 6.0, 0.05, offset_mm=offset_mm), half_deg=3.5, step_deg=0.05
        )
        assert s.defect_drop[:, BALL].max() * 1e6 == pytest.approx(drop_um, abs=0.005)
        current = peaks(s, h)
        if previous is not None:
            for name in PEAK_FIELDS:
                assert current[name] < previous[name], (offset_mm, name)
        previous = current
    # The sign of L does not matter at alpha_beta = 0: the same drops, the same sweep.
    _, _, plus = passage(make_defect(1.0, 6.0, 0.05, offset_mm=0.25), half_deg=3.5, step_deg=0.05)
    _, _, minus = passage(
        make_defect(1.0, 6.0, 0.05, offset_mm=-0.25), half_deg=3.5, step_deg=0.05
    )
    assert relative(minus.force_inner, plus.force_inner) < SAME_STATE
    # L = a/2: the track runs along the defect's edge; the ball is disengaged (§10.3).
    for offset_mm in (0.5, 0.7):
        cage, h, s = passage(
            make_defect(1.0, 6.0, 0.05, offset_mm=offset_mm), half_deg=3.5, step_deg=0.05
        )
        assert np.all(s.defect_drop == 0)
        for name in (
            'displacement',
            'stiffness',
            'force_inner',
            'force_outer',
            'contact_angle_inner',
            'contact_angle_outer',
        ):
            assert relative(getattr(s, name), getattr(h, name)) < SAME_STATE, name


# --- the critical deflection angle ---------------------------------------------------------------

FIG22 = dict(a_mm=0.02, theta_b_deg=2.0, depth_mm=0.05)  # §10.4: b = 2.5783 mm, h_a = 4.5 nm
ARC = RO * math.radians(FIG22['theta_b_deg'])
CRITICAL_DEG = math.degrees(
    math.atan(FIG22['a_mm'] * MM / ARC)
)  # tan(alpha_gamma) = a/b: 0.444 deg


def expected_zone_deg(deflection_deg):
    """theta_eff of eq. (8), written out from docs/model.md §10.4."""
    alpha = math.radians(deflection_deg)
    if deflection_deg < CRITICAL_DEG:
        return FIG22['theta_b_deg'] / math.cos(alpha)
    return math.degrees(FIG22['a_mm'] * MM / (RO * math.sin(alpha)))


def _profile_at(cage, d, fraction, zone_deg):
    """d at |s| = fraction * theta_eff/2 from the centre, mean of both sides, over d's peak."""
    x = (cage - CENTRE_DEG) / (zone_deg / 2)
    both = np.interp(fraction, x, d) + np.interp(-fraction, x, d)
    return both / 2 / np.max(d)


def test_contact_condition_changes_at_the_critical_deflection():
    """Paper Figs. 22/23: a = 0.02 mm, H = 0.05 mm, theta_b = 2 deg, deflected by alpha_beta.

    With the defect turned, the foot's distance to the long sides falls off
    linearly from the centre line, d = a/2 - |s| sin(alpha_beta), so the drop is a
    tent h = sagitta(d) with h_a = 4.5 nm at the centre. Below alpha_gamma the
    track still leaves through the start and end edges before the tent reaches
    zero: the mutation lasts theta_b/cos(alpha_beta) and keeps a truncated tent,
    (1 - x tan(alpha_beta)/tan(alpha_gamma))^2 at x = |s|/(b/2). From alpha_gamma
    on the track crosses only the long sides: the mutation lasts
    a/(Ro sin(alpha_beta)), shrinking, and its shape no longer changes, (1 - x)^2.
    The drop is tiny (Q_i changes by ~1e-4 relative), so only relative changes
    (span and normalised shape of the mutation) are compared.
    """
    assert CRITICAL_DEG == pytest.approx(0.4444, abs=1e-4)
    step = 0.01
    for deflection_deg in (0.0, 0.2, 0.3, 0.4, 0.5, 0.7, 1.0):
        cage, h, s = passage(
            make_defect(**FIG22, deflection_deg=deflection_deg), half_deg=1.3, step_deg=step
        )
        d = -deviation(s, h, 'force_inner')
        # The tiny drop: ~1e-4 of ball 3's load, and the peak at the centre is h_a for every angle.
        assert np.max(d / h.force_inner[:, BALL]) == pytest.approx(1.05e-4, rel=0.05)
        assert s.defect_drop[:, BALL].max() == pytest.approx(sagitta(0.01 * MM), rel=1e-3)
        # Span of the mutation. Off the defect the deviation is exactly 0; inside, a
        # tent (1 - x)^2 above 1e-6 of the ~8 mN peak loses 0.1 % of the span at
        # each end, the grid up to a step.
        over = np.flatnonzero(np.abs(d) > 1e-6 * d.max())
        span = cage[over[-1]] - cage[over[0]]
        zone = expected_zone_deg(deflection_deg)
        assert span == pytest.approx(zone, abs=2.5 * step), deflection_deg
        # Shape at half the half-span.
        shape = _profile_at(cage, d, 0.5, zone)
        if deflection_deg == 0.0:
            assert shape == pytest.approx(1.0, abs=0.03)  # the flat top at h_a
        elif deflection_deg < CRITICAL_DEG:
            ratio = math.tan(math.radians(deflection_deg)) / math.tan(math.radians(CRITICAL_DEG))
            assert shape == pytest.approx((1 - 0.5 * ratio) ** 2, abs=0.02), deflection_deg
            assert shape > 0.25 + 0.04
        else:
            assert shape == pytest.approx(0.25, abs=0.01), deflection_deg
    # Below alpha_gamma the span barely changes (1/cos); above, it falls as 1/sin.
    assert expected_zone_deg(0.4) == pytest.approx(2.0, abs=0.001)
    assert expected_zone_deg(1.0) == pytest.approx(0.889, abs=0.001)


# --- sweep invariants ----------------------------------------------------------------------------


def test_healthy_sweep_repeats_with_the_ball_pitch():
    base = np.linspace(0.0, PITCH_DEG, 12, endpoint=False) + 3.0
    sweep = BearingModel(B218).sweep(
        PAPER_LOAD, SPEED, np.radians(np.concatenate([base, base + PITCH_DEG]))
    )
    assert sweep.all_converged
    n = len(base)
    assert relative(sweep.displacement[n:], sweep.displacement[:n]) < SAME_STATE
    assert relative(sweep.stiffness[n:], sweep.stiffness[:n]) < SAME_STATE
    # One pitch later ball j stands where ball j + 1 stood.
    for name in ('force_inner', 'force_outer', 'contact_angle_inner', 'contact_angle_outer'):
        later = getattr(sweep, name)[n:]
        assert relative(later, np.roll(getattr(sweep, name)[:n], -1, axis=1)) < SAME_STATE, name
    # ... but within a pitch the state does change (the load is radial).
    assert np.ptp(sweep.stiffness[:n, 0, 0]) > 1e-3 * sweep.stiffness[0, 0, 0]


def test_next_ball_repeats_the_passage_one_pitch_later():
    # Ball 2 crosses the defect exactly one pitch after ball 3: the same ring states (BPFO period).
    cage = cage_grid(2.5, 0.1)
    sweep = BearingModel(B218, make_defect(**FIG14)).sweep(
        PAPER_LOAD, SPEED, np.radians(np.concatenate([cage, cage + PITCH_DEG]))
    )
    assert sweep.all_converged
    n = len(cage)
    assert relative(sweep.displacement[n:], sweep.displacement[:n]) < SAME_STATE
    assert relative(sweep.stiffness[n:], sweep.stiffness[:n]) < SAME_STATE
    assert relative(sweep.force_inner[n:, BALL - 1], sweep.force_inner[:n, BALL]) < SAME_STATE


def test_every_step_of_a_revolution_converges():
    # The bundled demo case over a whole cage revolution, 0.25 deg steps: every ball
    # crosses the defect once, in one contiguous run of steps.
    cage = np.arange(0.0, 360.0, 0.25)
    sweep = BearingModel(B218, make_defect(**FIG14)).sweep(PAPER_LOAD, SPEED, np.radians(cage))
    assert sweep.all_converged
    assert np.all(sweep.residual_norm < 1e-5)
    assert np.all(np.isfinite(sweep.stiffness))
    for ball in range(16):
        over = sweep.defect_drop[:, ball] > 0
        assert over.sum() == pytest.approx(4.0 / 0.25, abs=1)
        # One run of steps, counted round the circle (ball 1 crosses at 358-2 deg).
        assert np.count_nonzero(over & ~np.roll(over, 1)) == 1, ball


# Outside, on the entry ramp, on the platform, on the exit ramp, ball 2 at the centre, outside.
SOLVE_CHECK_DEG = (221.0, 223.3, 225.0, 226.9, 247.5, 250.0)


@functools.lru_cache(maxsize=None)
def fig14_sweep_at_check_angles():
    return BearingModel(B218, make_defect(**FIG14)).sweep(
        PAPER_LOAD, SPEED, np.radians(SOLVE_CHECK_DEG)
    )


@pytest.mark.parametrize('index', range(len(SOLVE_CHECK_DEG)))
def test_sweep_equals_individual_solves(index):
    step = fig14_sweep_at_check_angles().step(index)
    solved = BearingModel(B218, make_defect(**FIG14)).solve(
        PAPER_LOAD, SPEED, math.radians(SOLVE_CHECK_DEG[index])
    )
    assert solved.converged and step.converged
    # Two converged solutions of the same equations from different starts (the
    # sweep warm-starts from interpolated healthy states, the solve starts cold).
    for name in (
        'displacement',
        'stiffness',
        'force_inner',
        'force_outer',
        'contact_angle_inner',
        'contact_angle_outer',
    ):
        assert relative(getattr(step, name), getattr(solved, name)) < 1e-9, name
    assert np.array_equal(step.defect_drop, solved.defect_drop)  # pure geometry


# --- what each modelling option changes (the numbers: benchmarks/option_effects.py) --------------

OPTION_VARIANTS = {
    'default': {},
    'gyro_sign=0': {'gyro_sign': 0},
    'gyro_sign=-1': {'gyro_sign': -1},
    'include_zp=false': {'include_zp': False},
    'hertz=brewe_hamrock_1977': {'hertz': 'brewe_hamrock_1977'},
    'hertz=hamrock_brewe_1983': {'hertz': 'hamrock_brewe_1983'},
    'drop_law=concave_exact': {'drop_law': 'concave_exact'},
    'drop_law=curvature_gap': {'drop_law': 'curvature_gap'},
    'drop_direction=contact_normal': {'drop_direction': 'contact_normal'},
}


@pytest.fixture(scope='module')
def option_sweeps():
    """Ball 3's passage over the fig14 defect (+-2.5 deg, 0.05 deg steps) per option value."""
    cage = np.radians(cage_grid(2.5, 0.05))
    sweeps = {}
    for name, overrides in OPTION_VARIANTS.items():
        model = BearingModel(B218, make_defect(**FIG14), ModelOptions(**overrides))
        sweeps[name] = model.sweep(PAPER_LOAD, SPEED, cage)
        assert sweeps[name].all_converged, name
    return sweeps


def _stats(sweep):
    kzz, qi = sweep.stiffness[:, 2, 2], sweep.force_inner[:, BALL]
    return kzz.mean(), np.ptp(kzz), qi.mean(), np.ptp(qi)


def test_option_effects_table(option_sweeps):
    base = _stats(option_sweeps['default'])
    # Shown with `pytest -s`; the full table is benchmarks/option_effects.py.
    print('\noption                           Kzz mean d%   Kzz p2p d%   Qi3 mean d%   Qi3 p2p d%')
    for name, sweep in option_sweeps.items():
        stats = _stats(sweep)
        print(
            f'{name:32s}'
            + ''.join(f'{100 * (v / b - 1):+12.2f}' for v, b in zip(stats, base, strict=True))
        )
    k = {name: _stats(s)[0] for name, s in option_sweeps.items()}
    # Gyroscopic friction direction (docs/model.md §4 [FLAG]): Kzz changes by a factor of about 2
    # between +1 and -1, and none (0) lies between them.
    assert 1.8 < k['gyro_sign=-1'] / k['default'] < 3.0
    assert k['default'] < k['gyro_sign=0'] < k['gyro_sign=-1']
    # zp (docs/model.md §3 [FLAG]): a small change, largest on the tilt stiffness (zp is a
    # lever arm): here +1.5 % on K_theta, +0.2 % on Kxx, Kyy, +0.03 % on Kzz.
    # (The "up to +-0.8 %" of §3 is for other cases; this one is at speed and tilted.)
    default, no_zp = option_sweeps['default'], option_sweeps['include_zp=false']
    change = np.abs(
        np.diagonal(no_zp.stiffness, axis1=1, axis2=2)
        / np.diagonal(default.stiffness, axis1=1, axis2=2)
        - 1
    )
    assert np.all(change.max(axis=0)[3:] > change.max(axis=0)[:3].max())
    assert 1e-4 < change.max() < 0.02
    # Closed-form Hertz (C1: within 2.5 % of exact per contact): Kzz within 1 %.
    for name in ('hertz=brewe_hamrock_1977', 'hertz=hamrock_brewe_1983'):
        assert 0 < abs(k[name] / k['default'] - 1) < 0.01, name


def test_defect_options_change_only_the_defect_steps(option_sweeps):
    default = option_sweeps['default']
    healthy_steps = ~(default.defect_drop > 0).any(axis=1)
    assert healthy_steps.sum() > 10
    for name in (
        'drop_law=concave_exact',
        'drop_law=curvature_gap',
        'drop_direction=contact_normal',
    ):
        sweep = option_sweeps[name]
        for field in ('displacement', 'stiffness', 'force_inner'):
            assert (
                relative(
                    getattr(sweep, field)[healthy_steps], getattr(default, field)[healthy_steps]
                )
                < SAME_STATE
            ), (name, field)
        assert (
            relative(sweep.force_inner[~healthy_steps], default.force_inner[~healthy_steps]) > 1e-4
        ), name


def test_drop_law_effects(option_sweeps):
    default = option_sweeps['default']
    qi = {name: option_sweeps[name].force_inner[:, BALL] for name in option_sweeps}
    # concave_exact: the edge ramps are ~15 % shallower, the platform is the same H:
    # the same bottom of the V, a smaller mean deviation.
    concave = option_sweeps['drop_law=concave_exact']
    assert concave.defect_drop[:, BALL].max() == pytest.approx(0.05 * MM, rel=1e-12)
    assert qi['drop_law=concave_exact'].min() == pytest.approx(qi['default'].min(), rel=0.01)
    assert qi['drop_law=concave_exact'].mean() > qi['default'].mean()
    # curvature_gap: the conforming groove makes the width-limited drop
    # 1/2 kappa_w (a/2)^2 = 4.49 um instead of H = 50 um: a ~4x smaller mutation.
    gap = option_sweeps['drop_law=curvature_gap']
    kappa_w = 1 / RB - 1 / B218.outer_groove_radius
    assert gap.defect_drop[:, BALL].max() == pytest.approx(
        0.5 * kappa_w * (1.5 * MM) ** 2, rel=1e-6
    )
    assert np.ptp(qi['drop_law=curvature_gap']) < 0.4 * np.ptp(qi['default'])
    # contact_normal: the drop moves the groove centre along the nominal 40 deg
    # normal, nearly along ball 3's contact line (~31-54 deg), so it costs more
    # approach than a radial shift of the same size: a deeper V.
    assert qi['drop_direction=contact_normal'].min() < qi['default'].min()
    assert (
        default.defect_drop[:, BALL].max()
        == option_sweeps['drop_direction=contact_normal'].defect_drop[:, BALL].max()
    )


def test_packaged_sweeps_are_what_their_constructor_makes():
    """_package fills a Sweep's dict directly: every field, the same as Sweep(**fields) makes."""
    import dataclasses

    from acbb_ros.model.solver import Sweep

    model = BearingModel(B218, make_defect(1.0, 10.0, 0.1), DEFAULT_OPTIONS)
    cage = np.radians(cage_grid(4.0, 2.0))
    loads = [PAPER_LOAD, Load(fx=210.0, fy=190.0, fz=1000.0)] * 2 + [PAPER_LOAD]
    for sweep in (
        model.sweep(PAPER_LOAD, SPEED, cage),
        model.solve_batch(loads, SPEED, cage),
    ):
        names = [field.name for field in dataclasses.fields(Sweep)]
        assert list(vars(sweep)) == names  # all set, in the order of the fields
        built = Sweep(**{name: getattr(sweep, name) for name in names})
        assert vars(built).keys() == vars(sweep).keys()
        assert all(getattr(built, name) is getattr(sweep, name) for name in names)
        with pytest.raises(dataclasses.FrozenInstanceError):
            sweep.speed = 0.0
