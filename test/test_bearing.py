"""Bearing configuration (acbb_ros.model.bearing): validation, bundled data, round trips.

Every rejected value must raise ConfigError whose ``key`` names the offending
YAML key (and whose message starts with it), because that is what a user sees
on the command line and in the node's parameter callback.
"""

import math

import pytest
import yaml
from hypothesis import given, settings, strategies as st

from acbb_ros.model.bearing import (
    MM,
    Bearing,
    bearing_from_mapping,
    bundled_bearings,
    load_bearing,
    read_yaml,
)
from acbb_ros.errors import ConfigError
from acbb_ros.paths import config_dir

REQUIRED = (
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
OPTIONAL = ('inner_clearance_mm', 'outer_clearance_mm', 'outer_raceway_radius_mm')

# b218 (paper Table 4) in catalogue units; what config/bearings/b218.yaml holds.
B218 = {
    'ball_diameter_mm': 22.225,
    'ball_count': 16,
    'pitch_diameter_mm': 125.2601,
    'free_contact_angle_deg': 40.0,
    'inner_groove_radius_mm': 11.62812,
    'outer_groove_radius_mm': 11.62812,
    'elastic_modulus_mpa': 2.075e5,
    'poisson_ratio': 0.3,
    'density_kg_m3': 7800.0,
    'outer_raceway_radius_mm': 73.8632,
}


def with_value(key, value, base=B218):
    mapping = dict(base)
    mapping[key] = value
    return mapping


def assert_names_key(mapping, key, match=None):
    with pytest.raises(ConfigError, match=match) as info:
        bearing_from_mapping(mapping)
    assert info.value.key == key
    assert str(info.value).startswith(key)
    return info.value


# --- keys ------------------------------------------------------------------------------------


def test_reference_mapping_is_valid(b218):
    bearing = bearing_from_mapping(B218, name='b218')
    assert isinstance(bearing, Bearing)
    assert bearing == b218


@pytest.mark.parametrize(
    'key', ['ball_diameter', 'Ball_Count', 'pitch_radius_mm', 'clearance_mm', '3']
)
def test_unknown_key_is_named(key):
    error = assert_names_key(with_value(key, 1.0), key, match='unknown key')
    assert 'ball_diameter_mm' in str(error)  # the message lists the allowed keys


def test_non_string_key_is_named():
    # YAML `1: 2` gives an integer key.
    assert_names_key(with_value(1, 2.0), '1', match='unknown key')


@pytest.mark.parametrize('key', REQUIRED)
def test_missing_required_key_is_named(key):
    mapping = dict(B218)
    del mapping[key]
    assert_names_key(mapping, key, match='missing')


@pytest.mark.parametrize('key', OPTIONAL)
def test_optional_keys_may_be_absent(key):
    mapping = dict(B218)
    mapping.pop(key, None)
    bearing_from_mapping(mapping)


# --- types -----------------------------------------------------------------------------------


@pytest.mark.parametrize('key', REQUIRED + OPTIONAL)
@pytest.mark.parametrize('value', ['abc', '22.2 mm', '', None, [1.0], {'value': 1.0}, '1e', 'e5'])
def test_non_number_is_named(key, value):
    assert_names_key(with_value(key, value), key, match='must be a number')


@pytest.mark.parametrize('key', REQUIRED + OPTIONAL)
@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf])
def test_non_finite_is_named(key, value):
    assert_names_key(with_value(key, value), key, match='finite')


@pytest.mark.parametrize('key', REQUIRED + OPTIONAL)
@pytest.mark.parametrize('value', [True, False])
def test_bool_is_not_a_number(key, value):
    # Python counts True as 1; YAML `yes` is never meant as a length or a count.
    assert_names_key(with_value(key, value), key, match='must be a number')


def test_yaml_nan_and_inf_literals_are_rejected():
    for text in ('.nan', '.inf', '-.inf'):
        mapping = with_value('ball_diameter_mm', yaml.safe_load(f'x: {text}')['x'])
        assert_names_key(mapping, 'ball_diameter_mm', match='finite')


def test_ball_count_must_be_whole():
    assert_names_key(with_value('ball_count', 16.5), 'ball_count', match='whole')
    assert bearing_from_mapping(with_value('ball_count', 16.0)).ball_count == 16
    assert isinstance(bearing_from_mapping(with_value('ball_count', 16.0)).ball_count, int)


# --- impossible values ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    'key',
    [
        'ball_diameter_mm',
        'pitch_diameter_mm',
        'inner_groove_radius_mm',
        'outer_groove_radius_mm',
        'elastic_modulus_mpa',
        'density_kg_m3',
    ],
)
@pytest.mark.parametrize('value', [0.0, -1.0, -1e-12])
def test_sizes_must_be_positive(key, value):
    assert_names_key(with_value(key, value), key, match='positive')


