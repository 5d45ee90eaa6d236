"""Bearing definition: YAML in catalogue units, validated, converted to SI once."""

import math
import re
from dataclasses import dataclass
from pathlib import Path

import yaml

from acbb_ros.checks import excerpt, is_real
from acbb_ros.errors import ConfigError
from acbb_ros.paths import bundled_or_path, config_dir
from acbb_ros.units import MM

MPA = 1e6

_REQUIRED = (
    'ball_diameter_mm',
    'ball_count',
    'pitch_diameter_mm',
    'free_contact_angle_deg',  # optional for kind deep_groove (see _DEEP_GROOVE_OPTIONAL)
    'inner_groove_radius_mm',
    'outer_groove_radius_mm',
    'elastic_modulus_mpa',
    'poisson_ratio',
    'density_kg_m3',
)
_OPTIONAL = ('inner_clearance_mm', 'outer_clearance_mm', 'outer_raceway_radius_mm')
#: The bearing kinds. ``angular_contact`` (the default): a groove with one high
#: shoulder per ring, loaded at a positive contact angle; ``deep_groove``: a
#: radial (Conrad) groove with shoulders on both sides, so a contact angle of
#: either sign is physical.
KINDS = ('angular_contact', 'deep_groove')
#: Keys only a deep-groove bearing takes.
_DEEP_GROOVE_ONLY = ('diametral_clearance_mm', 'shoulder_contact_angle_deg')
#: Keys of the angular-contact kind that a deep-groove bearing does not take:
#: its radial play is the one diametral clearance.
_ANGULAR_CONTACT_ONLY = ('inner_clearance_mm', 'outer_clearance_mm')
# A deep-groove bearing given both a free contact angle and a diametral
# clearance: they must agree to this many degrees (the angle a catalogue rounds
# to; a larger mismatch is a wrong clearance or a wrong angle).
_ANGLE_AGREEMENT_DEG = 0.01
# A groove radius above this many ball diameters is a flat race, not a groove:
# the Hertz and kinematic formulas here no longer describe it.
_MAX_GROOVE_CONFORMITY = 1.0
# PyYAML (YAML 1.1) reads a float as text unless it has a dot and a signed
# exponent: 2.075e5, 1e5 and 1e-3 all arrive as strings.
_YAML11_EXPONENT = re.compile(r'[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+')
# Slack on the lower bound of the outer raceway radius [mm], so that the default
# (exactly Dm/2 + D/2) survives a to_mapping round trip through metres.
_RACEWAY_ROUNDING_SLACK_MM = 1e-9


