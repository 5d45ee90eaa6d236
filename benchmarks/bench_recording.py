"""Recording under a load flood: how much of a 5 kHz ``load`` stream bearing_monitor records.

Starts bearing_monitor as a real process (recording on, default topics),
publishes ``speed`` at 100 Hz and ``load`` at ``--rate`` Hz for ``--seconds``
from this process, stops the node with SIGINT and reads the bag back (rosbags).
Prints: loads published, loads in the bag (and the share), the drops the
node itself reported on /diagnostics (``…: recording``, per topic), and the
predictions per second during the flood.

    python benchmarks/bench_recording.py [--rate 5000] [--seconds 10]
"""

import argparse
import os
import random
import sys
import tempfile
import time
import uuid
from pathlib import Path

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(150, 230)))
os.environ.setdefault('ROS_LOG_DIR', '/tmp/acbb-bench-log')
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test'))

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.context import Context
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from acbb_ros.units import RPM
from ros_harness import Peer, latest_status, start_node, stop_node, values_of

#: Publisher history [messages]: 0.2 s of the flood, so the publisher's own
#: history never overwrites samples a reliable subscriber has not yet acknowledged
#: (the figure is about the recorder, not about the publisher).
PUBLISHER_DEPTH = 1000
#: Loads are published in bursts every BURST_PERIOD_S [s]: a Python loop cannot
#: sleep 200 us reliably, 1 ms bursts of rate/1000 messages keep the mean rate.
BURST_PERIOD_S = 0.001
#: Longest wait for the node to work off its backlog after the flood [s].
DRAIN_WAIT_S = 30


def flood(context, rate, seconds, directory):
    ns = f'/benchrec{uuid.uuid4().hex[:6]}'
    bag = Path(directory) / 'bag'
    node = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        ns,
        [('recording.enabled', 'true'), ('recording.directory', str(bag))],
        log_path=Path(directory) / 'monitor.log',
    )
    peer = Peer(context, ns)
    loads = peer.node.create_publisher(
        WrenchStamped,
        'load',
        QoSProfile(depth=PUBLISHER_DEPTH, reliability=ReliabilityPolicy.RELIABLE),
    )
    speeds = peer.node.create_publisher(Float64, 'speed', 10)
    balls = peer.collect('ball_states', JointState)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    try:
        if not peer.run(30.0, until=lambda: len(balls) >= 20):
            raise RuntimeError('node produced no predictions')
        # The flood's own publisher must be matched with both of the node's load
        # subscriptions (the monitor's and the recorder's) before it starts: discovery
        # takes up to 2-3 s here, and a message sent before the match is not lost by
        # the recorder, it was never sent to it.
        if not peer.run(30.0, until=lambda: loads.get_subscription_count() >= 2):
            raise RuntimeError('the node did not subscribe to the flood')
        peer.run(1.0)
        msg = WrenchStamped()
        msg.header.frame_id = 'bearing'
        msg.wrench.force.y, msg.wrench.force.z = 200.0, 1000.0
        sent = 0
        balls.clear()
        start = time.monotonic()
        next_burst, next_speed = start, start
        while (now := time.monotonic()) < start + seconds:
            if now >= next_speed:
                speeds.publish(Float64(data=2000.0 * RPM))
                next_speed += 0.01
            target = int((now - start) * rate)
            while sent < target:
                msg.header.stamp = peer.node.get_clock().now().to_msg()
                # torque.z (not an input of the model) numbers the flood's loads.
                msg.wrench.torque.z = float(sent + 1)
                loads.publish(msg)
                sent += 1
            next_burst += BURST_PERIOD_S
            peer.executor.spin_once(timeout_sec=max(0.0, next_burst - time.monotonic()))
        elapsed = time.monotonic() - start
        predictions = len(balls) / elapsed
        # Let the node work off its backlog: until the recorded count stops growing.
        last = None
        for _ in range(DRAIN_WAIT_S):
            peer.run(1.0, publish=False)
            status = latest_status(diagnostics, ': recording')
            count = values_of(status).get('messages') if status is not None else None
            if count is not None and count == last:
                break
            last = count
        status = latest_status(diagnostics, ': recording')
        reported = values_of(status) if status is not None else {}
    finally:
        rc = stop_node(node)
        peer.close()
    recorded = 0
    with AnyReader([bag]) as reader:
        topic = f'{ns}/load'
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, _, raw in reader.messages(connections=connections):
            if reader.deserialize(raw, connection.msgtype).wrench.torque.z > 0:
                recorded += 1
    return sent, recorded, predictions, reported, status, rc


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rate', type=float, default=5000.0, help='load rate [Hz]')
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args()
    context = Context()
    rclpy.init(context=context)
    try:
        with tempfile.TemporaryDirectory(prefix='acbb-bench-rec-') as directory:
            sent, recorded, predictions, reported, status, rc = flood(
                context, args.rate, args.seconds, directory
            )
    finally:
        rclpy.try_shutdown(context=context)
    print(
        f'load flood {args.rate:g} Hz for {args.seconds:g} s ({os.cpu_count()} CPUs): '
        f'published {sent}, recorded {recorded} ({100 * recorded / max(sent, 1):.2f} %), '
        f'node exit code {rc}'
    )
    print(f'predictions during the flood: {predictions:.1f} /s')
    if status is not None:
        dropped = {k: v for k, v in reported.items() if k.startswith('dropped') or 'lost' in k}
        print(f'node reported: level {status.level[0]} "{status.message}" {dropped}')


if __name__ == '__main__':
    main()
