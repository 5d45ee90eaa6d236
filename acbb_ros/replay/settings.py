"""Replay settings: the node's parameter names and validator.

They come from a params file and the command line.
"""

from __future__ import annotations

from acbb_ros.errors import ConfigError
from acbb_ros.checks import suggestion
from acbb_ros.monitor.settings import (
    DEFAULTS,
    SETTINGS,
    build_model,
    check_settings,
    defect_settings,
    static_load_settings,
)
from acbb_ros.model.bearing import read_yaml
from acbb_ros.model.defect import defect_to_mapping, load_defect

#: The replay's default trigger: 'load' reproduces a live node run in load mode.
DEFAULT_TRIGGER = 'load'


#: Model options may be named without their ``model.`` prefix on the command line.
_MODEL_OPTIONS = {
    name.split('.', 1)[1]: name for name in SETTINGS.names if name.startswith('model.')
}
#: Node-only parameters a params file may hold; the replay ignores them.
_NODE_ONLY_PREFIXES = (
    'recording.',
    'use_sim_time',
    'qos_overrides.',
    'diagnostics.',
    'hardware_id',
    'foxglove.',
    'vibration_type',
)


def _setting(key):
    """Return the setting a command-line key names (``hertz`` for ``model.hertz``)."""
    key = _MODEL_OPTIONS.get(key, key)
    if key in SETTINGS:
        return SETTINGS[key]
    known = [*SETTINGS.names, *_MODEL_OPTIONS]
    raise ConfigError('--option', f'unknown setting {key!r}{suggestion(key, known)}')


def _flatten(mapping, prefix=''):
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            yield from _flatten(value, name + '.')
        else:
            yield name, value


def settings_from_params_file(path):
    """Monitor settings from a node parameters file (``config/monitor.yaml`` form)."""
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
        if name not in SETTINGS:
            raise ConfigError(
                name, f'unknown parameter in {path}{suggestion(name, SETTINGS.names)}'
            )
        out[name] = SETTINGS[name].check(value)
    return out


def replay_settings(
    *,
    params_file=None,
    bearing=None,
    defect=None,
    vibration_rate=None,
    options=(),
    static_load=None,
):
    """Build the monitor settings of a replay: defaults, then the file, then the options.

    The result is validated. ``static_load`` is the text of ``--static-load
    FX,FY,FZ[,MX,MY]`` [N, N m]: it enables the static load and, unless the
    file or an option sets ``cycle_trigger``, cycles on a timer (there are no
    load messages to trigger on). ``vibration_sample_rate_hz`` is in the
    result only when given (the file, ``vibration_rate`` or an option): the
    replay measures it in each bag otherwise.
    """
    values = {'cycle_trigger': DEFAULT_TRIGGER}
    trigger_given = False
    if params_file:
        from_file = settings_from_params_file(params_file)
        values.update(from_file)
        trigger_given = 'cycle_trigger' in from_file
    if bearing:
        values['bearing'] = bearing
    if defect:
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
        setting = _setting(key.strip())
        values[setting.name] = setting.parse(text.strip())
        trigger_given = trigger_given or setting.name == 'cycle_trigger'
    if static_load is not None:
        values.update(static_load_settings(static_load))
        if not trigger_given:
            values['cycle_trigger'] = 'timer'
    check_settings(values)  # the relations between settings
    build_model({**DEFAULTS, **values})  # the bearing and defect files load, the model builds
    if values.get('static_load.enabled'):
        from acbb_ros.monitor.core import MonitorCore

        MonitorCore(values)  # a static load the load topic would reject: the key named
    return values


#: --publish: how long to wait for subscribers before playing [s], and the
#: publishers' history depth (a second of vibration blocks at 20 kHz / 1000).
DEFAULT_PUBLISH_WAIT_S = 5.0
PUBLISH_QOS_DEPTH = 100
