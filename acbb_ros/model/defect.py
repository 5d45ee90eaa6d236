"""
Localized outer-raceway defect: geometry and the radial drop h of a ball centre.

The defect is a rectangular spall of circumferential length b = Ro·θb and axial
width a, depth H, centred on the outer raceway at azimuth φc, offset axially by
L from the ball track and rotated by αβ (docs/model.md §10, paper eqs. 1-13).
A ball whose foot (nominal contact point) lies inside the rectangle bridges the
rim and its centre drops radially outward by h >= 0; the solver subtracts h from
the radial groove-centre distance (docs/model.md §3, eq. 14).

Conventions
-----------
* SI inside: lengths [m], angles [rad].  The YAML edge (``*_mm``, ``*_deg``
  keys) is converted exactly once, in :func:`defect_from_mapping`.
* Raceway-surface coordinates: s = Ro·wrap(φ - φc) along the track, with wrap
  to (-π, π], and w across it.  The ball track is the nominal outer contact
  track, w_track = 0, held fixed in time (docs/model.md §10.2, [FLAG] track
  location).
* The defect rectangle is centred at (s, w) = (0, L) and rotated by αβ; in its
  own frame the foot is at
  ``s' =  s cos αβ + (w_track - L) sin αβ`` and
  ``w' = -s sin αβ + (w_track - L) cos αβ`` (docs/model.md §10.1).
  ``ds = b/2 - |s'|`` is the distance from the foot to the start/end edges and
  ``dw = a/2 - |w'|`` the distance to the long sides; the foot is inside when
  both are positive.  Outside, h = 0.
* Every law is capped by the depth H (the ball touches the bottom) and is
  continuous: h -> 0 as the foot reaches the rim.

Drop laws (``DROP_LAWS``, docs/model.md §12.4)
----------------------------------------------
``'flat_sagitta'`` (default, docs/model.md §10.1)
    h = min(H, Rb - sqrt(Rb² - d²)) with d = min(ds, dw), the distance from the
    foot to the nearest rim edge: the sagitta of the ball over that distance.
    This covers the paper's symmetric (eq. 6), offset (eq. 7) and deflection
    (eqs. 11, 13) distributions with one formula.
``'concave_exact'`` (docs/model.md §10.2, [FLAG] alternative for eq. 1)
    The circumferential (edge) drop uses the exact 2-D form for a concave race,
    the law of cosines about the ring centre O,
    h1(θ) = Ro cos θ - sqrt(Rb² - Ro² sin² θ) - (Ro - Rb) with θ = ds/Ro;
    the width bridging stays the flat sagitta of dw.  h = min(h1, h_w, H).
    About 15 % below the flat law for b218 (63.8 µm vs 75.0 µm at θ = 1°).
``'curvature_gap'`` (docs/model.md §10.2, [FLAG] physically better, not the paper)
    The gap between ball and raceway near the contact, minimised over the rim:
    h = min over rim points of ½(κs Δs² + κw Δw²), with κs = 1/Rb - 1/Ro and
    κw = 1/Rb - 1/ro (ro the outer groove radius), capped by H.  In the
    conforming groove the width-limited drop is ~22x smaller than the flat law
    for b218 (a = 1 mm: 0.50 µm instead of 11.25 µm).

The caller represents "no defect" by ``None``; this module never sees it.
"""

from dataclasses import dataclass
import functools
import math

import numpy as np

from acbb_ros.checks import excerpt, is_real, suggestion
from acbb_ros.errors import ConfigError
from acbb_ros.model.bearing import read_yaml
from acbb_ros.paths import bundled_or_path

DROP_LAWS = ('flat_sagitta', 'concave_exact', 'curvature_gap')
"""Names of the drop laws, default first (see the module docstring)."""

DEFAULT_DROP_LAW = DROP_LAWS[0]

_TWO_PI = 2.0 * math.pi

