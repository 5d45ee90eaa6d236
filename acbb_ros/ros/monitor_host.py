"""
``bearing_monitor_host``: N bearing monitors in one process, on one executor.

A gearbox has 6-12 bearings; one ``bearing_monitor`` process each costs
~150 MB. The host reads a YAML list of monitors and runs a
:class:`~acbb_ros.ros.monitor_node.BearingMonitor` for each, each under its
own namespace with its own parameters (and its own recording, if enabled),
all on one executor (rclpy's EventsExecutor by default, ``--executor single`` for
the SingleThreadedExecutor)::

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
import signal
import sys
import time
from pathlib import Path

import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rclpy.task import Future
from rclpy.validate_namespace import validate_namespace

from acbb_ros.errors import AcbbError, ConfigError
from acbb_ros.monitor.core import CycleResult
from acbb_ros.ros.entry import run_process
from acbb_ros.ros.monitor_node import BearingMonitor

#: Keys of one monitor's entry.
MONITOR_KEYS = ('namespace', 'params_file', 'parameters')
#: The executors ``--executor`` offers.
EXECUTORS = ('events', 'single')
#: With the EventsExecutor (no guard conditions) a batch is solved when every member has a
#: cycle in it, or by a one-shot timer once its first cycle has waited BATCH_HOLD_S [s]: long
#: enough for a burst of loads sent together (16 publishes from one Python process: ~1-2 ms
#: on a loaded machine) to join one batch, short against the 20 ms latency target. (A timer
#: ticking every millisecond instead cost ~10 % of a core in an idle host.)
BATCH_HOLD_S = 0.003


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


def _same_model(a, b):
    """Whether two monitors' models are one bearing, defect, options and kernel (one batch)."""
    if a is b:
        return True
    try:
        return bool(
            a.bearing == b.bearing
            and a.defect == b.defect
            and a.options == b.options
            and a.jacobian == b.jacobian
            and a.kernel == b.kernel
        )
    except (TypeError, ValueError):  # a field that does not compare as one bool: not shared
        return False


#: A load taken this long after DDS received it [s] means the host is working off a backlog
#: (keeping up, loads wait ~0.5 ms, 2 ms at p99): its batch is not solved when every member
#: has a cycle in it but grows until the guard or the timer solves it, so the backlog is
#: solved in fewer, larger batches (cheaper per cycle: the host catches up).
BACKLOG_S = 0.005


def _behind(monitor):
    """Whether ``monitor``'s cycle being queued solves a load that waited :data:`BACKLOG_S`."""
    received = monitor._load_received_ns
    return (
        received is not None
        and monitor._values['cycle_trigger'] == 'load'
        and time.time_ns() - received > BACKLOG_S * 1e9
    )