@pytest.mark.parametrize('value', [-16, 0, 1, 2])
def test_ball_count_at_least_three(value):
    assert_names_key(with_value('ball_count', value), 'ball_count', match='at least 3')


@pytest.mark.parametrize('key', ['inner_groove_radius_mm', 'outer_groove_radius_mm'])
@pytest.mark.parametrize('value', [22.225 / 2, 11.0, 5.0])
def test_groove_radius_must_exceed_ball_radius(key, value):
    assert_names_key(with_value(key, value), key, match='ball radius')


@pytest.mark.parametrize('key', ['inner_groove_radius_mm', 'outer_groove_radius_mm'])
def test_groove_radius_beyond_a_ball_diameter_is_not_a_groove(key):
    assert_names_key(with_value(key, 22.3), key, match='not a groove')


@pytest.mark.parametrize('value', [0.0, 90.0, -5.0, 95.0, 180.0])
def test_contact_angle_outside_open_interval(value):
    assert_names_key(
        with_value('free_contact_angle_deg', value), 'free_contact_angle_deg', match=r'\(0, 90\)'
    )


@pytest.mark.parametrize('value', [0.0, 0.5, -0.1, 0.6])
def test_poisson_ratio_outside_open_interval(value):
    assert_names_key(with_value('poisson_ratio', value), 'poisson_ratio', match=r'\(0, 0\.5\)')


def test_pitch_diameter_must_exceed_two_ball_diameters():
    assert_names_key(with_value('pitch_diameter_mm', 44.0), 'pitch_diameter_mm', match='twice')


def test_too_many_balls_for_the_pitch_circle():
    # Neighbours overlap when Dm sin(pi/N) <= D: for b218 (D/Dm = 0.1774) N <= 17 fits.
    assert math.sin(math.pi / 17) > 22.225 / 125.2601 > math.sin(math.pi / 18)
    assert bearing_from_mapping(with_value('ball_count', 17)).ball_count == 17
    for count in (18, 40, 1000):
        assert_names_key(with_value('ball_count', count), 'ball_count', match='do not fit')


@pytest.mark.parametrize('key', ['inner_clearance_mm', 'outer_clearance_mm'])
def test_clearances(key):
    bearing = bearing_from_mapping(with_value(key, 0.01))
    assert getattr(bearing, key[:-3]) == pytest.approx(1e-5, rel=1e-15)
    assert_names_key(with_value(key, -0.001), key, match='negative')
    # A0 cos(alpha0) = 1.03124 mm * cos 40 deg = 0.78998 mm: a gap that large leaves no contact.
    assert_names_key(with_value(key, 0.79), key, match='swallow')
    assert_names_key(with_value(key, 5.0), key, match='swallow')


def test_clearances_default_to_zero():
    bearing = bearing_from_mapping(B218)
    assert bearing.inner_clearance == 0.0 and bearing.outer_clearance == 0.0


def test_outer_raceway_radius():
    # Default: pitch radius + ball radius (docs/model.md §2), exactly.
    mapping = dict(B218)
    del mapping['outer_raceway_radius_mm']
    default = bearing_from_mapping(mapping)
    assert default.outer_raceway_radius == pytest.approx(
        (125.2601 / 2 + 22.225 / 2) * MM, rel=1e-15
    )
    # Inside the ball (below Dm/2 + D/2) is impossible; so is beyond Dm/2 + D (+ co).
    for value in (60.0, 62.64, 73.7, 125.2601 / 2 + 22.225 + 0.01, 200.0):
        assert_names_key(with_value('outer_raceway_radius_mm', value), 'outer_raceway_radius_mm')
    # An outer clearance moves the raceway outward and widens the upper bound with it.
    assert bearing_from_mapping(
        dict(with_value('outer_raceway_radius_mm', 85.0), outer_clearance_mm=0.2)
    ).outer_raceway_radius == pytest.approx(0.085)


def test_b218_raceway_radius_is_the_zero_load_groove_bottom(b218):
    # docs/model.md §2: Table 4's Ro is the outer raceway radius, consistent with alpha0 = 40 deg:
    # Ro = Dm/2 + ro - (ro - D/2) cos(alpha0). Table precision: 1e-4 mm.
    b = b218
    groove_bottom = (
        b.pitch_diameter / 2
        + b.outer_groove_radius
        - (b.outer_groove_radius - b.ball_radius) * math.cos(b.free_contact_angle)
    )
    assert b.outer_raceway_radius == pytest.approx(groove_bottom, abs=1e-7)


# --- YAML files and names ----------------------------------------------------------------------


