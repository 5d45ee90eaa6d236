"""The monitor's optional Foxglove WebSocket server, tested with a WebSocket client.

The client speaks the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1, which
foxglove-sdk 0.30 requires; the frames are those of foxglove.websocket.v1): it reads
the server's channel advertisements, subscribes, and decodes the binary message
frames (opcode 1, subscription id, log time, CDR payload) with the advertised schema.
"""

import asyncio
import json
import socket
import struct
import threading
import uuid

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from std_msgs.msg import Float64MultiArray

from acbb_ros.bag.cdr import typestore
from ros_harness import DISCOVERY_TIMEOUT_S, Peer, start_node, stop_node

pytestmark = pytest.mark.ros

websockets = pytest.importorskip('websockets')
pytest.importorskip('foxglove')

TYPES = (
    'sensor_msgs/msg/JointState',
    'sensor_msgs/msg/JointState',
    'visualization_msgs/msg/MarkerArray',
)
SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
MESSAGE_DATA = 0x01  # server binary opcode: a message on a subscription


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


async def _collect(url, topics, want, timeout_s):
    """Subscribe to ``topics``; return ({topic: advertised channel}, {topic: [(t, bytes)]})."""
    from websockets.asyncio.client import connect

    channels, received = {}, {t: [] for t in topics}
    async with connect(url, subprotocols=SUBPROTOCOLS, max_size=None) as ws:
        by_subscription = {}

        async def loop():
            async for frame in ws:
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message['op'] != 'advertise':
                        continue
                    subscriptions = []
                    for channel in message['channels']:
                        if channel['topic'] in topics and channel['topic'] not in channels:
                            channels[channel['topic']] = channel
                            sub_id = len(by_subscription) + 1
                            by_subscription[sub_id] = channel['topic']
                            subscriptions.append({'id': sub_id, 'channelId': channel['id']})
                    if subscriptions:
                        await ws.send(
                            json.dumps({'op': 'subscribe', 'subscriptions': subscriptions})
                        )
                elif frame[0] == MESSAGE_DATA:
                    sub_id, log_time = struct.unpack_from('<IQ', frame, 1)
                    received[by_subscription[sub_id]].append((log_time, frame[13:]))
                    if all(len(received[t]) >= want[t] for t in topics):
                        return

        await asyncio.wait_for(loop(), timeout_s)
    return channels, received


def test_foxglove_client_receives_predictions_verdict_and_markers(ros_context, tmp_path):
    namespace = f'/t{uuid.uuid4().hex[:8]}/front'
    port = _free_port()
    process = start_node(
        'bearing_monitor',
        'acbb_ros.ros.monitor_node',
        namespace,
        [
            ('foxglove.enabled', 'true'),
            ('foxglove.port', port),
            ('diagnosis.window_s', 0.5),
            ('diagnosis.period_s', 0.5),
        ],
        log_path=tmp_path / 'monitor.log',
    )
    peer = Peer(ros_context, namespace)
    vibration = peer.node.create_publisher(Float64MultiArray, 'vibration', 10)
    block = Float64MultiArray(data=list(np.sin(np.arange(1000) * 0.3)))
    peer.node.create_timer(0.05, lambda: vibration.publish(block))
    topics = [f'{namespace}/ball_states', f'{namespace}/fault', f'{namespace}/markers']
    want = {topics[0]: 20, topics[1]: 1, topics[2]: 2}
    result = {}

    def client():
        try:
            result['value'] = asyncio.run(
                _collect(f'ws://127.0.0.1:{port}', topics, want, DISCOVERY_TIMEOUT_S + 20)
            )
        except Exception as exc:  # reported below, with the node's log
            result['error'] = exc

    thread = threading.Thread(target=client)
    try:
        # The server comes up with the node; the client retries until it is there.
        deadline_s = DISCOVERY_TIMEOUT_S
        while deadline_s > 0 and not _listening(port):
            peer.run(0.2)
            deadline_s -= 0.2
        thread.start()
        while thread.is_alive():
            peer.run(0.2)  # inputs at 100 Hz, vibration at 20 Hz
        thread.join()
    finally:
        peer.close()
        stop_node(process)
    assert 'error' not in result, (result.get('error'), (tmp_path / 'monitor.log').read_text())
    channels, received = result['value']
    store = typestore()
    decoded = {}
    for topic, msgtype in zip(topics, TYPES, strict=True):
        channel = channels[topic]
        # Advertised with its ROS 2 schema, as foxglove_bridge does.
        assert (channel['encoding'], channel['schemaName']) == ('cdr', msgtype)
        assert channel['schemaEncoding'] == 'ros2msg'
        assert channel['schema'] == store.generate_msgdef(msgtype, ros_version=2)[0]
        # Decoded as Foxglove does: with the advertised schema (mcap_ros2's CDR reader
        # accepts the alignment padding rclpy's serializer leaves at the end).
        decode = DecoderFactory().decoder_for(
            'cdr', Schema(id=1, name=msgtype, encoding='ros2msg', data=channel['schema'].encode())
        )
        decoded[topic] = [decode(bytes(payload)) for _, payload in received[topic]]
    for msg in decoded[topics[0]] + decoded[topics[1]]:
        assert len(msg.name) == len(msg.position) > 0
    values = dict(zip(decoded[topics[0]][-1].name, decoded[topics[0]][-1].position, strict=True))
    assert values['ball_03/force_outer'] > 0  # a loaded ball of the paper's case
    assert list(decoded[topics[1]][-1].name[:2]) == ['level', 'indicator']
    assert {m.ns for m in decoded[topics[2]][-1].markers} == {'balls', 'defect'}
    # Log times are the node clock at publishing: increasing per channel.
    times = [t for t, _ in received[topics[0]]]
    assert times == sorted(times)


def _listening(port):
    with socket.socket() as s:
        return s.connect_ex(('127.0.0.1', port)) == 0