class CycleBatcher:
    """
    Solve the cycles that the monitors of one host begin together as one batch.

    A warm single solve costs ~1 ms of Python (the Newton iterations of one
    element); :meth:`BearingModel.solve_batch` of 16 elements costs little
    more than one. A monitor's cycle is begun in its callback
    (:meth:`MonitorCore.begin_cycle`) and queued here. The queue is solved
    (:meth:`flush`) at once when it holds a cycle of every member (the
    ``members`` given: nothing more to wait for; unless the host is behind,
    see :data:`BACKLOG_S`), else:

    * on the SingleThreadedExecutor (``hold_s`` None), by a guard
      condition triggered by the first cycle queued, whose callback first
      takes the loads already waiting on every member's subscription (one
      executor wake-up begins the cycles of all monitors whose loads arrived
      meanwhile, without a pass over the wait set per load);
    * on the EventsExecutor (``hold_s`` given; it has no guard conditions,
      and its C++ loop dispatches each message cheaply), by a one-shot timer
      once the queue's first cycle has waited ``hold_s`` [s].

    :meth:`flush` solves the queued cycles of each bearing model in one
    batch (each from its own monitor's previous solution) and finishes and
    publishes them in the order they were begun. Keeping up, a batch holds
    one cycle per monitor, each warm-started from its monitor's previous
    solution as alone; after a stall, a monitor's backlog joins one batch
    (each of its cycles from the solution before the batch: a larger batch
    is cheaper per cycle, so the host catches up). A cycle with no warm
    start (a monitor's first, or after a failure) is solved at once, as a
    lone ``bearing_monitor`` does.

    With ``timing``, every batched cycle's times are kept (see :attr:`TIMING_FIELDS`).
    """

    #: Per batched cycle, when ``timing`` is on: the monitor's index, the cycle time (the
    #: load's stamp in load-trigger mode), when DDS received the load, when the host took it,
    #: when its batch began solving, when the solve ended and when its outputs were published
    #: (system clock [ns]), and the batch size.
    TIMING_FIELDS = (
        'monitor',
        'cycle_ns',
        'received_ns',
        'taken_ns',
        'batch_ns',
        'solved_ns',
        'published_ns',
        'batch_size',
    )

    def __init__(self, node, members=(), timing=False, hold_s=None):
        self._queue = []  # (monitor, PendingCycle, model, cycle time [ns], taken [ns])
        self._queued = set()  # the monitors with a cycle in the queue
        self._members = list(members)  # the monitors whose load queues flush() takes from
        self._index = {m: k for k, m in enumerate(self._members)}
        if hold_s is None:
            self._guard = node.create_guard_condition(self._after_pass)
            self._timer = None
        else:  # the EventsExecutor has no guard conditions: a one-shot timer flushes instead
            self._guard = None
            self._timer = node.create_timer(hold_s, self._on_timer)
            self._timer.cancel()  # started (reset) by the first cycle queued
        self.timing = [] if timing else None

    def cycle(self, monitor, now_ns):
        """Begin ``monitor``'s cycle at ``now_ns``; solve it with the next batch if it can be."""
        core = monitor._core
        if monitor in self._queued and (core.previous is None or not core.would_solve(now_ns)):
            self.flush()  # keep this monitor's cycles in order (see MonitorCore.begin_cycle)
        started = time.perf_counter()
        pending = core.begin_cycle(now_ns)
        if isinstance(pending, CycleResult):
            monitor._publish_cycle(pending, now_ns, time.perf_counter() - started)
        elif pending.initial is None:
            solution = core.model.solve(pending.load, pending.speed, pending.cage_angle)
            result = core.finish_cycle(pending, solution)
            monitor._publish_cycle(result, now_ns, time.perf_counter() - started)
        else:
            if not self._queue:
                if self._guard is not None:
                    self._guard.trigger()
                else:
                    self._timer.reset()  # fires hold_s from now, unless flushed before
            taken_ns = time.time_ns() if self.timing is not None else 0
            self._queue.append((monitor, pending, core.model, now_ns, taken_ns))
            self._queued.add(monitor)
            if len(self._queued) == len(self._members) and not _behind(monitor):
                self.flush()  # a cycle of every member: nothing more to wait for

    def _on_timer(self):
        """Solve what is queued: its first cycle has waited ``hold_s`` (EventsExecutor)."""
        self.flush()

    def _after_pass(self):
        """Take the members' waiting loads (beginning their cycles), then solve (the guard)."""
        for monitor in self._members:
            monitor._take_loads()
        self.flush()

    def flush(self):
        """Solve the queued cycles (one batch per bearing model), finish and publish them."""
        queue, self._queue = self._queue, []
        self._queued = set()
        if self._timer is not None:
            self._timer.cancel()  # one shot: until the next first cycle
        if not queue:
            return
        started = time.perf_counter()
        batch_ns = time.time_ns() if self.timing is not None else 0
        groups = []  # (model, indices into queue)
        for index, entry in enumerate(queue):
            model = entry[2]
            for shared, members in groups:
                if _same_model(shared, model):
                    members.append(index)
                    break
            else:
                groups.append((model, [index]))
        solutions = [None] * len(queue)
        for model, members in groups:
            cycles = [queue[i][1] for i in members]
            if len(cycles) == 1:
                p = cycles[0]
                solutions[members[0]] = model.solve(
                    p.load, p.speed, p.cage_angle, initial=p.initial
                )
                continue
            batch = model.solve_batch(
                [p.load for p in cycles],
                [p.speed for p in cycles],
                [p.cage_angle for p in cycles],
                initial=[p.initial for p in cycles],
                # Starts from a member's signature sweep (states over one pitch, corrected
                # for each step's load; ignored where it does not apply), as the replay does.
                reference=queue[members[0]][0]._core.solve_reference,
            )
            for i, solution in zip(members, batch.steps(), strict=True):
                solutions[i] = solution
        share = (time.perf_counter() - started) / len(queue)  # a cycle's share of the solves
        solved_ns = time.time_ns() if self.timing is not None else 0
        for entry, solution in zip(queue, solutions, strict=True):
            monitor, pending, _, now_ns, taken_ns = entry
            result = monitor._core.finish_cycle(pending, solution)
            monitor._publish_cycle(result, now_ns, share)
            if self.timing is not None:
                self.timing.append(
                    (
                        self._index.get(monitor, -1),
                        now_ns,
                        monitor._load_received_ns or 0,
                        taken_ns,
                        batch_ns,
                        solved_ns,
                        time.time_ns(),
                        len(queue),
                    )
                )

    def save_timing(self, path):
        """Write the kept times to ``path`` (.npz, one int64 array per :attr:`TIMING_FIELDS`)."""
        import numpy as np

        table = np.array(self.timing or [], dtype=np.int64).reshape(-1, len(self.TIMING_FIELDS))
        np.savez(path, **{name: table[:, k] for k, name in enumerate(self.TIMING_FIELDS)})


