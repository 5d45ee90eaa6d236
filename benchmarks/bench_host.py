"""Many bearings per process: N monitors in one ``bearing_monitor_host`` against N processes.

Both layouts in one run, one after the other, with the same inputs: every
monitor gets a load at 100 Hz (``cycle_trigger: load``, so each load is
solved at once and its ``ball_states`` carries the load's stamp) and a speed
at 10 Hz (fresh well within ``input_timeout_s``), all from one peer process
(this one). The peer subscribes to every monitor's ``ball_states`` raw (no
deserialization: the stamp is read from the CDR bytes), so it keeps up.

Printed per layout: latency load -> ball_states (p50, p99; the stamp is the
send time, the same clock), predictions per second, CPU of the monitor
process(es) over the run as % of one core, and RSS (the host's, or the sum of
the processes'). Targets for the host with 16 monitors: RSS <= 300 MB, CPU <=
100 % of one core, p99 <= 20 ms. The machine is shared: figures are noisy.

    python benchmarks/bench_host.py [--monitors 16] [--seconds 10]
"""

import argparse
import os
import random
import struct
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(150, 230)))
os.environ.setdefault('ROS_LOG_DIR', '/tmp/acbb-bench-log')
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test'))

import rclpy  # noqa: E402
import yaml  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from acbb_ros.units import RPM  # noqa: E402
from ros_harness import console, start_node, stop_node  # noqa: E402

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
PAGE = os.sysconf('SC_PAGE_SIZE')
LOAD_PERIOD_S = 0.01  # 100 Hz
SPEED_EVERY = 10  # a speed with every 10th load: 10 Hz
SETTINGS = {'cycle_trigger': 'load', 'rate_hz': 100.0}
READY_TIMEOUT_S = 120.0  # 16 processes importing scipy on a loaded 2-core machine take a while


