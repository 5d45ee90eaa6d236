"""
Tests of acbb_ros.model.defect: the defect geometry h (docs/model.md §10 and §11, C6/C7).

Reference numbers come from docs/model.md §10.5 (b218 quick numbers),
§10.2 (the [FLAG] laws) and §10.4 (deflection case of Figs. 22/23).  The document
prints them rounded; ``assert_printed`` accepts exactly half a unit in the last
printed digit, the only uncertainty a rounded number carries.
"""

import functools
import math
import pathlib
import timeit

from hypothesis import assume, given, settings, strategies as st
import numpy as np
import pytest
import yaml

from acbb_ros.model.defect import (
    critical_deflection_angle,
    Defect,
    defect_drop,
    defect_from_mapping,
    defect_to_mapping,
    defect_zone,
    DROP_LAWS,
    effective_angular_length,
    platform_start_angle,
    YAML_KEYS,
)
from acbb_ros.errors import ConfigError
from acbb_ros.units import MM

# b218, paper Table 4 / docs/model.md §2 and §10.5 [m].
BALL_RADIUS = 22.225e-3 / 2.0
OUTER_RACEWAY_RADIUS = 73.8632e-3
OUTER_GROOVE_RADIUS = 11.62812e-3
B218 = dict(
    ball_radius=BALL_RADIUS,
    outer_raceway_radius=OUTER_RACEWAY_RADIUS,
    outer_groove_radius=OUTER_GROOVE_RADIUS,
)

UM = 1.0e-6  # [m/µm]

# Symmetry and shift tests compare h at azimuths that are equal only up to the
# rounding of φ - φc and of the wrap (a few ulp of 2π, ~2e-15 rad, i.e.
# ~1.5e-16 m of track at Ro); |dh/ds| stays below 1 for every geometry drawn
# here (sagitta slope d/sqrt(Rb² - d²) with d <= 2.5 mm), so 1e-15 m is a
# ~7x margin over the worst rounding, and ~1e-9 of a micrometre.
H_ATOL = 1.0e-15  # [m]

ROOT = pathlib.Path(__file__).resolve().parents[1]


def assert_printed(value, reference, decimals):
    """Assert that ``value`` rounds to the printed ``reference``: half a unit in the last digit."""
    assert abs(value - reference) <= 0.5 * 10.0**-decimals, (value, reference)


def make_defect(a_mm, theta_b_deg, depth_mm, offset_mm=0.0, deflection_deg=0.0, center_deg=270.0):
    """Build a defect through the YAML front door, in the units of the paper's tables."""
    return defect_from_mapping(
        {
            'center_azimuth_deg': center_deg,
            'axial_width_mm': a_mm,
            'angular_length_deg': theta_b_deg,
            'depth_mm': depth_mm,
            'offset_mm': offset_mm,
            'deflection_deg': deflection_deg,
        }
    )


def drop(defect, azimuth, law='flat_sagitta'):
    return defect_drop(azimuth, defect, law=law, **B218)


def centre_drop(defect, law='flat_sagitta'):
    return float(drop(defect, defect.center_azimuth, law))


def sagitta(distance):
    """Rb - sqrt(Rb² - d²) written naively: an independent check of the module's stable form."""
    return BALL_RADIUS - math.sqrt(BALL_RADIUS**2 - distance**2)


def fine_grid(defect, half_span, step):
    """Azimuths φc + k·step covering [φc - half_span, φc + half_span] [rad]."""
    count = int(round(half_span / step))
    return defect.center_azimuth + step * np.arange(-count, count + 1)


def nonzero_extent(defect, half_span, step, law='flat_sagitta'):
    """Angular extent [rad] of h > 0 measured on a grid: within 2 steps below the truth."""
    azimuth = fine_grid(defect, half_span, step)
    index = np.flatnonzero(drop(defect, azimuth, law) > 0.0)
    return (index[-1] - index[0]) * step


def platform_length(defect, half_span, step, level):
    """Angular length [rad] of the set h == level measured on a grid (within 2 steps)."""
    azimuth = fine_grid(defect, half_span, step)
    index = np.flatnonzero(drop(defect, azimuth) == level)
    assert index.size and np.all(np.diff(index) == 1), 'platform must be one interval'
    return (index[-1] - index[0]) * step


# --------------------------------------------------------------------------------------------
# Reference values, docs/model.md §10.5 (b218, flat law, defect centre)
# --------------------------------------------------------------------------------------------


def test_centre_drop_one_millimetre_width():
    # C6 / docs/model.md §10.5: h_centre = 11.2543 µm for a = 1 mm with H large.  θb = 6° so
    # the end edges are farther than a/2 and only the width limits.
    defect = make_defect(a_mm=1.0, theta_b_deg=6.0, depth_mm=10.0)
    h = centre_drop(defect)
    assert_printed(h / UM, 11.2543, 4)
    # Same number from the naive sagitta: two float evaluations of one formula,
    # agreeing to rounding (cancellation in the naive form costs ~1e-12 relative).
    assert h == pytest.approx(sagitta(0.5 * MM), rel=1e-10)


@pytest.mark.parametrize(
    'a_mm, h_um, decimals',
    [
        # docs/model.md §10.5, "h_a vs a" row, printed to these decimals.
        (0.02, 0.0045, 4),
        (0.1, 0.1125, 4),
        (0.3, 1.012, 3),
        (0.5, 2.81, 2),
        (1.0, 11.25, 2),
        (2.0, 45.1, 1),
        (3.0, 101.7, 1),
    ],
)
def test_width_limited_drop_table(a_mm, h_um, decimals):
    # θb = 10° puts the end edges >= 4.5 mm away (> a/2) and H = 1 mm > 101.7 µm:
    # the width alone limits the centre drop.
    defect = make_defect(a_mm=a_mm, theta_b_deg=10.0, depth_mm=1.0)
    assert_printed(centre_drop(defect) / UM, h_um, decimals)


def test_paper_deflection_case_drop_is_nanometres():
    # docs/model.md §10.4: a = 0.02 mm gives h_a = 4.5 nm.
    defect = make_defect(a_mm=0.02, theta_b_deg=2.0, depth_mm=0.05)
    assert_printed(centre_drop(defect) / 1.0e-9, 4.5, 1)


