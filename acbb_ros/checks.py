"""
Checks of numbers, names and arrays shared by every layer (configuration, signals, topic values).

Each check raises :class:`~acbb_ros.errors.ConfigError` (a ValueError) naming
the key at fault, and quotes the bad value only as a short excerpt: a value
can be huge (a YAML alias expansion, a long array), and an error message must
stay cheap to build and short to read.
"""

import difflib
import math
import numbers
import reprlib

import numpy as np

from acbb_ros.errors import ConfigError

# A bounded repr: a few items per container, two levels deep, short strings.
_REPR = reprlib.Repr()
_REPR.maxlevel = 2
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 4
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlong = 40


def excerpt(value):
    """Represent ``value`` briefly, at bounded cost, for an error message."""
    return _REPR.repr(value)


def suggestion(name, known):
    """' (did you mean ...?)' for the closest of ``known`` to ``name``, or ''."""
    close = difflib.get_close_matches(str(name)[:200], [str(k) for k in known], n=1)
    return f' (did you mean {close[0]!r}?)' if close else ''


def is_real(value):
    """Tell whether ``value`` is a real number (int, float, numpy scalar) and not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def real(key, value, low=-math.inf, high=math.inf, *, open_low=False, open_high=False):
    """
    ``value`` as a float within the given bounds; a ConfigError naming ``key`` otherwise.

    Bounds are inclusive unless ``open_low`` / ``open_high``. A non-finite
    value passes only where the bound itself is infinite and open.
    """
    if not is_real(value):
        raise ConfigError(key, f'must be a number, got {excerpt(value)}')
    value = float(value)
    if math.isnan(value) or (not math.isfinite(value) and high != math.inf):
        raise ConfigError(key, f'must be finite, got {value!r}')
    below = value <= low if open_low else value < low
    above = value >= high if open_high else value > high
    if below or above:
        lo_mark, hi_mark = ('(' if open_low else '['), (')' if open_high else ']')
        raise ConfigError(key, f'must lie in {lo_mark}{low:g}, {high:g}{hi_mark}, got {value!r}')
    return value


def integer(key, value, low=-math.inf, high=math.inf):
    """``value`` as an int within [low, high] (a whole float is accepted)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        if is_real(value) and float(value).is_integer():
            value = int(value)
        else:
            raise ConfigError(key, f'must be a whole number, got {excerpt(value)}')
    if not low <= value <= high:
        raise ConfigError(key, f'must lie in [{low}, {high}], got {value!r}')
    return int(value)


def choice(key, value, choices):
    """Return ``value`` if it is one of ``choices`` (a bool is not 1 or 0 here)."""
    is_bool_for_number = isinstance(value, bool) and not any(isinstance(c, bool) for c in choices)
    if is_bool_for_number or value not in choices:
        allowed = ', '.join(map(str, choices))
        raise ConfigError(key, f'must be one of {allowed}, got {excerpt(value)}')
    return value


def per_sample_speed(speed, n, name):
    """
    Return a shaft speed [rad/s] given as one number or one per sample, as an (n,) float array.

    Raises ValueError naming ``name`` for a wrong shape or a non-finite value.
    """
    values = np.asarray(speed, dtype=float)
    if values.ndim == 0:
        values = np.full(n, float(values))
    if values.shape != (n,):
        raise ValueError(
            f'{name}: must be a number or have shape ({n},), got shape {values.shape}'
        )
    if not np.all(np.isfinite(values)):
        raise ValueError(f'{name}: must be finite')
    return values
