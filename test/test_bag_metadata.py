"""Bags as Jazzy's rosbag2 writes and parses them (metadata version 9, MCAP storage).

The structure checked here is rosbag2_storage's for version 9: ``offered_qos_profiles``
in metadata.yaml (and in the embedded ``rosbag2`` metadata record) is a YAML sequence of
QoS mappings with the policies as lower-case names and durations as ``{sec, nsec}``;
the MCAP channel metadata holds the same list as YAML text plus ``topic_type_hash``.
Type hashes are checked against the RIHS01 values rosidl generated into the installed
ROS 2 message packages (``share/<package>/msg/<Type>.json``).
"""

import json
import os
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from acbb_ros.bag.cdr import typestore
from acbb_ros.bag.writer import BagRecorder, TopicSpec, offered_qos
from acbb_ros.monitor.contract import OUTPUT_QOS, RECORDED_TYPES

ROOT = Path(__file__).resolve().parent.parent
QOS_KEYS = [
    'history',
    'depth',
    'reliability',
    'durability',
    'deadline',
    'lifespan',
    'liveliness',
    'liveliness_lease_duration',
    'avoid_ros_namespace_conventions',
]
#: The names rmw's qos_string_conversions give (what rosbag2 v9 writes and parses).
POLICY_NAMES = {
    'history': {'system_default', 'keep_last', 'keep_all', 'unknown'},
    'reliability': {'system_default', 'reliable', 'best_effort', 'unknown', 'best_available'},
    'durability': {'system_default', 'transient_local', 'volatile', 'unknown', 'best_available'},
    'liveliness': {'system_default', 'automatic', 'manual_by_topic', 'unknown', 'best_available'},
}
T0 = 1_767_225_600_000_000_000


def check_qos_list(profiles, where):
    """Assert ``profiles`` is a rosbag2 v9 offered-QoS list."""
    assert isinstance(profiles, list), f'{where}: offered_qos_profiles is {type(profiles)}'
    for profile in profiles:
        assert list(profile) == QOS_KEYS, where
        for key, names in POLICY_NAMES.items():
            assert profile[key] in names, (where, key, profile[key])
        assert isinstance(profile['depth'], int) and profile['depth'] >= 0
        for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            assert sorted(profile[key]) == ['nsec', 'sec'], (where, key)
            assert all(isinstance(v, int) and v >= 0 for v in profile[key].values())
            assert profile[key]['nsec'] < 1_000_000_000
        assert isinstance(profile['avoid_ros_namespace_conventions'], bool)


def check_rosbag2_v9(bag):
    """Assert that bag folder ``bag`` is a rosbag2 v9 MCAP bag in rosbag2's structure.

    Returns {topic: offered QoS list} from metadata.yaml.
    """
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    topics = {}
    for entry in info['topics_with_message_count']:
        meta = entry['topic_metadata']
        assert list(meta) == [
            'name',
            'type',
            'serialization_format',
            'offered_qos_profiles',
            'type_description_hash',
        ]
        check_qos_list(meta['offered_qos_profiles'], f'{bag.name}: {meta["name"]}')
        assert meta['type_description_hash'] == typestore().hash_rihs01(meta['type'])
        topics[meta['name']] = (meta['type'], meta['offered_qos_profiles'])
    for relative in info['relative_file_paths']:
        with open(bag / relative, 'rb') as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            for channel in summary.channels.values():
                msgtype, qos = topics[channel.topic]
                assert sorted(channel.metadata) == ['offered_qos_profiles', 'topic_type_hash']
                # Channel metadata values are strings: the same list as YAML text.
                assert isinstance(channel.metadata['offered_qos_profiles'], str)
                assert (yaml.safe_load(channel.metadata['offered_qos_profiles']) or []) == qos
                assert channel.metadata['topic_type_hash'] == typestore().hash_rihs01(msgtype)
            (record,) = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
            embedded = yaml.safe_load(record.metadata['serialized_metadata'])
            assert embedded['version'] == 9
            for entry in embedded['topics_with_message_count']:
                meta = entry['topic_metadata']
                check_qos_list(meta['offered_qos_profiles'], f'{relative} (embedded)')
                assert meta['offered_qos_profiles'] == topics[meta['name']][1]
    return {name: qos for name, (_, qos) in topics.items()}


def _reference_hash(msgtype):
    """RIHS01 hash rosidl generated for ``msgtype``, from the installed package's JSON."""
    package, _, name = msgtype.split('/')
    for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
        path = Path(prefix) / 'share' / package / 'msg' / f'{name}.json'
        if path.exists():
            hashes = json.loads(path.read_text())['type_hashes']
            return next(h['hash_string'] for h in hashes if h['type_name'] == msgtype)
    return None