@pytest.mark.parametrize(
    'depth_mm, theta_a_deg',
    [
        # docs/model.md §10.5, "θa (flat)" row, printed to 3 decimals.
        (0.01, 0.366),
        (0.05, 0.817),
        (0.1, 1.154),
    ],
)
def test_platform_start_angle_table(depth_mm, theta_a_deg):
    defect = make_defect(a_mm=3.0, theta_b_deg=4.0, depth_mm=depth_mm)
    theta_a = platform_start_angle(defect, BALL_RADIUS, OUTER_RACEWAY_RADIUS)
    assert_printed(math.degrees(theta_a), theta_a_deg, 3)


def test_fig14_depth_limited_platform():
    # docs/model.md §10.5, Fig. 14: a = 3 mm, θb = 4°: h = min(H, 101.7 µm), so H = 0.05 mm is
    # depth-limited: a platform h = H of length θb - 2θa (C6).
    defect = make_defect(a_mm=3.0, theta_b_deg=4.0, depth_mm=0.05)
    assert centre_drop(defect) == defect.depth  # the cap is applied exactly
    theta_a = platform_start_angle(defect, BALL_RADIUS, OUTER_RACEWAY_RADIUS)
    expected = defect.angular_length - 2.0 * theta_a
    step = 1.0e-6  # [rad] 0.07 µm of track; grid lengths are within 2 steps
    measured = platform_length(defect, defect.angular_length, step, defect.depth)
    assert expected - 2.0 * step <= measured <= expected
    assert_printed(math.degrees(expected), 2.366, 3)  # 4° - 2·0.817° (docs/model.md §10.5 θa row)


@pytest.mark.parametrize(
    'theta_b_deg, length_deg',
    [
        # docs/model.md §10.5, Fig. 18 (a = 1 mm, H = 0.1 mm) prints 0.23°, 1.23°, 3.23°, 5.22°.
        # The width-limited platform is |s| <= b/2 - a/2, of length θb - a/Ro =
        # θb - 0.7757°: 0.2243°, 1.2243°, 3.2243°, 5.2243°.  The document's list is not
        # self-consistent (a length θb - const cannot give both 3.23 and 5.22); it
        # rounded 0.7757 to 0.77 for the first three.  The values here are the
        # correct 2-decimal roundings.
        (1.0, 0.22),
        (2.0, 1.22),
        (4.0, 3.22),
        (6.0, 5.22),
    ],
)
def test_fig18_width_limited_platform(theta_b_deg, length_deg):
    defect = make_defect(a_mm=1.0, theta_b_deg=theta_b_deg, depth_mm=0.1)
    plateau = centre_drop(defect)
    assert_printed(plateau / UM, 11.25, 2)  # docs/model.md §10.5: the peak saturates at 11.25 µm
    expected = defect.angular_length - defect.axial_width / OUTER_RACEWAY_RADIUS
    step = 1.0e-6  # [rad]; grid lengths are within 2 steps
    measured = platform_length(defect, defect.angular_length, step, plateau)
    assert expected - 2.0 * step <= measured <= expected
    assert_printed(math.degrees(expected), length_deg, 2)


def test_fig18_peak_grows_then_saturates_with_length():
    # docs/model.md §10.5 / C7: the peak grows with θb until 11.25 µm is reached at θb ≈ 0.78°
    # (= a/Ro), then stays constant.
    saturation = 1.0 * MM / OUTER_RACEWAY_RADIUS
    assert_printed(math.degrees(saturation), 0.78, 2)
    peaks = [
        centre_drop(make_defect(a_mm=1.0, theta_b_deg=t, depth_mm=0.1))
        for t in (0.2, 0.4, 0.6, 0.7, 0.8, 1.0, 2.0, 4.0, 6.0)
    ]
    assert np.all(np.diff(peaks[:5]) > 0.0)
    assert peaks[4:] == [peaks[4]] * 5  # exactly the width-limited sagitta
    # Below saturation the peak is the edge sagitta at the centre, b/2 away.
    assert peaks[0] == pytest.approx(
        sagitta(0.5 * OUTER_RACEWAY_RADIUS * math.radians(0.2)), rel=1e-9
    )


@pytest.mark.parametrize(
    'offset_mm, h_um',
    [
        # docs/model.md §10.5, Fig. 20 (a = 1 mm, H = 0.05 mm, θb = 6°), printed to 2 decimals.
        (0.0, 11.25),
        (0.1, 7.20),
        (0.25, 2.81),
        (0.4, 0.45),
        (0.45, 0.11),
        (0.5, 0.0),
    ],
)
@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_fig20_offset_table(offset_mm, h_um, sign):
    # A signed offset: ±L give the same drop.
    defect = make_defect(a_mm=1.0, theta_b_deg=6.0, depth_mm=0.05, offset_mm=sign * offset_mm)
    assert_printed(centre_drop(defect) / UM, h_um, 2)


@pytest.mark.parametrize('law', DROP_LAWS)
@given(
    a_mm=st.floats(0.01, 5.0),
    excess=st.floats(0.0, 3.0),
    sign=st.sampled_from([1, -1]),
    theta_b_deg=st.floats(0.1, 20.0),
)
@settings(max_examples=50, deadline=None)
def test_disengaged_once_offset_reaches_half_width(law, a_mm, excess, sign, theta_b_deg):
    # C6 / docs/model.md §10.3: h ≡ 0 for |L| >= a/2 (αβ = 0), with every law.
    defect = make_defect(a_mm, theta_b_deg, 0.1, offset_mm=sign * (0.5 * a_mm + excess))
    azimuth = np.linspace(0.0, 2.0 * math.pi, 20001)
    azimuth = np.concatenate([azimuth, defect.center_azimuth + np.linspace(-0.2, 0.2, 20001)])
    assert not np.any(drop(defect, azimuth, law))
    assert defect_zone(defect, OUTER_RACEWAY_RADIUS) is None


# --------------------------------------------------------------------------------------------
# Deflection, docs/model.md §10.4 (Figs. 22/23: a = 0.02 mm, H = 0.05 mm, θb = 2°)
# --------------------------------------------------------------------------------------------


