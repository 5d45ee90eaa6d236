"""The recorder takes each topic's QoS from its publishers, also from those that come late."""

import time
import uuid

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosbags.highlevel import AnyReader
from std_msgs.msg import Float64, Float64MultiArray

from acbb_ros.bag.cdr import typestore
from acbb_ros.bag.writer import BagRecorder
from acbb_ros.ros.recording import GRAPH_POLL_PERIOD_S, attach_recorder
from ros_harness import DISCOVERY_TIMEOUT_S, Peer, start_node, stop_node

pytestmark = pytest.mark.ros


def _metadata_qos(bag):
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {
        t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
        for t in info['topics_with_message_count']
    }


def test_publishers_that_appear_after_the_recorder(ros_context, tmp_path):
    namespace = f'/t{uuid.uuid4().hex[:8]}'
    recorder_node = _node('recorder', namespace, ros_context)
    bag = tmp_path / 'bag'
    recorder = BagRecorder(
        bag,
        {
            f'{namespace}/latched': 'std_msgs/msg/Float64',
            f'{namespace}/sensor': 'std_msgs/msg/Float64',
        },
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(recorder_node)
    try:
        subscriptions = attach_recorder(recorder_node, recorder)
        assert subscriptions == []  # no publisher yet: nothing to match, wait for one
        # Publishers come later, in another node: a latched one that publishes once
        # before anybody subscribes, and a best-effort sensor stream.
        source = _node('source', namespace, ros_context)
        executor.add_node(source)
        latched = source.create_publisher(
            Float64,
            'latched',
            QoSProfile(
                depth=1,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL,
            ),
        )
        latched.publish(Float64(data=42.0))
        sensor = source.create_publisher(Float64, 'sensor', qos_profile_sensor_data)
        deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
        value = 0.0
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            if len(subscriptions) == 2 and sensor.get_subscription_count():
                sensor.publish(Float64(data=value))
                value += 1.0
            counts = recorder.message_counts
            if counts[f'{namespace}/latched'] >= 1 and counts[f'{namespace}/sensor'] >= 20:
                break
        assert recorder.message_counts[f'{namespace}/latched'] == 1
        assert recorder.message_counts[f'{namespace}/sensor'] >= 20
    finally:
        recorder.close()
        executor.shutdown()
    qos = _metadata_qos(bag)
    assert [p['durability'] for p in qos[f'{namespace}/latched']] == ['transient_local']
    assert [p['reliability'] for p in qos[f'{namespace}/sensor']] == ['best_effort']
    with AnyReader([bag], default_typestore=typestore()) as reader:
        latched_values = [
            reader.deserialize(raw, c.msgtype).data
            for c, _, raw in reader.messages()
            if c.topic.endswith('/latched')
        ]
    assert latched_values == [42.0]  # the message published before the recorder subscribed


def test_a_weaker_publisher_later_recreates_the_subscription(ros_context, tmp_path):
    namespace = f'/t{uuid.uuid4().hex[:8]}'
    node = _node('recorder', namespace, ros_context)
    source = _node('source', namespace, ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(source)
    recorder = BagRecorder(tmp_path / 'bag', {f'{namespace}/x': 'std_msgs/msg/Float64'})
    try:
        source.create_publisher(Float64, 'x', 10)  # reliable first
        subscriptions = attach_recorder(node, recorder)
        (first,) = subscriptions
        assert first.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        best_effort = source.create_publisher(Float64, 'x', qos_profile_sensor_data)
        deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
        while time.monotonic() < deadline and recorder.message_counts[f'{namespace}/x'] < 5:
            executor.spin_once(timeout_sec=GRAPH_POLL_PERIOD_S / 4)
            if subscriptions[0] is not first and best_effort.get_subscription_count():
                best_effort.publish(Float64(data=1.0))
        (second,) = subscriptions
        assert second is not first
        assert second.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert recorder.message_counts[f'{namespace}/x'] >= 5
    finally:
        recorder.close()
        executor.shutdown()


@pytest.mark.parametrize('publisher_qos', ['sensor_data', 'reliable'])
def test_monitor_records_inputs_of_late_publishers(ros_context, tmp_path, publisher_qos):
    """The issue's symptom: best-effort inputs started after the monitor were not recorded."""
    namespace = f'/t{uuid.uuid4().hex[:8]}/front'
    bag = tmp_path / 'bag'
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [('recording.enabled', 'true'), ('recording.directory', str(bag))],
        log_path=tmp_path / 'monitor.log',
    )
    peer = Peer(ros_context, namespace)
    peer.node.destroy_publisher(peer.speed_pub)  # the harness's reliable ones: replaced below
    peer.node.destroy_publisher(peer.load_pub)
    try:
        diagnostics = peer.collect('/diagnostics', DiagnosticArray)
        assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: diagnostics, publish=False)
        qos = qos_profile_sensor_data if publisher_qos == 'sensor_data' else 10
        peer.speed_pub = peer.node.create_publisher(Float64, 'speed', qos)
        peer.load_pub = peer.node.create_publisher(WrenchStamped, 'load', qos)
        vibration = peer.node.create_publisher(Float64MultiArray, 'vibration', qos)
        block = Float64MultiArray(data=[0.0] * 1000)
        peer.node.create_timer(0.05, lambda: vibration.publish(block))
        peer.run(3.0)  # 3 s of inputs at 100 Hz, vibration at 20 Hz
    finally:
        peer.close()
        assert stop_node(process) == 0
    qos = _metadata_qos(bag)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {
        t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']
    }
    want = 'best_effort' if publisher_qos == 'sensor_data' else 'reliable'
    for topic in ('speed', 'load', 'vibration'):
        name = f'{namespace}/{topic}'
        # Subscribed within GRAPH_POLL_PERIOD_S of the publisher's discovery: most of 3 s.
        assert counts[name] >= (100 if topic != 'vibration' else 20), (name, counts)
        assert [p['reliability'] for p in qos[name]] == [want], name


def _node(name, namespace, context):
    import rclpy

    return rclpy.create_node(name, namespace=namespace, context=context)
