"""
``bearing_monitor_managed``: the monitor as a managed (lifecycle) node.

The same node as :mod:`acbb_ros.ros.monitor_node` (name, parameters, topics),
driven by the lifecycle transitions (``lifecycle_msgs/srv/ChangeState`` on
``<node>/change_state``) instead of starting at once:

=========== ==================================================================
transition  what happens
=========== ==================================================================
configure   declare and check the parameters, load the bearing, build the
            model (a bad value fails the transition, naming it; the node
            stays unconfigured)
activate    subscribe to the inputs, publish predictions and diagnostics,
            start recording (``recording.enabled``; a bag per activation)
deactivate  stop both: no subscriptions, publishers, timers; the bag is
            closed and complete (the machine at rest)
cleanup     release the model and the background worker (unconfigured again)
shutdown    as cleanup, from any state
=========== ==================================================================

The plain ``bearing_monitor`` stays the default; this one is for a system
manager (nav2's lifecycle manager, a launch file's lifecycle events) that
brings nodes up in order.
"""

import sys

import rclpy
from rclpy.lifecycle import LifecycleNodeMixin, TransitionCallbackReturn
from rclpy.node import Node

from acbb_ros.errors import AcbbError
from acbb_ros.ros.entry import close_node, run_process
from acbb_ros.ros.monitor_node import BearingMonitor


class ManagedBearingMonitor(LifecycleNodeMixin, BearingMonitor):
    """:class:`BearingMonitor` whose set-up runs as lifecycle transitions."""

    def __init__(self, **kwargs):
        # Not BearingMonitor.__init__ (it configures and activates at once).
        Node.__init__(self, 'bearing_monitor', **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        self._core = None
        self._active = False

    def on_configure(self, state):
        try:
            self._configure()
        except AcbbError as exc:
            self.get_logger().error(f'configure failed: {exc}')
            self._core = None
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(f'configured: {self._core.model.bearing.name}')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        try:
            self._activate()
        except AcbbError as exc:  # e.g. the recording folder is not empty
            self.get_logger().error(f'activate failed: {exc}')
            self._deactivate()
            return TransitionCallbackReturn.FAILURE
        self._active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        self._deactivate()
        self._active = False
        self.get_logger().info('deactivated: not subscribing, publishing or recording')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        if self._active:
            self._deactivate()
            self._active = False
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _deactivate(self):
        if getattr(self, '_inputs', None) is not None:
            super()._deactivate()

    def _release(self):
        if self._core is not None:
            self.close()
            self._core = None

    def close(self):
        """Stop background work and close a recording (also when never configured)."""
        if self._core is not None:
            super().close()


def main(argv=None):
    """Entry point of ``bearing_monitor_managed``; returns the exit code."""
    args = sys.argv if argv is None else argv
    return run_process(args, ManagedBearingMonitor, rclpy.spin, close_node)


if __name__ == '__main__':
    sys.exit(main())
