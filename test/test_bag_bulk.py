"""
The bulk bag paths: BagRecorder.write_many, JointStateEncoder.encode_many, the direct chunk reader.

Each is checked against the one-message-at-a-time path it replaces, on real
files read back by rosbags and by mcap (+ mcap_ros2's decoder), and the
bulk write path against the recorder's crash-safety rules (a file cut
mid-write, a full disk).
"""

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from acbb_ros.bag.cdr import JointStateEncoder, serialize_joint_state
from acbb_ros.bag.fast_read import fast_route, message_batches
from acbb_ros.bag.mcap_fast import channel_groups
from acbb_ros.bag.salvage import salvage
from acbb_ros.bag.writer import BagRecorder

REPO_ROOT = Path(__file__).resolve().parent.parent
STORE = get_typestore(Stores.ROS2_JAZZY)
FLOAT64 = 'std_msgs/msg/Float64'
ARRAY = 'std_msgs/msg/Float64MultiArray'
JOINTS = 'sensor_msgs/msg/JointState'
TOPICS = {'/speed': FLOAT64, '/vibration': ARRAY, '/ball_states': JOINTS, '/late': FLOAT64}
SECOND = 1_000_000_000
T0 = 1_767_225_600 * SECOND  # an arbitrary epoch stamp [ns]
NAMES = [f'ball_{k:02d}' for k in range(12)]


def float64(value):
    return STORE.serialize_cdr(STORE.types[FLOAT64](data=float(value)), FLOAT64)


def array(i, size):
    types = STORE.types
    layout = types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    return STORE.serialize_cdr(types[ARRAY](layout=layout, data=np.full(size, float(i))), ARRAY)