def fig22_defect(deflection_deg):
    return make_defect(a_mm=0.02, theta_b_deg=2.0, depth_mm=0.05, deflection_deg=deflection_deg)


def test_fig22_arc_length_and_critical_angle():
    defect = fig22_defect(0.0)
    assert_printed(OUTER_RACEWAY_RADIUS * defect.angular_length / MM, 2.5783, 4)  # b, §10.4
    alpha_gamma = critical_deflection_angle(defect, OUTER_RACEWAY_RADIUS)
    # tan αγ = a/b (eq. 8); exact up to the rounding of atan2 and one product.
    assert math.tan(alpha_gamma) == pytest.approx(
        0.02 * MM / (OUTER_RACEWAY_RADIUS * defect.angular_length), rel=1e-14
    )


def test_fig22_effective_length_numbers():
    alpha_gamma = critical_deflection_angle(fig22_defect(0.0), OUTER_RACEWAY_RADIUS)
    # docs/model.md §10.4: θ_eff = 2.000° up to αγ ...
    for deflection in np.linspace(0.0, alpha_gamma, 12, endpoint=False):
        theta_eff = effective_angular_length(
            fig22_defect(math.degrees(deflection)), OUTER_RACEWAY_RADIUS
        )
        assert_printed(math.degrees(theta_eff), 2.000, 3)
    # ... 1.778° at 0.5°, 0.889° at 1°.
    for deflection_deg, theta_eff_deg in ((0.5, 1.778), (1.0, 0.889), (-1.0, 0.889)):
        theta_eff = effective_angular_length(fig22_defect(deflection_deg), OUTER_RACEWAY_RADIUS)
        assert_printed(math.degrees(theta_eff), theta_eff_deg, 3)


def test_effective_length_branches_meet_at_critical_angle():
    # Eq. (8): θb/cos αγ = a/(Ro sin αγ) when tan αγ = a/b; both sides are one
    # division apart, so they agree to a few ulp.
    defect = fig22_defect(0.0)
    alpha_gamma = critical_deflection_angle(defect, OUTER_RACEWAY_RADIUS)
    below = defect.angular_length / math.cos(alpha_gamma)
    above = defect.axial_width / (OUTER_RACEWAY_RADIUS * math.sin(alpha_gamma))
    assert below == pytest.approx(above, rel=1e-13)


@pytest.mark.parametrize('deflection_deg', [0.0, 0.2, 0.44, 0.45, 0.5, 1.0, 5.0, -0.3, -1.0])
def test_fig22_effective_length_matches_measured_extent(deflection_deg):
    # C6: θ_eff of eq. (8) is the extent of h > 0 along the track measured from
    # defect_drop, and the length of defect_zone.  0.44° and 0.45° straddle
    # αγ = 0.4444°.
    defect = fig22_defect(deflection_deg)
    theta_eff = effective_angular_length(defect, OUTER_RACEWAY_RADIUS)
    step = 1.0e-7  # [rad]: 7 nm of track, 1/3500 of the shortest θ_eff here (5°)
    measured = nonzero_extent(defect, 0.03, step)
    assert theta_eff - 2.0 * step <= measured <= theta_eff
    start, end = defect_zone(defect, OUTER_RACEWAY_RADIUS)
    # The zone and eq. (8) are two closed forms of one interval: a few ulp apart.
    assert end - start == pytest.approx(theta_eff, rel=1e-12)


def test_contact_condition_changes_at_critical_angle():
    # C7 / docs/model.md §10.4: below αγ the track leaves through the end edges (|s'| = b/2,
    # condition I-IV), above it through the long sides (|w'| = a/2, II-III); so
    # θ_eff grows with αβ below αγ and shrinks above it.
    base = fig22_defect(0.0)
    alpha_gamma = critical_deflection_angle(base, OUTER_RACEWAY_RADIUS)
    half_b = 0.5 * OUTER_RACEWAY_RADIUS * base.angular_length
    half_a = 0.5 * base.axial_width
    for fraction in (0.3, 0.9, 1.1, 3.0):
        deflection = fraction * alpha_gamma
        defect = fig22_defect(math.degrees(deflection))
        start, end = defect_zone(defect, OUTER_RACEWAY_RADIUS)
        s_end = 0.5 * (end - start) * OUTER_RACEWAY_RADIUS
        if fraction < 1.0:
            assert s_end * math.cos(deflection) == pytest.approx(half_b, rel=1e-12)
            assert s_end * math.sin(deflection) < half_a
        else:
            assert s_end * math.sin(deflection) == pytest.approx(half_a, rel=1e-12)
            assert s_end * math.cos(deflection) < half_b
    lengths = [
        effective_angular_length(fig22_defect(math.degrees(f * alpha_gamma)), OUTER_RACEWAY_RADIUS)
        for f in (0.0, 0.5, 0.99, 1.01, 2.0, 4.0)
    ]
    assert lengths[0] < lengths[1] < lengths[2]
    assert lengths[3] > lengths[4] > lengths[5]


# --------------------------------------------------------------------------------------------
# The [FLAG] laws, docs/model.md §10.2
# --------------------------------------------------------------------------------------------


def test_concave_exact_edge_drop_at_one_degree():
    # docs/model.md §10.2: at θi = 1° from the start edge the concave form gives 63.8 µm
    # against 75.0 µm for the flat sagitta ("about 15 % smaller").  a = 20 mm and
    # H = 1 mm keep the width and the depth out of the way; θb = 4° > 2·1°.
    defect = make_defect(a_mm=20.0, theta_b_deg=4.0, depth_mm=1.0)
    azimuth = defect.center_azimuth - 0.5 * defect.angular_length + math.radians(1.0)
    concave = float(drop(defect, azimuth, 'concave_exact'))
    flat = float(drop(defect, azimuth, 'flat_sagitta'))
    assert_printed(concave / UM, 63.8, 1)
    assert_printed(flat / UM, 75.0, 1)
    assert_printed(1.0 - concave / flat, 0.15, 2)


