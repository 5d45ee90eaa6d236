"""
``bearing_monitor_host``: N bearing monitors in one process, on one executor.

A gearbox has 6-12 bearings; one ``bearing_monitor`` process each costs
~150 MB. The host reads a YAML list of monitors and runs a
:class:`~acbb_ros.ros.monitor_node.BearingMonitor` for each, each under its
own namespace with its own parameters (and its own recording, if enabled),
all on one ``SingleThreadedExecutor``::

    bearing_monitor_host --monitors config/monitor_host.yaml [--ros-args ...]

The YAML (:func:`load_host_config`)::

    monitors:
      - namespace: /gearbox/input_shaft     # required, unique
        params_file: config/monitor.yaml    # optional: a bearing_monitor parameters file
        parameters:                         # optional: overrides, as ``-p name:=value``
          rate_hz: 100.0
          recording.enabled: true
          recording.directory: bags/input_shaft
      - namespace: /gearbox/output_shaft

``parameters`` keys are parameter names (dotted, as ``-p`` takes them) or
nested mappings of them; values keep their YAML type (write ``100.0`` for a
double, as in a parameters file). They override the ``params_file``, which
overrides the defaults. Each monitor keeps its own one-thread worker for
the signature and diagnosis jobs (an idle thread costs nothing; the jobs of
different monitors run in parallel with the executor's callbacks, as in N
processes, but share the GIL).
"""

import argparse
import sys
from pathlib import Path

import rclpy
import yaml
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.validate_namespace import validate_namespace

from acbb_ros.errors import AcbbError, ConfigError
from acbb_ros.ros.monitor_node import BearingMonitor

#: Keys of one monitor's entry.
MONITOR_KEYS = ('namespace', 'params_file', 'parameters')


def _flatten(mapping, prefix=''):
    flat = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(_flatten(value, f'{name}.'))
        else:
            flat[name] = value
    return flat


def load_host_config(path):
    """
    Read and check a host YAML.

    Returns
    -------
    list of dict
        Per monitor: ``namespace`` (str), ``params_file`` (Path or None) and
        ``parameters`` ({dotted name: value}).

    Raises
    ------
    ConfigError
        Naming the entry and key that are wrong (a missing or repeated
        namespace, an unknown key, a params file that does not exist, ...).

    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError('--monitors', f'cannot read {path}: {exc.strerror or exc}') from exc
    except yaml.YAMLError as exc:
        raise ConfigError('--monitors', f'{path} is not valid YAML: {exc}') from exc
    if not isinstance(data, dict) or not isinstance(data.get('monitors'), list):
        raise ConfigError('monitors', f'{path} must hold a list under the key "monitors"')
    if not data['monitors']:
        raise ConfigError('monitors', f'{path} lists no monitor')
    unknown = set(data) - {'monitors'}
    if unknown:
        raise ConfigError(sorted(unknown)[0], f'unknown key in {path} (known: monitors)')
    monitors, seen = [], set()
    for k, entry in enumerate(data['monitors']):
        where = f'monitors[{k}]'
        if not isinstance(entry, dict):
            raise ConfigError(where, 'must be a mapping with a namespace')
        unknown = set(entry) - set(MONITOR_KEYS)
        if unknown:
            raise ConfigError(
                f'{where}.{sorted(unknown)[0]}', f'unknown key (known: {", ".join(MONITOR_KEYS)})'
            )
        namespace = entry.get('namespace')
        if not isinstance(namespace, str) or not namespace.startswith('/'):
            raise ConfigError(f'{where}.namespace', f'must be an absolute name, got {namespace!r}')
        namespace = namespace.rstrip('/') or '/'
        try:
            validate_namespace(namespace)
        except Exception as exc:  # noqa: BLE001 - rclpy's InvalidNamespaceException
            raise ConfigError(f'{where}.namespace', str(exc)) from exc
        if namespace in seen:
            raise ConfigError(f'{where}.namespace', f'{namespace} is listed twice')
        seen.add(namespace)
        params_file = entry.get('params_file')
        if params_file is not None:
            params_file = Path(params_file)
            if not params_file.is_absolute():
                params_file = path.parent / params_file
            if not params_file.is_file():
                raise ConfigError(f'{where}.params_file', f'no such file: {params_file}')
        parameters = entry.get('parameters') or {}
        if not isinstance(parameters, dict):
            raise ConfigError(f'{where}.parameters', 'must be a mapping of parameter names')
        monitors.append(
            {
                'namespace': namespace,
                'params_file': params_file,
                'parameters': _flatten(parameters),
            }
        )
    return monitors


def create_monitors(monitors, context=None):
    """One :class:`BearingMonitor` per entry of :func:`load_host_config` (closed on error)."""
    nodes = []
    try:
        for entry in monitors:
            cli_args = []
            if entry['params_file'] is not None:
                cli_args = ['--ros-args', '--params-file', str(entry['params_file'])]
            overrides = [Parameter(name, value=v) for name, v in entry['parameters'].items()]
            nodes.append(
                BearingMonitor(
                    namespace=entry['namespace'],
                    cli_args=cli_args,
                    parameter_overrides=overrides,
                    context=context,
                )
            )
    except BaseException:
        close_monitors(nodes)
        raise
    return nodes


def close_monitors(nodes):
    for node in nodes:
        node.close()
        node.destroy_node()


def build_parser():
    parser = argparse.ArgumentParser(
        prog='bearing_monitor_host',
        description='Several bearing monitors in one process (one executor).',
    )
    parser.add_argument(
        '--monitors', required=True, metavar='FILE.yaml', help='the monitors to host (YAML)'
    )
    return parser


def main(argv=None):
    args = list(sys.argv if argv is None else argv)
    own = rclpy.utilities.remove_ros_args(args)[1:]
    try:
        options = build_parser().parse_args(own)
        monitors = load_host_config(options.monitors)
    except AcbbError as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    rclpy.init(args=args)
    nodes = []
    executor = None
    try:
        nodes = create_monitors(monitors)
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        nodes[0].get_logger().info(
            f'hosting {len(nodes)} monitors: {", ".join(m["namespace"] for m in monitors)}'
        )
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except AcbbError as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    except rclpy.exceptions.InvalidParameterValueException as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    except Exception:
        if rclpy.ok():  # as bearing_monitor: an RCLError during shutdown is the shutdown
            raise
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        close_monitors(nodes)
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
