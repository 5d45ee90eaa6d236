"""
``acbb replay``: the bearing monitor over recorded bags, offline, as fast as the CPU allows.

The live node (:mod:`acbb_ros.node`) is a thin ROS layer over
:class:`acbb_ros.monitor.MonitorCore`; this module drives the same core from
a rosbag2 bag instead of DDS:

* **Input.** A rosbag2 bag (MCAP or sqlite3 storage; a folder with
  ``metadata.yaml``, or a bare ``.mcap`` / ``.db3`` file) read with rosbags'
  ``AnyReader``. The input topics are ``speed``, ``load`` and ``vibration``
  (vibration optional) in the bag's root namespace or in the one namespace
  that holds them (detected; :func:`find_inputs`). A damaged MCAP bag is
  copied into a temporary clean bag first and replayed from there, and the
  result says what was wrong: a file cut short or never closed by
  :func:`acbb_ros.recording.salvage` (every record before the damage); a
  closed file with a bad chunk by :func:`recover_indexed_mcap` (every intact
  chunk, through the file's index).
* **Clock.** Bag time. Messages are fed in log-time order, each with its log
  time as the receipt time. In ``cycle_trigger: load`` (the replay default)
  every accepted load is solved at its header stamp, exactly as the live node
  does in that mode, so the predictions of a replay equal those of a live run
  on the same inputs (to solver tolerance: the warm start may differ). In
  ``timer`` mode a cycle runs every ``1 / rate_hz`` of bag time. The
  signature and diagnosis jobs, which the node runs in a worker thread, run
  inline right after the cycle that makes them due.
* **Batches.** A cycle's inputs (load, speed, cage angle) do not depend on
  earlier solutions, so the replay begins cycles as their messages come
  (:meth:`~acbb_ros.monitor.MonitorCore.begin_cycle`), solves up to
  :data:`BATCH_STEPS` of them in one ``model.solve_batch`` and finishes them
  in order. A batch ends early wherever something depends on the solutions:
  before a signature or diagnosis job would run, before diagnostics are
  written, before a cycle that cannot be solved, and at the end. Output
  messages are buffered so that the output bag holds everything in the
  order an unbatched replay writes it; ``--no-batch`` solves each cycle on
  its own (``MonitorCore.cycle``, as live). The two agree to solver
  tolerance (each batch warm-starts from the solution before it).
* **Output** (one folder per bag): ``bag/``, a rosbag2 MCAP bag with the
  inputs and every prediction, signature, fault and diagnostics message on
  the topics and types the live node uses, in the inputs' namespace
  (:data:`OUTPUT_TYPES`; outputs stamped with their cycle time); a report
  (``summary.md``, ``summary.json``, ``inputs.png``, ``sweep.png``,
  ``envelope.png``).
* ``--publish`` plays the input topics into a live ROS graph instead
  (rclpy, real time x ``--rate``): the only part that imports rclpy.

:func:`synthesize_rig_bag` writes input bags from the simulated rig's signal
code (no ROS, deterministic): ``tools/make-sample-bags``, the tests and the
benchmark use it.

Stamps and log times are integer nanoseconds, SI inside, rpm only in the
report's text and plots.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import shutil
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable, Mapping, Optional

import numpy as np

from .errors import AcbbError, ConfigError
from .monitor import (DEFAULTS, DEFECT_KEYS, FAULT_LEVELS, SETTINGS, CycleResult, MonitorCore, defect_settings,
                      status_texts)

EXIT_OK, EXIT_FAILED = 0, 1
RPM = 2 * math.pi / 60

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
#: The replay's default trigger: 'load' reproduces a live node run in load mode.
DEFAULT_TRIGGER = 'load'
#: Most cycles solved in one batch (model.solve_batch). A single warm solve
#: costs ~0.5-1 ms, nearly all of it Python overhead of the ~100 numpy calls
#: per Newton iteration; batched, that overhead is shared, and past ~100
#: steps a step costs ~0.05 ms. In practice batches end earlier, before the
#: next diagnosis (once per diagnosis.period_s, 1 s) or signature; the cap
#: only bounds the memory of long stretches without either (~20 kB a step).
BATCH_STEPS = 256
#: Chunk size of the output bag [bytes]: written offline, so no crash safety
#: is needed; 1 MiB chunks compress well and keep the index small.
OUTPUT_CHUNK_SIZE = 1 << 20
#: Progress is reported every this many messages (cheap: one division).
PROGRESS_EVERY = 256
#: The progress bar appears only once a bag has run this long [s]: short
#: bags finish before a bar would be readable.
PROGRESS_DELAY_S = 1.0
#: Redraw the bar at most this often [s].
PROGRESS_REDRAW_S = 0.2
#: Rejection reasons kept as examples for the report (the counts are complete).
MAX_REJECTION_EXAMPLES = 5
#: Cage-angle steps of the report's sweep over one defect passage: 0.2 deg
#: steps for 16 balls over two ball pitches.
REPORT_SWEEP_STEPS = 226
#: Ball whose passage the report's sweep plots (1-based; plot_sweep's default).
REPORT_BALL = 3
#: First stamp of the sample bags [ns]: 2026-01-01T00:00:00Z, fixed so that
#: regenerated bags are byte-identical.
SAMPLE_EPOCH_NS = 1_767_225_600_000_000_000
#: --publish: how long to wait for subscribers before playing [s], and the
#: publishers' history depth (a second of vibration blocks at 20 kHz / 1000).
DEFAULT_PUBLISH_WAIT_S = 5.0
PUBLISH_QOS_DEPTH = 100


class ReplayError(AcbbError):
    """A bag cannot be replayed: missing, unreadable, without the inputs, or with wrong types."""


# --------------------------------------------------------------------------
# Message encoding (rosbags type store; no rclpy)

@functools.lru_cache(maxsize=1)
def typestore():
    """The rosbags type store of ROS 2 Jazzy, loaded once."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _stamp(ts, stamp_ns):
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return ts.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def _header(ts, stamp_ns, frame_id):
    return ts.types['std_msgs/msg/Header'](stamp=_stamp(ts, stamp_ns), frame_id=frame_id)


def serialize_joint_state(stamp_ns, frame_id, names, values):
    """CDR bytes of a ``sensor_msgs/JointState`` holding ``values`` in ``position`` (the slow, general way)."""
    ts = typestore()
    msg = ts.types['sensor_msgs/msg/JointState'](
        header=_header(ts, stamp_ns, frame_id), name=list(names),
        position=np.asarray(values, dtype=np.float64), velocity=np.zeros(0), effort=np.zeros(0))
    return ts.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


class JointStateEncoder:
    """
    CDR bytes of JointStates whose frame and names never change: only the stamp and the values do.

    A replay writes three such messages per cycle with the same 96 + 25 + 5
    names each time; serializing the names again costs ~80 us a message. The
    bytes are a template made once by the general serializer, with the
    stamp (bytes 4..12) and the ``position`` doubles replaced. The layout is
    checked against the general serializer at construction (falling back to
    it if the check fails), and the test suite compares the two.
    """

    def __init__(self, frame_id, names):
        self.frame_id, self.names = frame_id, tuple(names)
        n = len(self.names)
        template = serialize_joint_state(0, frame_id, self.names, np.zeros(n))
        # After position: two empty sequences (velocity, effort), a uint32 count each.
        end = len(template) - 8
        self._head, self._middle, self._tail = template[:4], template[12:end - 8 * n], template[end:]
        self._count = n
        probe = np.linspace(-1.5, 2.5, n)
        self.fast = self._encode(1_234_567_891_011, probe) == serialize_joint_state(
            1_234_567_891_011, frame_id, self.names, probe)

    def _encode(self, stamp_ns, values):
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return b''.join((self._head, struct.pack('<iI', sec, nanosec), self._middle,
                         np.asarray(values, dtype='<f8').tobytes(), self._tail))

    def encode(self, stamp_ns, values):
        if len(values) != self._count:
            raise ValueError(f'expected {self._count} values, got {len(values)}')
        if self.fast:
            return self._encode(stamp_ns, values)
        return serialize_joint_state(stamp_ns, self.frame_id, self.names, values)


def serialize_diagnostics(stamp_ns, statuses):
    """CDR bytes of a ``diagnostic_msgs/DiagnosticArray``; ``statuses``: (level, name, message, hardware_id, [(key, text)])."""
    ts = typestore()
    status = ts.types['diagnostic_msgs/msg/DiagnosticStatus']
    key_value = ts.types['diagnostic_msgs/msg/KeyValue']
    msg = ts.types['diagnostic_msgs/msg/DiagnosticArray'](
        header=_header(ts, stamp_ns, ''),
        status=[status(level=int(level), name=name, message=message, hardware_id=hardware,
                       values=[key_value(key=k, value=v) for k, v in values])
                for level, name, message, hardware, values in statuses])
    return ts.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray')


# --------------------------------------------------------------------------
# Finding the input topics

@dataclasses.dataclass(frozen=True)
class InputTopics:
    """The input topics of one bag."""

    namespace: str          #: '' (root) or e.g. '/rig/bearing'; the outputs go there too
    topics: dict            #: role -> absolute topic name (no 'vibration' key when there is none)
    types: dict             #: role -> message type


def _normalise_namespace(namespace):
    text = '/' + namespace.strip().strip('/')
    return '' if text == '/' else text


def _parent(topic):
    return topic.rsplit('/', 1)[0]


