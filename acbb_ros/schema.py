"""
One settings schema for every front door: ROS parameters, parameter files, replay options, the rig.

A :class:`Setting` is one named value: its default (which fixes its type), its
meaning with the unit in brackets, and its limits (an inclusive range, an
exclusive bound at zero, or a list of choices). A :class:`Schema` is an
ordered set of them. :meth:`Setting.check` is the only validator of a single
value, whichever door it came through (rclpy-typed parameters, YAML, command
line text through :meth:`Setting.parse`); relations between values are the
owner's job (e.g. :func:`acbb_ros.monitor.settings.check_settings`).
:mod:`acbb_ros.ros.params` turns a schema into declared ROS parameters with
descriptors.
"""

import math
from dataclasses import dataclass
from typing import Iterable, Mapping, Optional

from acbb_ros.checks import excerpt as _excerpt
from acbb_ros.checks import suggestion
from acbb_ros.errors import ConfigError

#: The ROS parameter type names of the Python types a setting can have.
ROS_TYPE_NAMES = {
    bool: 'bool',
    int: 'integer',
    float: 'double',
    str: 'string',
    list: 'string array',
}
_TRUE = ('true', '1', 'yes', 'on')
_FALSE = ('false', '0', 'no', 'off')


@dataclass(frozen=True)
class Setting:
    """One setting: its default (which fixes its type), meaning and limits."""

    name: str
    default: object
    description: str  #: meaning and [unit]
    minimum: Optional[float] = None  #: inclusive lower bound (None: none)
    maximum: Optional[float] = None  #: inclusive upper bound (None: none)
    positive: bool = False  #: also require > 0 (an exclusive bound at 0)
    choices: tuple = ()  #: allowed values
    dynamic: bool = True  #: may change at run time (else read-only once started)
    allow_empty: bool = True  #: a string or list may be empty

    @property
    def kind(self):
        """Python type of the value: bool, int, float, str or list (of str)."""
        return type(self.default)

    @property
    def type_name(self):
        """The ROS parameter type name ('double', 'integer', ...)."""
        return ROS_TYPE_NAMES[self.kind]

    def check(self, value, *, strict=False):
        """
        Return ``value`` if it fits, converted to the setting's type; else raise ConfigError.

        Parameters
        ----------
        value : object
            The candidate value.
        strict : bool
            Types exactly as ROS parameters have them: refuse an integer for a
            float setting (rclpy does, so the message can say how to write it)
            and a whole float for an integer one. By default a whole number is
            accepted and converted, as YAML and the command line need.

        """
        kind = self.kind
        if kind is float:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            if strict and isinstance(value, int):
                ok = False
            hint = (
                '; write it with a decimal point (2000.0, not 2000)'
                if isinstance(value, int) and not isinstance(value, bool)
                else ''
            )
        elif kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
            if not strict and isinstance(value, float) and value.is_integer():
                ok, value = True, int(value)
            hint = ''
        elif kind is list:
            ok = isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)
            hint = ''
        else:
            ok, hint = isinstance(value, kind), ''
        if not ok:
            got = ROS_TYPE_NAMES.get(type(value), type(value).__name__)
            raise ConfigError(
                self.name,
                f'must be of type {self.type_name} like {self.default!r}, '
                f'got {got} {_excerpt(value)}{hint}',
            )
        if kind is float:
            value = float(value)
        if kind in (int, float):
            if not math.isfinite(value):
                raise ConfigError(self.name, f'must be finite, got {value!r}')
            if self.positive and not value > 0:
                raise ConfigError(self.name, f'must be > 0, got {value!r}')
            low = -math.inf if self.minimum is None else self.minimum
            high = math.inf if self.maximum is None else self.maximum
            if not low <= value <= high:
                raise ConfigError(self.name, f'must lie in [{low:g}, {high:g}], got {value!r}')
        if self.choices and value not in self.choices:
            raise ConfigError(
                self.name,
                f'must be one of {", ".join(map(repr, self.choices))}, got {_excerpt(value)}',
            )
        if kind in (str, list) and not self.allow_empty and not value:
            raise ConfigError(self.name, 'must not be empty')
        return list(value) if kind is list else value

    def parse(self, text):
        """Read the setting from command-line text, then :meth:`check` it."""
        kind = self.kind
        if kind is bool:
            lowered = text.strip().lower()
            if lowered in _TRUE:
                return True
            if lowered in _FALSE:
                return False
            raise ConfigError(self.name, f'expected true or false, got {_excerpt(text)}')
        if kind in (int, float):
            try:
                value = int(text) if kind is int else float(text)
            except ValueError:
                article = 'an integer' if kind is int else 'a number'
                raise ConfigError(self.name, f'expected {article}, got {_excerpt(text)}') from None
            return self.check(value)
        if kind is list:
            return self.check([item.strip() for item in text.split(',') if item.strip()])
        return self.check(text)


class Schema:
    """An ordered, named set of settings."""

    def __init__(self, settings: Iterable[Setting]):
        self._settings = {}
        for setting in settings:
            if setting.name in self._settings:
                raise ValueError(f'setting {setting.name!r} defined twice')
            self._settings[setting.name] = setting

    def __iter__(self):
        return iter(self._settings.values())

    def __len__(self):
        return len(self._settings)

    def __contains__(self, name):
        return name in self._settings

    def __getitem__(self, name):
        return self._settings[name]

    def __add__(self, other):
        return Schema([*self, *other])

    @property
    def names(self):
        return tuple(self._settings)

    @property
    def defaults(self):
        """{name: default} of every setting."""
        return {s.name: s.default for s in self}

    def setting(self, name, *, key=None):
        """Return the setting ``name``; an unknown name is a ConfigError with a suggestion."""
        try:
            return self._settings[name]
        except KeyError:
            raise ConfigError(key or name, self.unknown_message(name)) from None

    def unknown_message(self, name, noun='setting'):
        """Say 'unknown setting (did you mean ...?)' for a name not in the schema."""
        return f'unknown {noun}{suggestion(name, self.names)}'

    def validate(self, values: Mapping, *, complete=True):
        """
        Check every value of ``values`` against its setting; return them converted.

        With ``complete`` the result holds every setting (defaults fill the
        gaps). An unknown name is an error naming it, with a suggestion.
        """
        out = self.defaults if complete else {}
        for name, value in values.items():
            out[name] = self.setting(name).check(value)
        return out