def usage(pids):
    """(CPU seconds, RSS bytes) summed over processes, from /proc."""
    cpu = rss = 0
    for pid in pids:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        cpu += (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
        rss += int(Path(f'/proc/{pid}/statm').read_text().split()[1]) * PAGE
    return cpu, rss


class Driver:
    """One node that feeds every monitor and times its ball_states."""

    def __init__(self, context, namespaces):
        self.node = rclpy.create_node(f'bench_host_{uuid.uuid4().hex[:6]}', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.loads, self.speeds = [], []
        self.arrivals = {ns: [] for ns in namespaces}
        for ns in namespaces:
            self.loads.append(self.node.create_publisher(WrenchStamped, f'{ns}/load', 50))
            self.speeds.append(self.node.create_publisher(Float64, f'{ns}/speed', 10))
            self.node.create_subscription(
                JointState,
                f'{ns}/ball_states',
                lambda raw, out=self.arrivals[ns]: out.append((time.time_ns(), raw[4:12])),
                100,
                raw=True,
            )
        self.count = 0

    def publish(self):
        stamp = self.node.get_clock().now().to_msg()
        msg = WrenchStamped()
        msg.header.frame_id = 'bearing'
        msg.header.stamp = stamp
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = 200.0, 200.0, 1000.0
        for publisher in self.loads:
            publisher.publish(msg)
        if self.count % SPEED_EVERY == 0:
            for publisher in self.speeds:
                publisher.publish(Float64(data=2000 * RPM))
        self.count += 1

    def run(self, seconds, until=None):
        deadline = time.monotonic() + seconds
        next_send = time.monotonic()
        while time.monotonic() < deadline:
            if time.monotonic() >= next_send:
                self.publish()
                next_send += LOAD_PERIOD_S
                if next_send < time.monotonic() - 0.1:  # far behind: do not burst
                    next_send = time.monotonic()
            self.executor.spin_once(timeout_sec=max(0.0, min(0.002, next_send - time.monotonic())))
            if until is not None and until():
                return True
        return until is None or until()

    def latencies_ms(self):
        delays = []
        for arrivals in self.arrivals.values():
            for received, stamp in arrivals:
                sec, nanosec = struct.unpack('<iI', bytes(stamp))
                delays.append((received - (sec * 1_000_000_000 + nanosec)) * 1e-6)
        return np.array(delays)

    def clear(self):
        for arrivals in self.arrivals.values():
            arrivals.clear()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def measure(context, namespaces, pids, seconds):
    driver = Driver(context, namespaces)
    try:
        ready = driver.run(READY_TIMEOUT_S, until=lambda: all(driver.arrivals.values()))
        if not ready:
            silent = [ns for ns, a in driver.arrivals.items() if not a]
            raise RuntimeError(f'no ball_states from {len(silent)} monitors, e.g. {silent[:3]}')
        driver.run(1.0)  # settle: signature sweeps after the first speed
        driver.clear()
        cpu0, _ = usage(pids)
        started = time.monotonic()
        driver.run(seconds)
        elapsed = time.monotonic() - started
        cpu1, rss = usage(pids)
        delays = driver.latencies_ms()
        rate = sum(len(a) for a in driver.arrivals.values()) / elapsed
        return delays, rate, (cpu1 - cpu0) / elapsed, rss
    finally:
        driver.close()


def report(label, n, delays, rate, cpu, rss):
    p50, p99 = np.percentile(delays, [50, 99]) if len(delays) else (np.nan, np.nan)
    print(
        f'  {label:26s}: latency p50 {p50:6.2f} ms, p99 {p99:7.2f} ms; '
        f'{rate:7.1f} predictions/s (of {100 * n} wanted); CPU {100 * cpu:6.1f} % of one core; '
        f'RSS {rss / 2**20:6.0f} MB'
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--monitors', type=int, default=16)
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args(argv)
    n = args.monitors
    root = f'/bh{uuid.uuid4().hex[:6]}'
    namespaces = [f'{root}/m{k:02d}' for k in range(n)]
    one, five, _ = os.getloadavg()
    print(
        f'monitor host: {n} monitors (b218, fig14 defect, load trigger, 100 Hz each), '
        f'{args.seconds:g} s per layout; load average {one:.2f} {five:.2f} on '
        f'{os.cpu_count()} CPUs'
    )
    context = Context()
    rclpy.init(context=context)
    work = Path(tempfile.mkdtemp(prefix='acbb-bench-host-'))
    try:
        config = work / 'host.yaml'
        config.write_text(
            yaml.safe_dump(
                {'monitors': [{'namespace': ns, 'parameters': SETTINGS} for ns in namespaces]}
            )
        )
        import subprocess

        host = subprocess.Popen(
            console('bearing_monitor_host', 'acbb_ros.ros.monitor_host')
            + ['--monitors', str(config)],
            env=dict(os.environ),
            stdout=open(work / 'host.log', 'w'),
            stderr=subprocess.STDOUT,
        )
        try:
            host_figures = measure(context, namespaces, [host.pid], args.seconds)
        finally:
            stop_node(host)
        report(f'one host, {n} monitors', n, *host_figures)
        processes = [
            start_node('bearing_monitor', 'acbb_ros.ros.monitor_node', ns, list(SETTINGS.items()))
            for ns in namespaces
        ]
        try:
            process_figures = measure(
                context, namespaces, [p.pid for p in processes], args.seconds
            )
        finally:
            for process in processes:
                stop_node(process)
        report(f'{n} processes', n, *process_figures)
        delays, rate, cpu, rss = host_figures
        met = [
            f'RSS {"<=" if rss <= 300 * 2**20 else "> "} 300 MB',
            f'CPU {"<=" if cpu <= 1.0 else "> "} 100 %',
            f'p99 {"<=" if np.percentile(delays, 99) <= 20 else "> "} 20 ms',
        ]
        print(
            f'  host / processes: RSS {rss / process_figures[3]:.2f} x, '
            f'CPU {cpu / process_figures[2]:.2f} x; host targets: {", ".join(met)}'
        )
    finally:
        rclpy.try_shutdown(context=context)
    return 0


if __name__ == '__main__':
    sys.exit(main())
