"""Modelling options (acbb_ros.model.options): docs/model.md §12 defaults, validation, --option."""

import dataclasses
import itertools

import pytest
from acbb_ros.model import defect
from acbb_ros.errors import ConfigError
from acbb_ros.model.options import (
    DROP_DIRECTIONS,
    DROP_LAWS,
    GYRO_SIGNS,
    HERTZ_ROUTES,
    ModelOptions,
    parse_option_assignments,
)

# docs/model.md §12, items 1-4, and the values each [FLAG] allows.
SPEC_DEFAULTS = {
    'gyro_sign': 1,  # 12.1 derived friction direction (docs/model.md §4)
    'include_zp': True,  # 12.2 zp kept
    'hertz': 'exact',  # 12.2 elliptic-integral route (docs/model.md §5)
    'drop_law': 'flat_sagitta',  # 12.4 flat sagitta (docs/model.md §10.1)
    'drop_direction': 'radial',  # 12.3 radial, as the paper says (docs/model.md §3)
}
CHOICES = {
    'gyro_sign': (1, 0, -1),
    'include_zp': (True, False),
    'hertz': ('exact', 'brewe_hamrock_1977', 'hamrock_brewe_1983'),
    'drop_law': ('flat_sagitta', 'concave_exact', 'curvature_gap'),
    'drop_direction': ('radial', 'contact_normal'),
}


def test_defaults_are_spec_section_12():
    options = ModelOptions()
    assert options.as_dict() == SPEC_DEFAULTS
    assert [f.name for f in dataclasses.fields(ModelOptions)] == list(SPEC_DEFAULTS)
    assert type(options.gyro_sign) is int and type(options.include_zp) is bool


def test_choice_lists():
    assert GYRO_SIGNS == CHOICES['gyro_sign']
    assert HERTZ_ROUTES == CHOICES['hertz']
    assert DROP_LAWS == CHOICES['drop_law']
    assert DROP_DIRECTIONS == CHOICES['drop_direction']
    # One list of drop laws: the option and the defect module must agree, default first.
    assert DROP_LAWS == defect.DROP_LAWS
    assert defect.DEFAULT_DROP_LAW == SPEC_DEFAULTS['drop_law']


def test_frozen():
    options = ModelOptions()
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.gyro_sign = 0


@pytest.mark.parametrize('combination', list(itertools.product(*CHOICES.values())))
def test_every_combination_is_valid_and_round_trips(combination):
    values = dict(zip(CHOICES, combination, strict=True))
    options = ModelOptions(**values)
    assert options.as_dict() == values
    assert ModelOptions(**options.as_dict()) == options
    # ... and through the strings a user types after --option.
    assert ModelOptions().with_overrides({k: str(v) for k, v in values.items()}) == options


BAD_VALUES = [
    ('gyro_sign', 2),
    ('gyro_sign', -2),
    ('gyro_sign', 0.5),
    ('gyro_sign', True),
    ('gyro_sign', False),
    ('gyro_sign', '1'),
    ('gyro_sign', None),
    ('include_zp', 1),
    ('include_zp', 0),
    ('include_zp', 'true'),
    ('include_zp', None),
    ('hertz', 'EXACT'),
    ('hertz', 'brewe_hamrock'),
    ('hertz', ''),
    ('hertz', 1),
    ('hertz', None),
    ('drop_law', 'flat'),
    ('drop_law', 'sagitta'),
    ('drop_law', ['flat_sagitta']),
    ('drop_direction', 'axial'),
    ('drop_direction', 'Radial'),
    ('drop_direction', 0),
]


@pytest.mark.parametrize('key, value', BAD_VALUES)
def test_bad_value_names_the_key(key, value):
    with pytest.raises(ConfigError) as info:
        ModelOptions(**{key: value})
    assert info.value.key == key
    assert str(info.value).startswith(f'{key}:')


@pytest.mark.parametrize('key', list(CHOICES))
def test_error_lists_the_allowed_values(key):
    with pytest.raises(ConfigError) as info:
        ModelOptions().with_overrides({key: 'nonsense'})
    assert info.value.key == key
    if key == 'include_zp':
        assert 'true or false' in str(info.value)
    else:
        for choice in CHOICES[key]:
            assert str(choice) in str(info.value)


