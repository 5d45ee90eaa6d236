"""The replay's plumbing made cheaper (issue 11) gives what the general paths give.

* libyaml's emitter writes the metadata texts ``yaml.safe_dump`` writes;
  :mod:`acbb_ros.bag.fast_yaml` reads what ruamel reads (rosbags' loader);
* the replay output's chunks carry zstd frame checksums instead of CRC32s
  (and its files are not fsynced): rosbags and mcap read the same messages as
  from a CRC32 bag, and a damaged chunk is still found by each reader;
* the diagnostics CDR writer gives the general serializer's bytes;
* the wrench checks give the general checks' answers;
* a batch finished at once leaves the core as finishing it cycle by cycle.
"""

import math
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader
from ruamel.yaml import YAML

from acbb_ros.bag import fast_yaml
from acbb_ros.bag.cdr import _serialize_diagnostics_general, serialize_diagnostics
from acbb_ros.bag.fast_read import message_batches
from acbb_ros.bag.writer import BagRecorder, TopicSpec, dump_yaml, offered_qos
from acbb_ros.monitor.core import MonitorCore, ball_record
from acbb_ros.monitor.inputs import InputLimits, load_problem, solution_problem
from acbb_ros.monitor.settings import DEFAULTS
from acbb_ros.model.solver import Load

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000_000_000_000


# --------------------------------------------------------------------------
# YAML


def _metadata_texts():
    return sorted((ROOT / 'bags').glob('*/metadata.yaml'))


def test_libyaml_dump_is_safe_dump_text(tmp_path):
    """The recorder's metadata.yaml and QoS texts are what yaml.safe_dump writes, byte for byte."""
    topics = {
        '/a': TopicSpec.from_type('/a', 'std_msgs/msg/Float64', [offered_qos()]),
        '/ünï côdé/b': TopicSpec.from_type(
            '/ünï côdé/b', 'sensor_msgs/msg/JointState', [offered_qos('best_effort')] * 2
        ),
    }
    with BagRecorder(tmp_path / 'bag', topics) as rec:
        rec.write('/a', b'\x00\x01\x00\x00' + bytes(8), T0)
        metadata = rec._metadata()
    for data in (metadata, [dict(offered_qos())], {'long': 'x ' * 300, 'n': [1, 2.5, None]}):
        assert dump_yaml(data) == yaml.safe_dump(data, sort_keys=False, default_flow_style=False)
    on_disk = (tmp_path / 'bag' / 'metadata.yaml').read_text()
    assert yaml.safe_load(on_disk) == rec._metadata()


#: Documents on which YAML 1.1 (PyYAML) and 1.2 (ruamel) differ, or that ruamel refuses: each
#: must come out as ruamel reads it (or raise as ruamel does).
DIFFERING = [
    'a: yes\nb: no\nc: on\nd: off\n',
    'n: 012\nm: 0o17\nh: 0x1F\n',
    'f: 1e3\ng: 1_000\ns: 1:20\n',
    'when: 2001-12-14\n',
    'base: &b {x: 1}\nmerged:\n  <<: *b\n  y: 2\n',
    'x: .inf\ny: .nan\n',
    '%YAML 1.1\n---\na: yes\n',
    'k: !!str 12\nb: !!binary aGVsbG8=\n',
]
REFUSED = ['a: 1\na: 2\n', 'a: [1, 2\n', 'x: *undefined\n']


@pytest.mark.parametrize('text', DIFFERING + ['a: [1, 2.5, -3, "012", true, ~, "", x]\n'])
def test_fast_yaml_reads_what_ruamel_reads(text):
    assert fast_yaml.load(text) == YAML(typ='safe').load(text)


@pytest.mark.parametrize('text', REFUSED)
def test_fast_yaml_refuses_what_ruamel_refuses(text):
    with pytest.raises(Exception) as ruamel:
        YAML(typ='safe').load(text)
    with pytest.raises(type(ruamel.value)):
        fast_yaml.load(text)


