"""
``acbb topic``: list, info, echo and hz over rclpy's graph API.

A stand-in for ``ros2 topic`` (ros2cli is not on PyPI): each call starts a
hidden node in a context of its own, waits for discovery by polling the
graph (``--discovery-timeout``, default 2 s) and reads messages through raw
subscriptions whose type comes from the graph.  Messages are printed as YAML
from a recursive walk over ``get_fields_and_field_types()``
(rosidl_runtime_py is not available either).

The pure parts (:func:`message_to_plain`, :func:`format_message`,
:func:`select_field`, :func:`rate_statistics`) import no rclpy; rclpy is
imported by :func:`topic_main` only.
"""

from __future__ import annotations

import argparse
import array
import collections
import dataclasses
import math
import os
import sys
import time
from typing import Optional, Sequence

import yaml

from acbb_ros.commandline import ArgumentParser, parse_arguments
from acbb_ros.errors import AcbbError
from acbb_ros.ros.recording import compatible_qos, message_class
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rclpy.serialization import deserialize_message
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

#: Default time to wait for the graph to show a topic before calling it
#: absent [s]: discovery between processes (Fast DDS, loopback) took about
#: 0.12 s in 7 of 10 tries here and 1.9–2.9 s in the others.
DEFAULT_DISCOVERY_TIMEOUT_S = 3.0
#: Extra time ``info -v`` waits for node names, which arrive after the
#: endpoints (Fast DDS reports ``_NODE_NAME_UNKNOWN_`` meanwhile) [s].
NODE_NAME_GRACE_S = 1.0
_UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
#: Graph polling period while waiting for discovery [s].
GRAPH_POLL_S = 0.05
#: Executor wake-up period: bounds how late a deadline is noticed [s].
SPIN_STEP_S = 0.1
#: ``hz`` prints its statistics this often [s].
HZ_PRINT_PERIOD_S = 1.0
#: Default ``hz`` window, in intervals between messages (ros2's default).
DEFAULT_HZ_WINDOW = 10000
#: Subscription depth of echo and hz.
SUBSCRIPTION_DEPTH = 100
#: rmw reports an infinite QoS duration as the largest int64 [ns].
INFINITE_DURATION_NS = 2**63 - 1


class TopicToolError(AcbbError):
    """A topic command cannot do what was asked (absent topic, bad field …)."""


# --------------------------------------------------------------------------
# Pure helpers


def message_to_plain(value):
    """
    Convert a ROS message (or field value) to plain Python for YAML.

    Messages become dicts in field order (via ``get_fields_and_field_types``),
    sequences and arrays (lists, ``array.array``, numpy arrays) become lists,
    ``bytes`` become lists of ints; other values pass unchanged.
    """
    fields = getattr(value, 'get_fields_and_field_types', None)
    if fields is not None:
        return {name: message_to_plain(getattr(value, name)) for name in fields()}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple, array.array)):
        return [message_to_plain(item) for item in value]
    if hasattr(value, 'tolist') and hasattr(value, 'dtype'):  # numpy array or scalar
        return value.tolist()
    return value


def format_message(value) -> str:
    """YAML-ish text of a message or field value, as ``ros2 topic echo`` prints."""
    plain = message_to_plain(value)
    if isinstance(plain, (dict, list)):
        if not plain:
            return '{}' if isinstance(plain, dict) else '[]'
        return yaml.safe_dump(
            plain,
            sort_keys=False,
            default_flow_style=False,
            allow_unicode=True,
            width=float('inf'),
        ).rstrip('\n')
    text = yaml.safe_dump(
        plain, default_flow_style=True, allow_unicode=True, width=float('inf')
    ).rstrip('\n')
    return text[:-4] if text.endswith('\n...') else text