@pytest.mark.parametrize(
    'key', ['gyro', 'zp', 'hertz_route', 'Hertz', 'drop', 'gyro_sign ', 'speed_rpm']
)
def test_unknown_option_names_the_key(key):
    with pytest.raises(ConfigError, match='unknown model option') as info:
        ModelOptions().with_overrides({key: '1'})
    assert info.value.key == key
    for known in CHOICES:
        assert known in str(info.value)


# --- string parsing (the --option KEY=VALUE values) ---------------------------------------------


@pytest.mark.parametrize('text, value', [('1', 1), ('0', 0), ('-1', -1), ('+1', 1), (' -1 ', -1)])
def test_gyro_sign_from_text(text, value):
    options = ModelOptions().with_overrides({'gyro_sign': text})
    assert options.gyro_sign == value and type(options.gyro_sign) is int


@pytest.mark.parametrize('text', ['2', '1.0', 'one', '', '-'])
def test_gyro_sign_bad_text(text):
    with pytest.raises(ConfigError) as info:
        ModelOptions().with_overrides({'gyro_sign': text})
    assert info.value.key == 'gyro_sign'


@pytest.mark.parametrize(
    'text, value',
    [
        ('true', True),
        ('True', True),
        ('TRUE', True),
        ('yes', True),
        ('on', True),
        ('1', True),
        ('false', False),
        ('False', False),
        ('no', False),
        ('off', False),
        ('0', False),
        (' false ', False),
    ],
)
def test_include_zp_from_text(text, value):
    assert ModelOptions().with_overrides({'include_zp': text}).include_zp is value


@pytest.mark.parametrize('text', ['maybe', '', '2', 'y', 'nope'])
def test_include_zp_bad_text(text):
    with pytest.raises(ConfigError) as info:
        ModelOptions().with_overrides({'include_zp': text})
    assert info.value.key == 'include_zp'


def test_text_choices_are_stripped_but_case_sensitive():
    assert (
        ModelOptions().with_overrides({'hertz': ' hamrock_brewe_1983 '}).hertz
        == 'hamrock_brewe_1983'
    )
    with pytest.raises(ConfigError):
        ModelOptions().with_overrides({'drop_law': 'Flat_Sagitta'})


def test_with_overrides_copies():
    base = ModelOptions()
    changed = base.with_overrides({'gyro_sign': '0', 'drop_law': 'curvature_gap'})
    assert base == ModelOptions()
    assert changed == ModelOptions(gyro_sign=0, drop_law='curvature_gap')
    assert base.with_overrides({}) == base
    # Non-string values pass through unchanged and are validated the same way.
    assert base.with_overrides({'include_zp': False}).include_zp is False
    with pytest.raises(ConfigError):
        base.with_overrides({'include_zp': 0})


def test_parse_option_assignments():
    assert parse_option_assignments(['gyro_sign=0', 'hertz=exact']) == {
        'gyro_sign': '0',
        'hertz': 'exact',
    }
    assert parse_option_assignments([' drop_law = concave_exact']) == {
        'drop_law': ' concave_exact'
    }
    assert parse_option_assignments(['key=a=b']) == {'key': 'a=b'}  # split at the first '='
    assert parse_option_assignments(['gyro_sign=1', 'gyro_sign=-1']) == {
        'gyro_sign': '-1'
    }  # last wins
    assert parse_option_assignments([]) == {} and parse_option_assignments(None) == {}
    # Together: what `acbb ... --option drop_law=concave_exact --option include_zp=off` builds.
    options = ModelOptions().with_overrides(
        parse_option_assignments(['drop_law = concave_exact', 'include_zp=off', 'gyro_sign=-1'])
    )
    assert options == ModelOptions(gyro_sign=-1, include_zp=False, drop_law='concave_exact')


@pytest.mark.parametrize('item', ['gyro_sign', '=1', ' =1', '', 'gyro_sign:1'])
def test_parse_option_assignments_bad_item(item):
    with pytest.raises(ConfigError, match='KEY=VALUE') as info:
        parse_option_assignments([item])
    assert info.value.key == '--option'
    assert repr(item) in str(info.value)


def test_empty_value_names_the_key():
    for key in CHOICES:
        with pytest.raises(ConfigError) as info:
            ModelOptions().with_overrides(parse_option_assignments([f'{key}=']))
        assert info.value.key == key