@pytest.mark.parametrize('path', _metadata_texts(), ids=lambda p: p.parent.name)
def test_rosbag2_metadata_takes_libyaml_and_reads_alike(path):
    """The sample bags' metadata and their channels' QoS texts: the fast route, same values."""
    text = path.read_text()
    fast_yaml._check(yaml.compose(text, Loader=yaml.CSafeLoader))  # nothing differs: libyaml
    assert fast_yaml.load(text) == YAML(typ='safe').load(text)
    with open(next(path.parent.glob('*.mcap')), 'rb') as stream:
        for channel in make_reader(stream).get_summary().channels.values():
            qos = channel.metadata['offered_qos_profiles']
            fast_yaml._check(yaml.compose(qos, Loader=yaml.CSafeLoader))
            assert fast_yaml.load(qos) == YAML(typ='safe').load(qos)


@settings(max_examples=300, deadline=None)
@given(
    st.dictionaries(
        st.text(st.characters(codec='utf-8', exclude_characters='\x00'), max_size=6),
        st.one_of(
            st.text(st.sampled_from('yesnoYNtrufalsxO0123456789.-+_:eE~ '), max_size=8),
            st.integers(),
            st.floats(allow_nan=False),
            st.booleans(),
            st.none(),
        ),
        max_size=5,
    )
)
def test_fast_yaml_agrees_with_ruamel_on_random_documents(data):
    """Dumped with plain scalars where PyYAML allows: 1.1/1.2 lookalikes ('yes', '012', '1e3')."""
    text = yaml.safe_dump(data, default_style=None)
    for plain in (text, text.replace("'", '')):  # unquoted too: the words become plain
        try:
            expected = YAML(typ='safe').load(plain)
        except Exception as exc:  # noqa: BLE001 - ruamel refuses: so must the fast route
            with pytest.raises(type(exc)):
                fast_yaml.load(plain)
            continue
        assert fast_yaml.load(plain) == expected


def test_rosbags_reads_alike_with_and_without_libyaml():
    bag = ROOT / 'bags' / 'outer_defect_steady'
    found = []
    for swap in (False, True):
        reader = AnyReader([bag])
        if swap:
            with fast_yaml.libyaml_for_rosbags():
                reader.open()
        else:
            reader.open()
        found.append(
            [(c.id, c.topic, c.msgtype, c.msgcount, c.digest, c.ext) for c in reader.connections]
        )
        reader.close()
    assert found[0] == found[1]
    from rosbags.rosbag2 import reader as module

    assert module.YAML is YAML  # put back


# --------------------------------------------------------------------------
# Chunk checksums of bags written offline


def _record(directory, chunk_crc):
    specs = {
        '/v': TopicSpec.from_type('/v', 'std_msgs/msg/Float64'),
        '/j': TopicSpec.from_type('/j', 'sensor_msgs/msg/JointState'),
    }
    rng = np.random.default_rng(3)
    messages = []
    for k in range(6000):
        data = b'\x00\x01\x00\x00' + rng.random(1).tobytes()
        messages.append(('/v', data, T0 + k * 1_000_000))
    with BagRecorder(
        directory,
        specs,
        chunk_size=16384,
        zstd_level=-3,
        flush_interval_s=None,
        background_flush=False,
        chunk_crc=chunk_crc,
        durable=chunk_crc,  # the replay's recorder: neither CRC32s nor fsyncs
    ) as rec:
        for start in range(0, len(messages), 100):
            assert rec.write_many(*zip(*messages[start : start + 100], strict=True)) == 100
    return messages


def _chunks(path):
    with open(path, 'rb') as stream:
        return [r for r in StreamReader(stream, emit_chunks=True).records if isinstance(r, Chunk)]