def messages(count, seed):
    """[(topic, CDR bytes, log time)]: four topics, one first appearing late, varied sizes.

    Every message carries its index ``i`` (the Float64's data, the array's
    values, the JointState's first position), so order and content can be
    checked after decoding.
    """
    rng = np.random.default_rng(seed)
    out, t = [], T0
    for i in range(count):
        kinds = ['/speed', '/vibration', '/ball_states'] + (['/late'] if i > count // 2 else [])
        kind = rng.choice(kinds)
        if kind in ('/speed', '/late'):
            data = float64(i)
        elif kind == '/vibration':
            data = array(i, int(rng.integers(1, 400)))
        else:
            values = np.concatenate(([float(i)], rng.normal(size=len(NAMES) - 1)))
            data = serialize_joint_state(t, 'bearing', NAMES, values)
        t += int(rng.integers(0, 3)) * 1_000_000  # equal log times happen too
        out.append((str(kind), data, t))
    return out


def index_of(topic, msg):
    if topic in ('/speed', '/late'):
        return int(msg.data)
    if topic == '/vibration':
        return int(msg.data[0])
    return int(msg.position[0])


def read_rosbags(bag):
    with AnyReader([Path(bag)], default_typestore=STORE) as reader:
        return [
            (c.topic, t, index_of(c.topic, reader.deserialize(raw, c.msgtype)))
            for c, t, raw in reader.messages()
        ]


def read_mcap(bag):
    out = []
    for path in sorted(Path(bag).glob('*.mcap')):
        with open(path, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
                out.append((channel.topic, message.log_time, index_of(channel.topic, decoded)))
    return out


def record(bag, written, runs=None, **options):
    """Write ``written`` one by one (runs None) or by write_many in runs of the given sizes."""
    options = {'flush_interval_s': None, 'background_flush': False, **options}
    with BagRecorder(bag, TOPICS, **options) as rec:
        if runs is None:
            for message in written:
                assert rec.write(*message)
        else:
            start, sizes = 0, iter(runs)
            while start < len(written):
                part = written[start : start + next(sizes)]
                start += len(part)
                assert rec.write_many(*zip(*part, strict=True)) == len(part)
    return rec


@pytest.mark.parametrize('chunk_size', [4096, 64 * 1024, 1 << 20])
@pytest.mark.parametrize('compression', ['zstd', 'none'])
def test_write_many_writes_the_bytes_of_one_write_each(tmp_path, chunk_size, compression):
    written = messages(3000, seed=chunk_size)
    rng = np.random.default_rng(5)
    runs = rng.integers(1, 700, size=len(written))  # runs across chunk boundaries
    one = record(tmp_path / 'one' / 'bag', written, chunk_size=chunk_size, compression=compression)
    many = record(
        tmp_path / 'many' / 'bag', written, runs, chunk_size=chunk_size, compression=compression
    )
    assert one.message_counts == many.message_counts
    for name in ('bag_0.mcap', 'metadata.yaml'):
        assert (tmp_path / 'one' / 'bag' / name).read_bytes() == (
            tmp_path / 'many' / 'bag' / name
        ).read_bytes()
    # And what both readers decode is what was written, in order.
    expected = [(topic, t, i) for i, (topic, _, t) in enumerate(written)]
    assert read_rosbags(tmp_path / 'many' / 'bag') == sorted(expected, key=lambda m: m[1])
    assert read_mcap(tmp_path / 'many' / 'bag') == expected


def test_write_many_with_rotation_and_zstd_level(tmp_path):
    """With segment rotation write_many writes one by one: the same segments as write()."""
    written = messages(2000, seed=3)
    options = {'chunk_size': 8192, 'max_bytes': 40_000, 'zstd_level': 1}
    record(tmp_path / 'one' / 'bag', written, **options)
    record(tmp_path / 'many' / 'bag', written, [333] * len(written), **options)
    segments = sorted(p.name for p in (tmp_path / 'one' / 'bag').glob('*.mcap'))
    assert len(segments) > 3
    for name in segments + ['metadata.yaml']:
        assert (tmp_path / 'one' / 'bag' / name).read_bytes() == (
            tmp_path / 'many' / 'bag' / name
        ).read_bytes()
    expected = [(topic, t, i) for i, (topic, _, t) in enumerate(written)]
    assert read_mcap(tmp_path / 'many' / 'bag') == expected


def replay_like_messages(cycles, seed):
    """[(topic, CDR bytes, log time)] laid out as a replay writes them, with random content.

    Per cycle: the inputs that arrived (a random subset of /speed, /vibration,
    /late), then three JointState topics of different sizes made by
    encode_many (random stamps and values), one of them first appearing late.
    """
    rng = np.random.default_rng(seed)
    joints = {
        f'/joints_{k}': JointStateEncoder(f'frame_{k}', [f'j{k}_{m}' for m in range(size)])
        for k, size in enumerate((1, 7, 40))
    }
    stamps = T0 + np.cumsum(rng.integers(0, 5_000_000, size=cycles))
    encoded = {
        topic: encoder.encode_many(stamps, rng.normal(size=(cycles, encoder._count)))
        for topic, encoder in joints.items()
    }
    out = []
    for k, t in enumerate(stamps.tolist()):
        for topic in ('/speed', '/vibration', '/late'):
            if rng.random() < 0.5 and (topic != '/late' or k > cycles // 3):
                data = float64(k) if topic != '/vibration' else array(k, int(rng.integers(1, 300)))
                out.append((topic, data, t))
        for topic, datas in encoded.items():
            if topic != '/joints_2' or k > cycles // 2:
                out.append((topic, datas[k], t))
    return out


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_write_many_of_replay_like_runs_writes_the_bytes_of_one_write_each(tmp_path, seed):
    """Many topics, registered mid-run, in runs across chunks: the bytes of write() each.

    With the options of the replay's output (zstd at a fast level, no chunk
    CRC), and read back by rosbags and mcap (every message, in order).
    """
    written = replay_like_messages(600, seed)
    topics = {**TOPICS, **{f'/joints_{k}': JOINTS for k in range(3)}}
    options = {'chunk_size': 32 * 1024, 'zstd_level': -3, 'chunk_crc': False}
    runs = np.random.default_rng(seed).integers(1, 400, size=len(written))
    rec = {}
    for name, split in (('one', None), ('many', runs)):
        options_all = {'flush_interval_s': None, 'background_flush': False, **options}
        with BagRecorder(tmp_path / name / 'bag', topics, **options_all) as rec[name]:
            if split is None:
                for message in written:
                    assert rec[name].write(*message)
            else:
                start = 0
                for size in split.tolist():
                    part = written[start : start + size]
                    if not part:
                        break
                    start += len(part)
                    assert rec[name].write_many(*zip(*part, strict=True)) == len(part)
    assert rec['one'].message_counts == rec['many'].message_counts
    for name in ('bag_0.mcap', 'metadata.yaml'):
        assert (tmp_path / 'one' / 'bag' / name).read_bytes() == (
            tmp_path / 'many' / 'bag' / name
        ).read_bytes()
    with open(tmp_path / 'many' / 'bag' / 'bag_0.mcap', 'rb') as stream:
        read = [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(stream).iter_messages(log_time_order=False)
        ]
    assert read == [(topic, t, bytes(data)) for topic, data, t in written]
    with AnyReader([tmp_path / 'many' / 'bag'], default_typestore=STORE) as reader:
        joints = [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.topic == '/joints_1'
        ]
    assert len(joints) == 600 and all(len(msg.position) == 7 for msg in joints)


def test_channel_groups_split_a_run_by_channel_in_order_of_first_message():
    rng = np.random.default_rng(4)
    for count in (0, 1, 2, 17, 500):
        ids = rng.choice([3, 9, 1, 40, 7], size=count).astype(np.uint16)
        groups = channel_groups(ids)
        firsts = list(dict.fromkeys(ids.tolist()))  # the channels by first appearance
        assert [channel for channel, _ in groups] == firsts
        for channel, where in groups:
            assert where.tolist() == np.flatnonzero(ids == channel).tolist()


def test_zstd_level_changes_the_compressed_bytes_only(tmp_path):
    written = messages(1500, seed=4)
    record(tmp_path / 'lib' / 'bag', written, [100] * 1500, chunk_size=16384)
    record(tmp_path / 'three' / 'bag', written, [100] * 1500, chunk_size=16384, zstd_level=3)
    record(tmp_path / 'one' / 'bag', written, [100] * 1500, chunk_size=16384, zstd_level=1)
    lib = (tmp_path / 'lib' / 'bag' / 'bag_0.mcap').read_bytes()
    # Our chunk finalisation at the library's level writes the library's bytes.
    assert (tmp_path / 'three' / 'bag' / 'bag_0.mcap').read_bytes() == lib
    assert (tmp_path / 'one' / 'bag' / 'bag_0.mcap').read_bytes() != lib
    assert read_rosbags(tmp_path / 'one' / 'bag') == read_rosbags(tmp_path / 'lib' / 'bag')
    assert read_mcap(tmp_path / 'one' / 'bag') == read_mcap(tmp_path / 'lib' / 'bag')
    with pytest.raises(Exception, match='zstd_level'):
        BagRecorder(tmp_path / 'bad', TOPICS, zstd_level=40)


def test_write_many_file_cut_mid_write_is_salvaged_to_a_prefix(tmp_path):
    """A process killed during a run: the file on disk holds whole pieces; salvage reads them."""
    written = messages(3000, seed=6)
    bag = tmp_path / 'live'
    rec = BagRecorder(
        bag, TOPICS, chunk_size=8192, compression='none', background_flush=False, reserve_bytes=0
    )
    for start in range(0, 2500, 250):
        part = written[start : start + 250]
        rec.write_many(*zip(*part, strict=True))
    # Not closed (as if killed): the file ends after the last committed chunk.
    path = bag / 'live_0.mcap'
    size = path.stat().st_size
    report = salvage(path, tmp_path / 'clean')
    (segment,) = report.segments
    assert segment.bytes_discarded == 0  # it ends on a complete record
    got = read_rosbags(tmp_path / 'clean')
    assert len(got) > 2000  # all but the chunk in progress (8 KiB: < 100 messages)
    expected = [(topic, t, i) for i, (topic, _, t) in enumerate(written)]
    assert sorted(got, key=lambda m: m[2]) == expected[: len(got)]
    # Cut anywhere inside: salvage still gives a prefix of what was written.
    for cut in (size // 3, size // 2 + 17, size - 5):
        shutil.copy(path, tmp_path / 'cut.mcap')
        with open(tmp_path / 'cut.mcap', 'r+b') as stream:
            stream.truncate(cut)
        shutil.rmtree(tmp_path / 'cutclean', ignore_errors=True)
        salvage(tmp_path / 'cut.mcap', tmp_path / 'cutclean')
        got = read_mcap(tmp_path / 'cutclean')
        assert got == expected[: len(got)] and len(got) > 0
    rec.close()


def test_write_many_on_a_full_disk_pauses_counts_and_keeps_the_bag_readable(tmp_path):
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from fs_harness import fill, small_tmpfs

    written = [('/vibration', array(i, 100), T0 + i * 1000) for i in range(3000)]
    with small_tmpfs(tmp_path / 'fs', 2 * 2**20) as fs:
        fill(fs, 600 * 2**10)  # about 600 KiB for the bag: ~700 messages of 870 bytes
        rec = BagRecorder(
            fs / 'bag',
            TOPICS,
            chunk_size=16 * 2**10,
            compression='none',  # incompressible size: the disk fills predictably
            background_flush=False,
            reserve_bytes=64 * 2**10,
            resume_on_space=True,
        )
        taken = 0
        for start in range(0, len(written), 300):
            part = written[start : start + 300]
            taken += rec.write_many(*zip(*part, strict=True))
        health = rec.health
        assert health.state == 'paused' and 'No space left on device' in health.reason
        assert health.failures == 1
        # Offered = in the bag + counted lost; taken = what reached the recorder before it paused.
        assert health.written['/vibration'] + health.lost['/vibration'] == len(written)
        assert health.written['/vibration'] <= taken < len(written)
        assert health.lost_bytes > 0
        got = [i for _, _, i in read_mcap(fs / 'bag')]
        assert got == list(range(health.written['/vibration']))
        assert [i for _, _, i in read_rosbags(fs / 'bag')] == got
        rec.close()


def test_write_many_checks_its_arguments(tmp_path):
    with BagRecorder(tmp_path / 'bag', TOPICS, flush_interval_s=None) as rec:
        with pytest.raises(Exception, match='not recorded'):
            rec.write_many(['/speed', '/nope'], [float64(1), float64(2)], [T0, T0])
        with pytest.raises(ValueError, match='same length'):
            rec.write_many(['/speed'], [float64(1), float64(2)], [T0, T0])
        assert rec.write_many([], [], []) == 0
        assert rec.message_counts['/speed'] == 0  # nothing of a refused run was written


def test_encode_many_equals_encode_and_decodes(tmp_path):
    encoder = JointStateEncoder('bearing', NAMES)
    assert encoder.fast
    rng = np.random.default_rng(8)
    stamps = [T0 + int(k) for k in rng.integers(0, 10**12, size=50)] + [-1, 0, 2**31 * SECOND - 1]
    values = rng.normal(size=(len(stamps), len(NAMES)))
    many = encoder.encode_many(stamps, values)
    assert [bytes(m) for m in many] == [
        encoder.encode(t, v) for t, v in zip(stamps, values, strict=True)
    ]
    for data, t, v in zip(many, stamps, values, strict=True):
        msg = STORE.deserialize_cdr(bytes(data), JOINTS)
        assert msg.header.stamp.sec * SECOND + msg.header.stamp.nanosec == t
        assert list(msg.name) == NAMES and np.array_equal(msg.position, v)
    # Outside int32 seconds: the general serializer's error, as encode() gives it.
    with pytest.raises(Exception):  # noqa: B017 - whatever the general serializer raises
        encoder.encode_many([2**31 * SECOND], values[:1])
    with pytest.raises(ValueError, match='rows of 12'):
        encoder.encode_many([T0], np.zeros((1, 3)))


def test_encode_many_equals_the_general_serializer_for_random_names_and_frames():
    """Names and frames of every length mod 8 (the doubles' padding varies): the same bytes."""
    rng = np.random.default_rng(12)
    for trial in range(24):
        frame = 'f' * int(rng.integers(0, 12))
        names = ['n' * int(rng.integers(0, 9)) + str(k) for k in range(int(rng.integers(0, 30)))]
        encoder = JointStateEncoder(frame, names)
        assert encoder.fast, (frame, names)
        count = int(rng.integers(1, 20))
        stamps = rng.integers(-(2**31) * SECOND, (2**31 - 1) * SECOND, size=count)
        values = rng.normal(size=(count, len(names))) * 10.0 ** rng.integers(-300, 300)
        assert encoder.encode_many(stamps, values) == [
            serialize_joint_state(int(t), frame, names, v)
            for t, v in zip(stamps, values, strict=True)
        ], trial


@settings(max_examples=150, deadline=None)  # no deadline: the first example builds the store
@given(
    frame=st.text(max_size=12),
    names=st.lists(st.text(max_size=10), max_size=12),
    stamp=st.integers(-(2**31) * SECOND, (2**31 - 1) * SECOND + SECOND - 1),
    data=st.data(),
)
def test_the_written_template_equals_the_general_serializer(frame, names, stamp, data):
    """Any frame and names (non-ASCII, empty, every length mod 4 and 8): the same bytes.

    The template is written field by field, not by the general serializer.
    """
    values = data.draw(
        st.lists(st.floats(allow_nan=False), min_size=len(names), max_size=len(names))
    )
    encoder = JointStateEncoder(frame, names)
    assert encoder.encode(stamp, values) == serialize_joint_state(stamp, frame, names, values)


def rosbags_messages(bag):
    with AnyReader([Path(bag)], default_typestore=STORE) as reader:
        connections = list(reader.connections)
        expected = [(c.id, t, bytes(raw)) for c, t, raw in reader.messages(connections)]
        batches = list(message_batches(reader, connections))
        return (
            fast_route(reader, connections),
            expected,
            [(c.id, t, raw) for batch in batches for c, t, raw in batch],
        )


@pytest.mark.parametrize(
    'bag',
    [
        'bags/healthy',
        'bags/outer_defect_steady',
        'bags/outer_defect_ramp',
        'bags/healthy/healthy_0.mcap',  # a bare MCAP file
    ],
)
def test_fast_reader_gives_rosbags_messages_on_the_sample_bags(bag):
    fast, expected, got = rosbags_messages(REPO_ROOT / bag)
    assert fast and len(expected) > 1000
    assert got == expected


def test_fast_reader_order_with_overlapping_chunks_segments_and_a_topic_subset(tmp_path):
    """Log times out of order (chunks overlap), equal log times, three segments, two topics."""
    written = messages(4000, seed=9)
    rng = np.random.default_rng(10)
    shuffled = [
        (topic, data, t + int(rng.integers(-50, 50)) * 1_000_000) for topic, data, t in written
    ]
    bag = tmp_path / 'bag'
    record(bag, shuffled, chunk_size=4096, max_bytes=100_000)
    assert len(list(bag.glob('*.mcap'))) >= 3
    fast, expected, got = rosbags_messages(bag)
    assert fast and got == expected
    with AnyReader([bag], default_typestore=STORE) as reader:
        some = [c for c in reader.connections if c.topic in ('/speed', '/late')]
        expected = [(c.id, t, bytes(raw)) for c, t, raw in reader.messages(some)]
        got = [(c.id, t, raw) for b in message_batches(reader, some) for c, t, raw in b]
        assert fast_route(reader, some) and got == expected and len(got) > 500


def test_fast_reader_falls_back_to_rosbags_for_sqlite3(tmp_path):
    bag = tmp_path / 'db3'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connection = writer.add_connection('/speed', FLOAT64, typestore=STORE)
        for i in range(1200):
            writer.write(connection, T0 + i, float64(i))
    assert list(bag.glob('*.db3'))
    fast, expected, got = rosbags_messages(bag)
    assert not fast and len(expected) == 1200 and got == expected


def test_fast_reader_raises_on_a_damaged_chunk_after_the_good_ones(tmp_path):
    bag = tmp_path / 'bag'
    record(bag, messages(3000, seed=11), chunk_size=8192, compression='none')
    path = bag / 'bag_0.mcap'
    with open(path, 'rb') as stream:
        chunks = sorted(
            c.chunk_start_offset for c in make_reader(stream).get_summary().chunk_indexes
        )
    data = bytearray(path.read_bytes())
    at = chunks[len(chunks) // 2] + 200  # inside the records of a middle chunk: its CRC fails
    data[at] ^= 0xFF
    path.write_bytes(bytes(data))
    with AnyReader([bag], default_typestore=STORE) as reader:
        connections = list(reader.connections)
        got = []
        with pytest.raises(Exception, match='checksum mismatch'):
            for batch in message_batches(reader, connections):
                got.extend(batch)
        with pytest.raises(Exception, match='checksum mismatch'):
            for _ in reader.messages(connections):
                pass
    assert 0 < len(got) < 3000
    assert os.path.getsize(path) == len(data)


def test_fast_reader_takes_the_chunks_a_first_look_kept(tmp_path):
    """A first look with keep=True (one topic, stopped early) keeps its chunks for the next
    reading: all topics, the same messages as rosbags, though the kept chunks are damaged on
    disk by then (they are not read again); taken once (the reading after it meets the damage).
    """
    bag = tmp_path / 'bag'
    record(bag, messages(3000, seed=12), chunk_size=8192, compression='none')
    path = bag / 'bag_0.mcap'
    with open(path, 'rb') as stream:
        chunks = sorted(
            c.chunk_start_offset for c in make_reader(stream).get_summary().chunk_indexes
        )
    assert len(chunks) > 4
    with AnyReader([bag], default_typestore=STORE) as reader:
        connections = list(reader.connections)
        expected = [(c.id, t, bytes(raw)) for c, t, raw in reader.messages(connections)]
        speed = [c for c in connections if c.topic == '/speed']  # in every chunk
        first_look = message_batches(reader, speed, keep=True)
        next(first_look)
        next(first_look)  # the first chunks (a group or two) decompressed, then no more
        first_look.close()
        data = bytearray(path.read_bytes())
        data[chunks[0] + 200] ^= 0xFF  # the first chunk's CRC fails if it is read again
        path.write_bytes(bytes(data))
        got = [(c.id, t, raw) for b in message_batches(reader, connections) for c, t, raw in b]
        assert got == expected
        with pytest.raises(Exception, match='checksum mismatch'):
            for _ in message_batches(reader, connections):
                pass


def test_segment_file_commits_small_and_large_pieces_in_order(tmp_path):
    """Small writes gathered, large bytes kept as they are: the file is every byte, in order."""
    from acbb_ros.bag.writer import _SEPARATE_PIECE, _WRITEV_PIECES, _SegmentFile

    rng = np.random.default_rng(3)
    segment = _SegmentFile(tmp_path / 'seg.mcap')
    expected = bytearray()
    # More pieces than one writev takes, large ones (bytes) between runs of small ones, a
    # bytearray and a memoryview among them (copied: they could change after the write).
    for k in range(3 * _WRITEV_PIECES):
        size = _SEPARATE_PIECE + int(rng.integers(0, 999)) if k % 3 == 0 else int(k % 17)
        piece = rng.integers(0, 256, size=size, dtype=np.uint8).tobytes()
        if k % 7 == 1:
            piece = bytearray(piece)
        elif k % 11 == 2:
            piece = memoryview(piece)
        assert segment.write(piece) == size
        expected += piece
        if isinstance(piece, bytearray):
            piece[:] = bytes(len(piece))  # changed after the write: not in the file
        assert segment.tell() == len(expected)
        if k == _WRITEV_PIECES:
            segment.commit()
            assert segment.pending == 0 and segment.committed == len(expected)
    assert segment.pending == segment.tell() - segment.committed > 0
    segment.commit()
    assert (tmp_path / 'seg.mcap').read_bytes() == expected
    segment.write(b'dropped')
    segment.end_with(b'tail')
    segment.close()
    assert (tmp_path / 'seg.mcap').read_bytes() == expected + b'tail'