def find_inputs(available: Mapping[str, Optional[str]], requested: Mapping[str, str] = None,
                namespace: Optional[str] = None) -> InputTopics:
    """
    Pick the input topics of a bag and check their types.

    Parameters
    ----------
    available : mapping
        Topic name -> message type of every topic in the bag (None when a
        topic has several types).
    requested : mapping, optional
        Role ('speed', 'load', 'vibration') -> topic name. An absolute name
        is taken as is; a relative one (the default is the role itself) is
        looked up in ``namespace``, or in the one namespace of the bag that
        holds the relative speed and load names.
    namespace : str, optional
        Namespace to look relative names up in ('' or '/' for the root).

    Raises
    ------
    ReplayError
        No namespace has the inputs, several do (and none was chosen), a
        chosen topic is missing, or a topic's type is not one the role can
        be read from.

    """
    names = {role: role for role in INPUT_ROLES}
    unknown = sorted(set(requested or {}) - set(INPUT_ROLES))
    if unknown:
        raise ReplayError(f'--topics: unknown role {unknown[0]!r} (roles: {", ".join(INPUT_ROLES)})')
    names.update({role: name.strip() for role, name in (requested or {}).items()})
    for role, name in names.items():
        if not name.strip('/'):
            raise ReplayError(f'--topics: empty topic name for {role}')
    listing = ', '.join(f'{t} ({m})' for t, m in sorted(available.items())) or 'none'
    if namespace is not None:
        ns = _normalise_namespace(namespace)
    elif names['load'].startswith('/'):
        ns = _parent(names['load'])
    elif names['speed'].startswith('/'):
        ns = _parent(names['speed'])
    else:
        found = None
        for role in REQUIRED_ROLES:
            name = names[role]
            here = {topic[:-len(name) - 1] for topic in available
                    if topic == '/' + name or topic.endswith('/' + name)}
            found = here if found is None else found & here
        if not found:
            raise ReplayError(f'no namespace holds both {names["speed"]!r} and {names["load"]!r} topics '
                              f'(topics in the bag: {listing}); name them with --topics')
        if len(found) > 1:
            choices = ', '.join(n or '/' for n in sorted(found))
            raise ReplayError(f'the bag holds the inputs in several namespaces: {choices}; pick one with '
                              f'--namespace NS or --topics speed=NS/{names["speed"]},load=NS/{names["load"]},'
                              f'vibration=NS/{names["vibration"]}')
        ns = found.pop()
    topics, types = {}, {}
    for role in INPUT_ROLES:
        name = names[role]
        topic = name if name.startswith('/') else f'{ns}/{name}'
        if topic not in available:
            if role == 'vibration' and role not in (requested or {}):
                continue                    # optional: predictions only
            raise ReplayError(f'{role} topic {topic} is not in the bag (topics in the bag: {listing})')
        msgtype = available[topic]
        if msgtype not in INPUT_TYPES[role]:
            known = msgtype is not None and msgtype in typestore().types
            what = ('several types' if msgtype is None else
                    f'type {msgtype}' + ('' if known else ', a type unknown to ROS 2 Jazzy\'s standard messages'))
            raise ReplayError(f'{role} topic {topic} has {what}; {role} is read from '
                              f'{" or ".join(INPUT_TYPES[role])} (choose the topic with --topics {role}=NAME)')
        topics[role], types[role] = topic, msgtype
    return InputTopics(ns, topics, types)


def parse_topics_option(text):
    """``speed=NAME,load=NAME,vibration=NAME`` (any subset) -> {role: name}."""
    result = {}
    for item in filter(None, (part.strip() for part in (text or '').split(','))):
        role, sep, name = item.partition('=')
        if not sep or not role.strip() or not name.strip():
            raise ReplayError(f'--topics: expected ROLE=NAME, got {item!r}')
        result[role.strip()] = name.strip()
    return result


# --------------------------------------------------------------------------
# Opening a bag, salvaging a damaged one

def _mcap_files(path):
    if path.is_file():
        return [path] if path.suffix == '.mcap' else []
    return sorted(path.glob('*.mcap'))