def test_offline_chunks_carry_zstd_checksums_and_read_alike(tmp_path):
    written = _record(tmp_path / 'crc' / 'bag', True)
    _record(tmp_path / 'xxh' / 'bag', False)
    crc, xxh = (_chunks(tmp_path / side / 'bag' / 'bag_0.mcap') for side in ('crc', 'xxh'))
    assert len(crc) == len(xxh) > 10
    assert all(c.uncompressed_crc != 0 for c in crc)
    assert all(c.uncompressed_crc == 0 for c in xxh)
    # zstd frame header descriptor: bit 2 is the content-checksum flag.
    assert all(c.data[4] & 0x04 for c in xxh)
    assert not any(c.data[4] & 0x04 for c in crc)
    for side in ('crc', 'xxh'):
        bag = tmp_path / side / 'bag'
        with AnyReader([bag]) as reader:
            got = [(c.topic, bytes(raw), t) for c, t, raw in reader.messages()]
            batched = [
                (c.topic, bytes(raw), t)
                for batch in message_batches(reader, reader.connections)
                for c, t, raw in batch
            ]
        assert got == batched == written
        with open(bag / 'bag_0.mcap', 'rb') as stream:
            mcap = [
                (ch.topic, m.data, m.log_time)
                for _, ch, m in make_reader(stream, validate_crcs=True).iter_messages()
            ]
        assert mcap == written


def _damage(path, chunk):
    """Flip one bit in the last compressed byte before the frame checksum of ``chunk``."""
    raw = bytearray(path.read_bytes())
    index = raw.find(chunk.data)
    raw[index + len(chunk.data) - 5] ^= 0x10
    path.write_bytes(bytes(raw))


def test_a_damaged_offline_chunk_is_found_by_every_reader(tmp_path):
    bag = tmp_path / 'bag'
    _record(bag, False)
    path = bag / 'bag_0.mcap'
    chunk = _chunks(path)[3]
    _damage(path, chunk)
    with pytest.raises(Exception):  # noqa: B017, PT011 - rosbags: the zstd error
        with AnyReader([bag]) as reader:
            for _ in reader.messages():
                pass
    with pytest.raises(Exception):  # noqa: B017, PT011 - the replay's reader: the same
        with AnyReader([bag]) as reader:
            for _ in message_batches(reader, reader.connections):
                pass
    with open(path, 'rb') as stream, pytest.raises(Exception):  # noqa: B017, PT011
        for _ in make_reader(stream).iter_messages():
            pass
    start = chunk.message_start_time
    damaged = next(c for c in _chunks(path) if c.message_start_time == start)
    assert damaged.data != chunk.data  # the damage is in the chunk the readers refused


# --------------------------------------------------------------------------
# Diagnostics CDR, wrench checks


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**31 * 10**9 - 1),
    st.lists(
        st.tuples(
            st.integers(0, 3),
            st.text(max_size=9),
            st.text(max_size=9),
            st.text(max_size=5),
            st.lists(st.tuples(st.text(max_size=7), st.text(max_size=7)), max_size=4),
        ),
        max_size=4,
    ),
)
def test_diagnostics_bytes_are_the_general_serializers(stamp_ns, statuses):
    assert serialize_diagnostics(stamp_ns, statuses) == _serialize_diagnostics_general(
        stamp_ns, statuses
    )


def _load_problem_general(force, moment, limits, kind='angular_contact'):
    """The checks as written before the wrench's plain tests (sequences of any length)."""
    values = list(force) + list(moment)
    if not all(math.isfinite(v) for v in values):
        return 'load has a non-finite component'
    if max(abs(v) for v in force) > limits.max_force:
        return f'a force component exceeds {limits.max_force:g} N'
    if max(abs(v) for v in moment) > limits.max_moment:
        return f'a moment component exceeds {limits.max_moment:g} N m'
    if kind == 'deep_groove':
        return None
    if force[2] < 0:
        return f'thrust Fz = {force[2]:g} N: an angular-contact bearing needs positive thrust'
    if force[2] == 0 and any(v != 0 for v in values):
        return (
            'thrust Fz = 0 N with a radial load or moment: an angular-contact bearing needs '
            'positive thrust to carry them'
        )
    return None


