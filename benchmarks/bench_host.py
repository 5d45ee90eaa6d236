"""Many bearings per process: N monitors in one ``bearing_monitor_host`` against N processes.

Layouts measured one after the other in one run, with the same inputs: the
host of a baseline commit (main before this work, :data:`HOST_BASELINE`), the
host of this tree, and N separate ``bearing_monitor`` processes. Every
monitor gets a load at 100 Hz (``cycle_trigger: load``: each load is solved
at once and its ``ball_states`` carries the load's stamp) and a speed at
10 Hz.

The inputs come from one process (``--role load``), the outputs are taken by
another (``--role probe``), so neither disturbs the monitors nor the other:
the load process stamps each load just before publishing it (system clock);
the probe reads the stamp from the raw CDR of each ``ball_states`` and takes
the time DDS received it (the rmw message info, set on arrival in the probe
process, however late the probe's Python gets to it). Latency = received -
stamp, the same clock.

Printed per layout: latency load -> ball_states (p50, p99), predictions per
second, CPU of the monitor process(es) over the measured window as % of one
core, RSS (the host's, or the sum of the processes'); then, for this tree's
host, where the latency goes (``bearing_monitor_host --timing``: DDS to the
host, waiting in the load queue, waiting for the batch, the solve, finishing
and publishing, DDS to the probe; p50 and p99 of each). Targets for the host
with 16 monitors: RSS <= 300 MB, CPU <= 100 % of one core, p99 <= 20 ms. The
machine is shared: figures are noisy; the load average is printed.

    python benchmarks/bench_host.py [--monitors 16] [--seconds 10] [--repeats 1]
                                    [--baseline REV | --baseline none] [--no-processes]
                                    [--single-executor]
"""

import argparse
import json
import os
import random
import signal
import struct
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(150, 230)))
os.environ.setdefault('ROS_LOG_DIR', '/tmp/acbb-bench-log')
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / 'test'))
sys.path.insert(0, str(HERE))

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
PAGE = os.sysconf('SC_PAGE_SIZE')
LOAD_PERIOD_S = 0.01  # 100 Hz
SPEED_EVERY = 10  # a speed with every 10th load: 10 Hz
SETTINGS = {'cycle_trigger': 'load', 'rate_hz': 100.0}
READY_TIMEOUT_S = 120.0  # 16 processes importing scipy on a loaded 2-core machine take a while
SETTLE_S = 2.0  # after every monitor answered: first signature sweeps, start-up backlog
#: The probe's queue per topic: 10 s of 100 Hz, so a slow probe loses nothing (the latency is
#: DDS's arrival time, not the time the probe's Python takes the message).
PROBE_DEPTH = 1000
#: main before this host work (batching after the executor pass, all outputs published).
HOST_BASELINE = '9f8addf'
#: One BLAS thread, as benchmarks/_baseline.environment gives the baseline side.
THREADS = {'OMP_NUM_THREADS': '1', 'OPENBLAS_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1'}


def namespaces(root, n):
    return [f'{root}/m{k:02d}' for k in range(n)]


# --------------------------------------------------------------------------
# The two helper processes