def _unlisted_segments(path):
    """MCAP files of a bag folder that metadata.yaml does not list (a killed recording's last segment)."""
    import yaml
    meta = path / 'metadata.yaml'
    if not path.is_dir() or not meta.is_file():
        return []
    try:
        info = yaml.safe_load(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        listed = {Path(p).name for p in info.get('relative_file_paths') or ()}
    except Exception:           # noqa: BLE001 - a bad metadata.yaml is rosbags' error to report
        return []
    return [p for p in _mcap_files(path) if p.name not in listed]


@dataclasses.dataclass(frozen=True)
class _Recovery:
    messages: int                   #: messages recovered into the clean copy
    findings: tuple                 #: what is damaged, one text per finding
    first_ns: int
    last_ns: int
    where: str                      #: 'before the damage' or 'outside the damaged chunks'


def _salvage_sequential(path, target, problem, on_error):
    """:func:`acbb_ros.recording.salvage` (stream reader: everything up to the first damage)."""
    from .recording import RecordingError, salvage
    try:
        report = salvage(path, target)
    except (RecordingError, OSError) as exc:
        on_error()
        raise ReplayError(f'{path}: cannot read the bag ({problem}), and salvage failed: {exc}') from exc
    findings = [f'{seg.path.name}: {seg.problem}' for seg in report.segments if not seg.complete]
    findings += [f'{seg.path.name}: {seg.bytes_discarded} damaged bytes skipped' for seg in report.segments
                 if seg.complete and seg.bytes_discarded]
    if not findings and _unlisted_segments(path):
        findings = [problem]
    first = report.first_log_time_ns or 0
    return _Recovery(report.message_count, tuple(findings), first, report.last_log_time_ns or first,
                     'before the damage')


def recover_indexed_mcap(path, target):
    """
    Copy every intact chunk of closed MCAP files (footer and index present) into a clean bag at ``target``.

    rosbags reads all chunks of a file together, so one chunk that fails its
    CRC or does not decompress makes the whole file unreadable; here each
    chunk is read on its own through the file's chunk index, with the
    schemas and channels of the summary section, and a bad one is skipped.
    Returns None when a file has no usable index (then only a sequential
    salvage can help).
    """
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    from .recording import BagRecorder, TopicSpec
    files = _mcap_files(Path(path))
    summaries = []
    for file in files:
        try:
            with open(file, 'rb') as stream:
                summary = make_reader(stream).get_summary()
        except Exception:               # noqa: BLE001 - a damaged summary: no index to go by
            return None
        if summary is None or not summary.chunk_indexes:
            return None
        summaries.append(summary)
    recorder = BagRecorder(target, {}, chunk_size=OUTPUT_CHUNK_SIZE, flush_interval_s=None, background_flush=False)
    findings, count, first, last = [], 0, None, None
    try:
        for file, summary in zip(files, summaries):
            with open(file, 'rb') as stream:
                for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                    try:
                        stream.seek(index.chunk_start_offset + 1 + 8)       # opcode, record length
                        records = breakup_chunk(Chunk.read(ReadDataStream(stream)), validate_crc=True)
                    except Exception as exc:    # noqa: BLE001 - CRC, codec or framing: skip this chunk
                        span = (index.message_end_time - index.message_start_time) * 1e-9
                        findings.append(f'{file.name}: chunk at byte {index.chunk_start_offset} ({span:.2f} s of '
                                        f'messages) damaged ({type(exc).__name__}: {exc}), skipped')
                        continue
                    for record in records:
                        if not isinstance(record, Message):
                            continue
                        channel = summary.channels.get(record.channel_id)
                        schema = summary.schemas.get(channel.schema_id) if channel is not None else None
                        if schema is None:
                            continue
                        if channel.topic not in recorder.topics:
                            recorder.add_topic(TopicSpec(channel.topic, schema.name,
                                                         schema.data.decode('utf-8', errors='replace')))
                        recorder.write(channel.topic, record.data, record.log_time, record.publish_time)
                        count += 1
                        first = record.log_time if first is None else min(first, record.log_time)
                        last = record.log_time if last is None else max(last, record.log_time)
    finally:
        recorder.close()
    return _Recovery(count, tuple(findings), first or 0, last or first or 0, 'outside the damaged chunks')


class BagSource:
    """
    An open input bag: rosbags' AnyReader on the bag, or on a salvaged copy of a damaged one.

    Attributes
    ----------
    damage : str
        What is wrong with the bag ('' when it is intact); then the reader
        holds every message that could be recovered.
    storage : str
        'mcap' or 'sqlite3'.

    """

    def __init__(self, path):
        self.path = Path(path)
        self.damage = ''
        self._temporary = None
        self.reader = None
        if not self.path.exists():
            raise ReplayError(f'{self.path}: no such bag (file or folder)')
        self.storage = 'mcap' if _mcap_files(self.path) else 'sqlite3'

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def open(self):
        from rosbags.highlevel import AnyReader
        unlisted = _unlisted_segments(self.path)
        problem = None
        if not unlisted:
            try:
                self.reader = AnyReader([self.path], default_typestore=typestore())
                self.reader.open()
                return
            except Exception as exc:       # noqa: BLE001 - rosbags raises many kinds; judged below
                self.reader = None
                problem = f'{type(exc).__name__}: {exc}' if not str(exc) else str(exc)
        else:
            problem = f'{", ".join(p.name for p in unlisted)} not listed in metadata.yaml (a killed recording)'
        if self.storage != 'mcap':
            raise ReplayError(f'{self.path}: cannot read the bag: {problem}')
        self._open_salvaged(problem)

    @property
    def salvaged(self):
        """True when the reader reads a salvaged copy."""
        return self._temporary is not None

    def salvage(self, problem):
        """Read a salvaged copy from now on (after ``problem`` showed while reading the bag itself)."""
        if self.reader is not None:
            self.reader.close()
            self.reader = None
        self._open_salvaged(problem)

    def _open_salvaged(self, problem):
        from rosbags.highlevel import AnyReader
        self._temporary = Path(tempfile.mkdtemp(prefix='acbb-replay-salvage-'))
        target = self._temporary / 'bag'
        recovery = None
        if not _unlisted_segments(self.path):
            # Closed files keep their index: read chunk by chunk, skipping bad chunks.
            recovery = recover_indexed_mcap(self.path, target)
            if recovery is None:
                shutil.rmtree(target, ignore_errors=True)
        if recovery is None:
            # No index (cut short, never closed): read the records in sequence up to the damage.
            recovery = _salvage_sequential(self.path, target, problem, self.close)
        if not recovery.findings:
            self.close()
            raise ReplayError(f'{self.path}: cannot read the bag: {problem}')
        findings = '; '.join(recovery.findings)
        if recovery.messages == 0:
            self.close()
            raise ReplayError(f'{self.path}: damaged ({findings}); no message could be recovered')
        self.damage = (f'damaged bag ({findings}); replayed the {recovery.messages} messages readable '
                       f'{recovery.where}, {(recovery.last_ns - recovery.first_ns) * 1e-9:.2f} s')
        try:
            self.reader = AnyReader([target], default_typestore=typestore())
            self.reader.open()
        except Exception as exc:           # noqa: BLE001
            self.close()
            raise ReplayError(f'{self.path}: {self.damage}, but the recovered copy cannot be read: {exc}') from exc

    def close(self):
        if self.reader is not None:
            try:
                self.reader.close()
            except Exception:              # noqa: BLE001 - closing a half-open reader
                pass
            self.reader = None
        if self._temporary is not None:
            shutil.rmtree(self._temporary, ignore_errors=True)
            self._temporary = None

    def available(self):
        """{topic: type or None (several types)} of the bag."""
        out = {}
        for connection in self.reader.connections:
            previous = out.get(connection.topic, connection.msgtype)
            out[connection.topic] = connection.msgtype if previous == connection.msgtype else None
        return out


# --------------------------------------------------------------------------
# Settings from the command line (the node's names and validator)

_SETTING_DEFAULTS = {name: default for name, default, *_ in SETTINGS}
_MODEL_OPTIONS = {name.split('.', 1)[1]: name for name in _SETTING_DEFAULTS if name.startswith('model.')}
#: Node-only parameters a params file may hold; the replay ignores them.
_NODE_ONLY_PREFIXES = ('recording.', 'use_sim_time', 'qos_overrides.')


def _parse_value(name, text):
    default = _SETTING_DEFAULTS[name]
    if isinstance(default, bool):
        lowered = text.strip().lower()
        if lowered in ('true', '1', 'yes', 'on'):
            return True
        if lowered in ('false', '0', 'no', 'off'):
            return False
        raise ConfigError(name, f'expected true or false, got {text!r}')
    try:
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
    except ValueError:
        raise ConfigError(name, f'expected a{"n integer" if isinstance(default, int) else " number"}, '
                                f'got {text!r}') from None
    return text


def _setting_name(key):
    if key in _SETTING_DEFAULTS:
        return key
    if key in _MODEL_OPTIONS:
        return _MODEL_OPTIONS[key]
    import difflib
    close = difflib.get_close_matches(key, list(_SETTING_DEFAULTS) + list(_MODEL_OPTIONS), n=1)
    raise ConfigError('--option', f'unknown setting {key!r}' + (f' (did you mean {close[0]!r}?)' if close else ''))


def _flatten(mapping, prefix=''):
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            yield from _flatten(value, name + '.')
        else:
            yield name, value


def settings_from_params_file(path):
    """Monitor settings from a node parameters file (``config/monitor.yaml`` form)."""
    from .bearing import read_yaml
    data = read_yaml(path)
    if not isinstance(data, dict) or len(data) != 1 or not isinstance(next(iter(data.values())), dict) \
            or 'ros__parameters' not in next(iter(data.values())):
        raise ConfigError(str(path), 'expected one top key (node name or /**) with ros__parameters')
    parameters = next(iter(data.values()))['ros__parameters'] or {}
    out = {}
    for name, value in _flatten(parameters):
        if name.startswith(_NODE_ONLY_PREFIXES):
            continue
        if name not in _SETTING_DEFAULTS:
            raise ConfigError(name, f'unknown parameter in {path}')
        default = _SETTING_DEFAULTS[name]
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        out[name] = value
    return out


def replay_settings(*, params_file=None, bearing=None, defect=None, vibration_rate=None, options=()):
    """The monitor settings of a replay: defaults, then the file, then the options; validated."""
    values = {'cycle_trigger': DEFAULT_TRIGGER}
    if params_file:
        values.update(settings_from_params_file(params_file))
    if bearing:
        values['bearing'] = bearing
    if defect:
        from .defect import defect_to_mapping, load_defect
        try:
            loaded = load_defect(defect)      # validated: every key present, known and possible
        except ConfigError as exc:
            raise ConfigError('--defect', str(exc)) from exc
        values.update(defect_settings(defect_to_mapping(loaded)))
        values['defect_enabled'] = True
    if vibration_rate is not None:
        values['vibration_sample_rate_hz'] = float(vibration_rate)
    for item in options:
        key, sep, text = item.partition('=')
        if not sep or not key.strip():
            raise ConfigError('--option', f'expected KEY=VALUE, got {item!r}')
        name = _setting_name(key.strip())
        values[name] = _parse_value(name, text.strip())
    MonitorCore(values)       # validates everything (ConfigError naming the setting)
    return values


# --------------------------------------------------------------------------
# The replay of one bag

@dataclasses.dataclass(frozen=True)
class ReplayResult:
    """What the replay of one bag did (plain data: it crosses process boundaries)."""

    bag: str
    name: str
    out_dir: str = ''
    output_bag: str = ''
    error: str = ''                 #: why the bag could not be replayed at all ('' if it was)
    damage: str = ''                #: what is wrong with a bag that was replayed in part
    storage: str = ''
    namespace: str = ''
    topics: dict = dataclasses.field(default_factory=dict)        #: role -> topic
    start_ns: int = 0
    duration_s: float = 0.0         #: log-time span of the inputs replayed [s]
    elapsed_s: float = 0.0          #: wall time of the replay, report excluded [s]
    messages: dict = dataclasses.field(default_factory=dict)      #: role -> messages replayed
    ignored_messages: int = 0       #: messages of other topics (e.g. recorded outputs) not replayed
    cycles: int = 0
    predictions: int = 0
    failures: int = 0
    rejected: dict = dataclasses.field(default_factory=dict)      #: role -> rejected messages
    rejection_examples: tuple = ()
    signatures: int = 0
    diagnoses: tuple = ()           #: per diagnosed window: dict (see _diagnosis_row)
    job_failures: dict = dataclasses.field(default_factory=dict)  #: kind -> [count, first message]
    verdict: dict = None
    timing: dict = dataclasses.field(default_factory=dict)        #: part -> seconds
    batches: int = 0                #: batched solves of the solvable cycles (0: each solved on its own)
    settings: dict = dataclasses.field(default_factory=dict)
    files: tuple = ()

    @property
    def speedup(self):
        """Bag time replayed per wall second [-]."""
        return self.duration_s / self.elapsed_s if self.elapsed_s > 0 else math.nan

    @property
    def ok(self):
        return not self.error and not self.damage


def _diagnosis_row(t_s, d):
    def deg(x):
        return None if x is None else math.degrees(x)
    return {'time_s': t_s, 'level': d.level, 'assessed': bool(d.assessed), 'indicator': float(d.indicator),
            'predicted_frequency_hz': d.predicted_frequency, 'matched_frequency_hz': d.matched_frequency,
            'frequency_error': d.frequency_error, 'harmonics_found': int(d.harmonics_found),
            'harmonics': len(d.harmonic_ratios), 'size_estimate_deg': deg(d.size_estimate),
            'size_uncertainty_deg': deg(d.size_uncertainty), 'message': d.message}


def verdict_of(rows):
    """
    One verdict over the diagnosed windows: the level most of them have.

    A tie goes to the worse level. The details (indicator, frequencies,
    size) are those of the latest window at that level. None without an
    assessed window.
    """
    assessed = [r for r in rows if r['assessed']]
    if not assessed:
        return None
    counts = {level: sum(r['level'] == level for r in assessed) for level in FAULT_LEVELS}
    level = max(FAULT_LEVELS, key=lambda lv: (counts[lv], FAULT_LEVELS[lv]))
    latest = [r for r in assessed if r['level'] == level][-1]
    return dict(latest, counts=counts, windows=len(assessed), max_indicator=max(r['indicator'] for r in assessed))


@dataclasses.dataclass(frozen=True)
class _DeferredDiagnostics:
    """A diagnostics message due while cycles were pending: what it reports that they cannot change."""

    time_ns: int
    inputs: object          #: MonitorCore.status_inputs at time_ns
    messages: int           #: input messages replayed by then


class _Replayer:
    """The per-bag state of a replay: the core, the output bag, the counters, the report data."""

    def __init__(self, source, inputs, settings, out_dir, batch_steps=BATCH_STEPS):
        from .recording import BagRecorder, TopicSpec
        self.source, self.inputs, self.settings = source, inputs, settings
        self.source_start = source.reader.start_time
        self.core = MonitorCore(settings)
        self.trigger = settings['cycle_trigger']
        self.frame = settings['frame_id']
        ns = inputs.namespace
        self.fqn = f'{ns}/{NODE_NAME}'
        self.out_topics = {name: name if name.startswith('/') else f'{ns}/{name}' for name in OUTPUT_TYPES}
        specs = {topic: TopicSpec.from_type(topic, inputs.types[role]) for role, topic in inputs.topics.items()}
        specs.update({self.out_topics[name]: TopicSpec.from_type(self.out_topics[name], msgtype)
                      for name, msgtype in OUTPUT_TYPES.items()})
        self.bag_dir = Path(out_dir) / 'bag'
        self.recorder = BagRecorder(self.bag_dir, specs, chunk_size=OUTPUT_CHUNK_SIZE, flush_interval_s=None,
                                    background_flush=False)
        self._encoders = {}
        self.messages = {role: 0 for role in inputs.topics}
        self.rejection_examples = []
        self.signatures = 0
        self.diagnoses = []
        self.latest_diagnosis = {}      # level -> Diagnosis (the report's envelope spectrum)
        self.job_failures = {}
        self.timing = {'read': 0.0, 'cycle': 0.0, 'signature': 0.0, 'diagnosis': 0.0, 'write': 0.0}
        self.cycle_time_s = math.nan
        self.history = {'speed': [], 'load': []}      # (t_ns, value(s)) for the report
        self.next_diagnostics_ns = None
        self.last_log_ns = None
        self.next_cycle_ns = None
        self.period_ns = int(round(1e9 / settings['rate_hz']))
        self.batch_steps = int(batch_steps)        # 0: every cycle solved on its own
        # Cycles begun and not yet solved: (PendingCycle, log time [ns], jobs due after it).
        self._pending = []
        # What is to be written once they are, in order: (topic, data, log_ns) of an input, None
        # for the next pending cycle's records, or a _DeferredDiagnostics.
        self._writes = []
        self.batches = 0

    # --- output ---------------------------------------------------------------
    def write_input(self, topic, data, log_ns):
        """Copy an input message to the output bag (after the records of any cycle still pending)."""
        if self._pending:
            self._writes.append((topic, data, log_ns))
        else:
            self.recorder.write(topic, data, log_ns)

    def _write_named(self, topic, stamp_ns, log_ns, names, values):
        key = (topic, tuple(names))
        encoder = self._encoders.get(key)
        if encoder is None:
            encoder = self._encoders[key] = JointStateEncoder(self.frame, names)
        self.recorder.write(self.out_topics[topic], encoder.encode(stamp_ns, values), log_ns)

    def _diagnostics(self, now_ns):
        """The diagnostics message at ``now_ns``: written now, or after the pending cycles are finished."""
        if self._pending:
            self._writes.append(_DeferredDiagnostics(now_ns, self.core.status_inputs(now_ns),
                                                     sum(self.messages.values())))
        else:
            self._write_diagnostics(now_ns)

    def _write_diagnostics(self, now_ns, inputs=None, messages=None):
        hardware = self.core.model.bearing.name
        rows = [(st.level, f'{self.fqn}: {st.suffix}', st.message, hardware, status_texts(st.values))
                for st in self.core.statuses(now_ns, self.cycle_time_s, inputs)]
        rows.append((0, f'{self.fqn}: replay', f'replaying {self.source.path.name}', hardware,
                     status_texts({'messages': sum(self.messages.values()) if messages is None else messages,
                                   'source': str(self.source.path)})))
        self.recorder.write(self.out_topics['/diagnostics'], serialize_diagnostics(now_ns, rows), now_ns)

    # --- the loop --------------------------------------------------------------
    def feed(self, role, msg, log_ns):
        """One input message at its log time [ns]."""
        core = self.core
        if self.trigger == 'timer':
            if self.next_cycle_ns is None:
                self.next_cycle_ns = log_ns + self.period_ns
            while self.next_cycle_ns < log_ns:           # messages logged at a cycle's time came first
                self._cycle(self.next_cycle_ns, self.next_cycle_ns)
                self.next_cycle_ns += self.period_ns
        if self.next_diagnostics_ns is None:
            self.next_diagnostics_ns = log_ns + DIAGNOSTICS_PERIOD_NS
        elif log_ns >= self.next_diagnostics_ns:
            self._diagnostics(log_ns)
            while self.next_diagnostics_ns <= log_ns:
                self.next_diagnostics_ns += DIAGNOSTICS_PERIOD_NS
        self.last_log_ns = log_ns
        self.messages[role] += 1
        if role == 'speed':
            problem = core.on_speed(float(msg.data), log_ns)
            self.history['speed'].append((log_ns, float(msg.data)))
        elif role == 'load':
            f, m = msg.wrench.force, msg.wrench.torque
            force, moment = (f.x, f.y, f.z), (m.x, m.y, m.z)
            stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            problem = core.on_load(msg.header.frame_id, force, moment, log_ns,
                                   stamp_ns if self.trigger == 'load' else None)
            self.history['load'].append((log_ns, force + moment[:2]))
            if problem is None and self.trigger == 'load':
                self._cycle(stamp_ns, log_ns)
        else:
            dims = msg.layout.dim
            problem = core.on_vibration(msg.data, dims[0].size if dims else None, log_ns)
        if problem and len(self.rejection_examples) < MAX_REJECTION_EXAMPLES:
            self.rejection_examples.append(f'{role} at {(log_ns - self.source_start) * 1e-9:.3f} s: {problem}')

    def finish(self):
        """Cycles still due in timer mode, and the final diagnostics, at the last message's time."""
        if self.last_log_ns is None:
            return
        if self.trigger == 'timer' and self.next_cycle_ns is not None:
            while self.next_cycle_ns <= self.last_log_ns:
                self._cycle(self.next_cycle_ns, self.next_cycle_ns)
                self.next_cycle_ns += self.period_ns
        self._diagnostics(self.last_log_ns)
        self.flush()

    def _cycle(self, now_ns, log_ns):
        """A cycle at ``now_ns``: begun now, solved now or with the next batch."""
        if not self.batch_steps:
            self._single_cycle(now_ns, log_ns)
            return
        core = self.core
        if self._pending and not core.would_solve(now_ns):
            self.flush()                    # an unsolvable cycle clears the latest solution: keep the order
        started = time.perf_counter()
        pending = core.begin_cycle(now_ns)
        if isinstance(pending, CycleResult):
            self.timing['cycle'] += time.perf_counter() - started
            return                          # nothing to solve, publish or start
        # A job would start after this cycle if it gives records: solve up to here first,
        # so that the job sees the inputs and solutions of this very cycle.
        due = core.signature_due() or core.diagnosis_due(now_ns)
        self._pending.append((pending, log_ns, due))
        self._writes.append(None)
        self.timing['cycle'] += time.perf_counter() - started
        if due or len(self._pending) >= self.batch_steps:
            self.flush()

    def flush(self):
        """Solve the pending cycles in one batch; finish them and write what waited for them, in order.

        A deferred diagnostics message comes after the cycles begun before it
        are finished and before the later ones are: it reports what an
        unbatched replay would have reported at its time.
        """
        if not self._pending:
            return
        pending, writes = self._pending, self._writes
        self._pending, self._writes = [], []
        core = self.core
        clock = time.perf_counter
        started = clock()
        cycles = [p for p, _, _ in pending]
        self.batches += 1
        batch = core.model.solve_batch([p.load for p in cycles], [p.speed for p in cycles],
                                       [p.cage_angle for p in cycles], initial=cycles[0].initial)
        solved = clock()
        self.cycle_time_s = (solved - started) / len(cycles)     # a cycle's share of the batch
        finishing = other = 0.0         # time finishing cycles, and writing diagnostics (not "write")
        result = None                   # of the latest cycle finished
        finished = iter(zip(pending, batch.steps()))
        for item in writes:
            if item is None:
                (p, log_ns, _), solution = next(finished)
                t0 = clock()
                result = core.finish_cycle(p, solution)
                finishing += clock() - t0
                if result.records is not None:
                    for topic, (names, values) in result.records.items():
                        self._write_named(topic, p.time_ns, log_ns, names, values)
            elif type(item) is tuple:
                self.recorder.write(*item)
            else:
                t0 = clock()
                self._write_diagnostics(item.time_ns, item.inputs, item.messages)
                other += clock() - t0
        self.timing['cycle'] += solved - started + finishing
        self.timing['write'] += clock() - solved - finishing - other
        last, log_ns, due = pending[-1]       # the cycle of `result`: every cycle has one None in writes
        if due and result.records is not None:
            self._jobs(last.time_ns, log_ns)

    def _single_cycle(self, now_ns, log_ns):
        started = time.perf_counter()
        result = self.core.cycle(now_ns)
        middle = time.perf_counter()
        self.timing['cycle'] += middle - started
        if result.solution is None:
            return
        self.cycle_time_s = middle - started
        if result.records is None:
            return                       # a failure: counted by the core, reported by its diagnostics
        for topic, (names, values) in result.records.items():
            self._write_named(topic, now_ns, log_ns, names, values)
        self.timing['write'] += time.perf_counter() - middle
        self._jobs(now_ns, log_ns)

    def _jobs(self, now_ns, log_ns):
        core = self.core
        for kind, topic in (('signature', 'signature'), ('diagnosis', 'fault')):
            started = time.perf_counter()
            try:
                work = core.signature_job() if kind == 'signature' else core.diagnosis_job(now_ns)
                if work is None:
                    continue
                record = (core.accept_signature if kind == 'signature' else core.accept_diagnosis)(*work())
            except Exception as exc:     # noqa: BLE001 - a failed job must not stop the replay (as live)
                entry = self.job_failures.setdefault(kind, [0, f'{type(exc).__name__}: {exc}'])
                entry[0] += 1
                continue
            finally:
                self.timing[kind] += time.perf_counter() - started
            if kind == 'signature':
                if record is None:
                    entry = self.job_failures.setdefault(kind, [0, 'signature sweep did not converge'])
                    entry[0] += 1
                    continue
                self.signatures += 1
            else:
                d = core.diagnosis
                self.diagnoses.append(_diagnosis_row((now_ns - self.source_start) * 1e-9, d))
                if d.assessed:
                    self.latest_diagnosis[d.level] = (d, now_ns)
            if record is not None:
                self._write_named(topic, now_ns, log_ns, *record)


def _output_name(path):
    path = Path(path)
    return path.stem if path.is_file() else path.name


def _prepare_out_dir(out_dir):
    """Create ``out_dir``, replacing an earlier replay's output there (never anything else)."""
    out_dir = Path(out_dir)
    if out_dir.exists():
        entries = {p.name for p in out_dir.iterdir()}
        ours = {'bag', 'summary.md', 'summary.json', 'inputs.png', 'sweep.png', 'envelope.png'}
        if entries - ours or ('bag' in entries and not (out_dir / 'bag' / 'metadata.yaml').exists()
                              and any((out_dir / 'bag').iterdir())):
            raise ReplayError(f'{out_dir} exists and is not the output of an earlier replay; choose another --out')
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    return out_dir


@dataclasses.dataclass
class _Run:
    replayer: object
    first: Optional[int]            #: log time of the first and last input replayed [ns]
    last: Optional[int]
    ignored: int                    #: messages of other topics
    read_error: str                 #: ' after 1.234 s: ReaderError: ...' when reading failed, else ''


def _run(source, inputs, values, out_dir, progress, batch_steps=BATCH_STEPS):
    """Feed every input message of ``source`` to a new :class:`_Replayer`; the output bag is closed on return."""
    reader = source.reader
    connections = [c for c in reader.connections if c.topic in inputs.topics.values()]
    role_of = {c.id: role for c in connections for role, t in inputs.topics.items() if c.topic == t}
    topic_of = {c.id: c.topic for c in connections}
    ignored = sum(c.msgcount for c in reader.connections if c.id not in role_of)
    replayer = _Replayer(source, inputs, values, out_dir, batch_steps)
    start, span = reader.start_time, max(reader.end_time - reader.start_time, 1)
    first = last = None
    read_error = ''
    count = 0
    try:
        deserialize = reader.deserialize
        write = replayer.write_input
        timing = replayer.timing
        iterator = reader.messages(connections=connections)
        while True:
            t0 = time.perf_counter()
            try:
                connection, log_ns, raw = next(iterator)
                msg = deserialize(raw, connection.msgtype)
            except StopIteration:
                break
            except Exception as exc:     # noqa: BLE001 - damage found while reading: keep what came before
                at = '' if last is None else f' after {(last - start) * 1e-9:.3f} s'
                read_error = f'{at}: {type(exc).__name__}: {exc}'
                break
            timing['read'] += time.perf_counter() - t0
            write(topic_of[connection.id], raw, log_ns)
            replayer.feed(role_of[connection.id], msg, log_ns)
            first = log_ns if first is None else first
            last = log_ns
            count += 1
            if progress is not None and count % PROGRESS_EVERY == 0:
                progress((log_ns - start) / span)
        replayer.finish()
    finally:
        replayer.recorder.close()
    return _Run(replayer, first, last, ignored, read_error)


def replay_bag(bag, out_dir, settings=None, *, topics=None, namespace=None, report=True,
               progress: Optional[Callable[[float], None]] = None, batch_steps=BATCH_STEPS) -> ReplayResult:
    """
    Replay one bag through the monitor core; write the output bag and the report into ``out_dir``.

    Parameters
    ----------
    bag : str or Path
        Bag folder, ``.mcap`` or ``.db3`` file.
    out_dir : str or Path
        Folder for ``bag/`` and the report (created; an earlier replay's
        output there is replaced).
    settings : dict, optional
        Monitor settings (:data:`acbb_ros.monitor.SETTINGS` names); missing
        ones take the replay defaults (``cycle_trigger: load``).
    topics, namespace
        Input topic choice, see :func:`find_inputs`.
    report : bool
        Also write the report files.
    progress : callable, optional
        Called with the fraction of the bag's time replayed, now and then.
    batch_steps : int
        Most cycles solved in one batch (default :data:`BATCH_STEPS`); 0
        solves every cycle on its own, as the live node does. Both give the
        same outputs to solver tolerance.

    Returns
    -------
    ReplayResult
        ``damage`` says what was wrong with a damaged bag that was replayed
        up to the damage.

    Raises
    ------
    ReplayError
        Nothing could be replayed (see :func:`find_inputs`, :class:`BagSource`).
    ConfigError
        Impossible settings.

    """
    values = {**DEFAULTS, 'cycle_trigger': DEFAULT_TRIGGER, **(settings or {})}
    MonitorCore(values)              # settings errors before any output is created
    if isinstance(batch_steps, bool) or not isinstance(batch_steps, int) or batch_steps < 0:
        raise ConfigError('batch_steps', f'must be a whole number >= 0, got {batch_steps!r}')
    started = time.perf_counter()
    with BagSource(bag) as source:
        inputs = find_inputs(source.available(), topics, namespace)
        out_dir = _prepare_out_dir(out_dir)
        run = _run(source, inputs, values, out_dir, progress, batch_steps)
        if run.read_error and source.storage == 'mcap' and not source.salvaged:
            # rosbags opened the bag but a chunk is bad (it decompresses chunks
            # ahead, so the error can come before any message): start again
            # from a salvaged copy, which skips what is damaged and keeps the rest.
            try:
                source.salvage(f'read error{run.read_error}')
            except ReplayError:
                pass                 # nothing better to be had: keep what was read before the error
            else:
                inputs = find_inputs(source.available(), topics, namespace)
                out_dir = _prepare_out_dir(out_dir)
                run = _run(source, inputs, values, out_dir, progress, batch_steps)
        replayer = run.replayer
        damage = '; '.join(filter(None, (source.damage, run.read_error and f'read error{run.read_error}')))
        elapsed = time.perf_counter() - started
        c = replayer.core.counters
        result = ReplayResult(
            bag=str(bag), name=Path(out_dir).name, out_dir=str(out_dir), output_bag=str(replayer.bag_dir),
            damage=damage, storage=source.storage, namespace=inputs.namespace or '/', topics=dict(inputs.topics),
            start_ns=int(replayer.source_start),
            duration_s=0.0 if run.first is None else (run.last - run.first) * 1e-9, elapsed_s=elapsed,
            messages=dict(replayer.messages), ignored_messages=int(run.ignored), cycles=c.cycles,
            predictions=c.predictions, failures=c.failures, rejected=dict(c.rejected),
            rejection_examples=tuple(replayer.rejection_examples), signatures=replayer.signatures,
            diagnoses=tuple(replayer.diagnoses), job_failures={k: list(v) for k, v in replayer.job_failures.items()},
            verdict=verdict_of(replayer.diagnoses), timing=dict(replayer.timing), batches=replayer.batches,
            settings=dict(values))
        if progress is not None:
            progress(1.0)
        if report:
            files = write_report(result, replayer)
            result = dataclasses.replace(result, files=tuple(files))
    return result


# --------------------------------------------------------------------------
# The report

def _fmt(value, spec='.1f', none='-'):
    return none if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, spec)


