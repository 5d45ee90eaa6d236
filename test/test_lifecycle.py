"""bearing_monitor_managed: lifecycle transitions over DDS (lifecycle_msgs services)."""

import uuid

import pytest
import yaml
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from sensor_msgs.msg import JointState

from ros_harness import DISCOVERY_TIMEOUT_S, Peer, start_node, stop_node

pytestmark = pytest.mark.ros


#: How long one get_state waits before it is asked again while matching [s].
RETRY_S = 2.0


class Lifecycle:
    """Client of a managed node's change_state / get_state services."""

    def __init__(self, peer, node):
        self.peer = peer
        self.change = peer.node.create_client(ChangeState, f'{node}/change_state')
        self.get = peer.node.create_client(GetState, f'{node}/get_state')
        assert self.change.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
        assert self.get.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
        # wait_for_service sees the server's request reader; the server may not yet see the
        # client's response reader, and a response sent before that match is lost (seen once
        # in CI: get_state unanswered for 20 s). get_state is harmless to repeat: ask until
        # one answer arrives, so that both directions are matched before a transition.
        for _ in range(int(DISCOVERY_TIMEOUT_S / RETRY_S)):
            future = self.get.call_async(GetState.Request())
            self.peer.executor.spin_until_future_complete(future, timeout_sec=RETRY_S)
            if future.done():
                break
            self.get.remove_pending_request(future)

    def _call(self, client, request):
        future = client.call_async(request)
        self.peer.executor.spin_until_future_complete(future, timeout_sec=DISCOVERY_TIMEOUT_S)
        assert future.done()
        return future.result()

    def state(self):
        return self._call(self.get, GetState.Request()).current_state.id

    def transition(self, transition_id):
        request = ChangeState.Request()
        request.transition.id = transition_id
        return self._call(self.change, request).success


@pytest.fixture
def namespace():
    return f'/t{uuid.uuid4().hex[:8]}/front'


def test_transitions_configure_activate_deactivate_cleanup(ros_context, namespace, tmp_path):
    bag = tmp_path / 'bag'
    process = start_node(
        'bearing_monitor_managed',
        'acbb_ros.ros.managed_monitor',
        namespace,
        [('recording.enabled', 'true'), ('recording.directory', str(bag))],
        log_path=tmp_path / 'managed.log',
    )
    peer = Peer(ros_context, namespace)
    balls = peer.collect('ball_states', JointState)
    topic = f'{namespace}/ball_states'
    try:
        node = Lifecycle(peer, f'{namespace}/bearing_monitor')
        assert node.state() == State.PRIMARY_STATE_UNCONFIGURED
        peer.run(1.0)  # inputs arrive: nothing happens while unconfigured
        assert balls == [] and not peer.node.get_publishers_info_by_topic(topic)

        assert node.transition(Transition.TRANSITION_CONFIGURE)
        assert node.state() == State.PRIMARY_STATE_INACTIVE
        peer.run(1.0)  # configured, not active: still nothing published or recorded
        assert balls == [] and not bag.exists()

        assert node.transition(Transition.TRANSITION_ACTIVATE)
        assert node.state() == State.PRIMARY_STATE_ACTIVE
        assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 20)

        assert node.transition(Transition.TRANSITION_DEACTIVATE)
        assert node.state() == State.PRIMARY_STATE_INACTIVE
        peer.run(0.3)  # what was in flight
        count = len(balls)
        peer.run(1.0)  # the machine at rest: no predictions, and the bag is complete
        assert len(balls) == count
        assert not peer.node.get_publishers_info_by_topic(topic)
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        assert info['custom_data']['acbb_state'] == 'closed'
        recorded = {
            t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']
        }
        assert recorded[f'{namespace}/ball_states'] >= 10
        assert recorded[f'{namespace}/load'] >= 10

        # Active again: predictions resume, into a new bag.
        assert node.transition(Transition.TRANSITION_ACTIVATE)
        assert peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= count + 20)
        assert node.transition(Transition.TRANSITION_DEACTIVATE)
        assert (tmp_path / 'bag_1' / 'metadata.yaml').exists()

        assert node.transition(Transition.TRANSITION_CLEANUP)
        assert node.state() == State.PRIMARY_STATE_UNCONFIGURED
        # Configurable again after a cleanup.
        assert node.transition(Transition.TRANSITION_CONFIGURE)
        assert node.state() == State.PRIMARY_STATE_INACTIVE
    finally:
        peer.close()
        assert stop_node(process) == 0, (tmp_path / 'managed.log').read_text()


def test_configure_fails_on_a_bad_bearing_and_stays_unconfigured(ros_context, namespace, tmp_path):
    process = start_node(
        'bearing_monitor_managed',
        'acbb_ros.ros.managed_monitor',
        namespace,
        [('bearing', 'no_such_bearing')],
        log_path=tmp_path / 'managed.log',
    )
    peer = Peer(ros_context, namespace)
    try:
        node = Lifecycle(peer, f'{namespace}/bearing_monitor')
        assert not node.transition(Transition.TRANSITION_CONFIGURE)
        assert node.state() == State.PRIMARY_STATE_UNCONFIGURED
    finally:
        peer.close()
        stop_node(process)
    log = (tmp_path / 'managed.log').read_text()
    assert 'configure failed' in log and 'bearing' in log
