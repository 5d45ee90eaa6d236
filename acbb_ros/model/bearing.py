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
    'free_contact_angle_deg',
    'inner_groove_radius_mm',
    'outer_groove_radius_mm',
    'elastic_modulus_mpa',
    'poisson_ratio',
    'density_kg_m3',
)
_OPTIONAL = ('inner_clearance_mm', 'outer_clearance_mm', 'outer_raceway_radius_mm')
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
    """Geometry and material of one angular-contact ball bearing, SI units.

    Built once per bearing; the solver derives its per-bearing constants from
    it. ``name`` is for reports only.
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

    def __post_init__(self):
        if math.isnan(self.outer_raceway_radius):
            object.__setattr__(
                self, 'outer_raceway_radius', self.pitch_diameter / 2 + self.ball_diameter / 2
            )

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
        """Inner groove locus radius rp = Dm/2 + (ri - D/2) cos alpha0 [m] (eq. 15)."""
        return self.pitch_diameter / 2 + (self.inner_groove_radius - self.ball_radius) * math.cos(
            self.free_contact_angle
        )

    @property
    def inner_groove_locus_offset(self):
        """Inner groove locus offset zp = (ri - D/2) sin alpha0 [m] (eq. 15)."""
        return (self.inner_groove_radius - self.ball_radius) * math.sin(self.free_contact_angle)

    def to_mapping(self):
        """Return the YAML form (catalogue units) of this bearing."""
        return {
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


def number(mapping, key, source, *, integer=False):
    """Fetch ``mapping[key]`` as a finite float (or int), naming the key on failure."""
    value = mapping[key]
    if isinstance(value, str) and _YAML11_EXPONENT.fullmatch(value.strip()):
        value = float(value)  # PyYAML reads 2.075e5 (no exponent sign) as a string
    if not is_real(value):
        raise ConfigError(key, f'must be a number, got {excerpt(value)}', source)
    if not math.isfinite(value):
        raise ConfigError(key, f'must be finite, got {value!r}', source)
    if integer:
        if float(value) != int(value):
            raise ConfigError(key, f'must be a whole number, got {value!r}', source)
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
                str(key), f'unknown key (allowed: {", ".join(required + optional)})', source
            )
    for key in required:
        if key not in mapping:
            raise ConfigError(key, 'required key is missing', source)


def bearing_from_mapping(mapping, name='bearing', source=None):
    """Validate a bearing mapping in catalogue units and return it in SI."""
    check_keys(mapping, _REQUIRED, _OPTIONAL, source)
    v = {
        key: number(mapping, key, source, integer=(key == 'ball_count'))
        for key in _REQUIRED + _OPTIONAL
        if key in mapping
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
    if not 0 < v['free_contact_angle_deg'] < 90:
        raise ConfigError(
            'free_contact_angle_deg',
            f'must lie in (0, 90), got {v["free_contact_angle_deg"]}',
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
    alpha0 = math.radians(v['free_contact_angle_deg'])
    a0 = v['inner_groove_radius_mm'] + v['outer_groove_radius_mm'] - diameter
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
    )


def read_yaml(path):
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise ConfigError(str(path), f'cannot read: {exc.strerror}') from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(
            str(path), f'not a UTF-8 text file: {exc.reason} at byte {exc.start}'
        ) from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), f'not valid YAML: {exc}') from exc


def bundled_bearings():
    return sorted(p.stem for p in (config_dir() / 'bearings').glob('*.yaml'))


def load_bearing(name_or_path):
    """Load a bundled bearing by name (``b218``) or any YAML file by path."""
    path = bundled_or_path('bearing', name_or_path)
    return bearing_from_mapping(read_yaml(path), name=path.stem, source=str(path))