# A localized defect spans at most half the raceway.  The track coordinate is
# wrapped to (-π, π], so longer defects would also alias in s.
_MAX_ANGULAR_LENGTH = math.pi

# |αβ| = 90° would put the rectangle's length across the track: that is the same
# defect with a and b swapped, and cos αβ = 0 breaks eq. (8).
_MAX_ABS_DEFLECTION = 0.5 * math.pi


@dataclass(frozen=True)
class Defect:
    """
    One rectangular spall on the outer raceway, in SI units.

    Built once per bearing configuration (usually by
    :func:`defect_from_mapping`).  The constructor validates every field and
    normalises ``center_azimuth`` to [0, 2π); an impossible value raises
    ``ValueError`` naming the field.

    Attributes
    ----------
    center_azimuth : float
        φc, azimuth of the defect centre [rad], in [0, 2π).
    axial_width : float
        a, axial width of the upper surface [m], > 0.
    angular_length : float
        θb, angular distance between the start and end edges [rad],
        in (0, π]; the circumferential length is b = Ro·θb.
    depth : float
        H, radial depth [m], > 0.
    offset : float
        L, signed axial offset of the defect centreline from the ball
        track [m].
    deflection : float
        αβ, deflection of the defect centreline from the track direction
        [rad], in (-π/2, π/2).

    """

    center_azimuth: float  # φc [rad], normalised to [0, 2π)
    axial_width: float  # a [m]
    angular_length: float  # θb [rad]
    depth: float  # H [m]
    offset: float = 0.0  # L [m], signed
    deflection: float = 0.0  # αβ [rad]

    def __post_init__(self):
        for name, unit in _SI_UNITS.items():
            raw = getattr(self, name)
            value = _as_real(raw)
            problem = 'must be a real number' if value is None else _range_problem(name, value)
            if problem is not None:
                raise ValueError(f'Defect.{name}: {problem} (got {raw!r} {unit})')
            if name == 'center_azimuth':
                value = _wrap_two_pi(value)
            object.__setattr__(self, name, value)


_SI_UNITS = {
    'center_azimuth': 'rad',
    'axial_width': 'm',
    'angular_length': 'rad',
    'depth': 'm',
    'offset': 'm',
    'deflection': 'rad',
}


def _mm_to_m(value):
    return value / 1000.0


def _m_to_mm(value):
    return value * 1000.0


# field -> (YAML key, YAML unit, YAML -> SI, SI -> YAML, default [YAML unit] or None if required)
_YAML_SCHEMA = {
    'center_azimuth': ('center_azimuth_deg', 'deg', math.radians, math.degrees, None),
    'axial_width': ('axial_width_mm', 'mm', _mm_to_m, _m_to_mm, None),
    'angular_length': ('angular_length_deg', 'deg', math.radians, math.degrees, None),
    'depth': ('depth_mm', 'mm', _mm_to_m, _m_to_mm, None),
    'offset': ('offset_mm', 'mm', _mm_to_m, _m_to_mm, 0.0),
    'deflection': ('deflection_deg', 'deg', math.radians, math.degrees, 0.0),
}

YAML_KEYS = tuple(spec[0] for spec in _YAML_SCHEMA.values())
"""The keys of a defect mapping, in schema order."""


def _as_real(value):
    """
    Return ``value`` as a float, or None when it is not a real number.

    Booleans are rejected although Python counts them as integers: ``true`` in
    a YAML file is never meant as a length.
    """
    return float(value) if is_real(value) else None


def _range_problem(name, value):
    """
    Describe why the SI ``value`` of field ``name`` is impossible, or None.

    The words are unit-free or give both units so that the dataclass and the
    YAML loader can share them.
    """
    if not math.isfinite(value):
        return 'must be finite'
    if name in ('axial_width', 'depth') and value <= 0.0:
        return 'must be > 0'
    if name == 'angular_length' and not 0.0 < value <= _MAX_ANGULAR_LENGTH:
        return 'must be in (0, 180] deg: a localized defect spans at most half the raceway'
    if name == 'deflection' and not abs(value) < _MAX_ABS_DEFLECTION:
        return 'must lie strictly between -90 and 90 deg'
    return None