def test_curvature_gap_width_limited_drop():
    # docs/model.md §10.2: in the conforming groove the width-limited drop is 0.50 µm for
    # a = 1 mm instead of 11.25 µm, "about 22x" smaller (22.56x: between 22 and 23).
    defect = make_defect(a_mm=1.0, theta_b_deg=6.0, depth_mm=1.0)
    gap = centre_drop(defect, 'curvature_gap')
    assert_printed(gap / UM, 0.50, 2)
    kappa_w = 1.0 / BALL_RADIUS - 1.0 / OUTER_GROOVE_RADIUS
    assert gap == pytest.approx(0.5 * kappa_w * (0.5 * MM) ** 2, rel=1e-12)  # a few ulp
    assert 22.0 <= centre_drop(defect) / gap < 23.0


@pytest.mark.parametrize('law', DROP_LAWS)
@pytest.mark.parametrize('depth_mm', [0.01, 0.05, 0.1])
def test_platform_start_angle_is_where_edge_drop_reaches_depth(law, depth_mm):
    # θa of each law is where the edge drop computed by defect_drop reaches H.
    # a = 20 mm keeps the width from limiting (flat and concave: 6.3 mm sagitta;
    # curvature gap: 0.20 mm > H).  A relative step of 1e-6 pins θa far above the
    # rounding of the azimuth (~1e-15 relative).
    defect = make_defect(a_mm=20.0, theta_b_deg=6.0, depth_mm=depth_mm)
    theta_a = platform_start_angle(defect, BALL_RADIUS, OUTER_RACEWAY_RADIUS, law=law)
    start = defect.center_azimuth - 0.5 * defect.angular_length
    before, after = drop(defect, start + theta_a * np.array([1.0 - 1e-6, 1.0 + 1e-6]), law)
    assert before < defect.depth
    assert after == defect.depth


# --------------------------------------------------------------------------------------------
# Invariants (hypothesis over the valid geometry space)
# --------------------------------------------------------------------------------------------

geometries = st.builds(
    make_defect,
    a_mm=st.floats(0.01, 5.0),
    theta_b_deg=st.floats(0.1, 20.0),
    depth_mm=st.floats(0.001, 1.0),
    offset_mm=st.floats(-3.0, 3.0),
    deflection_deg=st.floats(-89.0, 89.0),
    center_deg=st.floats(0.0, 360.0, exclude_max=True),
)
laws = st.sampled_from(DROP_LAWS)


def near_defect(defect, fractions):
    """Azimuths φc + fraction·span (span well beyond the zone), plus a grid over ±7 rad."""
    span = 2.0 * (defect.angular_length + defect.axial_width / OUTER_RACEWAY_RADIUS)
    return np.concatenate(
        [defect.center_azimuth + span * np.asarray(fractions), np.linspace(-7.0, 7.0, 1001)]
    )


@given(
    defect=geometries, law=laws, fractions=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=50)
)
@settings(max_examples=300, deadline=None)
def test_drop_is_between_zero_and_depth(defect, law, fractions):
    h = drop(defect, near_defect(defect, fractions), law)
    assert np.all(np.isfinite(h))
    assert np.all(h >= 0.0)
    assert np.all(h <= defect.depth)


@given(defect=geometries, law=laws, u=st.floats(0.01, 0.99), v=st.floats(0.0, 1.0))
@settings(max_examples=300, deadline=None)
def test_drop_is_zero_outside_and_positive_inside_the_zone(defect, law, u, v):
    zone = defect_zone(defect, OUTER_RACEWAY_RADIUS)
    if zone is None:
        assert not np.any(drop(defect, near_defect(defect, np.linspace(-1, 1, 2001)), law))
        return
    start, end = zone
    length = end - start
    # A zone only a few ulp long is a grazing corner: which side of the rim its
    # points fall on is decided by rounding.  1e-9 rad is 1e6 times that.
    assume(length > 1.0e-9)
    # A track that runs along the spall's edge (|offset| = a/2, deflection ~1e-18 rad) is the
    # same grazing case along the track: zone and drop then disagree only by rounding.
    assume(abs(abs(defect.offset) - defect.axial_width / 2) > 1.0e-12)
    inside = start + u * length
    assert float(drop(defect, inside, law)) > 0.0
    # Outside: the rest of the circle, kept 1e-9 rad off the rim for the same reason.
    outside_length = 2.0 * math.pi - length - 2.0e-9
    assume(outside_length > 0.0)
    outside = end + 1.0e-9 + v * outside_length
    assert float(drop(defect, outside, law)) == 0.0


symmetric_geometries = st.one_of(
    st.builds(
        make_defect,
        a_mm=st.floats(0.01, 5.0),
        theta_b_deg=st.floats(0.1, 20.0),
        depth_mm=st.floats(0.001, 1.0),
        offset_mm=st.floats(-3.0, 3.0),
        center_deg=st.floats(0.0, 360.0, exclude_max=True),
    ),
    st.builds(
        make_defect,
        a_mm=st.floats(0.01, 5.0),
        theta_b_deg=st.floats(0.1, 20.0),
        depth_mm=st.floats(0.001, 1.0),
        deflection_deg=st.floats(-89.0, 89.0),
        center_deg=st.floats(0.0, 360.0, exclude_max=True),
    ),
)


@given(
    defect=symmetric_geometries,
    law=laws,
    fractions=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=50),
)
@settings(max_examples=300, deadline=None)
def test_drop_is_symmetric_in_s(defect, law, fractions):
    # C6: h(s) = h(-s) for αβ = 0 (any L).  For L = 0 it holds for any αβ too (the
    # rectangle is point-symmetric about the track).
    span = 2.0 * (defect.angular_length + defect.axial_width / OUTER_RACEWAY_RADIUS)
    delta = span * np.asarray(fractions)
    ahead = drop(defect, defect.center_azimuth + delta, law)
    behind = drop(defect, defect.center_azimuth - delta, law)
    np.testing.assert_allclose(ahead, behind, rtol=0.0, atol=H_ATOL)


def mirrored(defect, *, offset_sign):
    return Defect(
        defect.center_azimuth,
        defect.axial_width,
        defect.angular_length,
        defect.depth,
        offset=offset_sign * defect.offset,
        deflection=-defect.deflection,
    )