def select_field(message, path: Optional[str]):
    """
    Return the field ``a.b.c`` of a message (integers index sequences).

    Raises
    ------
    TopicToolError
        When a part of the path names no field or index.

    """
    if not path:
        return message
    value = message
    for part in path.split('.'):
        fields = getattr(value, 'get_fields_and_field_types', None)
        if fields is not None and part in fields():
            value = getattr(value, part)
            continue
        if part.lstrip('-').isdigit() and not isinstance(value, (str, bytes)):
            try:
                value = value[int(part)]
                continue
            except (IndexError, TypeError):
                pass
        choices = ', '.join(fields()) if fields is not None else 'none'
        raise TopicToolError(f'field {path!r}: no {part!r} here (fields: {choices})')
    return value


@dataclasses.dataclass(frozen=True)
class RateStatistics:
    """
    Message rate over a window of arrival times.

    Attributes
    ----------
    rate_hz : float
        Intervals per second over the window [Hz].
    min_period_s, max_period_s, std_dev_s : float
        Smallest, largest and standard deviation of the intervals [s].
    window : int
        Number of intervals used.

    """

    rate_hz: float
    min_period_s: float
    max_period_s: float
    std_dev_s: float
    window: int

    def format(self) -> str:
        return (
            f'average rate: {self.rate_hz:.3f}\n'
            f'\tmin: {self.min_period_s:.3f}s max: {self.max_period_s:.3f}s '
            f'std dev: {self.std_dev_s:.5f}s window: {self.window}'
        )


def rate_statistics(stamps_ns: Sequence[int]) -> Optional[RateStatistics]:
    """Statistics of the intervals between arrival stamps [ns]; None below two."""
    if len(stamps_ns) < 2:
        return None
    stamps = list(stamps_ns)
    periods = [(b - a) * 1e-9 for a, b in zip(stamps, stamps[1:], strict=False)]
    span = sum(periods)
    if span <= 0.0:
        return None
    mean = span / len(periods)
    variance = sum((p - mean) ** 2 for p in periods) / len(periods)
    return RateStatistics(
        rate_hz=len(periods) / span,
        min_period_s=min(periods),
        max_period_s=max(periods),
        std_dev_s=math.sqrt(variance),
        window=len(periods),
    )


def _duration_text(duration) -> str:
    nanoseconds = int(duration.nanoseconds)
    if nanoseconds >= INFINITE_DURATION_NS:
        return 'Infinite'
    return f'{nanoseconds} nanoseconds'


def format_endpoint(info) -> str:
    """Format the ``-v`` block of ``topic info`` for one TopicEndpointInfo."""
    qos = info.qos_profile
    gid = '.'.join(f'{byte:02x}' for byte in info.endpoint_gid)
    depth = (
        f'{qos.history.name} ({qos.depth})'
        if qos.history.name == 'KEEP_LAST'
        else qos.history.name
    )
    return '\n'.join(
        [
            f'Node name: {info.node_name}',
            f'Node namespace: {info.node_namespace}',
            f'Topic type: {info.topic_type}',
            f'Topic type hash: {info.topic_type_hash}',
            f'Endpoint type: {info.endpoint_type.name}',
            f'GID: {gid}',
            'QoS profile:',
            f'  Reliability: {qos.reliability.name}',
            f'  History (Depth): {depth}',
            f'  Durability: {qos.durability.name}',
            f'  Lifespan: {_duration_text(qos.lifespan)}',
            f'  Deadline: {_duration_text(qos.deadline)}',
            f'  Liveliness: {qos.liveliness.name}',
            f'  Liveliness lease duration: {_duration_text(qos.liveliness_lease_duration)}',
        ]
    )


# --------------------------------------------------------------------------
# rclpy part


