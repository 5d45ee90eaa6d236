"""End-to-end benchmark of bearing_monitor as a real process over loopback DDS.

Prints: latency from a ``load`` message to the matching ``ball_states``
(p50, p99) at 100 Hz, in both cycle-trigger modes; the highest cycle rate
sustained without falling behind; CPU and RSS of the node process.

    ./run bench            (all benchmarks)   or
    python benchmarks/bench_node.py [--seconds S]
"""

import argparse
import os
import random
import sys
import time
import uuid
from pathlib import Path

import numpy as np

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(150, 230)))
os.environ.setdefault('ROS_LOG_DIR', '/tmp/acbb-bench-log')
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test'))

import rclpy
from rclpy.context import Context
from sensor_msgs.msg import JointState

from ros_harness import Peer, start_node, stop_node

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
PAGE = os.sysconf('SC_PAGE_SIZE')


def process_usage(pid):
    """(cpu seconds, rss bytes) of a process from /proc."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
    rss = int(Path(f'/proc/{pid}/statm').read_text().split()[1]) * PAGE
    return cpu, rss


def _wait_ready(peer, balls, seconds=30.0):
    return peer.run(seconds, until=lambda: len(balls) >= 20)


def latency(context, trigger, seconds):
    ns = f'/bench{uuid.uuid4().hex[:6]}'
    node = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        ns,
        [('cycle_trigger', trigger), ('rate_hz', 100.0)],
    )
    peer = Peer(context, ns)
    arrivals = []
    peer.node.create_subscription(
        JointState,
        'ball_states',
        lambda m: arrivals.append(
            (time.time(), m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
        ),
        10,
    )
    try:
        if not peer.run(30.0, until=lambda: len(arrivals) >= 20):
            raise RuntimeError('node produced no predictions')
        sends = []
        deadline = time.monotonic() + seconds
        next_send = time.monotonic()
        arrivals.clear()
        while time.monotonic() < deadline:
            if time.monotonic() >= next_send:
                sends.append(time.time())
                peer.publish_inputs()
                next_send += 0.01  # 100 Hz
            peer.executor.spin_once(timeout_sec=max(0.0, min(0.002, next_send - time.monotonic())))
        peer.run(0.2, publish=False)
        cpu0, _ = process_usage(node.pid)
        received = np.array([a[0] for a in arrivals])
        stamps = np.array([a[1] for a in arrivals])
        delays = []
        for sent in sends[5:-5]:
            # The matching prediction: the first one computed after this load was sent.
            later = np.flatnonzero(stamps >= sent)
            if later.size:
                delays.append(received[later[0]] - sent)
        cpu, rss = process_usage(node.pid)
        return np.array(delays) * 1e3, rss, len(arrivals) / seconds
    finally:
        stop_node(node)
        peer.close()


def sustained(context, rate, seconds):
    ns = f'/bench{uuid.uuid4().hex[:6]}'
    node = start_node(
        'bearing_monitor', 'acbb_ros.ros.monitor_node', ns, [('rate_hz', float(rate))]
    )
    peer = Peer(context, ns)
    arrivals = []
    peer.node.create_subscription(
        JointState, 'ball_states', lambda m: arrivals.append(time.monotonic()), 100
    )
    try:
        if not _wait_ready(peer, arrivals):
            raise RuntimeError('node produced no predictions')
        cpu0, _ = process_usage(node.pid)
        arrivals.clear()
        start = time.monotonic()
        peer.run(seconds, every=0.01)
        achieved = len(arrivals) / (time.monotonic() - start)
        cpu1, rss = process_usage(node.pid)
        return achieved, (cpu1 - cpu0) / seconds, rss
    finally:
        stop_node(node)
        peer.close()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args()
    context = Context()
    rclpy.init(context=context)
    print(
        f'bearing_monitor benchmark: b218, default defect, 2000 rpm, Fx=Fy=200 N, Fz=1000 N; '
        f'{os.cpu_count()} CPUs; {args.seconds:g} s per run'
    )
    try:
        for trigger in ('load', 'timer'):
            delays, rss, rate = latency(context, trigger, args.seconds)
            print(
                f'latency load->ball_states, trigger={trigger:5s} at 100 Hz: '
                f'p50 {np.percentile(delays, 50):6.2f} ms, '
                f'p99 {np.percentile(delays, 99):6.2f} ms, max {delays.max():6.2f} ms '
                f'({len(delays)} loads, {rate:.1f} predictions/s), RSS {rss / 2**20:.0f} MB'
            )
        best = None
        for rate in (100, 250, 500, 750, 1000):
            achieved, cpu, rss = sustained(context, rate, args.seconds / 2)
            keeps_up = achieved >= 0.95 * rate
            print(
                f'rate_hz {rate:5d}: achieved {achieved:7.1f} predictions/s '
                f'({100 * achieved / rate:5.1f} %), '
                f'node CPU {100 * cpu:5.1f} % of one core, RSS {rss / 2**20:.0f} MB'
                + ('' if keeps_up else '  <- falls behind')
            )
            if keeps_up:
                best = rate
            else:
                break
        print(f'highest rate sustained (>= 95 % of target): {best} Hz')
    finally:
        rclpy.try_shutdown(context=context)


if __name__ == '__main__':
    main()