@given(
    defect=geometries, law=laws, fractions=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=50)
)
@settings(max_examples=200, deadline=None)
def test_mirror_symmetries(defect, law, fractions):
    # Mirroring the track (s -> -s) is the same as flipping αβ; mirroring across
    # it (w -> -w) is the same as flipping both L and αβ.  Every law has the
    # mirror symmetry of the ball, so h must follow.
    span = 2.0 * (defect.angular_length + defect.axial_width / OUTER_RACEWAY_RADIUS)
    delta = span * np.asarray(fractions)
    h = drop(defect, defect.center_azimuth + delta, law)
    np.testing.assert_allclose(
        h,
        drop(mirrored(defect, offset_sign=1.0), defect.center_azimuth - delta, law),
        rtol=0.0,
        atol=H_ATOL,
    )
    np.testing.assert_allclose(
        h,
        drop(mirrored(defect, offset_sign=-1.0), defect.center_azimuth + delta, law),
        rtol=0.0,
        atol=H_ATOL,
    )


@given(
    defect=geometries,
    law=laws,
    shift=st.floats(-20.0, 20.0),
    fractions=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=50),
)
@settings(max_examples=200, deadline=None)
def test_drop_depends_only_on_azimuth_relative_to_centre(defect, law, shift, fractions):
    # Rotating balls and defect together (also across φ = 0 and by whole turns)
    # leaves h unchanged: the wrap of s is right.  Shifts up to 20 rad add
    # rounding of ~ulp(27) = 3.6e-15 rad, i.e. 2.6e-16 m of track: within H_ATOL.
    span = 2.0 * (defect.angular_length + defect.axial_width / OUTER_RACEWAY_RADIUS)
    azimuth = defect.center_azimuth + span * np.asarray(fractions)
    shifted = Defect(
        defect.center_azimuth + shift,
        defect.axial_width,
        defect.angular_length,
        defect.depth,
        defect.offset,
        defect.deflection,
    )
    np.testing.assert_allclose(
        drop(defect, azimuth, law), drop(shifted, azimuth + shift, law), rtol=0.0, atol=H_ATOL
    )


@given(defect=geometries, fractions=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=50))
@settings(max_examples=200, deadline=None)
def test_alternative_laws_never_exceed_the_flat_sagitta(defect, fractions):
    # Both [FLAG] laws account for a race curving away from the ball, so they can
    # only lower the drop: h1_concave(θ) = sag(Ro sin θ) - Ro(1 - cos θ) <=
    # sag(Ro θ); and ½κ d² <= d²/(2Rb) <= sag(d) for κ < 1/Rb.  1e-12 relative
    # covers rounding in the three evaluations.
    azimuth = near_defect(defect, fractions)
    flat = drop(defect, azimuth, 'flat_sagitta')
    for law in ('concave_exact', 'curvature_gap'):
        assert np.all(drop(defect, azimuth, law) <= flat * (1.0 + 1e-12))


def paper_symmetric_drop(theta_i, defect, law):
    """
    docs/model.md §10.2 in the paper's variables, written independently of the module.

    h = min(h1(θi), h_a, H) with θi measured from the start edge in [0, θb].
    """
    if not 0.0 < theta_i < defect.angular_length:
        return 0.0
    edge = min(theta_i, defect.angular_length - theta_i)
    ro, rb = OUTER_RACEWAY_RADIUS, BALL_RADIUS
    if law == 'flat_sagitta':
        h1 = sagitta(min(ro * edge, rb))
    else:  # concave_exact, the three-term law of cosines of docs/model.md §10.2
        h1 = ro * math.cos(edge) - math.sqrt(rb**2 - (ro * math.sin(edge)) ** 2) - (ro - rb)
    return min(h1, sagitta(0.5 * defect.axial_width), defect.depth)


@given(
    a_mm=st.floats(0.01, 5.0),
    theta_b_deg=st.floats(0.1, 12.0),
    depth_mm=st.floats(0.001, 1.0),
    center_deg=st.floats(0.0, 360.0, exclude_max=True),
    law=st.sampled_from(['flat_sagitta', 'concave_exact']),
    fractions=st.lists(st.floats(-0.1, 1.1), min_size=1, max_size=30),
)
@settings(max_examples=200, deadline=None)
def test_symmetric_case_matches_paper_variables(
    a_mm, theta_b_deg, depth_mm, center_deg, law, fractions
):
    # docs/model.md §10.2 vs §10.1 (L = 0, αβ = 0).  The naive three-term concave form
    # cancels terms of size Ro = 0.074 m: its rounding is a few ulp(Ro) ≈ 1e-17 m,
    # well inside H_ATOL.  θb <= 12° keeps Ro sin θ < Rb (the concave edge exists).
    defect = make_defect(a_mm, theta_b_deg, depth_mm, center_deg=center_deg)
    start = defect.center_azimuth - 0.5 * defect.angular_length
    theta_i = defect.angular_length * np.asarray(fractions)
    expected = [paper_symmetric_drop(t, defect, law) for t in theta_i]
    np.testing.assert_allclose(drop(defect, start + theta_i, law), expected, rtol=0.0, atol=H_ATOL)


@given(
    a_mm=st.floats(0.01, 5.0),
    theta_b_deg=st.floats(0.1, 20.0),
    depth_mm=st.floats(0.001, 1.0),
    offset_mm=st.floats(-3.0, 3.0),
)
@settings(max_examples=200, deadline=None)
def test_offset_peak_formula(a_mm, theta_b_deg, depth_mm, offset_mm):
    # docs/model.md §10.3: along the track d = min(b/2 - |s|, a/2 - |L|), so the centre drop
    # is min(H, sag(b/2), sag(a/2 - |L|)) and 0 once |L| >= a/2.
    defect = make_defect(a_mm, theta_b_deg, depth_mm, offset_mm=offset_mm)
    half_b = 0.5 * OUTER_RACEWAY_RADIUS * defect.angular_length
    margin = 0.5 * defect.axial_width - abs(defect.offset)
    if margin <= 0.0:
        expected = 0.0
    else:
        expected = min(defect.depth, sagitta(min(half_b, margin, BALL_RADIUS)))
    assert centre_drop(defect) == pytest.approx(expected, rel=1e-9, abs=H_ATOL)