COMPONENT = st.one_of(
    st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e6, 1e6 + 1, -1e4, 1e4 + 1, math.inf, math.nan]),
    st.floats(-2e6, 2e6),
)


#: Bounds of the wrench checks: the defaults (which COMPONENT straddles), bounds equal to
#: components (the strict tests of the usual-load path fail there, the general ones pass),
#: infinite ones (an infinite component is still not finite) and a NaN one (nothing exceeds).
BOUND = st.sampled_from([None, 1.0, 0.0, 1e6 + 1, math.inf, math.nan])


@settings(max_examples=800, deadline=None)
@given(
    st.tuples(COMPONENT, COMPONENT, COMPONENT),
    st.tuples(COMPONENT, COMPONENT, COMPONENT),
    st.sampled_from(['angular_contact', 'deep_groove', None]),
    BOUND,
    BOUND,
)
@example((math.inf, 0.0, 1.0), (0.0, 0.0, 0.0), None, math.inf, None)
@example((0.0, 0.0, 1.0), (0.0, -math.inf, 0.0), 'deep_groove', None, math.inf)
@example((1.0, -1.0, 1.0), (1.0, 0.0, -1.0), None, 1.0, 1.0)
def test_wrench_checks_answer_as_the_general_ones(force, moment, kind, force_bound, moment_bound):
    defaults = InputLimits()
    limits = InputLimits(
        max_force=defaults.max_force if force_bound is None else force_bound,
        max_moment=defaults.max_moment if moment_bound is None else moment_bound,
    )
    assert load_problem(force, moment, limits, kind) == _load_problem_general(
        force, moment, limits, kind
    )


# --------------------------------------------------------------------------
# A batch finished at once


def _state(core):
    c = core.counters
    s = core.last_solution
    return (
        c.predictions,
        c.failures,
        core.solution_problem,
        None if s is None else (s.converged, s.status, s.cage_angle, s.displacement.tolist()),
        None if core.previous is None else core.previous.displacement.tolist(),
    )


def test_a_batch_finished_at_once_leaves_the_core_as_cycle_by_cycle():
    """Counters, last solution, its problem and the warm start; the same records' values."""
    cores = [MonitorCore({**DEFAULTS, 'defect_enabled': False}) for _ in range(2)]
    loads = [Load(100.0, 0.0, 2000.0, 0.0, 0.0)] * 4 + [Load(1e5, 0.0, 1.0, 0.0, 0.0)] * 2
    loads += [Load(150.0, 20.0, 2500.0, 0.0, 0.0)] * 3  # a failure or two in between, then fine
    pending = []
    for core in cores:
        core.on_speed(100.0, 0)
        pending.append([])
        for k, load in enumerate(loads):
            core.load = (load, k)
            pending[-1].append(core.begin_cycle(k))
    batch = cores[0].model.solve_batch(
        [p.load for p in pending[0]], [p.speed for p in pending[0]], [0.0] * len(loads)
    )
    one_by_one = [r.records for r in cores[0].finish_batch(pending[0], batch)]
    problems = cores[1].batch_problems(batch)
    records = cores[1].batch_records(batch)
    assert [r is None for r in one_by_one] == [p is not None for p in problems]
    assert any(p is not None for p in problems) and any(p is None for p in problems)
    cores[1].finish_steps(batch, problems, 0, 5)
    cores[1].finish_steps(batch, problems, 5, len(loads))
    assert _state(cores[0]) == _state(cores[1])
    for k, expected in enumerate(one_by_one):
        if expected is None:
            continue
        for topic, (names, values) in records.items():
            assert list(names) == list(expected[topic][0])
            assert np.array_equal(values[k], expected[topic][1])