@dataclass(frozen=True)
class Bearing:
    """Geometry and material of one ball bearing, SI units.

    Built once per bearing; the solver derives its per-bearing constants from
    it. ``name`` is for reports only.

    ``kind`` is ``'angular_contact'`` or ``'deep_groove'`` (:data:`KINDS`).
    For a deep-groove bearing the free contact angle and the diametral
    clearance are one quantity (:func:`free_contact_angle_from_clearance`):
    the angle at which both contacts close when the rings are pushed axially
    apart, and its reference state (ring displacement u = 0) has the rings
    centred, every ball at contact angle 0 with the clearance shared round it.
    """

    name: str
    ball_diameter: float  #: D [m]
    ball_count: int  #: N [-]
    pitch_diameter: float  #: Dm [m]
    free_contact_angle: float  #: alpha0 [rad]
    inner_groove_radius: float  #: ri [m]
    outer_groove_radius: float  #: ro [m]
    elastic_modulus: float  #: E [Pa], same for balls and rings
    poisson_ratio: float  #: nu [-]
    density: float  #: rho [kg/m^3]
    inner_clearance: float = 0.0  #: ci [m], radial gap at the inner race
    outer_clearance: float = 0.0  #: co [m], radial gap at the outer race
    outer_raceway_radius: float = math.nan  #: Ro [m]; NaN means Dm/2 + D/2
    kind: str = 'angular_contact'  #: one of :data:`KINDS`
    diametral_clearance: float = 0.0  #: Pd [m], deep groove only: radial play across a diameter
    #: Largest |contact angle| [rad] before the contact ellipse rides over a
    #: deep-groove shoulder; NaN: no limit given (only 90 deg is checked).
    shoulder_contact_angle: float = math.nan

    def __post_init__(self):
        if math.isnan(self.outer_raceway_radius):
            object.__setattr__(
                self, 'outer_raceway_radius', self.pitch_diameter / 2 + self.ball_diameter / 2
            )
        if self.kind not in KINDS:
            raise ValueError(f'kind must be one of {", ".join(KINDS)}, got {self.kind!r}')

    @property
    def deep_groove(self):
        """Whether this is a deep-groove (radial) bearing."""
        return self.kind == 'deep_groove'

    @property
    def nominal_contact_angle(self):
        """Contact angle of the reference state u = 0 [rad].

        alpha0 for the angular-contact kind; 0 for a deep-groove bearing
        (rings centred; a radial load runs its balls at about 0).
        """
        return 0.0 if self.deep_groove else self.free_contact_angle

    @property
    def radial_gap(self):
        """Total radial gap between ball and grooves in the reference state [m].

        ci + co for the angular-contact kind, Pd / 2 for a deep-groove bearing.
        """
        if self.deep_groove:
            return self.diametral_clearance / 2
        return self.inner_clearance + self.outer_clearance

    @property
    def ball_radius(self):
        return self.ball_diameter / 2

    @property
    def groove_centre_distance(self):
        """A0 = ri + ro - D [m]: distance of the two groove centres at zero load."""
        return self.inner_groove_radius + self.outer_groove_radius - self.ball_diameter

    @property
    def ball_mass(self):
        """Ball mass m = rho*pi*D^3/6 [kg]."""
        return self.density * math.pi * self.ball_diameter**3 / 6

    @property
    def ball_inertia(self):
        """J = m*D^2/10 [kg m^2], solid sphere about a diameter."""
        return self.ball_mass * self.ball_diameter**2 / 10

    @property
    def inner_groove_locus_radius(self):
        """Inner groove locus radius rp = Dm/2 + (ri - D/2) cos alpha_n [m] (eq. 15).

        alpha_n is :attr:`nominal_contact_angle` (alpha0, or 0 for deep groove).
        """
        return self.pitch_diameter / 2 + (self.inner_groove_radius - self.ball_radius) * math.cos(
            self.nominal_contact_angle
        )

    @property
    def inner_groove_locus_offset(self):
        """Inner groove locus offset zp = (ri - D/2) sin alpha_n [m] (eq. 15)."""
        return (self.inner_groove_radius - self.ball_radius) * math.sin(self.nominal_contact_angle)

    def to_mapping(self):
        """Return the YAML form (catalogue units) of this bearing."""
        mapping = {
            'kind': self.kind,
            'ball_diameter_mm': self.ball_diameter / MM,
            'ball_count': self.ball_count,
            'pitch_diameter_mm': self.pitch_diameter / MM,
            'free_contact_angle_deg': math.degrees(self.free_contact_angle),
            'inner_groove_radius_mm': self.inner_groove_radius / MM,
            'outer_groove_radius_mm': self.outer_groove_radius / MM,
            'elastic_modulus_mpa': self.elastic_modulus / MPA,
            'poisson_ratio': self.poisson_ratio,
            'density_kg_m3': self.density,
            'inner_clearance_mm': self.inner_clearance / MM,
            'outer_clearance_mm': self.outer_clearance / MM,
            'outer_raceway_radius_mm': self.outer_raceway_radius / MM,
        }
        if self.deep_groove:
            del mapping['inner_clearance_mm'], mapping['outer_clearance_mm']
            mapping['diametral_clearance_mm'] = self.diametral_clearance / MM
            if math.isfinite(self.shoulder_contact_angle):
                mapping['shoulder_contact_angle_deg'] = math.degrees(self.shoulder_contact_angle)
        return mapping


def free_contact_angle_from_clearance(clearance, inner_conformity, outer_conformity, diameter):
    """Free contact angle [rad] of a deep-groove bearing from its diametral clearance.

    cos alpha0 = 1 - Pd / (2 (fi + fo - 1) D) (Harris & Kotzalas, Essential
    Concepts of Bearing Technology, 5th ed., sec. 2.4, eq. 2.27). With the
    rings centred the groove centres lie in one radial plane, a distance
    A0 - Pd/2 apart (A0 = (fi + fo - 1) D, Pd/2 the radial play); moving one
    ring axially until both contacts close brings that distance to A0, so
    A0 cos alpha0 = A0 - Pd/2.

    Parameters
    ----------
    clearance : float
        Pd, diametral clearance (any length unit, as ``diameter``).
    inner_conformity, outer_conformity : float
        fi = ri/D, fo = ro/D [-].
    diameter : float
        Ball diameter D.
    """
    cosine = 1 - clearance / (2 * (inner_conformity + outer_conformity - 1) * diameter)
    return math.acos(min(1.0, max(-1.0, cosine)))