@given(
    a_mm=st.floats(0.01, 5.0),
    theta_b_deg=st.floats(0.1, 20.0),
    depth_mm=st.floats(0.001, 1.0),
    offset_mm=st.floats(-3.0, 3.0),
    deflection_deg=st.floats(-89.0, 89.0),
    fraction=st.floats(-0.6, 0.6),
)
@settings(max_examples=60, deadline=None)
def test_curvature_gap_is_the_minimum_over_the_rim(
    a_mm, theta_b_deg, depth_mm, offset_mm, deflection_deg, fraction
):
    # Brute force: sample the gap ½(κs Δs² + κw Δw²) densely along the four rim
    # edges (in track coordinates) and compare with the module's clipped
    # stationary points.  Sampling can only overestimate the minimum, by at most
    # ½·max(κs, κw)·(spacing/2)² (the sampled point nearest the true minimiser
    # is within half a spacing, and edge ends are sampled exactly).
    defect = make_defect(a_mm, theta_b_deg, 10.0, offset_mm, deflection_deg)
    zone = defect_zone(defect, OUTER_RACEWAY_RADIUS)
    assume(zone is not None)
    azimuth = 0.5 * (zone[0] + zone[1]) + fraction * (zone[1] - zone[0])
    module = float(drop(defect, azimuth, 'curvature_gap'))
    kappa_s = 1.0 / BALL_RADIUS - 1.0 / OUTER_RACEWAY_RADIUS
    kappa_w = 1.0 / BALL_RADIUS - 1.0 / OUTER_GROOVE_RADIUS
    s = OUTER_RACEWAY_RADIUS * (math.remainder(azimuth - defect.center_azimuth, 2 * math.pi))
    half_b = 0.5 * OUTER_RACEWAY_RADIUS * defect.angular_length
    half_a = 0.5 * defect.axial_width
    cos_d, sin_d = math.cos(defect.deflection), math.sin(defect.deflection)
    inside = (
        abs(s * cos_d - defect.offset * sin_d) < half_b
        and abs(-s * sin_d - defect.offset * cos_d) < half_a
    )
    if not inside:
        assert module == 0.0
        return
    samples = 20001
    best, spacing = math.inf, 0.0
    corners = [(-half_b, -half_a), (half_b, -half_a), (half_b, half_a), (-half_b, half_a)]
    for (p1, q1), (p2, q2) in zip(corners, corners[1:] + corners[:1], strict=True):
        t = np.linspace(0.0, 1.0, samples)
        along, across = p1 + t * (p2 - p1), q1 + t * (q2 - q1)  # defect frame
        rim_s = along * cos_d - across * sin_d  # back to track coordinates
        rim_w = defect.offset + along * sin_d + across * cos_d
        gap = 0.5 * (kappa_s * (rim_s - s) ** 2 + kappa_w * rim_w**2)
        best = min(best, float(gap.min()))
        spacing = max(spacing, math.hypot(p2 - p1, q2 - q1) / (samples - 1))
    bound = 0.5 * max(kappa_s, kappa_w) * (0.5 * spacing) ** 2
    expected = min(best, defect.depth)
    assert module <= expected * (1.0 + 1e-12)
    assert expected - module <= bound + 1e-12 * expected


@pytest.mark.parametrize('law', DROP_LAWS)
def test_curvature_and_concave_reduce_to_their_closed_forms_when_aligned(law):
    # For αβ = 0 the curvature gap is min(½κs ds², ½κw dw², H) and the concave law
    # min(h1(ds/Ro), sag(dw), H): check at a few points of a Fig. 20-like defect.
    defect = make_defect(a_mm=1.0, theta_b_deg=2.0, depth_mm=0.05, offset_mm=0.1)
    s = OUTER_RACEWAY_RADIUS * math.radians(1.0) * np.array([-0.95, -0.6, -0.2, 0.0, 0.3, 0.9])
    h = drop(defect, defect.center_azimuth + s / OUTER_RACEWAY_RADIUS, law)
    ds = 0.5 * OUTER_RACEWAY_RADIUS * defect.angular_length - np.abs(s)
    dw = 0.5 * defect.axial_width - abs(defect.offset)
    if law == 'curvature_gap':
        kappa_s = 1.0 / BALL_RADIUS - 1.0 / OUTER_RACEWAY_RADIUS
        kappa_w = 1.0 / BALL_RADIUS - 1.0 / OUTER_GROOVE_RADIUS
        expected = np.minimum(0.5 * kappa_s * ds**2, 0.5 * kappa_w * dw**2)
    elif law == 'concave_exact':
        theta = ds / OUTER_RACEWAY_RADIUS
        h1 = (
            OUTER_RACEWAY_RADIUS * np.cos(theta)
            - np.sqrt(BALL_RADIUS**2 - (OUTER_RACEWAY_RADIUS * np.sin(theta)) ** 2)
            - (OUTER_RACEWAY_RADIUS - BALL_RADIUS)
        )
        expected = np.minimum(h1, sagitta(dw))
    else:
        expected = np.array([sagitta(min(d, dw)) for d in ds])
    np.testing.assert_allclose(h, np.minimum(expected, defect.depth), rtol=0.0, atol=H_ATOL)


@pytest.mark.parametrize('law', DROP_LAWS)
def test_peak_trends(law):
    # C7 at the geometry level: the centre drop grows with H and a (until the
    # other limit binds) and shrinks with |L|, vanishing at L = a/2.
    def peak(**kw):
        args = dict(a_mm=1.0, theta_b_deg=4.0, depth_mm=0.1)
        args.update(kw)
        return centre_drop(make_defect(**args), law)

    by_depth = [peak(a_mm=3.0, depth_mm=d) for d in (0.0002, 0.0004, 0.001, 0.002)]
    by_width = [peak(a_mm=a) for a in (0.1, 0.3, 0.5, 1.0, 2.0)]
    by_offset = [peak(offset_mm=L) for L in (0.0, 0.1, 0.25, 0.4, 0.45)]
    assert np.all(np.diff(by_depth) > 0.0)
    assert np.all(np.diff(by_width) > 0.0)
    assert np.all(np.diff(by_offset) < 0.0)
    assert peak(offset_mm=0.5) == 0.0


# --------------------------------------------------------------------------------------------
# defect_drop interface
# --------------------------------------------------------------------------------------------


