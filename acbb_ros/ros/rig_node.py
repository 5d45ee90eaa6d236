"""``bearing_rig``: the simulated test rig as a ROS 2 node.

For the schema and signals see :mod:`acbb_ros.sim.rig`.
"""

import array
import sys

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import (
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from acbb_ros.errors import AcbbError, ConfigError
from acbb_ros.model.bearing import load_bearing
from acbb_ros.model.defect import load_defect
from acbb_ros.sim.rig import (
    IMPACT_HISTORY,
    MAX_BACKLOG_S,
    MAX_BLOCKS_PER_TICK,
    NODE_NAME,
    PARAMETERS,
    QOS_DEPTH,
    RPM,
    OrderTracker,
    rig_settings_from_mapping,
    spall_signal,
)
from acbb_ros.ros.entry import close_node, run_process
from acbb_ros.ros.params import changed_values, declare_settings
from acbb_ros.sim.vibration import OuterRaceFaultSignal


class BearingRig(Node):
    """The rig node; construction raises ConfigError (a ValueError) naming a bad parameter."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.settings = rig_settings_from_mapping(declare_settings(self, PARAMETERS))
        s = self.settings
        self.bearing = load_bearing(s.bearing)
        self.defect = load_defect(s.defect) if s.defect_enabled else None
        self.orders = OrderTracker(self.bearing)
        self.signal = OuterRaceFaultSignal(
            spall_signal(s.signal, self.bearing, self.defect),
            self.orders.order,
            s.seed,
            impact_history=IMPACT_HISTORY,
        )
        self.finished = Future()
        self._sample_offset = 0  # samples dropped after a backlog
        self._profile_epoch = 0.0  # profile time origin [s since start]
        self._update_order(0.0)

        self._speed_pub = self.create_publisher(Float64, 'speed', QOS_DEPTH)
        self._load_pub = self.create_publisher(WrenchStamped, 'load', QOS_DEPTH)
        self._vibration_pub = self.create_publisher(Float64MultiArray, 'vibration', QOS_DEPTH)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._start = self.get_clock().now()
        self._state_timer = self.create_timer(1.0 / s.rate, self._on_state_timer)
        # Half a block period: a block is at most half a period late.
        block_period = s.block_size / s.signal.sample_rate
        self._vibration_timer = self.create_timer(block_period / 2, self._on_vibration_timer)
        self.get_logger().info(
            f'bearing {self.bearing.name}, '
            f'defect {"off" if self.defect is None else s.defect}, '
            f'speed profile {s.speed.kind}, BPFO order {self.orders.order:.5f}, '
            f'{s.block_size} samples per block at {s.signal.sample_rate:g} Hz'
        )

    # --- parameters ---------------------------------------------------------
    def _on_set_parameters(self, parameters):
        values = dict(self.settings.values)
        try:
            values.update(changed_values(PARAMETERS, parameters))
            settings = rig_settings_from_mapping(values)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if settings.speed != self.settings.speed:
            self._profile_epoch = self._elapsed()
        self.settings = settings
        return SetParametersResult(successful=True)

    # --- time -----------------------------------------------------------------
    def _elapsed(self):
        """Node-clock time since start [s]."""
        return (self.get_clock().now() - self._start).nanoseconds * 1e-9

    def _speed_at(self, time):
        return self.settings.speed.at(np.asarray(time) - self._profile_epoch)

    def _update_order(self, time):
        order, converged = self.orders.update(self._speed_at(time), self.settings.load.at(time))
        if converged is False:
            self.get_logger().warning(
                f'bearing model did not converge at {self._speed_at(time) / RPM:.1f} rpm, '
                f'{self.settings.load.at(time)}; keeping BPFO order {order:.5f}',
                throttle_duration_sec=10.0,
            )
        self.signal.bpfo_per_shaft_hz = order

    # --- timers ---------------------------------------------------------------
    def _on_state_timer(self):
        now = self.get_clock().now()
        elapsed = (now - self._start).nanoseconds * 1e-9
        s = self.settings
        self._speed_pub.publish(Float64(data=float(self._speed_at(elapsed))))
        load = s.load.at(elapsed)
        message = WrenchStamped()
        message.header.stamp = now.to_msg()
        message.header.frame_id = s.frame_id
        message.wrench.force.x, message.wrench.force.y, message.wrench.force.z = (
            load.fx,
            load.fy,
            load.fz,
        )
        message.wrench.torque.x, message.wrench.torque.y = load.mx, load.my
        self._load_pub.publish(message)
        if s.duration > 0 and elapsed >= s.duration and not self.finished.done():
            self.get_logger().info(f'duration_s = {s.duration:g} s reached; exiting')
            self.finished.set_result(True)

    def _on_vibration_timer(self):
        fs = self.settings.signal.sample_rate
        n = self.settings.block_size
        due = int(self._elapsed() * fs) - self._sample_offset
        backlog = due - self.signal.samples_generated
        if backlog > MAX_BACKLOG_S * fs + n:
            dropped = backlog - n
            self._sample_offset += dropped
            self.get_logger().warning(
                f'vibration stream {dropped / fs:.2f} s behind the clock; dropping that backlog',
                throttle_duration_sec=10.0,
            )
        for _ in range(MAX_BLOCKS_PER_TICK):
            start = self.signal.samples_generated
            if start + n > due:
                break
            times = (start + self._sample_offset + np.arange(n)) / fs
            self._update_order(float(times[n // 2]))
            block = self.signal.next_block(n, self._speed_at(times))
            self._vibration_pub.publish(self._vibration_message(block))

    def _vibration_message(self, block):
        message = Float64MultiArray()
        message.layout.dim = [
            MultiArrayDimension(label='samples', size=len(block), stride=len(block))
        ]
        message.layout.data_offset = 0
        # array('d') is taken as is; a numpy array would be checked
        # element by element by the generated setter.
        message.data = array.array('d', np.ascontiguousarray(block, dtype=np.float64).tobytes())
        return message


def main(argv=None):
    """Entry point of ``bearing_rig``: run the rig until stopped or ``duration_s``.

    Returns the exit code.
    """

    def start():
        try:
            return BearingRig()
        except ValueError as exc:  # a parameter the rig's pure parts refuse
            raise AcbbError(str(exc)) from exc

    def spin(node):
        rclpy.spin_until_future_complete(node, node.finished)

    return run_process(argv, start, spin, close_node, label=f'{NODE_NAME}: ')


if __name__ == '__main__':
    sys.exit(main())