def _wrap_two_pi(angle):
    """Wrap a finite scalar angle [rad] to [0, 2π)."""
    wrapped = angle % _TWO_PI
    # A tiny negative angle rounds to exactly 2π; it is 0.
    return 0.0 if wrapped >= _TWO_PI else wrapped


def defect_from_mapping(mapping, source=None):
    """
    Build a :class:`Defect` from a YAML-style mapping in mm and degrees.

    Parameters
    ----------
    mapping : collections.abc.Mapping
        Keys ``center_azimuth_deg``, ``axial_width_mm``,
        ``angular_length_deg``, ``depth_mm`` (required) and ``offset_mm``,
        ``deflection_deg`` (optional, default 0).  Values are real numbers
        (not booleans, not strings).  ``center_azimuth_deg`` may be any finite
        value; it is wrapped to [0, 360).
    source : str, optional
        Where the mapping came from (a file name), quoted in error messages.

    Returns
    -------
    Defect
        The defect in SI units [m, rad].

    Raises
    ------
    ConfigError
        For an unknown, missing, non-numeric, non-finite or impossible value;
        ``key`` names the offending key.

    """
    if not hasattr(mapping, 'keys') or not hasattr(mapping, '__getitem__'):
        raise ConfigError(
            'defect',
            f'must be a mapping of {", ".join(YAML_KEYS)}, got {type(mapping).__name__}',
            source,
        )
    unknown = sorted(str(key) for key in mapping.keys() if key not in YAML_KEYS)
    if unknown:
        hints = []
        for key in unknown:
            hints.append(f'{excerpt(key)}{suggestion(key, YAML_KEYS)}')
        raise ConfigError(
            unknown[0],
            f'unknown defect key{"s" if len(unknown) > 1 else ""} {", ".join(hints)}; '
            f'allowed: {", ".join(YAML_KEYS)}',
            source,
        )
    values = {}
    for name, (key, unit, to_si, _from_si, default) in _YAML_SCHEMA.items():
        if key not in mapping:
            if default is None:
                raise ConfigError(key, f'required defect key is missing [{unit}]', source)
            values[name] = to_si(default)
            continue
        raw = mapping[key]
        value = _as_real(raw)
        if value is None:
            hint = ''
            if isinstance(raw, str):
                # PyYAML (YAML 1.1) reads 1e-3 as text; 1.0e-3 is a float.
                hint = '; YAML reads an exponent without a dot (1e-3) as text: write 1.0e-3'
            raise ConfigError(
                key,
                f'must be a real number [{unit}], got {type(raw).__name__} {excerpt(raw)}{hint}',
                source,
            )
        values[name] = to_si(value)
        problem = _range_problem(name, values[name])
        if problem is not None:
            raise ConfigError(key, f'{problem} (got {excerpt(raw)} {unit})', source)
    return Defect(**values)


def defect_to_mapping(defect):
    """
    Return the YAML-style mapping of ``defect`` (mm and degrees).

    The inverse of :func:`defect_from_mapping`, with every key present and
    plain Python floats, so the result can be dumped with ``yaml.safe_dump``.
    """
    mapping = {}
    for name, (key, _unit, _to_si, from_si, _default) in _YAML_SCHEMA.items():
        mapping[key] = from_si(getattr(defect, name))
    return mapping


