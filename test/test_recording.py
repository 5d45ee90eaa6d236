"""
Tests of acbb_ros.bag.recorder: real files read back by independent readers.

Every bag written here is read with rosbags' ``AnyReader`` and with the
``mcap`` reader plus ``mcap_ros2``'s decoder, and decoded values are
compared (never raw bytes: serializers differ in alignment padding).
"""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

import acbb_ros
from acbb_ros.errors import ConfigError
from acbb_ros.bag.salvage import salvage
from acbb_ros.bag.writer import BagRecorder, RecordingError, TopicSpec
from acbb_ros.cli.salvage import salvage_main

REPO_ROOT = Path(acbb_ros.__file__).resolve().parent.parent
STORE = get_typestore(Stores.ROS2_JAZZY)
FLOAT64 = 'std_msgs/msg/Float64'
WRENCH = 'geometry_msgs/msg/WrenchStamped'
ARRAY = 'std_msgs/msg/Float64MultiArray'
SECOND = 1_000_000_000
T0 = 1_700_000_000 * SECOND  # an arbitrary epoch stamp [ns]


def float64(value):
    return STORE.serialize_cdr(STORE.types[FLOAT64](data=float(value)), FLOAT64)


def wrench(i):
    types = STORE.types
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=i, nanosec=7 * i), frame_id=f'bearing_{i}'
    )
    vector = types['geometry_msgs/msg/Vector3']
    body = types['geometry_msgs/msg/Wrench'](
        force=vector(x=1.0 * i, y=-2.0 * i, z=0.5), torque=vector(x=0.0, y=0.25 * i, z=-1.0)
    )
    return STORE.serialize_cdr(types[WRENCH](header=header, wrench=body), WRENCH)


def float_array(i):
    import numpy as np

    types = STORE.types
    layout = types['std_msgs/msg/MultiArrayLayout'](
        dim=[types['std_msgs/msg/MultiArrayDimension'](label='ball', size=3, stride=3)],
        data_offset=0,
    )
    data = np.array([i, i + 0.5, -i], dtype=np.float64)
    return STORE.serialize_cdr(types[ARRAY](layout=layout, data=data), ARRAY)


def child_env():
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(REPO_ROOT)] + ([env['PYTHONPATH']] if env.get('PYTHONPATH') else [])
    )
    return env


def read_anyreader(bag):
    """[(topic, log_time, decoded)] in log-time order via rosbags."""
    with AnyReader([Path(bag)], default_typestore=STORE) as reader:
        return [
            (con.topic, stamp, reader.deserialize(raw, con.msgtype))
            for con, stamp, raw in reader.messages()
        ]


def read_mcap(bag):
    """[(topic, log_time, decoded)] in file order via mcap + mcap_ros2."""
    meta = yaml.safe_load((Path(bag) / 'metadata.yaml').read_text())
    out = []
    for name in meta['rosbag2_bagfile_information']['relative_file_paths']:
        with open(Path(bag) / name, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=False
            ):
                out.append((channel.topic, message.log_time, decoded))
    return out