def write(tmp_path, text, name='bearing.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_bad_yaml_file_names_the_file(tmp_path):
    path = write(tmp_path, 'ball_diameter_mm: [22.225\nball_count: 16\n')
    with pytest.raises(ConfigError, match='not valid YAML') as info:
        load_bearing(path)
    assert info.value.key == str(path)


def test_non_utf8_file_names_the_file(tmp_path):
    path = tmp_path / 'binary.yaml'
    path.write_bytes(b'ball_count: 16\n\xff\xfe\x00junk\n')
    with pytest.raises(ConfigError, match='UTF-8') as info:
        load_bearing(path)
    assert info.value.key == str(path)


def test_unreadable_path_names_the_path(tmp_path):
    with pytest.raises(ConfigError, match='cannot read') as info:
        read_yaml(tmp_path)  # a directory
    assert info.value.key == str(tmp_path)


@pytest.mark.parametrize(
    'text', ['- 22.225\n- 16\n', '22.225\n', '', '# only a comment\n', 'just text\n']
)
def test_non_mapping_yaml_is_rejected(tmp_path, text):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match='mapping') as info:
        load_bearing(path)
    assert info.value.key == '<top level>'
    assert str(path) in str(info.value)  # the file is named too


def test_error_from_a_file_names_key_and_file(tmp_path):
    path = write(tmp_path, yaml.safe_dump(with_value('poisson_ratio', 0.7)))
    with pytest.raises(ConfigError) as info:
        load_bearing(path)
    assert info.value.key == 'poisson_ratio'
    assert str(info.value).startswith(f'poisson_ratio in {path}:')


@pytest.mark.parametrize(
    'name', ['nosuch', 'b219', 'B218', 'config/bearings/nosuch.yaml', 'b218.yaml']
)
def test_nonexistent_name_or_path(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # 'b218.yaml' is then no file either
    with pytest.raises(ConfigError, match='neither a bundled bearing') as info:
        load_bearing(name)
    assert info.value.key == 'bearing'
    for bundled in ('b218', 'fag_b7014ac', 'rpf7039'):
        assert bundled in str(info.value)


def test_load_by_path_uses_the_file_stem_as_name(tmp_path):
    path = write(tmp_path, yaml.safe_dump(B218), name='my_bearing.yaml')
    bearing = load_bearing(str(path))
    assert bearing.name == 'my_bearing'
    assert bearing == bearing_from_mapping(B218, name='my_bearing')


# --- bundled bearings and docs/model.md §2 numbers -----------------------------------------------


def test_bundled_bearings_all_load():
    assert bundled_bearings() == ['6203', '6205', '6206', 'b218', 'fag_b7014ac', 'mfpt', 'rpf7039']
    for name in bundled_bearings():
        bearing = load_bearing(name)
        assert bearing.name == name
        assert bearing == load_bearing(config_dir() / 'bearings' / f'{name}.yaml')


def test_b218_spec_section_2_numbers(b218):
    b = b218
    # docs/model.md §2 prints A0, rp, zp to 1e-5/1e-4 mm, m to 1e-3 g and J to 5 figures:
    # compare at half a unit of the last printed digit.
    assert b.groove_centre_distance / MM == pytest.approx(1.03124, abs=5e-6)
    assert b.inner_groove_locus_radius / MM == pytest.approx(63.0250, abs=5e-5)
    assert b.inner_groove_locus_offset / MM == pytest.approx(0.3314, abs=5e-5)
    assert b.ball_mass * 1e3 == pytest.approx(44.835, abs=5e-4)
    assert b.ball_inertia == pytest.approx(2.2146e-6, abs=5e-11)
    # Inputs in SI (converted once, at load).
    assert b.ball_diameter == pytest.approx(0.022225, rel=1e-15)
    assert b.pitch_diameter == pytest.approx(0.1252601, rel=1e-15)
    assert b.free_contact_angle == pytest.approx(math.radians(40.0), rel=1e-15)
    assert b.elastic_modulus == pytest.approx(2.075e11, rel=1e-15)
    assert b.outer_raceway_radius == pytest.approx(0.0738632, rel=1e-15)


def test_other_bundled_bearings_default_raceway_radius():
    # FAG B7014AC: Dm/2 + D/2 = 44.75 + 6.25 = 51 mm, the table's Ro (docs/model.md §2).
    assert load_bearing('fag_b7014ac').outer_raceway_radius == pytest.approx(0.051, rel=1e-15)
    assert load_bearing('rpf7039').outer_raceway_radius == pytest.approx(0.0451, rel=1e-15)


# --- round trips --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    'name', ['b218', 'fag_b7014ac', 'rpf7039', '6203', '6205', '6206', 'mfpt']
)
def test_round_trip_through_mapping_and_yaml(name):
    bearing = load_bearing(name)
    mapping = bearing.to_mapping()
    if bearing.deep_groove:
        expected = set(REQUIRED + OPTIONAL) - {'inner_clearance_mm', 'outer_clearance_mm'}
        expected |= {'kind', 'diametral_clearance_mm'}
    else:
        expected = set(REQUIRED + OPTIONAL) | {'kind'}
    assert set(mapping) == expected
    assert bearing_from_mapping(mapping, name=name) == bearing
    # ... and through YAML text (what a user saving a bearing would write).
    assert bearing_from_mapping(yaml.safe_load(yaml.safe_dump(mapping)), name=name) == bearing