def check_defect_fits(defect, bearing, source=None):
    """Raise ConfigError (naming the YAML key) if ``defect`` does not fit ``bearing``.

    A defect configured for one bearing (the bundled fig14 spall belongs to
    b218) can be impossible on another:

    * wider than the raceway: the axial extent |L| + a/2 beyond the outer
      groove radius ro (no groove is wider than its circle's diameter 2 ro);
      the key is ``axial_width_mm`` (``offset_mm`` if the offset alone is);
    * deeper than the ball can drop: H above the ball radius (the sagitta of
      a ball over any spall is at most its radius), ``depth_mm``;
    * longer than the ball spacing: theta_b above one ball pitch 2 pi / Z (two
      balls in the spall at once; the signature assumes one passage per
      pitch), ``angular_length_deg``.
    """
    ro, rb, z = bearing.outer_groove_radius, bearing.ball_radius, bearing.ball_count
    if abs(defect.offset) >= ro:
        raise ConfigError(
            'offset_mm',
            f'|{defect.offset * 1e3:g}| mm puts the defect beyond the outer groove '
            f'(radius {ro * 1e3:g} mm) of bearing {bearing.name}',
            source,
        )
    if abs(defect.offset) + defect.axial_width / 2 > ro:
        raise ConfigError(
            'axial_width_mm',
            f'{defect.axial_width * 1e3:g} mm (at offset {defect.offset * 1e3:g} mm) is wider '
            f'than the outer raceway of bearing {bearing.name}: |L| + a/2 must not exceed the '
            f'groove radius {ro * 1e3:g} mm',
            source,
        )
    if defect.depth > rb:
        raise ConfigError(
            'depth_mm',
            f'{defect.depth * 1e3:g} mm is deeper than a ball of bearing {bearing.name} can '
            f'drop (its radius, {rb * 1e3:g} mm)',
            source,
        )
    pitch = 2 * math.pi / z
    if defect.angular_length > pitch:
        raise ConfigError(
            'angular_length_deg',
            f'{math.degrees(defect.angular_length):g} deg is longer than the ball spacing of '
            f'bearing {bearing.name} ({z} balls: {math.degrees(pitch):g} deg)',
            source,
        )


def critical_deflection_angle(defect, outer_raceway_radius):
    """
    Return αγ [rad], the deflection at which the track starts crossing only the long sides.

    tan αγ = a/b with b = Ro·θb (docs/model.md §10.4, paper eq. 8).
    ``outer_raceway_radius`` is Ro [m].
    """
    arc_length = outer_raceway_radius * defect.angular_length
    return math.atan2(defect.axial_width, arc_length)


def effective_angular_length(defect, outer_raceway_radius):
    """
    Return θ_eff [rad], the angular length of the track inside the rotated defect.

    Eq. (8) of the paper (docs/model.md §10.4), for L = 0::

        θ_eff = θb / cos|αβ|            for |αβ| <  αγ   (start and end edges)
        θ_eff = a / (Ro · sin|αβ|)       for |αβ| >= αγ   (long sides only)

    The two branches meet at αγ.  For L != 0 use :func:`defect_zone`.
    ``outer_raceway_radius`` is Ro [m].
    """
    deflection = abs(defect.deflection)
    if deflection < critical_deflection_angle(defect, outer_raceway_radius):
        return defect.angular_length / math.cos(deflection)
    return defect.axial_width / (outer_raceway_radius * math.sin(deflection))


def platform_start_angle(defect, ball_radius, outer_raceway_radius, law=DEFAULT_DROP_LAW):
    """
    Return θa [rad], the angle from an end edge where the edge drop reaches H.

    A depth-limited platform (h = H) spans [θa, θb - θa] of the defect when
    that interval is non-empty and the width does not limit first
    (docs/model.md §10.2, paper eqs. 4-5).  Per law:

    * ``'flat_sagitta'``: θa = sqrt(H(2Rb - H))/Ro (H is taken as at most Rb,
      the deepest the sagitta reaches before the ball falls through).
    * ``'concave_exact'``: θa = arccos[(Ro² + ρ² - Rb²)/(2Ro·ρ)] with
      ρ = Ro - Rb + H.
    * ``'curvature_gap'``: θa = sqrt(2H/κs)/Ro with κs = 1/Rb - 1/Ro.

    ``ball_radius`` is Rb [m], ``outer_raceway_radius`` Ro [m].
    """
    _check_law(law)
    rb, ro_race = (
        _check_radius('ball_radius', ball_radius),
        _check_radius('outer_raceway_radius', outer_raceway_radius),
    )
    if ro_race <= rb:
        raise ValueError(f'outer_raceway_radius ({ro_race} m) must exceed ball_radius ({rb} m)')
    depth = defect.depth
    if law == 'flat_sagitta':
        drop = min(depth, rb)
        return math.sqrt(drop * (2.0 * rb - drop)) / ro_race
    if law == 'concave_exact':
        rho = ro_race - rb + depth
        cosine = (ro_race**2 + rho**2 - rb**2) / (2.0 * ro_race * rho)
        return math.acos(min(1.0, max(-1.0, cosine)))
    kappa_s = 1.0 / rb - 1.0 / ro_race
    return math.sqrt(2.0 * depth / kappa_s) / ro_race