def test_drop_keeps_shape_and_matches_elementwise():
    defect = make_defect(
        a_mm=1.0, theta_b_deg=6.0, depth_mm=0.05, offset_mm=0.1, deflection_deg=3.0
    )
    rng = np.random.default_rng(7)
    azimuth = defect.center_azimuth + rng.uniform(-0.1, 0.1, size=(40, 16))
    for law in DROP_LAWS:
        h = drop(defect, azimuth, law)
        assert h.shape == (40, 16)
        elementwise = [float(drop(defect, float(phi), law)) for phi in azimuth.ravel()]
        np.testing.assert_array_equal(h.ravel(), elementwise)  # same arithmetic per element
        assert np.any(h > 0.0)
        # Only balls over the defect (as the model passes them: the law on all, no selection).
        inside = h > 0.0
        np.testing.assert_array_equal(drop(defect, azimuth[inside], law), h[inside])
    assert drop(defect, [4.7, 4.72]).shape == (2,)
    assert drop(defect, np.empty((0, 16))).shape == (0, 16)
    non_contiguous = azimuth[:, ::2]
    np.testing.assert_array_equal(drop(defect, non_contiguous), drop(defect, azimuth)[:, ::2])


@pytest.mark.parametrize(
    'kwargs, name',
    [
        (dict(law='sagitta'), 'law'),
        (dict(ball_radius=0.0), 'ball_radius'),
        (dict(ball_radius=float('nan')), 'ball_radius'),
        (dict(outer_raceway_radius=-1.0), 'outer_raceway_radius'),
        (dict(outer_raceway_radius=5.0e-3), 'outer_raceway_radius'),  # smaller than the ball
        (dict(outer_groove_radius=10.0e-3), 'outer_groove_radius'),  # ro < Rb: no groove
    ],
)
def test_drop_rejects_impossible_arguments(kwargs, name):
    args = dict(B218, law='flat_sagitta')
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        defect_drop(0.0, make_defect(1.0, 6.0, 0.05), **args)


def test_drop_is_fast_on_a_sweep():
    # A sweep evaluates 3600 instants x 16 balls.  Measured ~0.8 ms per call on
    # the dev machine; 25 ms (30x) catches a reintroduced Python loop (~100 ms for
    # 57 600 elements) without flaking on a loaded CI machine.  Best of 5 repeats
    # discards scheduling noise.
    defect = make_defect(
        a_mm=1.0, theta_b_deg=6.0, depth_mm=0.05, offset_mm=0.1, deflection_deg=3.0
    )
    azimuth = np.random.default_rng(1).uniform(0.0, 2.0 * math.pi, size=(3600, 16))
    for law in DROP_LAWS:
        seconds = (
            min(timeit.repeat(functools.partial(drop, defect, azimuth, law), number=5, repeat=5))
            / 5
        )
        assert seconds < 25.0e-3, (law, seconds)


# --------------------------------------------------------------------------------------------
# defect_from_mapping / defect_to_mapping
# --------------------------------------------------------------------------------------------

VALID = {
    'center_azimuth_deg': 270.0,
    'axial_width_mm': 3.0,
    'angular_length_deg': 4.0,
    'depth_mm': 0.05,
    'offset_mm': 0.0,
    'deflection_deg': 0.0,
}
REQUIRED = ('center_azimuth_deg', 'axial_width_mm', 'angular_length_deg', 'depth_mm')


def with_value(key, value):
    mapping = dict(VALID)
    mapping[key] = value
    return mapping


def assert_config_error(mapping, key):
    with pytest.raises(ConfigError) as caught:
        defect_from_mapping(mapping, source='defects/test.yaml')
    assert caught.value.key == key
    assert str(caught.value).startswith(key)
    assert 'defects/test.yaml' in str(caught.value)
    return str(caught.value)


def test_mapping_converts_units_once():
    defect = defect_from_mapping(VALID)
    assert defect == Defect(
        center_azimuth=math.radians(270.0),
        axial_width=3.0e-3,
        angular_length=math.radians(4.0),
        depth=0.05e-3,
    )


def test_optional_keys_default_to_zero():
    mapping = {key: VALID[key] for key in REQUIRED}
    defect = defect_from_mapping(mapping)
    assert defect.offset == 0.0
    assert defect.deflection == 0.0


def test_unknown_key_is_named_with_a_suggestion():
    mapping = dict(VALID)
    mapping['depth'] = 0.05
    message = assert_config_error(mapping, 'depth')
    assert "'depth_mm'" in message


def test_several_unknown_keys_are_all_named():
    mapping = dict(VALID, colour='red', axial_width=1.0)
    message = assert_config_error(mapping, 'axial_width')
    assert 'colour' in message


@pytest.mark.parametrize('key', REQUIRED)
def test_missing_required_key_is_named(key):
    mapping = dict(VALID)
    del mapping[key]
    assert_config_error(mapping, key)


@pytest.mark.parametrize('key', YAML_KEYS)
@pytest.mark.parametrize(
    'value',
    [
        None,
        'abc',
        '1e-3',
        True,
        False,
        [1.0],
        {'mm': 1.0},
        float('nan'),
        float('inf'),
        float('-inf'),
        np.nan,
        np.bool_(True),
    ],
)
def test_non_numeric_or_non_finite_value_is_named(key, value):
    message = assert_config_error(with_value(key, value), key)
    if value == '1e-3':
        assert '1.0e-3' in message  # the YAML 1.1 exponent hint


@pytest.mark.parametrize(
    'key, value',
    [
        ('axial_width_mm', 0.0),
        ('axial_width_mm', -1.0),
        ('depth_mm', 0.0),
        ('depth_mm', -0.05),
        ('angular_length_deg', 0.0),
        ('angular_length_deg', -4.0),
        ('angular_length_deg', 180.000001),
        ('angular_length_deg', 360.0),
        ('angular_length_deg', 720.0),
        ('deflection_deg', 90.0),
        ('deflection_deg', -90.0),
        ('deflection_deg', 135.0),
    ],
)
def test_impossible_value_is_named(key, value):
    message = assert_config_error(with_value(key, value), key)
    assert repr(value) in message