def verdict_lines(result):
    """The verdict as a few lines of text (also for the console)."""
    v = result.verdict
    s = result.settings
    if 'vibration' not in result.topics:
        return ['no vibration topic in the bag: predictions only, no fault diagnosis']
    if not s.get('diagnosis.enabled', True):
        return ['diagnosis disabled (diagnosis.enabled: false): no fault diagnosis']
    if 'diagnosis' in result.job_failures:
        count, first = result.job_failures['diagnosis']
        failed = [f'diagnosis failed {count} time{"s" if count != 1 else ""}: {first}']
    else:
        failed = []
    if v is None and failed and not result.diagnoses:
        return failed + ['no verdict: no window could be diagnosed']
    if v is None:
        reason = result.diagnoses[-1]['message'] if result.diagnoses else \
            f'no diagnosis (needs a full {s.get("diagnosis.window_s", 1.0):g} s vibration window with a prediction)'
        return failed + [f'not assessed: {reason}']
    counts = ', '.join(f'{v["counts"][level]} {level}' for level in ('fault', 'warn', 'ok'))
    lines = failed + [
        f'fault level: **{v["level"].upper()}** ({counts} of {v["windows"]} diagnosed windows)',
        f'indicator: {v["indicator"]:.2f} (latest {v["level"]} window; highest {v["max_indicator"]:.2f})',
        f'BPFO: matched {_fmt(v["matched_frequency_hz"], ".2f")} Hz, predicted '
        f'{_fmt(v["predicted_frequency_hz"], ".2f")} Hz'
        + ('' if v['frequency_error'] is None else f' ({v["frequency_error"] * 100:+.2f} %)'),
        f'harmonics found: {v["harmonics_found"]}/{v["harmonics"]}',
    ]
    if v['size_estimate_deg'] is not None:
        model = result.settings.get('defect.angular_length_deg') if result.settings.get('defect_enabled') else None
        lines.append(f'size estimate: {v["size_estimate_deg"]:.2f} deg +- {_fmt(v["size_uncertainty_deg"], ".2f")} deg'
                     + ('' if model is None else f' (the model\'s defect: {model:g} deg)'))
    elif v['level'] == 'fault':
        lines.append('size estimate: none (' + v['message'].split('no size: ')[-1] + ')')
    return lines