# Valid bearings over the whole input space: conformity 0.505..0.99, 1 to ~17 balls
# per pitch circle limit, any angle in (1, 89) deg.
valid_bearings = st.builds(
    lambda d, ratio, fi, fo, alpha, spacing, e, nu, rho, ci, co: {
        'ball_diameter_mm': d,
        'pitch_diameter_mm': d * ratio,
        'ball_count': max(3, int(spacing * math.pi / math.asin(1 / ratio))),
        'free_contact_angle_deg': alpha,
        'inner_groove_radius_mm': fi * d,
        'outer_groove_radius_mm': fo * d,
        'elastic_modulus_mpa': e,
        'poisson_ratio': nu,
        'density_kg_m3': rho,
        'inner_clearance_mm': ci * (fi + fo - 1) * d * math.cos(math.radians(alpha)),
        'outer_clearance_mm': co * (fi + fo - 1) * d * math.cos(math.radians(alpha)),
    },
    st.floats(0.5, 100),
    st.floats(2.5, 20),
    st.floats(0.505, 0.99),
    st.floats(0.505, 0.99),
    st.floats(1, 89),
    st.floats(0.3, 0.99),
    st.floats(1e3, 1e6),
    st.floats(0.01, 0.49),
    st.floats(100, 20000),
    st.floats(0, 0.3),
    st.floats(0, 0.3),
)


@settings(max_examples=200, deadline=None)
@given(valid_bearings)
def test_round_trip_property(mapping):
    bearing = bearing_from_mapping(mapping)
    again = bearing_from_mapping(bearing.to_mapping())
    for field in (
        'ball_diameter',
        'pitch_diameter',
        'free_contact_angle',
        'inner_groove_radius',
        'outer_groove_radius',
        'elastic_modulus',
        'poisson_ratio',
        'density',
        'inner_clearance',
        'outer_clearance',
        'outer_raceway_radius',
    ):
        # mm -> m -> mm -> m may move the last bit or two: 1e-15 relative.
        assert getattr(again, field) == pytest.approx(
            getattr(bearing, field), rel=1e-15, abs=1e-300
        )
    assert again.ball_count == bearing.ball_count


# --- the YAML 1.1 exponent quirk -----------------------------------------------------------------


@pytest.mark.parametrize(
    'text, value',
    [
        ('2.075e5', 2.075e5),
        ('2.075E5', 2.075e5),
        ('1e5', 1e5),
        ('+2.075e5', 2.075e5),
        ('.5e6', 5e5),
        ('2.06e5', 2.06e5),
    ],
)
def test_yaml11_exponent_without_sign_is_a_number(tmp_path, text, value):
    # PyYAML implements YAML 1.1: a float needs a dot and a signed exponent, so
    # 2.075e5 arrives as the string '2.075e5'. The bundled files are written that way.
    assert yaml.safe_load(f'x: {text}')['x'] == text
    path = write(
        tmp_path,
        yaml.safe_dump(B218).replace(
            'elastic_modulus_mpa: 207500.0', f'elastic_modulus_mpa: {text}'
        ),
    )
    assert f'elastic_modulus_mpa: {text}' in path.read_text()
    assert load_bearing(path).elastic_modulus == pytest.approx(value * 1e6, rel=1e-15)


def test_yaml11_exponent_with_negative_sign_and_no_dot(tmp_path):
    # '1e-3' is also a string to PyYAML (no dot).
    assert yaml.safe_load('x: 1e-3')['x'] == '1e-3'
    path = write(tmp_path, yaml.safe_dump(B218) + 'inner_clearance_mm: 1e-3\n')
    assert load_bearing(path).inner_clearance == pytest.approx(1e-6, rel=1e-15)


def test_bundled_b218_file_uses_the_quirk(b218):
    text = (config_dir() / 'bearings' / 'b218.yaml').read_text()
    assert 'elastic_modulus_mpa: 2.075e5' in text
    assert b218.elastic_modulus == 2.075e11


def test_exponent_quirk_does_not_accept_other_strings():
    for text in ('2.075e5 MPa', '2.075 e5', '2,075e5', 'e5', '0x10', '1_000'):
        assert_names_key(
            with_value('elastic_modulus_mpa', text), 'elastic_modulus_mpa', match='number'
        )
