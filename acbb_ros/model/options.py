"""Named modelling choices (docs/model.md §12), each with its default.

Every result carries the options it was computed with, so that a number can
always be traced back to the choices behind it.
"""

from dataclasses import asdict, dataclass, fields, replace

from acbb_ros.model.defect import DROP_LAWS  # the defect module owns its drop laws
from acbb_ros.checks import choice as _choice
from acbb_ros.errors import ConfigError

GYRO_SIGNS = (1, 0, -1)
HERTZ_ROUTES = ('exact', 'brewe_hamrock_1977', 'hamrock_brewe_1983')
DROP_DIRECTIONS = ('radial', 'contact_normal')


@dataclass(frozen=True)
class ModelOptions:
    """Modelling options; the defaults are those of docs/model.md §12.

    Attributes
    ----------
    gyro_sign : {1, 0, -1}
        Direction of the gyroscopic friction at the outer contact (docs/model.md §4):
        +1 the derived form (default), 0 no gyroscopic moment, -1 the
        opposite friction direction some public codes use.
    include_zp : bool
        Keep the axial offset zp of the inner-groove-centre locus (docs/model.md §2/§3,
        default True). Harris drops it (False).
    hertz : {'exact', 'brewe_hamrock_1977', 'hamrock_brewe_1983'}
        Hertz load-deflection constant (docs/model.md §5): 'exact' elliptic integrals
        (default), or the closed forms 'brewe_hamrock_1977' /
        'hamrock_brewe_1983'. Always evaluated at the current contact angle.
    drop_law : {'flat_sagitta', 'concave_exact', 'curvature_gap'}
        Defect drop law (docs/model.md §10): 'flat_sagitta' (default),
        'concave_exact', 'curvature_gap'.
    drop_direction : {'radial', 'contact_normal'}
        How the drop h moves the outer groove centre (docs/model.md §3): 'radial'
        (default, as the paper says) or along the nominal 'contact_normal'.

    Notes
    -----
    Fixed, not options: outer-raceway control throughout (docs/model.md §12.7); ball
    placement at the nominal cage speed (docs/model.md §12.6); quasi-static (§12.8).
    """

    gyro_sign: int = 1
    include_zp: bool = True
    hertz: str = 'exact'
    drop_law: str = 'flat_sagitta'
    drop_direction: str = 'radial'

    def __post_init__(self):
        _choice('gyro_sign', self.gyro_sign, GYRO_SIGNS)
        if not isinstance(self.include_zp, bool):
            raise ConfigError('include_zp', f'must be true or false, got {self.include_zp!r}')
        _choice('hertz', self.hertz, HERTZ_ROUTES)
        _choice('drop_law', self.drop_law, DROP_LAWS)
        _choice('drop_direction', self.drop_direction, DROP_DIRECTIONS)

    def as_dict(self):
        return asdict(self)

    def with_overrides(self, overrides):
        """Return a copy with ``{name: value}`` applied; values may be strings."""
        known = {f.name: f.type for f in fields(self)}
        parsed = {}
        for key, value in overrides.items():
            if key not in known:
                raise ConfigError(key, f'unknown model option (known: {", ".join(known)})')
            parsed[key] = _parse_option(key, value)
        return replace(self, **parsed)


def _parse_option(key, value):
    if not isinstance(value, str):
        return value
    text = value.strip()
    if key == 'gyro_sign':
        try:
            return int(text)
        except ValueError:
            raise ConfigError(key, f'must be one of 1, 0, -1, got {value!r}') from None
    if key == 'include_zp':
        lowered = text.lower()
        if lowered in ('true', '1', 'yes', 'on'):
            return True
        if lowered in ('false', '0', 'no', 'off'):
            return False
        raise ConfigError(key, f'must be true or false, got {value!r}')
    return text


def parse_option_assignments(assignments):
    """Turn ``['gyro_sign=0', 'hertz=exact']`` into a dict, naming bad items."""
    result = {}
    for item in assignments or ():
        key, sep, value = item.partition('=')
        if not sep or not key.strip():
            raise ConfigError('--option', f'expected KEY=VALUE, got {item!r}')
        result[key.strip()] = value
    return result