def test_a_batch_of_predictions_only_takes_the_short_way_to_the_same_problems_and_records():
    """Every step converged inside the model: no problem each, records as the steps' own."""
    core = MonitorCore({**DEFAULTS, 'defect_enabled': False})
    loads = [Load(100.0 + 10.0 * k, 0.0, 2000.0, 0.0, 0.0) for k in range(5)]
    batch = core.model.solve_batch(loads, [100.0] * 5, [0.1 * k for k in range(5)])
    assert batch.all_converged
    steps = batch.steps()
    assert core.batch_problems(batch) == [solution_problem(s) for s in steps] == [None] * 5
    records = core.batch_records(batch)
    for k, solution in enumerate(steps):
        assert np.array_equal(records['ball_states'][1][k], ball_record(solution)[1])


# --------------------------------------------------------------------------
# The sensor checks of many blocks at once


def _blocks():
    """Healthy, flat, clipped (one end, both ends), stuck, quiet, overloaded, non-finite blocks."""
    rng = np.random.default_rng(11)
    n = 1000
    healthy = [rng.normal(0, 5, n) for _ in range(20)]
    flat = [np.full(n, 0.25), np.zeros(n)]
    clipped = np.clip(rng.normal(0, 5, n), -100, 6.0)
    both = np.clip(rng.normal(0, 5, n), -6.0, 6.0)
    stuck = rng.normal(0, 5, n)
    stuck[300:450] = 1.5
    short_stuck = rng.normal(0, 5, n)
    short_stuck[10:60] = 2.0
    quiet, loud = rng.normal(0, 1e-4, n), rng.normal(0, 5e3, n)
    bad = rng.normal(0, 5, n)
    bad[7] = math.nan
    spread = [rng.normal(0, 10.0**e, n) for e in range(-5, 5)]
    return healthy + flat + [clipped, both, stuck, short_stuck, quiet, loud, bad] + spread


def test_sensor_checks_of_many_blocks_are_those_of_each():
    from acbb_ros.monitor.inputs import (
        SensorLimits,
        block_extremes,
        sensor_problem,
        sensor_problems,
    )

    blocks = _blocks()
    limits = SensorLimits()
    together = sensor_problems(np.stack(blocks), limits)
    problems = set()
    for block, (extremes, problem) in zip(blocks, together, strict=True):
        assert extremes == block_extremes(block) or math.isnan(extremes[0])
        if np.isfinite(block).all():
            assert problem == sensor_problem(block, limits)
            kinds = ('flat line', 'clipping', 'stuck value', 'implausible RMS')
            problems.add(
                next((k for k in kinds if problem.startswith(k)), problem) if problem else None
            )
    assert problems == {None, 'flat line', 'clipping', 'stuck value', 'implausible RMS'}


def test_the_collector_threshold_is_put_back(tmp_path):
    """Raised while replaying (also when replays overlap), the old one afterwards."""
    import gc

    from acbb_ros.replay.engine import REPLAY_GC_THRESHOLD, _young_collections_every, replay_bag

    before = gc.get_threshold()
    with _young_collections_every(REPLAY_GC_THRESHOLD):
        assert gc.get_threshold()[0] == max(before[0], REPLAY_GC_THRESHOLD)
        with _young_collections_every(REPLAY_GC_THRESHOLD):
            pass
        assert gc.get_threshold()[0] == max(before[0], REPLAY_GC_THRESHOLD)
    assert gc.get_threshold() == before
    result = replay_bag(ROOT / 'bags' / 'healthy', tmp_path / 'out', report=False)
    assert result.ok and result.predictions > 0
    assert gc.get_threshold() == before


# --------------------------------------------------------------------------
# The core that checked the settings takes the bag's vibration rate


def _output_records(bag):
    """(topic, log time, data) of every message of a replay's output bag, diagnostics aside.

    The diagnostics report the measured cycle time, which differs from run to run.
    """
    (path,) = Path(bag).glob('*.mcap')
    with open(path, 'rb') as stream:
        return [
            (channel.topic, message.log_time, message.data)
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False)
            if channel.topic != '/diagnostics'
        ]