class _Session:
    """A hidden node in a context of its own, with an executor."""

    def __init__(self):

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(
            f'_acbb_topic_{os.getpid()}', context=self.context, start_parameter_services=False
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)

    def topic_types(self, name: str, timeout_s: float) -> list[str]:
        """Poll the graph until ``name`` appears; its types, or [] after timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            for topic, types in self.node.get_topic_names_and_types():
                if topic == name:
                    return list(types)
            if time.monotonic() >= deadline:
                return []
            time.sleep(GRAPH_POLL_S)

    def spin_until(self, done, deadline: Optional[float]) -> None:
        """Spin until ``done()`` or the monotonic ``deadline`` (None: never)."""
        while not done():
            step = SPIN_STEP_S
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return
                step = min(step, left)
            self.executor.spin_once(timeout_sec=step)


def _resolve(session: _Session, name: str) -> str:
    try:
        return session.node.resolve_topic_name(name)
    except Exception as exc:  # rclpy raises its own InvalidTopicNameException
        raise TopicToolError(f'invalid topic name {name!r}: {exc}') from exc


def _single_type(session: _Session, name: str, timeout_s: float) -> str:
    types = session.topic_types(name, timeout_s)
    if not types:
        raise TopicToolError(f'topic {name} not found (waited {timeout_s:g} s for discovery)')
    if len(types) > 1:
        raise TopicToolError(f'topic {name} has several types: {", ".join(types)}')
    return types[0]


def _subscribe_raw(session: _Session, name: str, msgtype: str, callback):

    try:
        cls = message_class(msgtype)
    except AcbbError as exc:
        raise TopicToolError(str(exc)) from exc
    qos = compatible_qos(session.node.get_publishers_info_by_topic(name), SUBSCRIPTION_DEPTH)
    session.node.create_subscription(cls, name, callback, qos, raw=True)
    return cls


def _cmd_list(session: _Session, args, out) -> int:

    # No topic to wait for: collect during the whole discovery period.
    time.sleep(args.discovery_timeout)
    topics = sorted(session.node.get_topic_names_and_types())
    for name, types in topics:
        if not args.include_hidden and topic_or_service_is_hidden(name):
            continue
        print(f'{name} [{", ".join(types)}]' if args.show_types else name, file=out)
    return 0


def _cmd_info(session: _Session, args, out) -> int:
    name = _resolve(session, args.topic)
    types = session.topic_types(name, args.discovery_timeout)
    if not types:
        raise TopicToolError(
            f'topic {name} not found (waited {args.discovery_timeout:g} s for discovery)'
        )
    deadline = time.monotonic() + NODE_NAME_GRACE_S
    while True:
        publishers = session.node.get_publishers_info_by_topic(name)
        subscriptions = [
            info
            for info in session.node.get_subscriptions_info_by_topic(name)
            if info.node_name != session.node.get_name()
        ]
        named = all(info.node_name != _UNKNOWN_NODE for info in publishers + subscriptions)
        if not args.verbose or named or time.monotonic() >= deadline:
            break
        time.sleep(GRAPH_POLL_S)
    print(f'Type: {", ".join(types)}', file=out)
    for label, infos in (('Publisher', publishers), ('Subscription', subscriptions)):
        if args.verbose:
            print('', file=out)
        print(f'{label} count: {len(infos)}', file=out)
        if args.verbose:
            for info in infos:
                print('', file=out)
                print(format_endpoint(info), file=out)
    return 0


def _cmd_echo(session: _Session, args, out) -> int:

    name = _resolve(session, args.topic)
    msgtype = _single_type(session, name, args.discovery_timeout)
    limit = 1 if args.once else args.count
    state = {'received': 0, 'error': None}
    cls_holder = []

    def on_message(data):
        if state['error'] or (limit is not None and state['received'] >= limit):
            return
        message = deserialize_message(data, cls_holder[0])
        try:
            value = select_field(message, args.field)
        except TopicToolError as exc:
            state['error'] = exc
            return
        print(format_message(value), file=out)
        print('---', file=out, flush=True)
        state['received'] += 1

    cls_holder.append(_subscribe_raw(session, name, msgtype, on_message))
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    session.spin_until(
        lambda: state['error'] is not None or (limit is not None and state['received'] >= limit),
        deadline,
    )
    if state['error'] is not None:
        raise state['error']
    if limit is not None and state['received'] < limit:
        raise TopicToolError(
            f'received {state["received"]} of {limit} message(s) on {name} in {args.timeout:g} s'
        )
    return 0


def _cmd_hz(session: _Session, args, out) -> int:
    name = _resolve(session, args.topic)
    msgtype = _single_type(session, name, args.discovery_timeout)
    stamps = collections.deque(maxlen=args.window + 1)

    def on_message(_data):
        stamps.append(time.monotonic_ns())

    _subscribe_raw(session, name, msgtype, on_message)
    end = None if args.duration is None else time.monotonic() + args.duration
    printed = False
    try:
        while end is None or time.monotonic() < end:
            next_print = time.monotonic() + HZ_PRINT_PERIOD_S
            session.spin_until(lambda: False, next_print if end is None else min(next_print, end))
            stats = rate_statistics(stamps)
            if stats is not None:
                print(stats.format(), file=out, flush=True)
                printed = True
    except KeyboardInterrupt:
        pass
    if not printed:
        waited = f'in {args.duration:g} s' if args.duration is not None else 'before stop'
        raise TopicToolError(f'fewer than two messages on {name} {waited}')
    return 0


def _parser() -> ArgumentParser:
    common = ArgumentParser(add_help=False)
    common.add_argument(
        '--discovery-timeout',
        type=float,
        default=DEFAULT_DISCOVERY_TIMEOUT_S,
        metavar='S',
        help='time to wait for discovery before calling a topic '
        f'absent [s] (default {DEFAULT_DISCOVERY_TIMEOUT_S:g})',
    )
    parser = ArgumentParser(
        prog='acbb topic', description='Inspect ROS 2 topics (no ros2cli needed).'
    )
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    p_list = sub.add_parser('list', parents=[common], help='list topics')
    p_list.add_argument('-t', '--show-types', action='store_true', help='show topic types')
    p_list.add_argument('--include-hidden', action='store_true', help='show hidden topics')

    p_info = sub.add_parser('info', parents=[common], help='type and endpoints of a topic')
    p_info.add_argument('topic')
    p_info.add_argument(
        '-v', '--verbose', action='store_true', help='print every endpoint with its QoS'
    )

    p_echo = sub.add_parser('echo', parents=[common], help='print messages')
    p_echo.add_argument('topic')
    p_echo.add_argument('--once', action='store_true', help='print one message, then exit')
    p_echo.add_argument(
        '--count', type=_positive_int, metavar='N', help='print N messages, then exit'
    )
    p_echo.add_argument('--field', metavar='A.B', help='print only this field')
    p_echo.add_argument(
        '--timeout',
        type=float,
        metavar='S',
        help='give up after S seconds (error if fewer messages came)',
    )

    p_hz = sub.add_parser('hz', parents=[common], help='measure the message rate')
    p_hz.add_argument('topic')
    p_hz.add_argument(
        '--window',
        type=_positive_int,
        default=DEFAULT_HZ_WINDOW,
        metavar='N',
        help=f'intervals averaged (default {DEFAULT_HZ_WINDOW})',
    )
    p_hz.add_argument('--duration', type=float, metavar='S', help='stop after S seconds')
    return parser


def _positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f'must be positive, got {value}')
    return value


_COMMANDS = {'list': _cmd_list, 'info': _cmd_info, 'echo': _cmd_echo, 'hz': _cmd_hz}


def topic_main(argv: Optional[Sequence[str]] = None, out=None) -> int:
    """
    ``acbb topic {list,info,echo,hz}``; returns the exit code.

    Errors (absent topic, bad field, no message in time) print ``ERROR: …``
    to stderr and return 1; Ctrl-C ends echo/hz normally.
    """
    out = sys.stdout if out is None else out
    args, code = parse_arguments(_parser(), argv)
    if args is None:
        return code
    if (
        args.discovery_timeout < 0
        or (getattr(args, 'timeout', None) or 0) < 0
        or (getattr(args, 'duration', None) or 0) < 0
    ):
        print('ERROR: times must not be negative', file=sys.stderr)
        return 1
    session = None
    try:
        session = _Session()
        return _COMMANDS[args.command](session, args, out)
    except TopicToolError as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    except Exception as exc:  # rclpy's shutdown on SIGINT/SIGTERM
        if type(exc).__name__ == 'ExternalShutdownException':
            return 0
        raise
    finally:
        if session is not None:
            session.close()


if __name__ == '__main__':
    sys.exit(topic_main())