def number(mapping, key, source, *, integer=False):
    """Fetch ``mapping[key]`` as a finite float (or int), naming the key on failure."""
    value = mapping[key]
    if isinstance(value, str) and _YAML11_EXPONENT.fullmatch(value.strip()):
        value = float(value)  # PyYAML reads 2.075e5 (no exponent sign) as a string
    if not is_real(value):
        raise ConfigError(key, f'must be a number, got {excerpt(value)}', source)
    if not math.isfinite(value):
        raise ConfigError(key, f'must be finite, got {excerpt(value)}', source)
    if integer:
        if float(value) != int(value):
            raise ConfigError(key, f'must be a whole number, got {excerpt(value)}', source)
        return int(value)
    return float(value)


def check_keys(mapping, required, optional, source):
    if not isinstance(mapping, dict):
        raise ConfigError(
            '<top level>',
            f'must be a mapping of keys to values, got {type(mapping).__name__}',
            source,
        )
    for key in mapping:
        if key not in required and key not in optional:
            raise ConfigError(
                str(key)[:80], f'unknown key (allowed: {", ".join(required + optional)})', source
            )
    for key in required:
        if key not in mapping:
            raise ConfigError(key, 'required key is missing', source)


def bearing_from_mapping(mapping, name='bearing', source=None):
    """Validate a bearing mapping in catalogue units and return it in SI.

    ``kind`` (default ``angular_contact``) selects the keys: a deep-groove
    bearing takes ``diametral_clearance_mm`` (default 0) and
    ``shoulder_contact_angle_deg`` (optional), and its
    ``free_contact_angle_deg`` is optional (from the clearance; if both are
    given they must agree); the angular-contact kind takes the inner and outer
    radial clearances instead.
    """
    kind = mapping.get('kind', 'angular_contact') if isinstance(mapping, dict) else None
    if kind is not None and kind not in KINDS:
        raise ConfigError('kind', f'must be one of {", ".join(KINDS)}, got {kind!r}', source)
    deep = kind == 'deep_groove'
    if deep:
        required = tuple(k for k in _REQUIRED if k != 'free_contact_angle_deg')
        optional = (
            ('kind', 'free_contact_angle_deg')
            + tuple(k for k in _OPTIONAL if k not in _ANGULAR_CONTACT_ONLY)
            + _DEEP_GROOVE_ONLY
        )
        misplaced, other = _ANGULAR_CONTACT_ONLY, 'angular_contact (use diametral_clearance_mm)'
    else:
        required, optional = _REQUIRED, ('kind',) + _OPTIONAL
        misplaced, other = _DEEP_GROOVE_ONLY, 'deep_groove'
    if isinstance(mapping, dict):
        for key in misplaced:
            if key in mapping:
                raise ConfigError(key, f'only for kind {other}, not for kind {kind}', source)
    check_keys(mapping, required, optional, source)
    v = {
        key: number(mapping, key, source, integer=(key == 'ball_count'))
        for key in required + optional
        if key in mapping and key != 'kind'
    }

    def positive(key):
        if v[key] <= 0:
            raise ConfigError(key, f'must be positive, got {v[key]}', source)

    for key in (
        'ball_diameter_mm',
        'pitch_diameter_mm',
        'inner_groove_radius_mm',
        'outer_groove_radius_mm',
        'elastic_modulus_mpa',
        'density_kg_m3',
    ):
        positive(key)
    diameter = v['ball_diameter_mm']
    if v['ball_count'] < 3:
        raise ConfigError('ball_count', f'must be at least 3, got {v["ball_count"]}', source)
    if not deep and not 0 < v['free_contact_angle_deg'] < 90:
        raise ConfigError(
            'free_contact_angle_deg',
            f'must lie in (0, 90) for an angular-contact bearing, got '
            f'{v["free_contact_angle_deg"]} (a bearing loaded at 0 deg is kind: deep_groove)',
            source,
        )
    if not 0 < v['poisson_ratio'] < 0.5:
        raise ConfigError(
            'poisson_ratio', f'must lie in (0, 0.5), got {v["poisson_ratio"]}', source
        )
    for key in ('inner_groove_radius_mm', 'outer_groove_radius_mm'):
        if v[key] <= diameter / 2:
            raise ConfigError(
                key, f'must exceed the ball radius {diameter / 2} mm, got {v[key]}', source
            )
        if v[key] > _MAX_GROOVE_CONFORMITY * diameter:
            raise ConfigError(
                key,
                f'{v[key]} mm is more than {_MAX_GROOVE_CONFORMITY} ball diameter: '
                'not a groove this model describes',
                source,
            )
    if v['pitch_diameter_mm'] <= 2 * diameter:
        raise ConfigError(
            'pitch_diameter_mm',
            f'must exceed twice the ball diameter, got {v["pitch_diameter_mm"]}',
            source,
        )
    # Neighbouring balls may not overlap on the pitch circle.
    pitch_chord = v['pitch_diameter_mm'] * math.sin(math.pi / v['ball_count'])
    if pitch_chord <= diameter:
        raise ConfigError(
            'ball_count',
            f'{v["ball_count"]} balls of {diameter} mm do not fit on a '
            f'{v["pitch_diameter_mm"]} mm pitch circle',
            source,
        )
    for key in ('inner_clearance_mm', 'outer_clearance_mm'):
        if v.get(key, 0.0) < 0:
            raise ConfigError(key, f'must not be negative, got {v[key]}', source)
    kind = 'deep_groove' if deep else 'angular_contact'
    a0 = v['inner_groove_radius_mm'] + v['outer_groove_radius_mm'] - diameter
    if deep:
        alpha0, clearance, shoulder = _deep_groove_angle(v, a0, diameter, source)
    else:
        alpha0, clearance, shoulder = math.radians(v['free_contact_angle_deg']), 0.0, math.nan
    gaps = v.get('inner_clearance_mm', 0.0) + v.get('outer_clearance_mm', 0.0)
    if gaps >= a0 * math.cos(alpha0):
        raise ConfigError(
            'inner_clearance_mm' if v.get('inner_clearance_mm', 0.0) else 'outer_clearance_mm',
            f'the radial gaps ({gaps} mm) swallow the groove-centre distance '
            f'A0 cos(alpha0) = {a0 * math.cos(alpha0):.6g} mm',
            source,
        )
    # The outer raceway (groove bottom) lies outside the ball: at least Dm/2 + D/2.
    # At zero load it is Dm/2 + ro - (ro - D/2) cos(alpha0) + co, below
    # Dm/2 + D + co because ro <= D (the conformity bound above).
    pitch_radius = v['pitch_diameter_mm'] / 2
    raceway = v.get('outer_raceway_radius_mm', pitch_radius + diameter / 2)
    lowest = pitch_radius + diameter / 2
    highest = pitch_radius + diameter + v.get('outer_clearance_mm', 0.0)
    if not lowest - _RACEWAY_ROUNDING_SLACK_MM <= raceway < highest:
        raise ConfigError(
            'outer_raceway_radius_mm',
            f'must be at least the pitch radius plus the ball radius '
            f'({lowest:.6g} mm) and below the pitch radius plus a ball diameter plus the outer '
            f'clearance ({highest:.6g} mm), got {raceway}',
            source,
        )
    return Bearing(
        name=name,
        ball_diameter=diameter * MM,
        ball_count=v['ball_count'],
        pitch_diameter=v['pitch_diameter_mm'] * MM,
        free_contact_angle=alpha0,
        inner_groove_radius=v['inner_groove_radius_mm'] * MM,
        outer_groove_radius=v['outer_groove_radius_mm'] * MM,
        elastic_modulus=v['elastic_modulus_mpa'] * MPA,
        poisson_ratio=v['poisson_ratio'],
        density=v['density_kg_m3'],
        inner_clearance=v.get('inner_clearance_mm', 0.0) * MM,
        outer_clearance=v.get('outer_clearance_mm', 0.0) * MM,
        outer_raceway_radius=raceway * MM,
        kind=kind,
        diametral_clearance=clearance * MM,
        shoulder_contact_angle=shoulder,
    )