def metadata(bag):
    return yaml.safe_load((Path(bag) / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def test_round_trip_three_types(tmp_path):
    bag = tmp_path / 'bag'
    topics = {'/x': FLOAT64, '/bearing/wrench': WRENCH, '/bearing/loads': ARRAY}
    with BagRecorder(bag, topics) as rec:
        for i in range(50):
            stamp = T0 + i * 10_000_000
            rec.write('/x', float64(i / 4), stamp)
            rec.write('/bearing/wrench', wrench(i), stamp + 1)
            rec.write('/bearing/loads', float_array(i), stamp + 2)

    for rows in (read_anyreader(bag), read_mcap(bag)):
        assert len(rows) == 150
        by_topic = {}
        for topic, stamp, msg in rows:
            by_topic.setdefault(topic, []).append((stamp, msg))
        assert [m.data for _, m in by_topic['/x']] == [i / 4 for i in range(50)]
        assert [s for s, _ in by_topic['/x']] == [T0 + i * 10_000_000 for i in range(50)]
        w = by_topic['/bearing/wrench'][17][1]
        stamp = w.header.stamp
        assert (stamp.sec, stamp.nanosec, w.header.frame_id) == (17, 119, 'bearing_17')
        assert (w.wrench.force.x, w.wrench.force.y, w.wrench.torque.y) == (17.0, -34.0, 4.25)
        arr = by_topic['/bearing/loads'][9][1]
        assert list(arr.data) == [9.0, 9.5, -9.0]
        assert arr.layout.dim[0].label == 'ball'


def test_metadata_is_rosbag2_v9(tmp_path):
    bag = tmp_path / 'run1'
    rec = BagRecorder(bag, {'/x': FLOAT64, '/unused': WRENCH})
    provisional = metadata(bag)
    assert provisional['relative_file_paths'] == []
    assert provisional['custom_data']['acbb_state'] == 'recording'
    for i in range(10):
        rec.write('/x', float64(i), T0 + i * SECOND // 10)
    rec.close()
    rec.close()  # idempotent

    meta = metadata(bag)
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['run1_0.mcap']
    assert meta['message_count'] == 10
    assert meta['starting_time']['nanoseconds_since_epoch'] == T0
    assert meta['duration']['nanoseconds'] == 9 * SECOND // 10
    assert meta['files'] == [
        {
            'path': 'run1_0.mcap',
            'starting_time': {'nanoseconds_since_epoch': T0},
            'duration': {'nanoseconds': 9 * SECOND // 10},
            'message_count': 10,
        }
    ]
    counts = {
        t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']
    }
    assert counts == {'/x': 10, '/unused': 0}
    x_meta = meta['topics_with_message_count'][0]['topic_metadata']
    assert x_meta['type'] == FLOAT64 and x_meta['serialization_format'] == 'cdr'
    assert x_meta['type_description_hash'] == STORE.hash_rihs01(FLOAT64)
    assert meta['custom_data']['acbb_state'] == 'closed'
    assert not list(bag.glob('*.tmp'))

    # The MCAP side: ros2 profile, ros2msg schema text, embedded metadata.
    with open(bag / 'run1_0.mcap', 'rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        (schema,) = summary.schemas.values()
        assert (schema.name, schema.encoding) == (FLOAT64, 'ros2msg')
        assert schema.data == b'float64 data\n'
        assert [m.name for m in reader.iter_metadata()] == ['rosbag2']


def test_offered_qos_round_trip(tmp_path):
    # rosbags matches a file's channel to a metadata.yaml topic by the QoS
    # text: if the two differed, AnyReader would silently yield nothing.
    qos = {
        'history': 'keep_last',
        'depth': 7,
        'reliability': 'best_effort',
        'durability': 'volatile',
        'deadline': {'sec': 0, 'nsec': 0},
        'lifespan': {'sec': 0, 'nsec': 0},
        'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
        'avoid_ros_namespace_conventions': False,
    }
    bag = tmp_path / 'bag'
    with BagRecorder(bag, {'/x': TopicSpec.from_type('/x', FLOAT64, [qos])}) as rec:
        rec.write('/x', float64(1.5), T0)
        with pytest.raises(RecordingError):
            rec.set_offered_qos('/x', [])
    with AnyReader([bag], default_typestore=STORE) as reader:
        (con,) = reader.connections
        assert con.ext.offered_qos_profiles[0].depth == 7
        assert len(list(reader.messages())) == 1


def test_rotation_by_size(tmp_path):
    bag = tmp_path / 'sized'
    max_bytes = 20_000
    with BagRecorder(
        bag, {'/x': FLOAT64, '/w': WRENCH}, max_bytes=max_bytes, chunk_size=4096
    ) as rec:
        for i in range(3000):
            rec.write('/x', float64(i), T0 + i * 1_000_000)
            if i % 10 == 0:
                rec.write('/w', wrench(i), T0 + i * 1_000_000 + 1)
    files = metadata(bag)['relative_file_paths']
    assert len(files) >= 4
    assert files == [f'sized_{i}.mcap' for i in range(len(files))]
    for name in files:
        # Soft limit: the index and summary written at close come on top of
        # the data section (about 100 bytes per chunk); 20 % covers that.
        assert (bag / name).stat().st_size < 1.2 * max_bytes
    for rows in (read_anyreader(bag), read_mcap(bag)):
        xs = [m.data for topic, _, m in rows if topic == '/x']
        assert xs == [float(i) for i in range(3000)]
        assert sum(1 for topic, _, _ in rows if topic == '/w') == 300
    assert sum(f['message_count'] for f in metadata(bag)['files']) == 3300


def test_rotation_by_duration(tmp_path):
    bag = tmp_path / 'timed'
    with BagRecorder(bag, {'/x': FLOAT64}, max_duration_s=1.0) as rec:
        for i in range(500):  # 5 s of log time at 100 Hz
            rec.write('/x', float64(i), T0 + i * 10_000_000)
        rec.split()  # an empty last segment is dropped at close
    meta = metadata(bag)
    assert len(meta['relative_file_paths']) == 5
    assert sorted(p.name for p in bag.glob('*.mcap')) == sorted(meta['relative_file_paths'])
    for entry in meta['files']:
        assert entry['message_count'] == 100
        assert entry['duration']['nanoseconds'] < SECOND
    assert meta['duration']['nanoseconds'] == 499 * 10_000_000
    rows = read_anyreader(bag)
    assert [m.data for _, _, m in rows] == [float(i) for i in range(500)]
    assert [m.data for _, _, m in read_mcap(bag)] == [float(i) for i in range(500)]


def test_timed_flush_and_finished_segments_survive_without_close(tmp_path):
    # Snapshot the folder while the recorder is still open (what a crash
    # leaves): metadata.yaml lists the finished segments, which read as a
    # bag as they are, and the open segment holds everything older than
    # one flush interval.
    bag = tmp_path / 'live'
    interval = 0.2
    rec = BagRecorder(bag, {'/x': FLOAT64}, max_duration_s=1.0, flush_interval_s=interval)
    try:
        for i in range(250):
            rec.write('/x', float64(i), T0 + i * 10_000_000)
        time.sleep(4 * interval)  # the flush thread's job; 4x leaves room for load
        snapshot = tmp_path / 'snapshot'
        snapshot.mkdir()
        for path in bag.iterdir():
            (snapshot / path.name).write_bytes(path.read_bytes())
    finally:
        rec.close()
    meta = metadata(snapshot)
    assert meta['relative_file_paths'] == ['live_0.mcap', 'live_1.mcap']
    assert meta['custom_data']['acbb_segment_in_progress'] == 'live_2.mcap'
    assert [m.data for _, _, m in read_anyreader(snapshot)] == [float(i) for i in range(200)]
    report = salvage(snapshot, tmp_path / 'clean')
    assert report.message_count == 250
    assert [seg.complete for seg in report.segments] == [True, True, False]
    assert [m.data for _, _, m in read_anyreader(tmp_path / 'clean')] == [
        float(i) for i in range(250)
    ]


def chunk_offsets(path):
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


@pytest.mark.parametrize('compression', ['zstd', 'none'])
def test_salvage_file_cut_inside_a_chunk(tmp_path, compression):
    bag = tmp_path / 'cut'
    with BagRecorder(
        bag, {'/x': FLOAT64, '/w': WRENCH}, chunk_size=2048, compression=compression
    ) as rec:
        for i in range(600):
            rec.write('/x', float64(i), T0 + i * 5_000_000)
            rec.write('/w', wrench(i), T0 + i * 5_000_000 + 1)
    path = bag / 'cut_0.mcap'
    chunks = chunk_offsets(path)
    assert len(chunks) > 10
    start, length = chunks[len(chunks) // 2]
    cut = start + length // 2
    with open(path, 'r+b') as stream:
        stream.truncate(cut)
    (bag / 'metadata.yaml').unlink()  # salvage must not need it

    report = salvage(path, tmp_path / 'clean')
    (seg,) = report.segments
    assert not seg.complete and seg.problem == 'file ends inside a record'
    assert seg.bytes_discarded == cut - start
    rows = read_anyreader(tmp_path / 'clean')
    xs = [m.data for topic, _, m in rows if topic == '/x']
    assert [m.data for topic, _, m in read_mcap(tmp_path / 'clean') if topic == '/x'] == xs
    # Every recovered message is intact and they form a prefix of what was
    # written.
    assert xs == [float(i) for i in range(len(xs))]
    whole = [m for topic, _, m in rows if topic == '/w']
    assert all(w.header.frame_id == f'bearing_{i}' for i, w in enumerate(whole))
    if compression == 'none':
        # Records of the cut chunk that lie wholly before the cut survive.
        assert seg.partial_chunk_messages > 0
    else:
        # A cut zstd frame yields nothing: exactly the earlier chunks survive.
        assert seg.partial_chunk_messages == 0
    assert report.messages_per_topic['/x'] >= 100
    assert report.last_log_time_ns == rows[-1][1]


@pytest.mark.parametrize('damage', ['crc', 'framing'])
def test_salvage_closed_file_skips_one_damaged_chunk_and_keeps_the_rest(tmp_path, damage):
    """One route for a closed file: a bad chunk is skipped, reading resumes after it."""
    bag = tmp_path / 'closed'
    with BagRecorder(bag, {'/x': FLOAT64, '/w': WRENCH}, chunk_size=2048) as rec:
        for i in range(600):
            rec.write('/x', float64(i), T0 + i * 5_000_000)
            rec.write('/w', wrench(i), T0 + i * 5_000_000 + 1)
    path = bag / 'closed_0.mcap'
    chunks = chunk_offsets(path)
    start, length = chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    if damage == 'crc':
        # Garbage inside the compressed data: the chunk record is framed, its content is not.
        data[start + length // 2 : start + length // 2 + 64] = bytes(64)
    else:
        # A record length of 2**62: the sequential reader cannot step over this record;
        # only the closed file's chunk index says where the next chunk starts.
        data[start + 1 : start + 9] = (1 << 62).to_bytes(8, 'little')
    path.write_bytes(bytes(data))

    report = salvage(bag, tmp_path / 'clean')
    (seg,) = report.segments
    assert seg.complete  # the footer is still there, read past the damage
    assert len(seg.damaged_chunks) == 1 and f'chunk at byte {start}' in seg.damaged_chunks[0]
    xs = [m.data for topic, _, m in read_anyreader(tmp_path / 'clean') if topic == '/x']
    # Exactly one chunk's messages are missing: those before and after it survive, in order.
    missing = sorted(set(range(600)) - {int(x) for x in xs})
    assert missing and missing == list(range(missing[0], missing[-1] + 1))
    assert 0 < missing[0] and missing[-1] < 599
    assert len(missing) < 600 // (len(chunks) // 2)  # at most about one chunk's share


KILL_CHILD = textwrap.dedent('''
    import os, sys, time
    from rosbags.typesys import Stores, get_typestore
    from acbb_ros.bag.writer import BagRecorder

    store = get_typestore(Stores.ROS2_JAZZY)
    Float64 = store.types['std_msgs/msg/Float64']
    bag, side, rate = sys.argv[1], sys.argv[2], float(sys.argv[3])
    fd = os.open(side, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    recorder = BagRecorder(bag, {'/acbb/x': 'std_msgs/msg/Float64'})
    period, next_time, i = 1.0 / rate, time.monotonic(), 0
    while True:
        stamp = time.time_ns()
        recorder.write('/acbb/x', store.serialize_cdr(Float64(data=float(i)),
                                                      'std_msgs/msg/Float64'), stamp)
        # What has been handed to write(), on disk before the next message.
        os.pwrite(fd, f'{i} {stamp}'.ljust(40).encode(), 0)
        os.fsync(fd)
        i += 1
        next_time += period
        time.sleep(max(0.0, next_time - time.monotonic()))
''')


def test_sigkill_loses_at_most_about_one_flush_interval(tmp_path):
    script = tmp_path / 'child.py'
    script.write_text(KILL_CHILD)
    bag, side = tmp_path / 'killed', tmp_path / 'side.txt'
    child = subprocess.Popen(
        [sys.executable, str(script), str(bag), str(side), '200'], env=child_env()
    )
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:  # wait for 2 s of recording
            text = side.read_text() if side.exists() else ''
            if text.strip() and int(text.split()[0]) >= 400:
                break
            assert child.poll() is None, 'recorder child died'
            time.sleep(0.05)
        else:
            pytest.fail('recorder child did not record 400 messages in 30 s')
        time.sleep(0.37)  # not a multiple of the flush interval
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    index, last_written = map(int, side.read_text().split())

    report = salvage(bag, tmp_path / 'clean')
    assert report.messages_per_topic['/acbb/x'] > 300
    loss_s = (last_written - report.last_log_time_ns) * 1e-9
    # Flush interval 0.5 s; 1.0 s leaves room for a loaded 2-core machine.
    assert 0.0 <= loss_s <= 1.0, f'lost {loss_s:.3f} s'
    rows = read_anyreader(tmp_path / 'clean')
    assert [m.data for _, _, m in rows] == [float(i) for i in range(len(rows))]
    assert len(rows) <= index + 1
    assert len(read_mcap(tmp_path / 'clean')) == len(rows)


def test_salvage_main(tmp_path, capsys):
    assert salvage_main([str(tmp_path / 'missing'), str(tmp_path / 'out')]) == 1
    assert 'ERROR:' in capsys.readouterr().err
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    assert salvage_main([str(junk), str(tmp_path / 'out')]) == 1
    assert 'ERROR:' in capsys.readouterr().err
    assert salvage_main([]) == 1
    capsys.readouterr()

    bag = tmp_path / 'good'
    with BagRecorder(bag, {'/x': FLOAT64}) as rec:
        for i in range(5):
            rec.write('/x', float64(i), T0 + i)
    assert salvage_main([str(bag), str(tmp_path / 'out')]) == 0
    out = capsys.readouterr().out
    assert 'salvaged 5 messages' in out and '/x: 5' in out
    assert salvage_main([str(bag), str(tmp_path / 'out')]) == 1  # out not empty
    assert 'ERROR:' in capsys.readouterr().err


def test_bad_arguments(tmp_path):
    with pytest.raises(ConfigError, match='topics./x'):
        BagRecorder(tmp_path / 'a', {'/x': 'no_pkg/msg/Nothing'})
    with pytest.raises(ConfigError, match='max_bytes'):
        BagRecorder(tmp_path / 'b', {'/x': FLOAT64}, max_bytes=0)
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(RecordingError):
        BagRecorder(tmp_path / 'full', {'/x': FLOAT64})
    rec = BagRecorder(tmp_path / 'c', {'/x': FLOAT64})
    with pytest.raises(RecordingError):
        rec.write('/nope', float64(1), T0)
    rec.close()
    with pytest.raises(RecordingError):
        rec.write('/x', float64(1), T0)


def test_with_block_closes_on_exception(tmp_path):
    # The rosbags Writer aborts the bag here; this recorder must not.
    bag = tmp_path / 'bag'
    with pytest.raises(KeyboardInterrupt):
        with BagRecorder(bag, {'/x': FLOAT64}) as rec:
            rec.write('/x', float64(3), T0)
            raise KeyboardInterrupt
    assert [m.data for _, _, m in read_anyreader(bag)] == [3.0]


PUBLISHER = textwrap.dedent('''
    import sys
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import Float64

    rclpy.init()
    node = rclpy.create_node('acbb_test_publisher')
    pub = node.create_publisher(Float64, sys.argv[1], 10)
    count = [0]

    def tick():
        pub.publish(Float64(data=float(count[0])))
        count[0] += 1

    node.create_timer(1.0 / float(sys.argv[2]), tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''')

RECORDER = textwrap.dedent('''
    import sys
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from acbb_ros.bag.writer import BagRecorder
    from acbb_ros.ros.recording import attach_recorder

    rclpy.init()
    node = rclpy.create_node('acbb_test_recorder', namespace='/acbb_test')
    recorder = BagRecorder(sys.argv[1], {'/acbb_test/rec': 'std_msgs/msg/Float64'})
    subscriptions = attach_recorder(node, recorder, ['rec'])

    def report():
        if recorder.message_counts['/acbb_test/rec'] >= 20:
            print('RECORDED', flush=True)
            timer.cancel()

    timer = node.create_timer(0.1, report)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        recorder.close()
        node.destroy_node()
        rclpy.try_shutdown()
''')


@pytest.mark.ros
def test_record_from_rclpy_and_stop_with_sigint(tmp_path):
    (tmp_path / 'pub.py').write_text(PUBLISHER)
    (tmp_path / 'rec.py').write_text(RECORDER)
    bag = tmp_path / 'ros_bag'
    publisher = subprocess.Popen(
        [sys.executable, str(tmp_path / 'pub.py'), '/acbb_test/rec', '50'], env=child_env()
    )
    recorder = subprocess.Popen(
        [sys.executable, str(tmp_path / 'rec.py'), str(bag)],
        env=child_env(),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        # Discovery can take seconds and the first messages can be lost:
        # wait generously for 20 messages, assert nothing about the first.
        line = _read_line(recorder, timeout_s=30.0)
        assert line == 'RECORDED'
        recorder.send_signal(signal.SIGINT)
        assert recorder.wait(timeout=20) == 0
    finally:
        for proc in (recorder, publisher):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        if recorder.stdout:
            recorder.stdout.close()

    meta = metadata(bag)
    assert meta['custom_data']['acbb_state'] == 'closed'
    (topic,) = meta['topics_with_message_count']
    assert topic['message_count'] >= 20
    qos = topic['topic_metadata']['offered_qos_profiles']  # v9: a list of mappings
    assert qos[0]['reliability'] == 'reliable' and qos[0]['durability'] == 'volatile'
    for rows in (read_anyreader(bag), read_mcap(bag)):
        values = [m.data for _, _, m in rows]
        assert len(values) == topic['message_count']
        assert values == sorted(values) and values == [values[0] + k for k in range(len(values))]


def _read_line(proc, timeout_s):
    import selectors

    selector = selectors.DefaultSelector()
    selector.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if selector.select(timeout=0.2):
            return proc.stdout.readline().strip()
        if proc.poll() is not None:
            return f'exited with {proc.returncode}'
    return 'timeout'


# --------------------------------------------------------------------------
# Write errors: a real, small file system (tmpfs) filled up


def _payload(i):
    """A Float64MultiArray of about 840 bytes serialized, numbered ``i``."""
    import numpy as np

    types = STORE.types
    layout = types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    data = np.full(100, float(i))
    return STORE.serialize_cdr(types[ARRAY](layout=layout, data=data), ARRAY)


def _numbers(bag):
    """Message numbers in the bag, via rosbags and via mcap (each checked against the other)."""
    by_rosbags = [int(msg.data[0]) for _, _, msg in read_anyreader(bag)]
    by_mcap = sorted(int(msg.data[0]) for _, _, msg in read_mcap(bag))
    assert sorted(by_rosbags) == by_mcap
    return by_mcap


def test_disk_full_pauses_keeps_the_bag_readable_and_resumes(tmp_path):
    from fs_harness import fill, free_bytes, small_tmpfs

    with small_tmpfs(tmp_path / 'fs', 2 * 2**20) as fs:
        filler = fill(fs, 600 * 2**10)  # about 600 KiB for the bag
        rec = BagRecorder(
            fs / 'bag',
            {'/v': ARRAY},
            chunk_size=16 * 2**10,
            compression='none',  # incompressible size: the disk fills predictably
            background_flush=False,
            reserve_bytes=64 * 2**10,
            min_free_bytes=300 * 2**10,
            resume_on_space=True,
        )
        offered, low_seen, i = 0, False, 0
        # 600 KiB / 870 bytes a message: about 700 fit; 3000 is beyond any margin.
        for i in range(3000):
            offered += 1
            low_seen = low_seen or rec.health.low_space
            if not rec.write('/v', _payload(i), T0 + i * 1000):
                break
        health = rec.health
        assert health.state == 'paused'
        assert 'No space left on device' in health.reason
        assert low_seen  # the free-space threshold warned before the disk was full
        assert health.failures == 1
        # Everything written before the error is a readable, complete bag now.
        numbers = _numbers(fs / 'bag')
        assert numbers == list(range(len(numbers)))
        assert len(numbers) == health.written['/v']
        assert len(numbers) + health.lost['/v'] == offered
        assert health.lost_bytes > 0
        # Writes while the disk is full are counted, never raised.
        assert not rec.write('/v', _payload(-1), T0)
        assert rec.health.lost['/v'] == health.lost['/v'] + 1
        # Space returns: the recording goes on in a new segment.
        os.unlink(filler)
        assert free_bytes(fs) > 2**20  # the bag holds about 600 KiB of the 2 MiB
        time.sleep(1.1)  # SPACE_CHECK_PERIOD_S: the next write checks again
        assert rec.write('/v', _payload(5000), T0 + 5000 * 1000)
        rec.close()
        health = rec.health
        assert health.resumes == 1 and health.segments == 2
        numbers = _numbers(fs / 'bag')
        assert numbers[-1] == 5000 and len(numbers) == health.written['/v']
        assert not (fs / 'bag' / '.acbb_reserve').exists()


def test_disk_full_without_resume_stops(tmp_path):
    from fs_harness import fill, small_tmpfs

    with small_tmpfs(tmp_path / 'fs', 1 * 2**20) as fs:
        filler = fill(fs, 400 * 2**10)
        rec = BagRecorder(
            fs / 'bag',
            {'/v': ARRAY},
            compression='none',
            background_flush=False,
            reserve_bytes=64 * 2**10,
        )
        i = 0
        while rec.write('/v', _payload(i), T0 + i) and i < 3000:
            i += 1
        assert rec.health.state == 'stopped'
        os.unlink(filler)
        time.sleep(1.1)
        assert not rec.write('/v', _payload(0), T0)  # stays stopped: not configured to resume
        rec.close()
        assert rec.health.state == 'closed'
        assert _numbers(fs / 'bag') == list(range(rec.health.written['/v']))


def test_unwritable_directory_is_a_recording_error(tmp_path):
    from fs_harness import small_tmpfs

    with small_tmpfs(tmp_path / 'ro', 2**20, read_only=True) as fs:
        with pytest.raises(RecordingError, match='Read-only file system'):
            BagRecorder(fs / 'bag', {'/v': ARRAY})


@pytest.mark.ros
def test_messages_lost_before_the_callback_are_counted(ros_context, tmp_path):
    """A queue overrun shows as a gap in the publication sequence numbers: counted per topic."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    from acbb_ros.ros.recording import attach_recorder

    node = rclpy.create_node('drops', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    best_effort = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    publisher = node.create_publisher(Float64, '/drops', best_effort)
    rec = BagRecorder(tmp_path / 'bag', {'/drops': FLOAT64})
    try:
        attach_recorder(node, rec, qos=best_effort)

        def spin_until(count):
            deadline = time.monotonic() + 10.0
            while rec.message_counts['/drops'] < count and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            for _ in range(20):  # then take whatever else arrives
                executor.spin_once(timeout_sec=0.01)

        while publisher.get_subscription_count() == 0:
            executor.spin_once(timeout_sec=0.05)
        publisher.publish(Float64(data=0.0))
        spin_until(1)
        assert rec.message_counts['/drops'] == 1
        # 200 more while nothing spins: the depth-5 queue keeps the newest 5.
        for i in range(200):
            publisher.publish(Float64(data=float(i + 1)))
        spin_until(6)
        health = rec.health
        assert health.written['/drops'] == 6
        assert health.lost['/drops'] == 195  # every message is either in the bag or counted
    finally:
        rec.close()
        executor.shutdown()
        node.destroy_node()


_FILE_TOO_LARGE_CHILD = textwrap.dedent(
    '''
    import json, resource, signal, sys
    sys.path.insert(0, sys.argv[2])
    from test_recording import ARRAY, T0, _payload
    from acbb_ros.bag.writer import BagRecorder

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of the signal
    rec = BagRecorder(sys.argv[1], {'/v': ARRAY}, compression='none', background_flush=False)
    # No file may grow past 200 kB from here on: an I/O error that is not a full disk.
    resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, resource.RLIM_INFINITY))
    offered = 0
    for i in range(2000):
        offered += 1
        if not rec.write('/v', _payload(i), T0 + i):
            break
    rec.write('/v', _payload(-1), T0)
    rec.close()
    h = rec.health
    print(json.dumps({'state': h.state, 'reason': h.reason, 'written': h.written['/v'],
                      'lost': h.lost['/v'], 'offered': offered + 1, 'failures': h.failures}))
    '''
)


def test_a_write_error_that_is_not_a_full_disk_stops_the_recording(tmp_path):
    """EFBIG (a file size limit) in a real process: stopped, reported, the bag stays readable."""
    import json

    done = subprocess.run(
        [
            sys.executable,
            '-c',
            _FILE_TOO_LARGE_CHILD,
            str(tmp_path / 'bag'),
            str(Path(__file__).parent),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env=child_env(),
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report['state'] == 'closed' and report['failures'] == 1
    assert 'File too large' in report['reason']
    assert report['written'] + report['lost'] == report['offered']
    assert report['written'] > 100  # the complete chunks before the limit are in the bag
    numbers = _numbers(tmp_path / 'bag')
    assert numbers == list(range(report['written']))


@pytest.mark.ros
def test_drop_counter_follows_two_publishers():
    """Two publishers' sequence numbers interleave; each gap is counted once, none invented."""
    from acbb_ros.ros.recording import _DropCounter

    # A at 5 kHz (loses 60-64), B at 100 Hz started earlier (loses 20-29): by time of arrival.
    a = [(k / 5000.0, k) for k in range(1, 2001) if not 60 <= k <= 64]
    b = [(0.0001 + k / 100.0 - 0.05, k) for k in range(1, 41) if not 20 <= k <= 29]
    counter = _DropCounter()
    counted = sum(
        counter.gap({'publication_sequence_number': seq}, lambda: 2) for _, seq in sorted(a + b)
    )
    assert counted == 15