def run_load(root, n):
    """Publish a load to every monitor at 100 Hz (a speed at 10 Hz) until SIGINT/SIGTERM."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import Float64

    from acbb_ros.units import RPM

    rclpy.init()
    node = rclpy.create_node(f'bench_load_{uuid.uuid4().hex[:6]}')
    try:
        loads = [
            node.create_publisher(WrenchStamped, f'{ns}/load', 50) for ns in namespaces(root, n)
        ]
        speeds = [node.create_publisher(Float64, f'{ns}/speed', 10) for ns in namespaces(root, n)]
        msg = WrenchStamped()
        msg.header.frame_id = 'bearing'
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = 200.0, 200.0, 1000.0
        speed = Float64(data=2000 * RPM)
        next_send, count = time.monotonic(), 0
        first_send = next_send
        while rclpy.ok():
            delay = next_send - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for publisher in loads:
                # Stamped just before its own publish: the latency starts when it is sent.
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
                publisher.publish(msg)
            if count % SPEED_EVERY == 0:
                for publisher in speeds:
                    publisher.publish(speed)
            count += 1
            next_send += LOAD_PERIOD_S
            if next_send < time.monotonic() - 0.1:  # far behind: do not burst
                next_send = time.monotonic()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    # What was offered: a sender starved of CPU skips ticks (it never bursts).
    print(f'sent {count * n} {time.monotonic() - first_send:.3f}', flush=True)
    return 0


def run_probe(root, n, seconds, out):
    """
    Take every monitor's ball_states; print ``ready`` and ``done`` around the measured window.

    Writes ``out`` (.npz): per message its monitor, stamp and DDS arrival [ns].
    """
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node(f'bench_probe_{uuid.uuid4().hex[:6]}')
    arrivals = []  # (monitor, received [ns], stamp bytes)
    subscriptions = []

    def take_all(*_):
        # One callback takes what waits on every subscription: the probe keeps up cheaply.
        for k, sub in enumerate(subscriptions):
            while (item := sub.handle.take_message(sub.msg_type, True)) is not None:
                arrivals.append((k, item[1]['received_timestamp'], bytes(item[0][4:12])))

    qos = QoSProfile(depth=PROBE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    for ns in namespaces(root, n):
        subscriptions.append(
            node.create_subscription(JointState, f'{ns}/ball_states', take_all, qos, raw=True)
        )
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while len({k for k, _, _ in arrivals}) < n:
            if time.monotonic() > deadline:
                silent = n - len({k for k, _, _ in arrivals})
                print(f'failed no ball_states from {silent} monitors', flush=True)
                return 1
            rclpy.spin_once(node, timeout_sec=0.05)
        end = time.monotonic() + SETTLE_S
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        take_all()
        arrivals.clear()
        started_ns = time.time_ns()
        print('ready', flush=True)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        stopped_ns = time.time_ns()
        print('done', flush=True)
        take_all()
        kept = [a for a in arrivals if started_ns <= a[1] < stopped_ns]
        stamps = np.array([struct.unpack('<iI', s) for _, _, s in kept], dtype=np.int64).reshape(
            -1, 2
        )
        np.savez(
            out,
            monitor=np.array([k for k, _, _ in kept], dtype=np.int64),
            received_ns=np.array([r for _, r, _ in kept], dtype=np.int64),
            stamp_ns=stamps[:, 0] * 1_000_000_000 + stamps[:, 1],
            window_s=np.array((stopped_ns - started_ns) * 1e-9),
        )
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --------------------------------------------------------------------------
# The parent: layouts, figures


def usage(pids):
    """(CPU seconds, RSS bytes) summed over processes, from /proc."""
    cpu = rss = 0
    for pid in pids:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        cpu += (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
        rss += int(Path(f'/proc/{pid}/statm').read_text().split()[1]) * PAGE
    return cpu, rss


def stop(process, sig=signal.SIGINT, timeout=15.0):
    if process.poll() is None:
        process.send_signal(sig)
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


def helper(role, root, n, *extra):
    command = [sys.executable, __file__, '--role', role, '--root', root, '--monitors', str(n)]
    return subprocess.Popen(
        [*command, *extra], env=dict(os.environ), stdout=subprocess.PIPE, text=True
    )


def measure(monitors, root, n, seconds, work):
    """Drive the monitor processes ``monitors``; return the layout's figures (a dict)."""
    load = helper('load', root, n)
    out = work / f'probe-{uuid.uuid4().hex[:6]}.npz'
    probe = helper('probe', root, n, '--seconds', str(seconds), '--out', str(out))
    pids = [m.pid for m in monitors]
    try:
        line = probe.stdout.readline().strip()
        if line != 'ready':
            raise RuntimeError(f'probe: {line or "ended"}')
        cpu0, _ = usage(pids)
        helpers0, _ = usage([load.pid, probe.pid])
        started = time.monotonic()
        line = probe.stdout.readline().strip()
        elapsed = time.monotonic() - started
        cpu1, rss = usage(pids)
        helpers1, _ = usage([load.pid, probe.pid])
        if line != 'done' or probe.wait(timeout=60) != 0:
            raise RuntimeError(f'probe: {line or "ended"}')
    finally:
        stop(load)
        stop(probe)
    sent = load.stdout.read().split()
    sent_rate = float(sent[1]) / float(sent[2]) if len(sent) == 3 else float('nan')
    got = np.load(out)
    delays_ms = (got['received_ns'] - got['stamp_ns']) * 1e-6
    return {
        'delays_ms': delays_ms,
        'rate': len(delays_ms) / float(got['window_s']),
        'sent_rate': sent_rate,
        'cpu': (cpu1 - cpu0) / elapsed,
        'helpers_cpu': (helpers1 - helpers0) / elapsed,
        'rss': rss,
        'probe': {k: got[k] for k in ('monitor', 'received_ns', 'stamp_ns')},
    }