def _with_info(callback):
    """``callback(msg, info)`` callable as rclpy's executors call it: with both, or one pair."""

    def call(*args):
        # rclpy 7.1's EventsExecutor passes the (msg, info) pair as one argument.
        callback(*(args[0] if len(args) == 1 else args))

    return call


class HostedMonitor(BearingMonitor):
    """
    A :class:`BearingMonitor` whose callbacks run on either executor of the host.

    rclpy 7.1's EventsExecutor hands a subscription callback that takes the
    message info (the load's receipt time, the vibration's source timestamp,
    the recorder's sequence numbers) the pair ``(msg, info)`` as one argument
    (and fails with the two-argument form); the SingleThreadedExecutor passes
    two. Each such callback is wrapped to take both forms, also for the
    subscriptions the recorder makes later.
    """

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        subscription = super().create_subscription(
            msg_type, topic, callback, qos_profile, **kwargs
        )
        if subscription._callback_type is Subscription.CallbackType.WithMessageInfo:
            subscription.callback = _with_info(callback)  # (its setter: one-argument type)
            # The type both executors read: with the info (one pair, or two arguments).
            subscription._callback_type = Subscription.CallbackType.WithMessageInfo
        return subscription


def create_monitors(monitors, context=None):
    """One :class:`HostedMonitor` per entry of :func:`load_host_config` (closed on error)."""
    nodes = []
    try:
        for entry in monitors:
            cli_args = []
            if entry['params_file'] is not None:
                cli_args = ['--ros-args', '--params-file', str(entry['params_file'])]
            overrides = [Parameter(name, value=v) for name, v in entry['parameters'].items()]
            nodes.append(
                HostedMonitor(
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
    parser.add_argument(
        '--timing',
        metavar='FILE.npz',
        help='keep the times of every batched cycle (received, taken, solved, published) '
        'and write them to FILE.npz at exit (benchmarks/bench_host.py reads them)',
    )
    parser.add_argument(
        '--executor',
        choices=EXECUTORS,
        default='events',
        help='events: rclpy.experimental.EventsExecutor (default; its wait loop is C++), '
        'single: SingleThreadedExecutor (a wait set rebuilt in Python on every wake-up)',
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

    def start():
        nodes = create_monitors(monitors)
        try:
            events = options.executor == 'events'
            executor = EventsExecutor() if events else SingleThreadedExecutor()
            batcher = None
            if len(nodes) > 1:
                batcher = CycleBatcher(
                    nodes[0],
                    nodes,
                    timing=options.timing is not None,
                    hold_s=BATCH_HOLD_S if events else None,
                )
                for node in nodes:
                    node.cycle_batcher = batcher
            for node in nodes:
                executor.add_node(node)
        except BaseException:
            close_monitors(nodes)
            raise
        nodes[0].get_logger().info(
            f'hosting {len(nodes)} monitors: {", ".join(m["namespace"] for m in monitors)}'
        )
        return nodes, executor, batcher

    def stop(hosted):
        nodes, executor, batcher = hosted
        executor.shutdown(timeout_sec=1.0)
        close_monitors(nodes)
        if batcher is not None and options.timing:
            batcher.save_timing(options.timing)

    if options.executor == 'events':
        # SIGINT must not raise KeyboardInterrupt inside a callback the EventsExecutor runs (it
        # logs that as a fatal callback error): rclpy's own handler shuts the context down
        # and _spin_events returns.
        signal.signal(signal.SIGINT, _ignore_signal)
        spin = _spin_events
    else:
        spin = _spin
    return run_process(args, start, spin, stop)


def _spin(hosted):
    hosted[1].spin()


def _ignore_signal(signum, frame):
    """Python-level SIGINT handler of an EventsExecutor host: rclpy's C handler acts."""


#: How often an EventsExecutor host checks for shutdown [s]: rclpy 7.1's signal handler
#: shuts the context down but does not wake that executor, so its spin would not return.
SHUTDOWN_POLL_S = 0.1


def _spin_events(hosted):
    """Spin an EventsExecutor until the context is shut down (SIGINT, SIGTERM)."""
    executor, never = hosted[1], Future()
    while rclpy.ok():
        executor.spin_until_future_complete(never, timeout_sec=SHUTDOWN_POLL_S)


if __name__ == '__main__':
    sys.exit(main())