def test_a_rate_measured_in_the_bag_gives_what_a_core_made_for_it_gives(tmp_path):
    """The settings' core, given the bag's rate (MonitorCore.apply): a fresh core's replay.

    A 10 kHz bag: measured in the bag, the core made for the default 20 kHz is set up for
    10 kHz without building its model again; given, the core is made for 10 kHz. The same
    predictions, diagnoses and output records.
    """
    from acbb_ros.replay.engine import replay_bag
    from acbb_ros.sim.sample_bags import synthesize_rig_bag

    assert DEFAULTS['vibration_sample_rate_hz'] != 10_000.0  # else nothing is set up anew
    bag = tmp_path / 'slow'
    synthesize_rig_bag(bag, {'vibration_sample_rate_hz': 10_000.0, 'seed': 3}, duration_s=3.0)
    measured = replay_bag(bag, tmp_path / 'measured', report=False)
    given = replay_bag(
        bag, tmp_path / 'given', {'vibration_sample_rate_hz': 10_000.0}, report=False
    )
    assert (measured.vibration_rate_source, given.vibration_rate_source) == (
        'from the bag',
        'given',
    )
    assert measured.settings == given.settings
    assert measured.diagnoses and measured.diagnoses == given.diagnoses
    assert (measured.predictions, measured.signatures) == (given.predictions, given.signatures)
    records = _output_records(measured.output_bag)
    assert records and records == _output_records(given.output_bag)


def test_the_output_bag_does_not_depend_on_the_output_run(tmp_path, monkeypatch):
    """Records handed on one flush at a time or in long runs: byte for byte the same bag.

    The replay's clock is held still, so that the diagnostics (which report the
    measured cycle time) are the same too. With a run of 1 each flush's records
    go to write_many as they come; with the default, runs that span several
    chunks (so chunks close inside a run).
    """
    import types

    from acbb_ros.bag.writer import OFFLINE_CHUNK_SIZE, BagRecorder
    from acbb_ros.replay import engine

    monkeypatch.setattr(
        engine,
        'time',
        types.SimpleNamespace(
            perf_counter=lambda: 0.0, process_time=lambda: 0.0, monotonic=time.monotonic
        ),
    )
    write_many = BagRecorder.write_many
    runs = []

    def spy(self, topics, datas, *args, **kwargs):
        runs[-1].append(sum(map(len, datas)))
        return write_many(self, topics, datas, *args, **kwargs)

    monkeypatch.setattr(BagRecorder, 'write_many', spy)
    bags = {}
    for run in (1, engine.OUTPUT_RUN):
        monkeypatch.setattr(engine, 'OUTPUT_RUN', run)
        runs.append([])
        result = engine.replay_bag(ROOT / 'bags' / 'healthy', tmp_path / str(run), report=False)
        assert result.ok and result.predictions > 0
        bags[run] = Path(result.output_bag)
    one, many = bags.values()
    names = sorted(p.name for p in one.iterdir())
    assert names == sorted(p.name for p in many.iterdir()) and len(names) == 2
    for name in names:
        assert (one / name).read_bytes() == (many / name).read_bytes()
    flushes, long_runs = runs
    assert len(flushes) > 10 * len(long_runs)
    assert max(flushes) < OFFLINE_CHUNK_SIZE < max(long_runs) // 2  # chunks close inside runs


# --------------------------------------------------------------------------
# Opening a bag of this package's own definitions


def _deserialized(reader):
    """The first message of each connection, deserialized: {topic: repr}."""
    out = {}
    for connection, _, raw in reader.messages():
        if connection.topic not in out:
            out[connection.topic] = repr(reader.deserialize(raw, connection.msgtype))
    return out


