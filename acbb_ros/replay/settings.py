"""Replay settings: the node's parameter names and validator.

They come from a params file and the command line.
"""

from __future__ import annotations

from acbb_ros.errors import ConfigError
from acbb_ros.monitor.core import SETTINGS, MonitorCore, defect_settings

#: The replay's default trigger: 'load' reproduces a live node run in load mode.
DEFAULT_TRIGGER = 'load'


# --------------------------------------------------------------------------
# Settings from the command line (the node's names and validator)

_SETTING_DEFAULTS = {name: default for name, default, *_ in SETTINGS}
_MODEL_OPTIONS = {
    name.split('.', 1)[1]: name for name in _SETTING_DEFAULTS if name.startswith('model.')
}
#: Node-only parameters a params file may hold; the replay ignores them.
_NODE_ONLY_PREFIXES = ('recording.', 'use_sim_time', 'qos_overrides.')


def _parse_value(name, text):
    default = _SETTING_DEFAULTS[name]
    if isinstance(default, bool):
        lowered = text.strip().lower()
        if lowered in ('true', '1', 'yes', 'on'):
            return True
        if lowered in ('false', '0', 'no', 'off'):
            return False
        raise ConfigError(name, f'expected true or false, got {text!r}')
    try:
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
    except ValueError:
        raise ConfigError(
            name,
            f'expected a{"n integer" if isinstance(default, int) else " number"}, got {text!r}',
        ) from None
    return text


def _setting_name(key):
    if key in _SETTING_DEFAULTS:
        return key
    if key in _MODEL_OPTIONS:
        return _MODEL_OPTIONS[key]
    import difflib

    close = difflib.get_close_matches(key, list(_SETTING_DEFAULTS) + list(_MODEL_OPTIONS), n=1)
    raise ConfigError(
        '--option',
        f'unknown setting {key!r}' + (f' (did you mean {close[0]!r}?)' if close else ''),
    )


def _flatten(mapping, prefix=''):
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            yield from _flatten(value, name + '.')
        else:
            yield name, value


def settings_from_params_file(path):
    """Monitor settings from a node parameters file (``config/monitor.yaml`` form)."""
    from acbb_ros.model.bearing import read_yaml

    data = read_yaml(path)
    if (
        not isinstance(data, dict)
        or len(data) != 1
        or not isinstance(next(iter(data.values())), dict)
        or 'ros__parameters' not in next(iter(data.values()))
    ):
        raise ConfigError(
            str(path), 'expected one top key (node name or /**) with ros__parameters'
        )
    parameters = next(iter(data.values()))['ros__parameters'] or {}
    out = {}
    for name, value in _flatten(parameters):
        if name.startswith(_NODE_ONLY_PREFIXES):
            continue
        if name not in _SETTING_DEFAULTS:
            raise ConfigError(name, f'unknown parameter in {path}')
        default = _SETTING_DEFAULTS[name]
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        out[name] = value
    return out


def replay_settings(
    *, params_file=None, bearing=None, defect=None, vibration_rate=None, options=()
):
    """Build the monitor settings of a replay: defaults, then the file, then the options.

    The result is validated.
    """
    values = {'cycle_trigger': DEFAULT_TRIGGER}
    if params_file:
        values.update(settings_from_params_file(params_file))
    if bearing:
        values['bearing'] = bearing
    if defect:
        from acbb_ros.model.defect import defect_to_mapping, load_defect

        try:
            loaded = load_defect(defect)  # validated: every key present, known and possible
        except ConfigError as exc:
            raise ConfigError('--defect', str(exc)) from exc
        values.update(defect_settings(defect_to_mapping(loaded)))
        values['defect_enabled'] = True
    if vibration_rate is not None:
        values['vibration_sample_rate_hz'] = float(vibration_rate)
    for item in options:
        key, sep, text = item.partition('=')
        if not sep or not key.strip():
            raise ConfigError('--option', f'expected KEY=VALUE, got {item!r}')
        name = _setting_name(key.strip())
        values[name] = _parse_value(name, text.strip())
    MonitorCore(values)  # validates everything (ConfigError naming the setting)
    return values


#: --publish: how long to wait for subscribers before playing [s], and the
#: publishers' history depth (a second of vibration blocks at 20 kHz / 1000).
DEFAULT_PUBLISH_WAIT_S = 5.0
PUBLISH_QOS_DEPTH = 100
