"""The one way a process of this package runs ROS: init, start, spin, stop, an exit code."""

import re
import sys

import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException

from acbb_ros.errors import AcbbError

EXIT_OK, EXIT_ERROR = 0, 1


def startup_error_text(exc):
    """
    One line naming what rcl refused at start-up, without rcl's source locations.

    ``failed to initialize rcl: Couldn't parse params file: '--params-file x.yaml'.
    Error: Error parsing a event near line 3, at /project/src/parse.c:782, ...``
    becomes ``--params-file x.yaml: cannot parse: Error parsing a event near line 3``.
    """
    text = str(exc)
    found = re.search(r"params file: '--params-file ([^']*)'\.? *(?:Error: )?(.*)", text)
    if found:
        path, reason = found.group(1), re.split(r', at /', found.group(2))[0]
        return f'--params-file {path}: cannot read or parse: {reason}'
    return re.split(r', at /', text)[0]


def run_process(args, start, spin, stop=None, *, label=''):
    """
    Run a ROS process; return its exit code.

    ``rclpy.init(args)``, then ``started = start()``, ``spin(started)`` until
    shutdown, and ``stop(started)`` whatever happened (if ``start`` returned).
    A configuration error -- a ``--ros-args``/params file rcl refuses, an
    :class:`AcbbError` or a bad parameter value while starting or running --
    is one ``ERROR: <label><message>`` line and exit 1. SIGINT/SIGTERM is exit
    0, also when it arrives as rcl's "context is not valid" RCLError: rclpy
    7.1 raises that instead of ExternalShutdownException when the signal
    lands while a callback publishes or the executor builds its wait set
    (seen in about 1 stop in 10 under load).
    """
    try:
        rclpy.init(args=args)
    except Exception as exc:  # noqa: BLE001 - rcl's RCLError: a bad --params-file or --ros-args
        print(f'ERROR: {label}{startup_error_text(exc)}', file=sys.stderr)
        return EXIT_ERROR
    started = None
    try:
        started = start()
        spin(started)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (AcbbError, InvalidParameterValueException) as exc:
        print(f'ERROR: {label}{exc}', file=sys.stderr)
        return EXIT_ERROR
    except Exception:
        if rclpy.ok():  # not the shutdown: a real failure
            raise
    finally:
        if started is not None and stop is not None:
            stop(started)
        rclpy.try_shutdown()
    return EXIT_OK


def close_node(node):
    """Close ``node`` (its recording, workers) if it can be closed, then destroy it."""
    close = getattr(node, 'close', None)
    if close is not None:
        close()
    node.destroy_node()