def _deep_groove_angle(v, a0, diameter, source):
    """Free contact angle [rad], clearance [mm] and shoulder limit [rad] of a deep-groove mapping.

    The angle follows from ``diametral_clearance_mm`` (0 without one); a given
    ``free_contact_angle_deg`` alone fixes the clearance instead; both given
    must agree to _ANGLE_AGREEMENT_DEG.
    """
    fi, fo = v['inner_groove_radius_mm'] / diameter, v['outer_groove_radius_mm'] / diameter
    angle = v.get('free_contact_angle_deg')
    if angle is not None and not 0 <= angle < 90:
        raise ConfigError(
            'free_contact_angle_deg',
            f'must lie in [0, 90) for a deep-groove bearing, got {angle}',
            source,
        )
    if 'diametral_clearance_mm' in v:
        clearance = v['diametral_clearance_mm']
        if clearance < 0:
            raise ConfigError(
                'diametral_clearance_mm', f'must not be negative, got {clearance}', source
            )
        if clearance >= 2 * a0:
            raise ConfigError(
                'diametral_clearance_mm',
                f'{clearance} mm is not below twice the groove-centre distance '
                f'2 (ri + ro - D) = {2 * a0:.6g} mm: the ball would fall out of the groove',
                source,
            )
        alpha0 = free_contact_angle_from_clearance(clearance, fi, fo, diameter)
        if angle is not None and abs(angle - math.degrees(alpha0)) > _ANGLE_AGREEMENT_DEG:
            raise ConfigError(
                'free_contact_angle_deg',
                f'{angle} deg disagrees with the {math.degrees(alpha0):.4f} deg that '
                f'diametral_clearance_mm = {clearance} gives (cos a0 = 1 - Pd / (2 (fi + fo - 1) '
                'D)); give one of the two',
                source,
            )
    else:
        alpha0 = math.radians(angle or 0.0)
        clearance = 2 * a0 * (1 - math.cos(alpha0))
    shoulder = math.nan
    if 'shoulder_contact_angle_deg' in v:
        limit = v['shoulder_contact_angle_deg']
        if not math.degrees(alpha0) < limit < 90:
            raise ConfigError(
                'shoulder_contact_angle_deg',
                f'must lie between the free contact angle ({math.degrees(alpha0):.4g} deg) and '
                f'90 deg, got {limit}',
                source,
            )
        shoulder = math.radians(limit)
    return alpha0, clearance, shoulder


