"""The monitor's topic and type contract, as data.

What the node subscribes to and publishes, what replay reads and writes.
"""

from __future__ import annotations


#: Output topics and types: the live node's ``RECORDED_TYPES`` (node.py)
#: without ``markers``, which the node does not record by default and which a
#: report has no use for. Relative names are put in the inputs' namespace.
#: (A test checks this against node.py, which imports rclpy and so is not
#: imported here.)
OUTPUT_TYPES = {
    'ball_states': 'sensor_msgs/msg/JointState',
    'stiffness': 'sensor_msgs/msg/JointState',
    'displacement': 'sensor_msgs/msg/JointState',
    'signature': 'sensor_msgs/msg/JointState',
    'fault': 'sensor_msgs/msg/JointState',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
#: The node's name: diagnostics are named ``<namespace>/bearing_monitor: <suffix>`` as live.
NODE_NAME = 'bearing_monitor'
#: The node publishes diagnostics at 1 Hz (node.DIAGNOSTICS_PERIOD_S); the
#: replay writes them every second of bag time.
DIAGNOSTICS_PERIOD_NS = 1_000_000_000
#: Input roles, and the message types each can be read from. The first type
#: of each is what the node subscribes to; the others are read the same way.
INPUT_ROLES = ('speed', 'load', 'vibration')
REQUIRED_ROLES = ('speed', 'load')
INPUT_TYPES = {
    'speed': ('std_msgs/msg/Float64', 'std_msgs/msg/Float32'),
    'load': ('geometry_msgs/msg/WrenchStamped',),
    'vibration': ('std_msgs/msg/Float64MultiArray', 'std_msgs/msg/Float32MultiArray'),
}


def normalise_namespace(namespace):
    text = '/' + namespace.strip().strip('/')
    return '' if text == '/' else text