def summary_markdown(result):
    """``summary.md`` of one replay."""
    r = result
    rejected = sum(r.rejected.values())
    lines = [f'# Replay of `{r.bag}`', '']
    if r.damage:
        lines += [f'> **ERROR: {r.damage}**', '']
    lines += ['## Verdict', ''] + [f'- {line}' for line in verdict_lines(r)] + ['']
    lines += ['## Counts', '',
              '| what | count |', '|---|---|',
              f'| input messages | {", ".join(f"{k} {v}" for k, v in r.messages.items())} |',
              f'| other messages in the bag (not replayed) | {r.ignored_messages} |',
              f'| cycles | {r.cycles} |', f'| predictions | {r.predictions} |',
              f'| solver failures (no result) | {r.failures} |',
              f'| rejected inputs | {rejected} ({", ".join(f"{k} {v}" for k, v in r.rejected.items())}) |',
              f'| signatures | {r.signatures} |', f'| diagnosed windows | {len(r.diagnoses)} |']
    for kind, (count, first) in r.job_failures.items():
        lines.append(f'| {kind} failures | {count} (first: {first}) |')
    lines.append('')
    if r.rejection_examples:
        lines += ['Rejected inputs (first ones):', ''] + [f'- {text}' for text in r.rejection_examples] + ['']
    s = r.settings
    defect = ('none (healthy model)' if not s['defect_enabled'] else
              ', '.join(f'{k} {s[f"defect.{k}"]:g}' for k in DEFECT_KEYS))
    lines += ['## Bag and settings', '',
              f'- storage {r.storage}, {r.duration_s:.2f} s of inputs, namespace `{r.namespace}`',
              '- topics: ' + ', '.join(f'{role} `{topic}`' for role, topic in r.topics.items()),
              f'- bearing {s["bearing"]}, defect {defect}',
              f'- cycle trigger {s["cycle_trigger"]}' + (f' at {s["rate_hz"]:g} Hz' if s['cycle_trigger'] == 'timer'
                                                          else ' (each load solved at its stamp)'),
              f'- vibration sample rate {s["vibration_sample_rate_hz"]:g} Hz, diagnosis window '
              f'{s["diagnosis.window_s"]:g} s every {s["diagnosis.period_s"]:g} s',
              f'- output bag: `{r.output_bag}` (MCAP, the live node\'s topics and types)', '']
    t = r.timing
    lines += ['## Timing', '',
              f'{r.elapsed_s:.2f} s for {r.duration_s:.2f} s of bag: {r.speedup:.1f} x real time '
              f'(solve {t.get("cycle", 0):.2f} s, signature {t.get("signature", 0):.2f} s, diagnosis '
              f'{t.get("diagnosis", 0):.2f} s, read {t.get("read", 0):.2f} s, write {t.get("write", 0):.2f} s); '
              + (f'{r.predictions + r.failures} solved cycles in {r.batches} batched solves' if r.batches
                 else 'each cycle solved on its own (--no-batch)'), '']
    figures = [('inputs.png', 'speed, load and fault indicator over time'),
               ('sweep.png', 'the model over a defect passage at the median operating point'),
               ('envelope.png', 'envelope spectrum with the predicted BPFO harmonics and the peaks found')]
    present = [(f, text) for f, text in figures if (Path(r.out_dir) / f).exists()]
    if present:
        lines += ['## Figures', ''] + [f'![{text}]({f})' for f, text in present] + ['']
    return '\n'.join(lines)