@pytest.mark.parametrize(
    'key, value',
    [
        ('angular_length_deg', 180.0),
        ('deflection_deg', 89.9),
        ('deflection_deg', -89.9),
        ('offset_mm', -0.4),
        ('offset_mm', 2.0),
        ('axial_width_mm', 1),
        ('depth_mm', np.float32(0.1)),
        ('center_azimuth_deg', np.int64(90)),
    ],
)
def test_boundary_and_numpy_values_are_accepted(key, value):
    defect = defect_from_mapping(with_value(key, value))
    assert all(
        type(getattr(defect, name)) is float
        for name in (
            'center_azimuth',
            'axial_width',
            'angular_length',
            'depth',
            'offset',
            'deflection',
        )
    )


@pytest.mark.parametrize(
    'center_deg, wrapped_deg',
    [
        (-90.0, 270.0),
        (630.0, 270.0),
        (360.0, 0.0),
        (-1.0e-15, 0.0),
        (0.0, 0.0),
        (-720.0, 0.0),
    ],
)
def test_center_azimuth_is_wrapped(center_deg, wrapped_deg):
    defect = defect_from_mapping(with_value('center_azimuth_deg', center_deg))
    assert 0.0 <= defect.center_azimuth < 2.0 * math.pi
    # Wrapping subtracts whole turns of 2π: a few ulp of the angle.
    assert math.degrees(defect.center_azimuth) == pytest.approx(wrapped_deg, abs=1e-12)


@pytest.mark.parametrize('mapping', [None, [('depth_mm', 1.0)], 'depth_mm: 1', 3.0])
def test_non_mapping_is_rejected(mapping):
    with pytest.raises(ConfigError) as caught:
        defect_from_mapping(mapping, source='x.yaml')
    assert caught.value.key == 'defect'


@pytest.mark.parametrize(
    'field, value',
    [
        ('depth', -1.0e-3),
        ('axial_width', 0.0),
        ('angular_length', 4.0),
        ('deflection', math.pi / 2),
        ('offset', math.inf),
        ('center_azimuth', math.nan),
        ('depth', '0.05'),
        ('depth', True),
    ],
)
def test_dataclass_validates_its_fields(field, value):
    fields = dict(center_azimuth=1.0, axial_width=1.0e-3, angular_length=0.05, depth=1.0e-4)
    fields[field] = value
    with pytest.raises(ValueError, match=f'Defect.{field}'):
        Defect(**fields)


def test_dataclass_is_frozen():
    defect = defect_from_mapping(VALID)
    with pytest.raises(AttributeError):
        defect.depth = 1.0


def signed_magnitudes(limit):
    """Zero or a value of magnitude in [1e-9, limit]."""
    return st.one_of(st.just(0.0), st.floats(1.0e-9, limit), st.floats(-limit, -1.0e-9))


# Magnitudes near 1e-308 would turn subnormal in SI (x/1000, x·π/180), where
# floats carry fewer significant bits and no relative bound holds; no defect
# dimension is that small, so the strategies start at 1e-9 (or exactly 0).
valid_mappings = st.fixed_dictionaries(
    {
        'center_azimuth_deg': st.one_of(st.just(0.0), st.floats(1.0e-9, 360.0, exclude_max=True)),
        'axial_width_mm': st.floats(1.0e-4, 50.0),
        'angular_length_deg': st.floats(1.0e-4, 180.0),
        'depth_mm': st.floats(1.0e-6, 10.0),
        'offset_mm': signed_magnitudes(50.0),
        'deflection_deg': signed_magnitudes(89.999),
    }
)


def angle_difference_deg(first, second):
    return (first - second + 180.0) % 360.0 - 180.0


@given(mapping=valid_mappings)
@settings(max_examples=300, deadline=None)
def test_mapping_round_trip(mapping):
    # mapping -> Defect -> mapping: two correctly rounded conversions (x/1000 and
    # x·1000, or x·π/180 and x·180/π) are at most ~2 ulp apart; 1e-15 relative is
    # ~4.5 ulp.  The centre is compared as an angle: 359.99999999999994° may wrap to
    # 0°, the same azimuth.
    back = defect_to_mapping(defect_from_mapping(mapping))
    assert set(back) == set(YAML_KEYS)
    for key in YAML_KEYS:
        assert type(back[key]) is float
        if key == 'center_azimuth_deg':
            assert abs(angle_difference_deg(back[key], mapping[key])) <= 1e-12
        else:
            assert back[key] == pytest.approx(mapping[key], rel=1e-15, abs=0.0)
    # And the Defect survives a trip through YAML text unchanged (same ~ulp bound).
    again = defect_from_mapping(yaml.safe_load(yaml.safe_dump(back)))
    first = defect_from_mapping(mapping)
    for name in ('axial_width', 'angular_length', 'depth', 'offset', 'deflection'):
        assert getattr(again, name) == pytest.approx(getattr(first, name), rel=1e-15, abs=0.0)


def test_round_trip_fills_optional_keys():
    mapping = {key: VALID[key] for key in REQUIRED}
    assert defect_to_mapping(defect_from_mapping(mapping)) == pytest.approx(
        dict(mapping, offset_mm=0.0, deflection_deg=0.0), rel=1e-15
    )


# --------------------------------------------------------------------------------------------
# The bundled default defect
# --------------------------------------------------------------------------------------------


def test_bundled_fig14_defect():
    path = ROOT / 'config' / 'defects' / 'fig14.yaml'
    defect = defect_from_mapping(
        yaml.safe_load(path.read_text(encoding='utf-8')), source=str(path)
    )
    # Paper Fig. 14: centre 270°, a = 3 mm, θb = 4°, H = 0.05 mm, L = 0, αβ = 0.
    assert defect == make_defect(a_mm=3.0, theta_b_deg=4.0, depth_mm=0.05)
    # docs/model.md §10.5: depth-limited (h_a = 101.7 µm > H), so the peak is H itself.
    assert centre_drop(defect) == defect.depth
    start, end = defect_zone(defect, OUTER_RACEWAY_RADIUS)
    assert math.degrees(start) == pytest.approx(268.0, abs=1e-12)  # 270° - θb/2, a few ulp
    assert math.degrees(end) == pytest.approx(272.0, abs=1e-12)