def defect_zone(defect, outer_raceway_radius):
    """
    Return the azimuth interval [rad] where the drop h can be nonzero.

    The track line w = 0 is intersected with the rotated rectangle
    (docs/model.md §10.1).  Returns ``(start, end)`` with ``start`` in [0, 2π) and
    ``end = start + length`` (so ``end`` may exceed 2π when the zone straddles
    φ = 0), or ``None`` when the track misses the defect's interior (for
    example |L| >= a/2 at αβ = 0, docs/model.md §10.3).  For L = 0 the length is
    θ_eff of :func:`effective_angular_length`.  ``outer_raceway_radius`` is
    Ro [m].
    """
    ro_race = outer_raceway_radius
    half_b = 0.5 * ro_race * defect.angular_length
    half_a = 0.5 * defect.axial_width
    offset = defect.offset
    cos_d, sin_d = math.cos(defect.deflection), math.sin(defect.deflection)
    # |s cos αβ - L sin αβ| < b/2 (between the end edges); cos αβ > 0.
    lower = (offset * sin_d - half_b) / cos_d
    upper = (offset * sin_d + half_b) / cos_d
    # |s sin αβ + L cos αβ| < a/2 (between the long sides).
    if sin_d == 0.0:
        if not abs(offset) * cos_d < half_a:
            return None
    else:
        ends = sorted(((-half_a - offset * cos_d) / sin_d, (half_a - offset * cos_d) / sin_d))
        lower, upper = max(lower, ends[0]), min(upper, ends[1])
    # s = Ro·wrap(φ - φc) lives in (-π Ro, π Ro].
    lower, upper = max(lower, -math.pi * ro_race), min(upper, math.pi * ro_race)
    if not lower < upper:
        return None
    start = _wrap_two_pi(defect.center_azimuth + lower / ro_race)
    return start, start + (upper - lower) / ro_race


def defect_drop(
    azimuth,
    defect,
    *,
    ball_radius,
    outer_raceway_radius,
    outer_groove_radius,
    law=DEFAULT_DROP_LAW,
):
    """
    Return h [m], the radial drop of the ball centre into the defect.

    Parameters
    ----------
    azimuth : array_like
        Ball azimuths φ [rad], any shape (e.g. (T, N) for T instants and N
        balls); any real values (they are wrapped).
    defect : Defect
        The defect.
    ball_radius : float
        Rb [m].
    outer_raceway_radius : float
        Ro [m], the outer raceway (groove-bottom) radius; b = Ro·θb.
    outer_groove_radius : float
        ro [m], the outer groove curvature radius (used by
        ``'curvature_gap'``; must exceed Rb).
    law : str
        One of :data:`DROP_LAWS` (see the module docstring).

    Returns
    -------
    numpy.ndarray
        h [m], float array of the shape of ``azimuth``, 0 <= h <= H, and 0
        outside the defect.

    Raises
    ------
    ValueError
        For an unknown law or impossible radii.

    """
    return drop_function(
        defect,
        ball_radius=ball_radius,
        outer_raceway_radius=outer_raceway_radius,
        outer_groove_radius=outer_groove_radius,
        law=law,
    )(azimuth)