def host_layout(label, command, env, root, n, seconds, work, config, timing=None):
    args = [*command, '--monitors', str(config)]
    if timing is not None:
        args += ['--timing', str(timing)]
    log = work / f'{label.replace(" ", "_")}.log'
    host = subprocess.Popen(
        args,
        env=env,
        cwd=str(work),
        stdout=open(log, 'w'),
        stderr=subprocess.STDOUT,
    )
    try:
        figures = measure([host], root, n, seconds, work)
    finally:
        code = stop(host)
    if code != 0:
        raise RuntimeError(f'{label}: exit {code}: {log.read_text()[-2000:]}')
    return figures


def report(label, n, figures):
    delays = figures['delays_ms']
    p50, p99 = np.percentile(delays, [50, 99]) if len(delays) else (np.nan, np.nan)
    print(
        f'  {label:28s}: latency p50 {p50:7.2f} ms, p99 {p99:7.2f} ms; '
        f'{figures["rate"]:7.1f} predictions/s (of {100 * n}; '
        f'{figures["sent_rate"]:.0f} loads/s sent); '
        f'CPU {100 * figures["cpu"]:6.1f} % of one core '
        f'({1000 * figures["cpu"] / max(figures["rate"], 1e-9):.2f} ms a prediction); '
        f'RSS {figures["rss"] / 2**20:6.0f} MB '
        f'(load+probe CPU {100 * figures["helpers_cpu"]:.0f} %)',
        flush=True,
    )