def _median_operating_point(replayer):
    from .solver import Load
    speeds = np.array([v for _, v in replayer.history['speed']])
    loads = np.array([v for _, v in replayer.history['load']])
    if not len(speeds) or not len(loads):
        return None, None
    return float(np.median(speeds)), Load(*np.median(loads, axis=0))


def write_report(result, replayer):
    """Plots and ``summary.md`` / ``summary.json`` into the result's folder; returns the paths written."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out = Path(result.out_dir)
    files = []
    start = result.start_ns
    # Speed, load, fault indicator over time.
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True, constrained_layout=True)
    speed = np.array(replayer.history['speed']) if replayer.history['speed'] else np.zeros((0, 2))
    if len(speed):
        axes[0].plot((speed[:, 0] - start) * 1e-9, speed[:, 1] / RPM, lw=1)
    axes[0].set_ylabel('speed [rpm]')
    loads = replayer.history['load']
    if loads:
        t = (np.array([x for x, _ in loads]) - start) * 1e-9
        values = np.array([v for _, v in loads])
        for k, label in enumerate(('Fx', 'Fy', 'Fz')):
            axes[1].plot(t, values[:, k], lw=1, label=label)
        axes[1].legend(loc='best', fontsize=8)
    axes[1].set_ylabel('force [N]')
    if result.diagnoses:
        rows = result.diagnoses
        colours = {'ok': 'tab:green', 'warn': 'tab:orange', 'fault': 'tab:red'}
        axes[2].scatter([r['time_s'] for r in rows], [r['indicator'] for r in rows],
                        c=[colours[r['level']] for r in rows], zorder=3)
        axes[2].plot([r['time_s'] for r in rows], [r['indicator'] for r in rows], color='0.6', lw=1)
        try:
            from .diagnosis import DiagnosisConfig
            axes[2].axhline(DiagnosisConfig().threshold, color='tab:red', ls='--', lw=1, label='fault threshold')
            axes[2].legend(loc='best', fontsize=8)
        except Exception:           # noqa: BLE001 - the plot does without the line
            pass
    else:
        axes[2].text(0.5, 0.5, 'no diagnosis', ha='center', va='center', transform=axes[2].transAxes)
    axes[2].set_ylabel('fault indicator [-]')
    axes[2].set_xlabel('bag time [s]')
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f'{result.name}: inputs and diagnosis')
    fig.savefig(out / 'inputs.png', dpi=90)
    plt.close(fig)
    files.append(out / 'inputs.png')

    # The model over one defect passage at the median operating point.
    speed_value, load = _median_operating_point(replayer)
    if result.predictions and speed_value is not None:
        from .plotting import plot_sweep
        model = replayer.core.model
        pitch = 2 * math.pi / model.bearing.ball_count
        centre = (model.defect.center_azimuth - (REPORT_BALL - 1) * pitch) if model.defect is not None else 0.0
        cage = centre + np.linspace(-pitch, pitch, REPORT_SWEEP_STEPS)
        try:
            sweep = model.sweep(load, speed_value, cage)
            plot_sweep(sweep, out / 'sweep.png', ball=REPORT_BALL,
                       title=f'{result.name}: median operating point {abs(speed_value) / RPM:.0f} rpm, '
                             f'Fx {load.fx:.0f} N, Fy {load.fy:.0f} N, Fz {load.fz:.0f} N; shaded: over the defect')
            files.append(out / 'sweep.png')
        except Exception as exc:    # noqa: BLE001 - a report without this figure is still a report
            print(f'WARNING: {result.name}: no sweep figure: {exc}', file=sys.stderr)

    # Envelope spectrum of the verdict's window.
    v = result.verdict
    chosen = replayer.latest_diagnosis.get(v['level']) if v else None
    if chosen is not None:
        d, _ = chosen
        spectrum = getattr(d, 'spectrum', None)
        if spectrum is None:
            try:
                from .diagnosis import envelope_spectrum
                samples, _speeds = replayer.core.vibration.contents()
                spectrum = envelope_spectrum(samples, replayer.core.vibration.sample_rate, d.band)
            except Exception:       # noqa: BLE001
                spectrum = None
        if spectrum is not None:
            files.append(_plot_envelope(out / 'envelope.png', result.name, d, spectrum))

    (out / 'summary.json').write_text(json.dumps(_jsonable(dataclasses.asdict(result)), indent=1) + '\n',
                                      encoding='utf-8')
    files.append(out / 'summary.json')
    (out / 'summary.md').write_text(summary_markdown(result) + '\n', encoding='utf-8')
    files.append(out / 'summary.md')
    return [str(f) for f in files]


def _plot_envelope(path, name, d, spectrum):
    import matplotlib.pyplot as plt
    harmonics = len(d.harmonic_ratios)
    predicted = d.predicted_frequency
    top = (harmonics + 1.5) * predicted
    f = np.asarray(spectrum.frequency)
    a = np.asarray(spectrum.amplitude)
    keep = (f > 0) & (f <= top)
    fig, ax = plt.subplots(figsize=(11, 5), constrained_layout=True)
    ax.plot(f[keep], a[keep], lw=0.8, color='0.3', label='squared-envelope spectrum')
    for k in range(1, harmonics + 1):
        ax.axvline(k * predicted, color='tab:blue', ls='--', lw=1, label='predicted k x BPFO' if k == 1 else None)
    if d.matched_frequency is not None:
        ks = np.arange(1, harmonics + 1)
        ax.plot(ks * d.matched_frequency, d.harmonic_amplitudes, 'v', color='tab:red', ms=9,
                label='peaks found (k x matched)')
        for k, ratio, amplitude in zip(ks, d.harmonic_ratios, d.harmonic_amplitudes):
            ax.annotate(f'{ratio:.1f}x floor', (k * d.matched_frequency, amplitude), textcoords='offset points',
                        xytext=(4, 6), fontsize=8)
    ax.set_xlabel('frequency [Hz]' + (' (order-tracked, at the mean speed)' if d.order_tracked else ''))
    ax.set_ylabel('amplitude [(m/s^2)^2]')
    import textwrap
    ax.set_title(textwrap.fill(f'{name}: {d.message}', 150), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (np.floating, np.integer)):
        return _jsonable(value.item())
    return value


# --------------------------------------------------------------------------
# Progress on stderr

class ProgressBar:
    """A one-line progress bar on a terminal: ``label [#####-----]  45 %``; silent elsewhere."""

    def __init__(self, label, stream=None, enabled=None, width=30):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.label, self.width = label, width
        self.started = time.monotonic()
        self._drawn_at = 0.0
        self._shown = False

    def update(self, fraction, note=''):
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.started < PROGRESS_DELAY_S or now - self._drawn_at < PROGRESS_REDRAW_S:
            return
        self._drawn_at = now
        fraction = min(max(fraction, 0.0), 1.0)
        filled = int(round(fraction * self.width))
        self.stream.write(f'\r{self.label} [{"#" * filled}{"-" * (self.width - filled)}] '
                          f'{fraction * 100:3.0f} % {note}\033[K')
        self.stream.flush()
        self._shown = True

    def close(self):
        if self._shown:
            self.stream.write('\r\033[K')
            self.stream.flush()


# --------------------------------------------------------------------------
# Several bags, in parallel

def expand_bags(paths):
    """Bags named on the command line: bag folders, .mcap/.db3 files, and folders of those."""
    bags = []
    for text in paths:
        path = Path(text)
        if not path.exists():
            raise ReplayError(f'{path}: no such bag (file or folder)')
        if path.is_file() or (path / 'metadata.yaml').exists():
            bags.append(path)
            continue
        mcaps = sorted(path.glob('*.mcap'))
        if mcaps and all(p.name.startswith(f'{path.name}_') for p in mcaps):
            bags.append(path)             # a rosbag2 folder whose metadata.yaml is missing
            continue
        inside = sorted(p for p in path.iterdir()
                        if (p.is_dir() and ((p / 'metadata.yaml').exists() or any(p.glob('*.mcap'))))
                        or (p.is_file() and p.suffix in ('.mcap', '.db3')))
        if not inside:
            raise ReplayError(f'{path}: neither a bag nor a folder of bags')
        bags.extend(inside)
    return bags


def _unique_names(bags):
    names, seen = [], {}
    for bag in bags:
        name = _output_name(bag)
        seen[name] = seen.get(name, 0) + 1
        names.append(name if seen[name] == 1 else f'{name}_{seen[name]}')
    return names


_PROGRESS_QUEUE = None


def _worker_init(queue):
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = queue


def _replay_job(index, bag, out_dir, settings, topics, namespace, report, batch_steps):
    """One bag in a worker: errors become a result, never an exception across the pool."""
    queue = _PROGRESS_QUEUE

    def progress(fraction):
        if queue is not None:
            queue.put((index, fraction))
    try:
        return replay_bag(bag, out_dir, settings, topics=topics, namespace=namespace, report=report,
                          progress=progress, batch_steps=batch_steps)
    except (AcbbError, OSError) as exc:
        return ReplayResult(bag=str(bag), name=Path(out_dir).name, error=str(exc))
    except Exception as exc:        # noqa: BLE001 - one broken bag must not lose the others' results
        return ReplayResult(bag=str(bag), name=Path(out_dir).name, error=f'{type(exc).__name__}: {exc}')


def replay_many(bags, out, settings, *, topics=None, namespace=None, jobs=1, report=True, progress_bar=None,
                batch_steps=BATCH_STEPS):
    """Replay ``bags`` into ``out/<name>`` each, ``jobs`` at a time in processes; results in bag order."""
    names = _unique_names(bags)
    outs = [Path(out) / name for name in names]
    bar = progress_bar
    if jobs <= 1 or len(bags) == 1:
        results = []
        for index, (bag, out_dir) in enumerate(zip(bags, outs)):
            def progress(fraction, index=index):
                if bar is not None:
                    bar.update((index + fraction) / len(bags), names[index])
            results.append(_replay_one(bag, out_dir, settings, topics, namespace, report, progress, batch_steps))
        return results
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    context = multiprocessing.get_context('fork')
    queue = context.Queue()
    fractions = [0.0] * len(bags)
    stop = threading.Event()

    def drain():
        while not stop.is_set() or not queue.empty():
            try:
                index, fraction = queue.get(timeout=0.1)
            except Exception:       # noqa: BLE001 - queue.Empty, or the queue closing
                continue
            fractions[index] = fraction
            if bar is not None:
                done = sum(f >= 1.0 for f in fractions)
                bar.update(sum(fractions) / len(bags), f'{done}/{len(bags)} bags done')
    reader = threading.Thread(target=drain, daemon=True)
    try:
        with ProcessPoolExecutor(max_workers=min(jobs, len(bags)), mp_context=context,
                                 initializer=_worker_init, initargs=(queue,)) as pool:
            futures = [pool.submit(_replay_job, i, bag, out_dir, settings, topics, namespace, report, batch_steps)
                       for i, (bag, out_dir) in enumerate(zip(bags, outs))]
            # Started after the workers are forked (a fork context forks them all at the
            # first submit), so no child inherits a lock this thread holds.
            reader.start()
            results = [f.result() for f in futures]
    finally:
        stop.set()
        if reader.is_alive():
            reader.join(timeout=2.0)
    return results


def _replay_one(bag, out_dir, settings, topics, namespace, report, progress, batch_steps):
    try:
        return replay_bag(bag, out_dir, settings, topics=topics, namespace=namespace, report=report,
                          progress=progress, batch_steps=batch_steps)
    except (AcbbError, OSError) as exc:
        return ReplayResult(bag=str(bag), name=Path(out_dir).name, error=str(exc))


def summary_table(results):
    """One line per bag, for the console."""
    header = ('bag', 'bag time', 'predictions', 'rejected', 'failures', 'verdict', 'indicator',
              'BPFO matched/predicted', 'x real time', 'status')
    rows = []
    for r in results:
        if r.error:
            rows.append((r.name, '-', '-', '-', '-', '-', '-', '-', '-', 'ERROR'))
            continue
        v = r.verdict
        if v is None:
            verdict = 'no vibration' if 'vibration' not in r.topics else 'not assessed'
            indicator = frequencies = '-'
        else:
            verdict = v['level']
            indicator = f'{v["indicator"]:.2f}'
            frequencies = f'{_fmt(v["matched_frequency_hz"])}/{_fmt(v["predicted_frequency_hz"])} Hz'
        rows.append((r.name, f'{r.duration_s:.1f} s', str(r.predictions), str(sum(r.rejected.values())),
                     str(r.failures), verdict, indicator, frequencies, f'{r.speedup:.1f}',
                     'DAMAGED' if r.damage else 'ok'))
    widths = [max(len(str(row[k])) for row in rows + [header]) for k in range(len(header))]
    lines = ['  '.join(str(cell).ljust(w) for cell, w in zip(header, widths)).rstrip()]
    lines.append('  '.join('-' * w for w in widths))
    lines += ['  '.join(str(cell).ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    return '\n'.join(lines)


# --------------------------------------------------------------------------
# --publish: play the inputs into a live ROS graph

def publish_bag(bag, *, topics=None, namespace=None, rate=1.0, wait_s=DEFAULT_PUBLISH_WAIT_S, subscribers=1,
                progress=None, log=print):
    """
    Publish a bag's input topics in real time x ``rate`` (log-time spacing).

    Returns (messages published, damage: what is wrong with a damaged bag
    whose readable part was published, '' when intact).

    Before the first message, waits up to ``wait_s`` for every input
    publisher to be matched by ``subscribers`` subscriptions (publisher-side
    matching, so reliable delivery holds from the first message). Stops
    cleanly on SIGINT/SIGTERM.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag2 import ReaderError

    from .recording import message_class
    if not (rate > 0 and math.isfinite(rate)):
        raise ReplayError(f'--rate must be a positive number, got {rate}')
    published = 0
    read_error = ''
    with BagSource(bag) as source:
        inputs = find_inputs(source.available(), topics, namespace)
        rclpy.init()
        node = None
        try:
            node = rclpy.create_node('acbb_replay_player')
            qos = QoSProfile(depth=PUBLISH_QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
            publishers = {topic: node.create_publisher(message_class(inputs.types[role]), topic, qos)
                          for role, topic in inputs.topics.items()}
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and \
                    any(p.get_subscription_count() < subscribers for p in publishers.values()):
                time.sleep(0.02)
            missing = [t for t, p in publishers.items() if p.get_subscription_count() < subscribers]
            if missing:
                log(f'acbb replay: no{" " if subscribers == 1 else f" {subscribers} "}subscriber(s) after '
                    f'{wait_s:g} s on {", ".join(missing)}; publishing anyway')
            reader = source.reader
            connections = [c for c in reader.connections if c.topic in publishers]
            start, span = reader.start_time, max(reader.end_time - reader.start_time, 1)
            wall0, bag0 = time.monotonic(), None
            try:
                for connection, log_ns, raw in reader.messages(connections=connections):
                    if bag0 is None:
                        bag0 = log_ns
                    due = wall0 + (log_ns - bag0) * 1e-9 / rate
                    delay = due - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    publishers[connection.topic].publish(bytes(raw))
                    published += 1
                    if progress is not None and published % 64 == 0:
                        progress((log_ns - start) / span)
            except (AnyReaderError, ReaderError) as exc:
                read_error = f'read error after {published} messages: {exc}'
            # Let the last reliable messages leave before the node goes.
            time.sleep(0.2)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        return published, '; '.join(filter(None, (source.damage, read_error)))


# --------------------------------------------------------------------------
# Input bags from the simulated rig's signal code (no ROS)

def synthesize_rig_bag(path, parameters=None, *, duration_s, start_ns=SAMPLE_EPOCH_NS, namespace='',
                       storage='mcap', vibration=True, progress=None):
    """
    Write the input bag the simulated rig (``bearing_rig``) would publish, deterministically.

    Drives the rig's pure parts exactly as :class:`acbb_ros.rig` does --
    speed and load profiles at ``rate_hz``, the ball-pass order re-solved by
    its :class:`~acbb_ros.rig.OrderTracker`, vibration blocks of
    ``vibration_block_size`` samples from
    :class:`~acbb_ros.vibration.OuterRaceFaultSignal` -- with bag time in
    place of the node clock: state message k at k / rate_hz, vibration block
    i when its last sample is due, (i + 1) n / fs after ``start_ns``. Log
    time = load stamp = that time; speed is written before the load of the
    same tick (the rig publishes it first).

    Parameters
    ----------
    path : str or Path
        Bag folder to create (must not exist, or be empty).
    parameters : mapping, optional
        Rig parameters (``config/rig.yaml`` names); validated by the rig's
        validator.
    duration_s : float
        Bag length [s].
    start_ns : int
        Time of the rig's start [ns].
    namespace : str
        Namespace of the topics ('' for the root).
    storage : {'mcap', 'sqlite3'}
        MCAP through :class:`acbb_ros.recording.BagRecorder`, sqlite3
        through rosbags' Writer.
    vibration : bool
        False: no vibration topic.

    Returns
    -------
    dict
        Messages written per topic.

    """
    from .bearing import load_bearing
    from .rig import OrderTracker, load_defect, rig_settings_from_mapping, spall_signal
    from .vibration import OuterRaceFaultSignal

    if storage not in ('mcap', 'sqlite3'):
        raise ConfigError('storage', f"must be 'mcap' or 'sqlite3', got {storage!r}")
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ConfigError('duration_s', f'must be a positive number of seconds, got {duration_s!r}')
    s = rig_settings_from_mapping(dict(parameters or {}))
    bearing = load_bearing(s.bearing)
    defect = load_defect(s.defect) if s.defect_enabled else None
    orders = OrderTracker(bearing)
    # As the rig: entry and exit events of the spall, their separation from its geometry.
    signal = OuterRaceFaultSignal(spall_signal(s.signal, bearing, defect), orders.order, s.seed)
    ts = typestore()
    T = ts.types
    ns = _normalise_namespace(namespace)
    names = {'speed': f'{ns}/speed', 'load': f'{ns}/load', 'vibration': f'{ns}/vibration'}
    types = {'speed': 'std_msgs/msg/Float64', 'load': 'geometry_msgs/msg/WrenchStamped',
             'vibration': 'std_msgs/msg/Float64MultiArray'}
    roles = ('speed', 'load', 'vibration') if vibration else ('speed', 'load')
    fs, n = s.signal.sample_rate, s.block_size
    ticks = int(math.floor(duration_s * s.rate + 1e-9))
    blocks = int(math.floor(duration_s * fs / n + 1e-9)) if vibration else 0
    layout = T['std_msgs/msg/MultiArrayLayout'](
        dim=[T['std_msgs/msg/MultiArrayDimension'](label='samples', size=n, stride=n)], data_offset=0)

    def state(k):
        t = k / s.rate
        stamp = start_ns + int(round(k * 1e9 / s.rate))
        load = s.load.at(t)
        vector3 = T['geometry_msgs/msg/Vector3']
        wrench = T['geometry_msgs/msg/WrenchStamped'](
            header=_header(ts, stamp, s.frame_id),
            wrench=T['geometry_msgs/msg/Wrench'](force=vector3(x=load.fx, y=load.fy, z=load.fz),
                                                 torque=vector3(x=load.mx, y=load.my, z=0.0)))
        return [(stamp, 'speed', ts.serialize_cdr(T['std_msgs/msg/Float64'](data=float(s.speed.at(t))),
                                                  types['speed'])),
                (stamp, 'load', ts.serialize_cdr(wrench, types['load']))]

    def block(i):
        times = (i * n + np.arange(n)) / fs
        middle = float(times[n // 2])
        signal.bpfo_per_shaft_hz = orders.update(s.speed.at(middle), s.load.at(middle))[0]
        data = signal.next_block(n, s.speed.at(times))
        msg = T['std_msgs/msg/Float64MultiArray'](layout=layout, data=np.ascontiguousarray(data, dtype=np.float64))
        return (start_ns + int(round((i + 1) * n * 1e9 / fs)), 'vibration',
                ts.serialize_cdr(msg, types['vibration']))

    counts = {role: 0 for role in roles}
    path = Path(path)
    if storage == 'mcap':
        from .recording import BagRecorder
        recorder = BagRecorder(path, {names[r]: types[r] for r in roles}, chunk_size=OUTPUT_CHUNK_SIZE,
                               flush_interval_s=None, background_flush=False)

        def write(role, stamp, data):
            recorder.write(names[role], data, stamp)
        close = recorder.close
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
        writer.open()
        connections = {r: writer.add_connection(names[r], types[r], typestore=ts) for r in roles}

        def write(role, stamp, data):
            writer.write(connections[role], stamp, data)
        close = writer.close
    try:
        k, i = 1, 0
        while k <= ticks or i < blocks:
            next_state = start_ns + int(round(k * 1e9 / s.rate)) if k <= ticks else None
            next_block = start_ns + int(round((i + 1) * n * 1e9 / fs)) if i < blocks else None
            if next_block is None or (next_state is not None and next_state <= next_block):
                messages, k = state(k), k + 1
            else:
                messages, i = [block(i)], i + 1
            for stamp, role, data in messages:
                write(role, stamp, data)
                counts[role] += 1
            if progress is not None and (k + i) % 200 == 0:
                progress((k / max(ticks, 1) + i / max(blocks, 1)) / (2 if blocks else 1))
    finally:
        close()          # try/finally, not `with`: rosbags' Writer aborts the bag on an exception
    return {names[r]: c for r, c in counts.items()}


# --------------------------------------------------------------------------
# The command line

class _ArgumentError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _ArgumentError(message)


def build_parser():
    p = _Parser(prog='acbb replay', description='Run the bearing monitor over recorded rosbag2 bags, offline and as '
                'fast as the CPU allows (or play their inputs into a live ROS graph with --publish).')
    p.add_argument('bags', nargs='+', metavar='BAG', help='bag folder, .mcap or .db3 file, or a folder of bags')
    p.add_argument('--out', default='out/replay', help='output folder; one subfolder per bag (default: out/replay)')
    p.add_argument('--bearing', help='bundled bearing name or YAML path (default: the monitor default, b218)')
    p.add_argument('--defect', help='defect YAML path or bundled name (fig14); default: the monitor\'s defect settings')
    p.add_argument('--params-file', help='a bearing_monitor parameters YAML (config/monitor.yaml form)')
    p.add_argument('--topics', help='input topics: speed=NAME,load=NAME,vibration=NAME (absolute, or relative '
                   'to the namespace; default speed, load, vibration)')
    p.add_argument('--namespace', help='namespace of the inputs when the bag has several (default: detected)')
    p.add_argument('--vibration-rate', type=float, metavar='HZ', help='vibration sample rate [Hz] (default: '
                   f'vibration_sample_rate_hz, {DEFAULTS["vibration_sample_rate_hz"]:g})')
    p.add_argument('--option', action='append', default=[], metavar='KEY=VALUE',
                   help='any monitor setting (cycle_trigger=timer, rate_hz=50.0, diagnosis.enabled=false, '
                        'model.hertz=..., or a model option by its short name); repeatable')
    p.add_argument('--jobs', type=int, default=1, metavar='N', help='bags replayed in parallel (processes)')
    p.add_argument('--no-report', action='store_true', help='write only the output bag (no plots, no summary)')
    p.add_argument('--no-batch', action='store_true', help='solve every cycle on its own, as the live node does '
                   f'(default: up to {BATCH_STEPS} cycles in one batched solve; same results to solver tolerance)')
    bar = p.add_mutually_exclusive_group()
    bar.add_argument('--progress', action='store_true', default=None, help='always show the progress bar')
    bar.add_argument('--no-progress', action='store_false', dest='progress', help='never show it')
    p.add_argument('--publish', action='store_true', help='publish the input topics into the ROS graph instead')
    p.add_argument('--rate', type=float, default=1.0, metavar='X', help='--publish: speed, x real time (default 1)')
    p.add_argument('--wait', type=float, default=DEFAULT_PUBLISH_WAIT_S, metavar='S',
                   help=f'--publish: wait up to S s for subscribers first (default {DEFAULT_PUBLISH_WAIT_S:g})')
    p.add_argument('--subscribers', type=int, default=1, metavar='N',
                   help='--publish: subscriptions each input must have before playing starts (default 1)')
    return p


def replay_main(argv=None) -> int:
    """``acbb replay ...``; returns the exit code (0 all good, 1 an error or a damaged bag)."""
    parser = build_parser()
    try:
        args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    except _ArgumentError as exc:
        parser.print_usage(sys.stderr)
        print(f'ERROR: acbb replay: {exc}', file=sys.stderr)
        return EXIT_FAILED
    except SystemExit as exc:          # --help
        return EXIT_OK if exc.code in (0, None) else EXIT_FAILED
    try:
        if args.jobs < 1:
            raise ConfigError('--jobs', f'must be at least 1, got {args.jobs}')
        topics = parse_topics_option(args.topics)
        bags = expand_bags(args.bags)
        if args.publish:
            return _publish_main(args, bags, topics)
        settings = replay_settings(params_file=args.params_file, bearing=args.bearing, defect=args.defect,
                                   vibration_rate=args.vibration_rate, options=args.option)
    except (AcbbError, OSError) as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return EXIT_FAILED
    bar = ProgressBar('replay', enabled=args.progress)
    try:
        results = replay_many(bags, args.out, settings, topics=topics, namespace=args.namespace, jobs=args.jobs,
                              report=not args.no_report, progress_bar=bar,
                              batch_steps=0 if args.no_batch else BATCH_STEPS)
    except KeyboardInterrupt:
        bar.close()
        print('ERROR: interrupted', file=sys.stderr)
        return EXIT_FAILED
    bar.close()
    for r in results:
        if r.error:
            print(f'ERROR: {r.bag}: {r.error}' if not r.error.startswith(str(r.bag)) else f'ERROR: {r.error}',
                  file=sys.stderr)
        elif r.damage:
            print(f'ERROR: {r.bag}: {r.damage}', file=sys.stderr)
    if len(results) == 1 and not results[0].error:
        r = results[0]
        print(f'{r.name}: {r.predictions} predictions from {r.duration_s:.1f} s of bag in {r.elapsed_s:.1f} s '
              f'({r.speedup:.1f} x real time); {sum(r.rejected.values())} rejected inputs, {r.failures} failures')
        for line in verdict_lines(r):
            print('  ' + line.replace('**', ''))
        print(f'  output: {r.out_dir}/ (bag/, summary.md)')
    else:
        print(summary_table(results))
        print(f'output: {args.out}/<bag>/ (bag/, summary.md, plots)')
    return EXIT_OK if all(r.ok for r in results) else EXIT_FAILED


def _publish_main(args, bags, topics):
    status = EXIT_OK
    for bag in bags:
        bar = ProgressBar(f'publish {_output_name(bag)}', enabled=args.progress)
        try:
            count, damage = publish_bag(bag, topics=topics, namespace=args.namespace, rate=args.rate,
                                        wait_s=args.wait, subscribers=args.subscribers, progress=bar.update,
                                        log=lambda text: print(text, file=sys.stderr))
        except (AcbbError, OSError) as exc:
            bar.close()
            print(f'ERROR: {exc}', file=sys.stderr)
            status = EXIT_FAILED
            continue
        bar.close()
        if damage:
            print(f'ERROR: {bag}: {damage}', file=sys.stderr)
            status = EXIT_FAILED
        print(f'{_output_name(bag)}: published {count} messages at {args.rate:g} x real time')
    return status