def test_an_own_bag_opens_without_its_type_store_and_reads_alike():
    """A bag this package wrote opens without parsing and registering its definitions; its
    first deserialize makes the store as rosbags' AnyReader does: the same messages, types
    and digests as AnyReader.
    """
    from acbb_ros.bag.reader import BagSource, OwnTypesReader

    bag = ROOT / 'bags' / 'healthy'
    with AnyReader([bag]) as plain:
        expected = _deserialized(plain)
        store = plain.typestore
        msgtypes = {c.msgtype for c in plain.connections}
        digests = {t: store.hash_rihs01(t) for t in msgtypes}
    with BagSource(bag) as source:
        reader = source.reader
        assert isinstance(reader, OwnTypesReader) and reader._deferred
        assert len(reader.connections) == 3
        assert _deserialized(reader) == expected and len(expected) == 3
        assert not reader._deferred
        assert {t: reader.typestore.hash_rihs01(t) for t in msgtypes} == digests
        assert all(reader.typestore.fielddefs[t] == store.fielddefs[t] for t in msgtypes)


def test_another_definition_opens_as_rosbags_opens_it(tmp_path):
    """A digest this package would not write (here a wrong one): rosbags' own open, which
    refuses it at once, as AnyReader does; a definition text of another writer: read alike.
    """
    from rosbags.highlevel import AnyReaderError

    from acbb_ros.bag.reader import OwnTypesReader

    right = TopicSpec.from_type('/speed', 'std_msgs/msg/Float64')
    cases = {
        'digest': TopicSpec('/speed', right.type, right.message_definition, 'RIHS01_' + '0' * 64),
        'text': TopicSpec(
            '/speed',
            right.type,
            '# a comment\n' + right.message_definition,
            right.type_description_hash,
        ),
    }
    for name, spec in cases.items():
        with BagRecorder(tmp_path / name, {'/speed': spec}) as rec:
            rec.write('/speed', b'\x00\x01\x00\x00' + np.float64(2.5).tobytes(), T0)
    for reader_type in (AnyReader, OwnTypesReader):
        with pytest.raises(AnyReaderError, match='hash mismatch'):
            reader_type([tmp_path / 'digest']).open()
        with reader_type([tmp_path / 'text']) as reader:
            assert not getattr(reader, '_deferred', False)
            assert [
                reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()
            ] == [2.5]


def test_the_inputs_history_is_kept_for_the_report_only(tmp_path, monkeypatch):
    """The report's input figure reads the replayer's history; a replay without it keeps none.

    Both replays give the same result and the same output records.
    """
    from acbb_ros.replay import engine

    replayers = []
    run = engine._run

    def spy(*args, **kwargs):
        out = run(*args, **kwargs)
        replayers.append(out.replayer)
        return out

    monkeypatch.setattr(engine, '_run', spy)
    monkeypatch.setattr(engine, 'write_report', lambda result, replayer: [])
    bag = ROOT / 'bags' / 'healthy'
    results = [
        engine.replay_bag(bag, tmp_path / 'report', report=True),
        engine.replay_bag(bag, tmp_path / 'none', report=False),
    ]
    kept, dropped = (r.history for r in replayers)
    with_report, without = results
    accepted = with_report.messages['speed'] - with_report.rejected['speed']
    (speed_ns, speeds), (load_ns, wrenches) = kept['speed'], kept['load']
    assert accepted > 0 and len(speed_ns) == len(speeds) == accepted
    assert len(load_ns) == len(wrenches) // 6 == with_report.messages['load'] > 0
    assert speed_ns == sorted(speed_ns) and load_ns == sorted(load_ns)
    assert all(type(x) is float for x in speeds + wrenches)  # numbers, not objects per message
    assert dropped == {'speed': ([], []), 'load': ([], [])}
    plain = ('timing', 'elapsed_s', 'out_dir', 'output_bag', 'name', 'files')
    assert {k: v for k, v in vars(with_report).items() if k not in plain} == {
        k: v for k, v in vars(without).items() if k not in plain
    }
    assert _output_records(with_report.output_bag) == _output_records(without.output_bag)