def drop_function(
    defect, *, ball_radius, outer_raceway_radius, outer_groove_radius, law=DEFAULT_DROP_LAW
):
    """Return ``h(azimuth)``: :func:`defect_drop` with these arguments, checked once.

    For a caller that computes the drop of one defect often (the model, every
    batch): the checks cost as much as the drop of a few balls.

    Raises
    ------
    ValueError
        For an unknown law or impossible radii.
    """
    _check_law(law)
    rb = _check_radius('ball_radius', ball_radius)
    ro_race = _check_radius('outer_raceway_radius', outer_raceway_radius)
    ro_groove = _check_radius('outer_groove_radius', outer_groove_radius)
    if ro_race <= rb:
        raise ValueError(f'outer_raceway_radius ({ro_race} m) must exceed ball_radius ({rb} m)')
    if ro_groove <= rb:
        raise ValueError(f'outer_groove_radius ({ro_groove} m) must exceed ball_radius ({rb} m)')
    return functools.partial(_drop, defect, rb, ro_race, ro_groove, law)


def _drop(defect, rb, ro_race, ro_groove, law, azimuth):
    """:func:`defect_drop` of checked arguments."""
    phi = np.asarray(azimuth, dtype=float)
    shape = phi.shape
    phi = phi.reshape(-1)  # 1-D so that the in-place steps below also work for a scalar
    cos_d, sin_d = math.cos(defect.deflection), math.sin(defect.deflection)
    offset = defect.offset
    half_b = 0.5 * ro_race * defect.angular_length
    half_a = 0.5 * defect.axial_width

    # Foot in the defect frame (w_track = 0), updated in place: full-size
    # temporaries (0.5 MB at 3600x16) are mmap-ed and page-faulted by glibc on
    # every call, which costs several times the arithmetic.
    s_rot = _track_coordinate(phi, defect.center_azimuth, ro_race)
    w_rot = np.multiply(s_rot, -sin_d)
    w_rot -= offset * cos_d
    s_rot *= cos_d
    s_rot -= offset * sin_d
    inside = np.abs(s_rot) < half_b
    inside &= np.abs(w_rot) < half_a

    # Most balls are outside the defect: apply the law to the inside ones only (all of
    # them when the caller has picked those already, as the model does: no selection then).
    everywhere = np.count_nonzero(inside) == len(inside)
    s_in, w_in = (s_rot, w_rot) if everywhere else (s_rot[inside], w_rot[inside])
    if law == 'flat_sagitta':
        drop = _sagitta(np.minimum(half_b - np.abs(s_in), half_a - np.abs(w_in)), rb)
    elif law == 'concave_exact':
        drop = np.minimum(
            _concave_edge_drop((half_b - np.abs(s_in)) / ro_race, rb, ro_race),
            _sagitta(half_a - np.abs(w_in), rb),
        )
    else:
        drop = _curvature_gap(
            s_in,
            w_in,
            half_b,
            half_a,
            cos_d,
            sin_d,
            kappa_s=1.0 / rb - 1.0 / ro_race,
            kappa_w=1.0 / rb - 1.0 / ro_groove,
        )
    if everywhere:
        return np.minimum(drop, defect.depth).reshape(shape)
    h = np.zeros(phi.shape)
    h[inside] = np.minimum(drop, defect.depth)
    return h.reshape(shape)


def _check_law(law):
    if law not in DROP_LAWS:
        raise ValueError(f'law: unknown drop law {law!r}; expected one of {", ".join(DROP_LAWS)}')


def _check_radius(name, value):
    radius = _as_real(value)
    if radius is None or not math.isfinite(radius) or radius <= 0.0:
        raise ValueError(f'{name}: must be a finite radius > 0 [m], got {value!r}')
    return radius


