"""The monitor's topic and type contract, as data.

What the node subscribes to and publishes, what replay reads and writes.
"""

from __future__ import annotations


#: Output topics and types: :data:`RECORDED_TYPES` without the inputs and
#: ``markers``, which the node does not record by default and which a report
#: has no use for. Relative names are put in the inputs' namespace.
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
#: The speed topic's default name when the speed is a joint's velocity (setting speed_joint).
JOINT_STATES_TOPIC = 'joint_states'
INPUT_TYPES = {
    'speed': ('std_msgs/msg/Float64', 'std_msgs/msg/Float32', 'sensor_msgs/msg/JointState'),
    'load': ('geometry_msgs/msg/WrenchStamped',),
    'vibration': ('std_msgs/msg/Float64MultiArray', 'std_msgs/msg/Float32MultiArray'),
}


def normalise_namespace(namespace):
    text = '/' + namespace.strip().strip('/')
    return '' if text == '/' else text


#: Every topic the node can record (its inputs and everything it publishes) and its type.
RECORDED_TYPES = {
    'speed': INPUT_TYPES['speed'][0],
    'load': INPUT_TYPES['load'][0],
    'vibration': INPUT_TYPES['vibration'][0],
    **{name: msgtype for name, msgtype in OUTPUT_TYPES.items() if name != '/diagnostics'},
    'markers': 'visualization_msgs/msg/MarkerArray',
    '/diagnostics': OUTPUT_TYPES['/diagnostics'],
}
#: What the node publishes, with its type (``markers`` included).
PUBLISHED_TYPES = {name: RECORDED_TYPES[name] for name in (*OUTPUT_TYPES, 'markers')}

#: QoS of each output publisher: (reliability, durability, depth). ``signature``
#: and ``fault`` change rarely and are latched (transient local, depth 1), so a
#: late subscriber (RViz, a dashboard) gets the current verdict at once; the
#: rest stream reliably with 10 messages of history (0.1 s at 100 Hz).
OUTPUT_QOS = {
    'ball_states': ('reliable', 'volatile', 10),
    'stiffness': ('reliable', 'volatile', 10),
    'displacement': ('reliable', 'volatile', 10),
    'signature': ('reliable', 'transient_local', 1),
    'fault': ('reliable', 'transient_local', 1),
    'markers': ('reliable', 'volatile', 10),
    '/diagnostics': ('reliable', 'volatile', 10),
}
#: QoS of the input subscriptions: best effort, so that both a sensor-data
#: (best-effort, REP 2003) and a reliable publisher match (a best-effort
#: subscription is compatible with either). Depth = messages kept while a
#: cycle runs: 50 state messages are 0.5 s at 100 Hz; 50 vibration blocks are
#: 2.5 s of 1000-sample blocks at 20 kHz, more than the longest solver stall.
#: ``qos_overrides.<topic>.subscription.*`` parameters change them per topic.
INPUT_QOS = {
    'speed': ('best_effort', 'volatile', 50),
    'load': ('best_effort', 'volatile', 50),
    'vibration': ('best_effort', 'volatile', 50),
}