def breakdown(timing_path, probe, cpu):
    """Print where a host cycle's latency goes: p50 and p99 of each stage [ms].

    ``cpu``: the host's CPU over the window [s per s].
    """
    t = np.load(timing_path)
    if not len(t['cycle_ns']):
        print('    (no timing recorded)')
        return
    # The probe's window only: join the host's cycles with the probe's arrivals.
    keys = {
        (int(m), int(s)): int(r)
        for m, s, r in zip(
            *(probe[k] for k in ('monitor', 'stamp_ns', 'received_ns')), strict=True
        )
    }
    rows = [
        (k, keys[(int(m), int(s))])
        for k, (m, s) in enumerate(zip(t['monitor'], t['cycle_ns'], strict=True))
        if (int(m), int(s)) in keys
    ]
    if not rows:
        print('    (no cycle of the probe window in the host timing)')
        return
    index = np.array([k for k, _ in rows])
    arrived = np.array([r for _, r in rows], dtype=np.int64)
    c = {name: t[name][index] for name in t.files}
    stages = [
        ('load sent -> host DDS', c['received_ns'] - c['cycle_ns']),
        ('in the load queue', c['taken_ns'] - c['received_ns']),
        ('waiting for the batch', c['batch_ns'] - c['taken_ns']),
        ('batch solve', c['solved_ns'] - c['batch_ns']),
        ('finish + publish', c['published_ns'] - c['solved_ns']),
        ('published -> probe DDS', arrived - c['published_ns']),
        ('total', arrived - c['cycle_ns']),
    ]
    sizes = c['batch_size']
    # What the host solved of the loads sent in the probe's window (by their stamps), against
    # what the probe took: the probe's reliable readers can lose messages when the probe is
    # starved (each writer keeps 10), the host's count is its own.
    first, last = probe['received_ns'].min(), probe['received_ns'].max()
    solved = int(((t['cycle_ns'] >= first) & (t['cycle_ns'] <= last)).sum())
    span_s = max((last - first) * 1e-9, 1e-9)
    print(
        f'    host solved {solved / span_s:.1f} loads/s in the window (the probe took '
        f'{len(probe["received_ns"]) / span_s:.1f}/s): '
        f'{1000 * cpu * span_s / max(solved, 1):.2f} ms CPU a solved load'
    )
    print(
        f'    where the latency goes ({len(index)} cycles; batch size p50 '
        f'{np.median(sizes):.0f}, min {sizes.min()}):'
    )
    for name, values in stages:
        p50, p99 = np.percentile(values * 1e-6, [50, 99])
        print(f'      {name:24s} p50 {p50:7.2f} ms  p99 {p99:7.2f} ms')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--monitors', type=int, default=16)
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--repeats', type=int, default=1, help='baseline/this host pairs')
    parser.add_argument(
        '--baseline',
        default=HOST_BASELINE,
        help=f'git revision of the baseline host (default {HOST_BASELINE}); "none": skip it',
    )
    parser.add_argument('--no-processes', action='store_true', help='skip the N processes')
    parser.add_argument(
        '--single-executor',
        action='store_true',
        help="also this host on the SingleThreadedExecutor (the default is rclpy's "
        'EventsExecutor)',
    )
    parser.add_argument('--role', choices=('load', 'probe'), help=argparse.SUPPRESS)
    parser.add_argument('--root', help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    n = args.monitors
    if args.role == 'load':
        return run_load(args.root, n)
    if args.role == 'probe':
        return run_probe(args.root, n, args.seconds, args.out)

    import yaml

    from ros_harness import console, start_node, stop_node

    one, five, _ = os.getloadavg()
    print(
        f'monitor host: {n} monitors (b218, fig14 defect, load trigger, 100 Hz each), '
        f'{args.seconds:g} s per layout; load average {one:.2f} {five:.2f} on '
        f'{os.cpu_count()} CPUs',
        flush=True,
    )
    work = Path(tempfile.mkdtemp(prefix='acbb-bench-host-'))
    host = console('bearing_monitor_host', 'acbb_ros.ros.monitor_host')
    hosts = [('this host', host, None)]
    if args.single_executor:
        hosts.append(('this host, --executor single', [*host, '--executor', 'single'], None))
    if args.baseline != 'none':
        import _baseline

        tree = _baseline.checkout(args.baseline)
        if tree is None:
            print(f'  (baseline {args.baseline} not available: this host only)')
        else:
            env = _baseline.environment(tree)
            hosts.insert(
                0,
                (
                    f'baseline host {args.baseline}',
                    [sys.executable, '-m', 'acbb_ros.ros.monitor_host'],
                    env,
                ),
            )
    results = {}
    for _ in range(args.repeats):
        for label, command, env in hosts:
            root = f'/bh{uuid.uuid4().hex[:6]}'
            config = work / f'{root[1:]}.yaml'
            config.write_text(
                yaml.safe_dump(
                    {
                        'monitors': [
                            {'namespace': ns, 'parameters': SETTINGS} for ns in namespaces(root, n)
                        ]
                    }
                )
            )
            timing = work / f'{root[1:]}-timing.npz' if env is None else None
            figures = host_layout(
                label,
                command,
                env or dict(os.environ, **THREADS),
                root,
                n,
                args.seconds,
                work,
                config,
                timing,
            )
            report(f'{label}, {n} monitors', n, figures)
            if timing is not None:
                breakdown(timing, figures['probe'], figures['cpu'])
            results.setdefault(label, []).append(figures)
    if not args.no_processes:
        root = f'/bp{uuid.uuid4().hex[:6]}'
        processes = [
            start_node('bearing_monitor', 'acbb_ros.ros.monitor_node', ns, list(SETTINGS.items()))
            for ns in namespaces(root, n)
        ]
        try:
            figures = measure(processes, root, n, args.seconds, work)
        finally:
            for process in processes:
                stop_node(process)
        report(f'{n} processes', n, figures)
        results['processes'] = [figures]
    mine = results['this host'][-1]
    p99 = float(np.percentile(mine['delays_ms'], 99))
    met = [
        f'RSS {"<=" if mine["rss"] <= 300 * 2**20 else "> "} 300 MB',
        f'CPU {"<=" if mine["cpu"] <= 1.0 else "> "} 100 %',
        f'p99 {"<=" if p99 <= 20 else "> "} 20 ms',
    ]
    print(f'  this host targets: {", ".join(met)}')
    if 'processes' in results:
        other = results['processes'][0]
        print(
            f'  this host / {n} processes: RSS {mine["rss"] / other["rss"]:.2f} x, '
            f'CPU {mine["cpu"] / other["cpu"]:.2f} x'
        )
    print(json.dumps({'load_average_after': os.getloadavg()[:2]}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