@pytest.mark.parametrize('msgtype', sorted({*RECORDED_TYPES.values(), 'rosgraph_msgs/msg/Clock'}))
def test_type_hash_matches_rosidl(msgtype):
    reference = _reference_hash(msgtype)
    if reference is None:
        pytest.skip(f'no installed rosidl type description for {msgtype}')
    assert TopicSpec.from_type('/x', msgtype).type_description_hash == reference


def test_reference_hash_of_float64_is_the_known_value():
    # The value rosidl prints for std_msgs/msg/Float64 (Jazzy), independent of rosbags.
    assert (
        typestore().hash_rihs01('std_msgs/msg/Float64')
        == 'RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a'
    )


def test_recorder_metadata_structure(tmp_path):
    bag = tmp_path / 'bag'
    latched = offered_qos('reliable', 'transient_local')
    sensor = offered_qos('best_effort', 'volatile')
    with BagRecorder(
        bag,
        {
            '/speed': TopicSpec.from_type('/speed', 'std_msgs/msg/Float64', [sensor]),
            '/fault': TopicSpec.from_type('/fault', 'sensor_msgs/msg/JointState', [latched]),
            '/empty': 'std_msgs/msg/Float64',
        },
        max_bytes=4096,
    ) as rec:
        payload = typestore().serialize_cdr(
            typestore().types['std_msgs/msg/Float64'](data=1.0), 'std_msgs/msg/Float64'
        )
        for i in range(400):  # several segments: every file's channels and record are checked
            rec.write('/speed', payload, T0 + i)
    qos = check_rosbag2_v9(bag)
    assert len(list(bag.glob('*.mcap'))) > 1
    assert qos == {'/speed': [sensor], '/fault': [latched], '/empty': []}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        assert len(list(reader.messages())) == 400
        by_topic = {c.topic: c for c in reader.connections}
        assert by_topic['/speed'].ext.offered_qos_profiles[0].reliability.name == 'BEST_EFFORT'


@pytest.mark.parametrize('name', ['healthy', 'outer_defect_steady', 'outer_defect_ramp'])
def test_sample_bags_are_rosbag2_v9(name):
    qos = check_rosbag2_v9(ROOT / 'bags' / name)
    assert set(qos) == {'/speed', '/load', '/vibration'}
    assert all(profiles == [offered_qos()] for profiles in qos.values())


def test_replay_output_carries_the_qos_over(tmp_path):
    from acbb_ros.replay.engine import replay_bag
    from acbb_ros.sim.sample_bags import synthesize_rig_bag

    source = tmp_path / 'in'
    sensor = offered_qos('best_effort', 'volatile')

    synthesize_rig_bag(source, {'defect_enabled': False, 'seed': 1}, duration_s=1.0)
    # Mark the input bag's speed as a sensor-data topic, in both places rosbag2 keeps it.
    _rewrite_speed_qos(source, [sensor])
    replay_bag(source, tmp_path / 'out', {'diagnosis.enabled': False}, report=False)
    qos = check_rosbag2_v9(tmp_path / 'out' / 'bag')
    assert qos['/speed'] == [sensor]
    assert qos['/load'] == [offered_qos()]
    # The outputs as the live node offers them: signature and fault latched.
    assert qos['/fault'] == [offered_qos(*OUTPUT_QOS['fault'][:2])]
    assert qos['/fault'][0]['durability'] == 'transient_local'
    assert qos['/ball_states'][0]['durability'] == 'volatile'


def _rewrite_speed_qos(bag, profiles):
    """Write ``bag`` again with ``profiles`` as /speed's offered QoS (recorder round trip)."""
    import shutil

    from acbb_ros.bag.reader import BagSource

    copy = bag.with_name(bag.name + '_qos')
    with BagSource(bag) as source:
        reader = source.reader
        specs = {
            c.topic: TopicSpec.from_type(
                c.topic, c.msgtype, profiles if c.topic == '/speed' else [offered_qos()]
            )
            for c in reader.connections
        }
        with BagRecorder(copy, specs, flush_interval_s=None, background_flush=False) as rec:
            for connection, stamp, raw in reader.messages():
                rec.write(connection.topic, raw, stamp)
    shutil.rmtree(bag)
    copy.rename(bag)  # metadata.yaml names its segments in_qos_0.mcap ...: still right