def _track_coordinate(azimuth, center_azimuth, radius):
    """
    Return s = R·wrap(φ - φc) [m] as a new array, with wrap to (-π, π].

    Subtracting the nearest multiple of 2π is ~20x faster than ``np.mod`` and
    lands in [-π, π]; only the -π end then needs moving.
    """
    angle = np.subtract(azimuth, center_azimuth)
    turns = np.divide(angle, _TWO_PI)
    np.rint(turns, out=turns)
    turns *= _TWO_PI
    angle -= turns
    angle[angle <= -math.pi] += _TWO_PI
    angle *= radius
    return angle


def _sagitta(distance, radius):
    """
    Return R - sqrt(R² - d²) for d in [0, R), inf for d >= R (ball falls in).

    Written as d²/(R + sqrt(R² - d²)) to avoid cancellation for d << R.
    """
    d = np.maximum(distance, 0.0)
    square = d * d
    root = np.sqrt(np.maximum(radius * radius - square, 0.0))
    # Divided only where d < R (radius + root > 0 there): nothing to silence, no errstate.
    return np.divide(
        square, radius + root, out=np.full(np.shape(square), np.inf), where=d < radius
    )


def _concave_edge_drop(theta, rb, ro_race):
    """
    Return the concave-race edge drop h1(θ) [m] (docs/model.md §10.2 [FLAG]).

    h1 = Ro cos θ - sqrt(Rb² - Ro² sin² θ) - (Ro - Rb), rewritten as
    sagitta_Rb(Ro sin θ) - 2 Ro sin²(θ/2) to avoid cancelling three large terms.
    Where Ro sin θ >= Rb the edge can no longer hold the ball: inf.
    """
    half_sine = np.sin(0.5 * np.maximum(theta, 0.0))
    # sin θ = 2 sin(θ/2) cos(θ/2), θ/2 in [0, π/2]: one transcendental call, not two.
    sine = 2.0 * half_sine * np.sqrt(1.0 - half_sine * half_sine)
    return _sagitta(ro_race * sine, rb) - 2.0 * ro_race * half_sine * half_sine


def _curvature_gap(s_rot, w_rot, half_b, half_a, cos_d, sin_d, *, kappa_s, kappa_w):
    """
    Return min over the rim of the gap ½(κs Δs² + κw Δw²) [m] (docs/model.md §10.2 [FLAG]).

    The gap is a quadratic form in track coordinates; in the defect frame its
    matrix is Rᵀ diag(κs, κw) R with R the rotation by αβ.  On each edge of the
    rectangle the minimiser along the edge is the stationary point of the
    form, clipped to the edge's extent.
    """
    k11 = kappa_s * cos_d * cos_d + kappa_w * sin_d * sin_d
    k22 = kappa_s * sin_d * sin_d + kappa_w * cos_d * cos_d
    k12 = (kappa_w - kappa_s) * cos_d * sin_d

    def gap(delta_1, delta_2):
        return 0.5 * (
            k11 * delta_1 * delta_1 + 2.0 * k12 * delta_1 * delta_2 + k22 * delta_2 * delta_2
        )

    best = None
    for end in (half_b, -half_b):  # end edges s' = ±b/2, w' in [-a/2, a/2]
        delta_1 = end - s_rot
        delta_2 = np.clip(-k12 * delta_1 / k22, -half_a - w_rot, half_a - w_rot)
        value = gap(delta_1, delta_2)
        best = value if best is None else np.minimum(best, value)
    for side in (half_a, -half_a):  # long sides w' = ±a/2, s' in [-b/2, b/2]
        delta_2 = side - w_rot
        delta_1 = np.clip(-k12 * delta_2 / k11, -half_b - s_rot, half_b - s_rot)
        best = np.minimum(best, gap(delta_1, delta_2))
    return best


def load_defect(name_or_path):
    """Load a bundled defect by name (``fig14``) or any defect YAML by path.

    A ConfigError names ``defect`` for a name or path that does not exist and
    the offending key for a file that does.
    """
    path = bundled_or_path('defect', name_or_path)
    return defect_from_mapping(read_yaml(path), source=str(path))
