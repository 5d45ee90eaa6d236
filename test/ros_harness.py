"""Helpers for tests that run ROS processes: start, talk to and stop real nodes."""

import os
import shutil
import signal
import subprocess
import sys
import time

import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64
from acbb_ros.units import RPM

DISCOVERY_TIMEOUT_S = 20.0  # discovery is bimodal: usually < 0.1 s, sometimes 2-3 s; be generous


def console(script, module):
    found = shutil.which(script)
    return [found] if found else [sys.executable, '-m', module]


def start_node(script, module, namespace, parameters=(), log_path=None):
    """Start a node as a real subprocess in ``namespace`` with ``-p name:=value`` parameters."""
    args = console(script, module) + ['--ros-args', '-r', f'__ns:={namespace}']
    for name, value in parameters:
        args += ['-p', f'{name}:={value}']
    out = open(log_path, 'w') if log_path else subprocess.DEVNULL
    return subprocess.Popen(args, env=dict(os.environ), stdout=out, stderr=subprocess.STDOUT)


def stop_node(process, sig=signal.SIGINT, timeout=15.0):
    if process.poll() is None:
        process.send_signal(sig)
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


class Peer:
    """A test-side node: publishes inputs and collects outputs of the node under test."""

    def __init__(self, context, namespace, name='test_peer'):
        self.node = rclpy.create_node(name, namespace=namespace, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.speed_pub = self.node.create_publisher(Float64, 'speed', 10)
        self.load_pub = self.node.create_publisher(WrenchStamped, 'load', 10)
        self.received = {}

    def collect(self, topic, msg_type, qos=10):
        self.received[topic] = []
        self.node.create_subscription(msg_type, topic, self.received[topic].append, qos)
        return self.received[topic]

    def publish_inputs(
        self, rpm=2000.0, force=(200.0, 200.0, 1000.0), moment=(0.0, 0.0), frame='bearing'
    ):
        self.speed_pub.publish(Float64(data=rpm * RPM))
        msg = WrenchStamped()
        msg.header.frame_id = frame
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = force
        msg.wrench.torque.x, msg.wrench.torque.y = moment
        self.load_pub.publish(msg)

    def run(self, seconds, until=None, every=0.01, **inputs):
        """Spin for up to ``seconds``, publishing ``inputs`` every ``every`` s (if given); stop
        when until().
        """
        deadline = time.monotonic() + seconds
        next_publish = 0.0
        while time.monotonic() < deadline:
            if inputs.get('publish', True) and time.monotonic() >= next_publish:
                self.publish_inputs(**{k: v for k, v in inputs.items() if k != 'publish'})
                next_publish = time.monotonic() + every
            self.executor.spin_once(timeout_sec=0.005)
            if until is not None and until():
                return True
        return until() if until is not None else True

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def latest_status(diagnostics, suffix):
    """The newest DiagnosticStatus whose name ends with ``suffix``, or None."""
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name.endswith(suffix):
                return status
    return None


def values_of(status):
    return {kv.key: kv.value for kv in status.values}