#: Largest configuration file read [bytes]: bearing, defect and replay files
#: are 1-3 kB (config/rig.yaml, the largest, 2.4 kB); 256 KiB is 100 times that
#: and parses in well under a second, while a huge file is refused unread (a
#: 50 MB file took minutes to parse).
MAX_CONFIG_BYTES = 256 * 1024
#: Longest YAML parser message quoted in an error [characters].
MAX_YAML_ERROR_CHARS = 300
#: libyaml's loader where PyYAML has it (about 10 times faster), else PyYAML's own.
_SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _parse_config_yaml(text):
    """
    Parse YAML text without anchors and aliases.

    A configuration file has no use for them, and an alias "bomb" (nested
    aliases) expands a 1 kB file to gigabytes: the event stream is checked
    for aliases first, before anything is composed.
    """
    for event in yaml.parse(text, Loader=_SAFE_LOADER):
        if isinstance(event, yaml.AliasEvent):
            mark = event.start_mark
            where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
            raise yaml.YAMLError(
                f'YAML aliases (*name) are not allowed in configuration files{where}'
            )
    return yaml.load(text, Loader=_SAFE_LOADER)  # noqa: S506 (a safe loader)


def read_yaml(path):
    """
    Parse a configuration YAML file, safely.

    Files over :data:`MAX_CONFIG_BYTES` and YAML aliases are refused (a
    ConfigError naming the file); parser messages are quoted shortened.
    """
    path = Path(path)
    try:
        with open(path, 'rb') as stream:
            data = stream.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(str(path), f'cannot read: {exc.strerror}') from exc
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(
            str(path), f'larger than {MAX_CONFIG_BYTES} bytes: not a configuration file'
        )
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise ConfigError(
            str(path), f'not a UTF-8 text file: {exc.reason} at byte {exc.start}'
        ) from exc
    try:
        return _parse_config_yaml(text)
    except yaml.YAMLError as exc:
        message = str(exc)
        if len(message) > MAX_YAML_ERROR_CHARS:
            message = message[:MAX_YAML_ERROR_CHARS] + ' ...'
        raise ConfigError(str(path), f'not valid YAML: {message}') from exc


def bundled_bearings():
    return sorted(p.stem for p in (config_dir() / 'bearings').glob('*.yaml'))


def load_bearing(name_or_path):
    """Load a bundled bearing by name (``b218``) or any YAML file by path."""
    path = bundled_or_path('bearing', name_or_path)
    return bearing_from_mapping(read_yaml(path), name=path.stem, source=str(path))
