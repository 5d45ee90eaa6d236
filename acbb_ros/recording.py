"""
Crash-safe rosbag2 recording (MCAP storage) and salvage of broken recordings.

The file-writing core (:class:`BagRecorder`, :func:`salvage`) imports neither
rclpy nor rosbag2: it takes serialized CDR bytes and integer nanosecond
stamps, writes MCAP with the ``mcap`` package and takes message definitions
from the rosbags type store.  Only :func:`attach_recorder` touches a node, and
it imports rclpy inside the function.

Bag layout (rosbag2 metadata version 9, ``storage_identifier: mcap``)::

    <directory>/metadata.yaml
    <directory>/<name>_0.mcap, <name>_1.mcap, ...     (<name> = folder name)

Crash safety comes from three rules:

* messages go to small chunks (``chunk_size``), and the chunk in progress is
  closed and handed to the operating system at least every
  ``flush_interval_s`` (a background thread does it when messages stop
  arriving), so a killed process loses at most about that much data;
* ``metadata.yaml`` is written when recording starts and rewritten atomically
  (temporary file, fsync, rename) whenever a segment is finished and at
  close; it lists finished segments only, so a killed recording is still a
  readable bag of its finished segments;
* :func:`salvage` reads every intact record of each segment with a
  sequential stream reader (no index, no footer needed) and writes a clean
  bag.

Stamps are integer nanoseconds [ns] throughout, like rosbag2 and MCAP.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import io
import os
import re
import struct
import sys
import threading
import time
import zlib
from pathlib import Path
from typing import Iterable, Iterator, Mapping, Optional, Sequence, Union

import yaml
from mcap import __version__ as _MCAP_VERSION
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from acbb_ros.errors import AcbbError, ConfigError

#: rosbag2 metadata format written here (Jazzy's rosbag2 writes version 9).
METADATA_VERSION = 9
METADATA_FILENAME = 'metadata.yaml'
STORAGE_IDENTIFIER = 'mcap'
#: Written to ``ros_distro``; the message definitions come from Jazzy's set.
ROS_DISTRO = 'jazzy'
#: Default chunk size [bytes]: small enough that one lost chunk is little
#: data, large enough that per-chunk overhead (about 100 bytes of header and
#: message index) stays below a few percent at typical message sizes.
DEFAULT_CHUNK_SIZE = 64 * 1024
#: Default upper bound on the age of data not yet handed to the OS [s].
DEFAULT_FLUSH_INTERVAL_S = 0.5
#: Bytes an MCAP Message record adds around the payload: opcode (1), record
#: length (8), channel id (2), sequence (4), log time (8), publish time (8).
MESSAGE_RECORD_OVERHEAD = 31
#: Shortest sleep of the flush thread [s], so that it never spins.
MIN_FLUSH_WAIT_S = 0.001
#: MCAP file magic, at the start (and after the footer) of every file.
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: Opcode (1 byte) and record length (8 bytes) that start every MCAP record.
RECORD_PREFIX = struct.Struct('<BQ')
#: Chunk record fixed head: start, end, uncompressed size, uncompressed crc.
CHUNK_HEAD = struct.Struct('<QQQI')
#: Largest record the salvage reader accepts [bytes]; a larger length field
#: in a damaged file is garbage and must not make us allocate gigabytes.
SALVAGE_RECORD_LIMIT = 1 << 30

_COMPRESSION = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}
_SEGMENT_INDEX = re.compile(r'_(\d+)\.mcap$')


class RecordingError(AcbbError):
    """A recording cannot be written or a broken one cannot be salvaged."""


# --------------------------------------------------------------------------
# Topics, message definitions and QoS text


@functools.lru_cache(maxsize=1)
def _typestore():
    """Return the rosbags type store of ROS 2 Jazzy (loaded once, lazily)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def message_definition(msgtype: str) -> tuple[str, str]:
    """
    Return the ``ros2msg`` definition text and RIHS01 hash of a message type.

    Parameters
    ----------
    msgtype : str
        Type name such as ``'geometry_msgs/msg/WrenchStamped'``.

    Returns
    -------
    tuple of str
        Definition text in the concatenated form rosbag2 and Foxglove expect
        (dependencies after ``=====`` separator lines) and the type
        description hash ``'RIHS01_…'``.

    Raises
    ------
    ConfigError
        When the Jazzy type store does not know the type.

    """
    store = _typestore()
    if msgtype not in store.types:
        raise ConfigError('type', f'unknown message type {msgtype!r} '
                          '(not in the ROS 2 Jazzy type store)')
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return text, store.hash_rihs01(msgtype)


def dump_qos_profiles(profiles: Sequence[Mapping]) -> str:
    """
    Serialize offered QoS profiles as rosbag2 does: one YAML text.

    rosbag2 stores ``offered_qos_profiles`` as a string holding a YAML list
    (in metadata.yaml and in the MCAP channel metadata).  Readers such as
    rosbags match a file's channels to metadata.yaml topics by this value, so
    both places must be written from the same text.
    """
    if not profiles:
        return ''
    return yaml.safe_dump([dict(p) for p in profiles], default_flow_style=False,
                          sort_keys=False)


def load_qos_profiles(text: str) -> tuple[dict, ...]:
    """Parse ``offered_qos_profiles`` text back to a tuple of dicts."""
    if not text:
        return ()
    try:
        loaded = yaml.safe_load(text)
    except yaml.YAMLError:
        return ()
    if not isinstance(loaded, list):
        return ()
    return tuple(item for item in loaded if isinstance(item, dict))


@dataclasses.dataclass(frozen=True)
class TopicSpec:
    """
    One recorded topic, fixed for the whole recording.

    Attributes
    ----------
    name : str
        Fully qualified topic name, e.g. ``'/bearing/wrench'``.
    type : str
        Message type, e.g. ``'geometry_msgs/msg/WrenchStamped'``.
    message_definition : str
        ``ros2msg`` definition text written as the MCAP schema.
    type_description_hash : str
        ``'RIHS01_…'`` or ``''`` when unknown.
    offered_qos : tuple of dict
        QoS profiles offered by the publishers, rosbag2 v9 key names.

    """

    name: str
    type: str
    message_definition: str
    type_description_hash: str = ''
    offered_qos: tuple = ()

    @classmethod
    def from_type(cls, name: str, msgtype: str, offered_qos: Sequence[Mapping] = ()):
        """Build a spec whose definition and hash come from the type store."""
        try:
            text, digest = message_definition(msgtype)
        except ConfigError as exc:
            raise ConfigError(f'topics.{name}', str(exc)) from exc
        return cls(name, msgtype, text, digest, tuple(dict(p) for p in offered_qos))


def _as_spec(name: str, value: Union[str, TopicSpec]) -> TopicSpec:
    if isinstance(value, TopicSpec):
        if value.name != name:
            raise ConfigError(f'topics.{name}', f'spec is named {value.name!r}')
        return value
    if not isinstance(value, str):
        raise ConfigError(f'topics.{name}', 'expected a type string or a TopicSpec')
    return TopicSpec.from_type(name, value)


# --------------------------------------------------------------------------
# Writing


@dataclasses.dataclass
class _Segment:
    """Book-keeping of one MCAP file (mutable while it is being written)."""

    path: Path
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None
    count: int = 0

    def add(self, log_time_ns: int) -> None:
        self.count += 1
        if self.start_ns is None or log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        if self.end_ns is None or log_time_ns > self.end_ns:
            self.end_ns = log_time_ns


class BagRecorder:
    """
    Write a rosbag2 directory with MCAP segments, safely against crashes.

    Parameters
    ----------
    directory : str or Path
        Bag folder to create; it must not exist or be empty.
    topics : mapping
        Topic name -> type string (``'std_msgs/msg/Float64'``) or
        :class:`TopicSpec`.  More can be added with :meth:`add_topic`.
    max_bytes : int, optional
        Start a new segment before a message would make the current file's
        data exceed this size [bytes].  A soft limit, like rosbag2's: the
        index and summary written when the segment closes add about 100
        bytes per chunk.
    max_duration_s : float, optional
        Start a new segment when a message's log time is this far past the
        segment's first message [s].
    chunk_size : int
        Uncompressed MCAP chunk size that closes a chunk [bytes].
    flush_interval_s : float or None
        Close the chunk in progress and write it to the file at least this
        often [s]; ``0`` flushes after every message; ``None`` closes chunks
        by size only (offline writing, not crash-safe).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.  With ``'none'`` even a chunk cut in the middle
        by a crash can be salvaged record by record.
    background_flush : bool
        Run a daemon thread that flushes on time when no messages arrive.
        Without it the interval is only checked in :meth:`write`.
    fsync : bool
        Also fsync at each timed flush (survives power loss, costs I/O).
        Segment ends and metadata rewrites are always fsynced.

    Notes
    -----
    All methods are thread-safe.  Use ``with BagRecorder(...) as rec:`` or
    ``try/finally: rec.close()``; unlike rosbags' Writer, leaving the
    ``with`` block through an exception still closes the bag properly.

    """

    def __init__(self, directory, topics: Mapping[str, Union[str, TopicSpec]], *,
                 max_bytes: Optional[int] = None,
                 max_duration_s: Optional[float] = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_interval_s: Optional[float] = DEFAULT_FLUSH_INTERVAL_S,
                 compression: str = 'zstd',
                 background_flush: bool = True,
                 fsync: bool = False):
        if max_bytes is not None and max_bytes <= 0:
            raise ConfigError('max_bytes', f'must be positive, got {max_bytes}')
        if max_duration_s is not None and max_duration_s <= 0:
            raise ConfigError('max_duration_s', f'must be positive, got {max_duration_s}')
        if chunk_size <= 0:
            raise ConfigError('chunk_size', f'must be positive, got {chunk_size}')
        if flush_interval_s is not None and flush_interval_s < 0:
            raise ConfigError('flush_interval_s', f'must be >= 0, got {flush_interval_s}')
        if compression not in _COMPRESSION:
            raise ConfigError('compression',
                              f'must be one of {sorted(_COMPRESSION)}, got {compression!r}')
        self.directory = Path(directory)
        self._specs: dict[str, TopicSpec] = {}
        for name, value in topics.items():
            self._specs[name] = _as_spec(name, value)
        self._max_bytes = max_bytes
        self._max_duration_ns = (None if max_duration_s is None
                                 else int(round(max_duration_s * 1e9)))
        self._chunk_size = int(chunk_size)
        self._flush_interval_s = (None if flush_interval_s is None
                                  else float(flush_interval_s))
        self._compression = _COMPRESSION[compression]
        self._fsync = fsync

        self._lock = threading.RLock()
        self._closed = False
        self._counts: dict[str, int] = {name: 0 for name in self._specs}
        self._finished: list[_Segment] = []
        self._segment: Optional[_Segment] = None
        self._file = None
        self._writer: Optional[Writer] = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._segment_counts: dict[str, int] = {}
        self._pending_bytes = 0
        self._pending_count = 0
        self._flushed_bytes = 0
        self._last_flush = time.monotonic()

        if self.directory.exists():
            if not self.directory.is_dir() or any(self.directory.iterdir()):
                raise RecordingError(f'{self.directory} exists and is not an empty folder')
        self.directory.mkdir(parents=True, exist_ok=True)
        with self._lock:
            self._open_segment()
            self._write_metadata()

        self._stop = threading.Event()
        self._thread = None
        if background_flush and self._flush_interval_s:
            self._thread = threading.Thread(target=self._flush_loop,
                                            name='acbb-bag-flush', daemon=True)
            self._thread.start()

    # -- public API --------------------------------------------------------

    @property
    def topics(self) -> dict[str, TopicSpec]:
        """Known topics, name -> :class:`TopicSpec` (a copy)."""
        with self._lock:
            return dict(self._specs)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far per topic (a copy)."""
        with self._lock:
            return dict(self._counts)

    @property
    def segment_paths(self) -> list[Path]:
        """Finished segments, then the one being written (if any)."""
        with self._lock:
            paths = [seg.path for seg in self._finished]
            if self._segment is not None:
                paths.append(self._segment.path)
            return paths

    @property
    def closed(self) -> bool:
        return self._closed

    def add_topic(self, spec: TopicSpec) -> None:
        """Add a topic while recording; the name must be new."""
        with self._lock:
            self._check_open()
            if spec.name in self._specs:
                raise RecordingError(f'topic {spec.name} is already recorded')
            self._specs[spec.name] = spec
            self._counts[spec.name] = 0

    def set_offered_qos(self, topic: str, profiles: Sequence[Mapping]) -> None:
        """
        Set the offered QoS of a topic that has no message yet.

        The QoS text is written to every segment's channel and to
        metadata.yaml and must be the same everywhere, so it is frozen when
        the topic's first message is written.
        """
        with self._lock:
            self._check_open()
            spec = self._spec(topic)
            if self._counts[topic]:
                raise RecordingError(f'topic {topic}: QoS is fixed once messages are written')
            self._specs[topic] = dataclasses.replace(
                spec, offered_qos=tuple(dict(p) for p in profiles))

    def has_messages(self, topic: str) -> bool:
        with self._lock:
            return self._counts.get(topic, 0) > 0

    def write(self, topic: str, data, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """
        Record one serialized message.

        Parameters
        ----------
        topic : str
            A known topic name.
        data : bytes
            Serialized CDR message (what a ``raw=True`` subscription gives).
        log_time_ns : int
            Receive time [ns], used for ordering, rotation and metadata.
        publish_time_ns : int, optional
            Send time [ns]; defaults to ``log_time_ns``.

        """
        log_time_ns = int(log_time_ns)
        with self._lock:
            self._check_open()
            if topic not in self._specs:
                raise RecordingError(f'topic {topic} is not recorded by this bag')
            size = len(data) + MESSAGE_RECORD_OVERHEAD
            if self._rotation_due(log_time_ns, size):
                self._rotate()
            channel_id = self._channel_ids.get(topic)
            if channel_id is None:
                channel_id = self._register(topic)
            self._writer.add_message(
                channel_id=channel_id, log_time=log_time_ns, data=bytes(data),
                publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
                sequence=(self._counts[topic] + 1) & 0xFFFFFFFF)
            self._segment.add(log_time_ns)
            self._counts[topic] += 1
            self._segment_counts[topic] = self._segment_counts.get(topic, 0) + 1
            self._pending_bytes += size
            self._pending_count += 1
            if self._pending_bytes >= self._chunk_size or (
                    self._flush_interval_s is not None
                    and time.monotonic() - self._last_flush >= self._flush_interval_s):
                self._flush_locked()

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS now."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def split(self) -> None:
        """Finish the current segment now and start the next (no-op if it is empty)."""
        with self._lock:
            self._check_open()
            if self._segment.count:
                self._rotate()

    def close(self) -> None:
        """Finish the last segment and write the final metadata.yaml (idempotent)."""
        thread = None
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            thread = self._thread
            try:
                if self._segment.count == 0 and self._finished:
                    self._discard_empty_segment()
                else:
                    self._finish_segment()
            finally:
                self._write_metadata()
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False

    # -- internals ---------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f'bag {self.directory} is closed')

    def _spec(self, topic: str) -> TopicSpec:
        try:
            return self._specs[topic]
        except KeyError:
            raise RecordingError(f'topic {topic} is not recorded by this bag') from None

    def _rotation_due(self, log_time_ns: int, size: int) -> bool:
        segment = self._segment
        if not segment.count:
            return False
        if (self._max_duration_ns is not None
                and log_time_ns - segment.start_ns >= self._max_duration_ns):
            return True
        if self._max_bytes is None:
            return False
        # Pending bytes are uncompressed, so the estimate errs large; near
        # the limit, compress them (flush) and decide on the real size.
        if self._flushed_bytes + self._pending_bytes + size <= self._max_bytes:
            return False
        if self._pending_count:
            self._flush_locked()
        return self._flushed_bytes + size > self._max_bytes

    def _open_segment(self) -> None:
        index = len(self._finished)
        path = self.directory / f'{self.directory.name}_{index}.mcap'
        self._file = open(path, 'xb')
        self._writer = Writer(self._file, chunk_size=self._chunk_size,
                              compression=self._compression)
        self._writer.start(profile='ros2', library=f'acbb_ros recording, mcap {_MCAP_VERSION}')
        # Header and magic go to the file at once: an empty segment is a
        # valid (footer-less) MCAP that the salvage reader accepts.
        self._file.flush()
        self._segment = _Segment(path)
        self._schema_ids = {}
        self._channel_ids = {}
        self._segment_counts = {}
        self._pending_bytes = 0
        self._pending_count = 0
        self._flushed_bytes = self._file.tell()
        self._last_flush = time.monotonic()

    def _register(self, topic: str) -> int:
        spec = self._specs[topic]
        schema_id = self._schema_ids.get(spec.type)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                name=spec.type, encoding='ros2msg',
                data=spec.message_definition.encode('utf-8'))
            self._schema_ids[spec.type] = schema_id
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=schema_id,
            metadata={'offered_qos_profiles': dump_qos_profiles(spec.offered_qos)})
        self._channel_ids[topic] = channel_id
        return channel_id

    def _flush_locked(self) -> None:
        if self._pending_count:
            self._writer.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        self._pending_bytes = 0
        self._pending_count = 0
        self._flushed_bytes = self._file.tell()
        self._last_flush = time.monotonic()

    def _flush_loop(self) -> None:
        # Wake when the last flush is one interval old, so no message waits
        # longer than the interval for the file (plus scheduling jitter).
        timeout = self._flush_interval_s
        while not self._stop.wait(timeout):
            with self._lock:
                if self._closed:
                    return
                if time.monotonic() - self._last_flush >= self._flush_interval_s:
                    self._flush_locked()
                timeout = max(self._last_flush + self._flush_interval_s - time.monotonic(),
                              MIN_FLUSH_WAIT_S)

    def _finish_segment(self) -> None:
        segment, self._segment = self._segment, None
        if segment is None:
            return
        writer, self._writer = self._writer, None
        stream, self._file = self._file, None
        self._segment_counts = {}
        self._finished.append(segment)
        try:
            # The whole-bag metadata, as rosbag2's MCAP plugin embeds it, so a
            # single segment file still says what it belongs to.
            writer.add_metadata('rosbag2', {
                'serialized_metadata': yaml.safe_dump(
                    self._metadata()['rosbag2_bagfile_information'], sort_keys=False)})
            writer.finish()
            stream.flush()
            os.fsync(stream.fileno())
        finally:
            stream.close()

    def _discard_empty_segment(self) -> None:
        """Drop the open segment that never got a message (after a split)."""
        segment, self._segment = self._segment, None
        stream, self._file, self._writer = self._file, None, None
        stream.close()
        segment.path.unlink()

    def _rotate(self) -> None:
        self._finish_segment()
        self._open_segment()
        self._write_metadata()

    def _metadata(self) -> dict:
        """rosbag2 v9 metadata of the finished segments."""
        files = []
        counts = {name: 0 for name in self._specs}
        for seg in self._finished:
            files.append({
                'path': seg.path.name,
                'starting_time': {'nanoseconds_since_epoch': seg.start_ns or 0},
                'duration': {'nanoseconds': (seg.end_ns - seg.start_ns) if seg.count else 0},
                'message_count': seg.count,
            })
        # Per-topic counts of finished segments = all counts minus those
        # written to the segment still open.
        for name, count in self._counts.items():
            counts[name] = count
        for name, count in self._segment_counts.items():
            counts[name] -= count
        starts = [seg.start_ns for seg in self._finished if seg.count]
        ends = [seg.end_ns for seg in self._finished if seg.count]
        start = min(starts) if starts else 0
        duration = (max(ends) - start) if ends else 0
        state = 'closed' if self._closed else 'recording'
        custom = {'acbb_state': state}
        if self._segment is not None:
            custom['acbb_segment_in_progress'] = self._segment.path.name
        return {'rosbag2_bagfile_information': {
            'version': METADATA_VERSION,
            'storage_identifier': STORAGE_IDENTIFIER,
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(seg.count for seg in self._finished),
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': spec.name,
                    'type': spec.type,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': dump_qos_profiles(spec.offered_qos),
                    'type_description_hash': spec.type_description_hash,
                }, 'message_count': counts[spec.name]}
                for spec in self._specs.values()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [seg.path.name for seg in self._finished],
            'files': files,
            'custom_data': custom,
            'ros_distro': ROS_DISTRO,
        }}

    def _write_metadata(self) -> None:
        text = yaml.safe_dump(self._metadata(), sort_keys=False, default_flow_style=False)
        _atomic_write(self.directory / METADATA_FILENAME, text)


def _atomic_write(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` so that readers see old or new, never half."""
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'w', encoding='utf-8') as stream:
        stream.write(text)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(tmp, path)
    try:
        dir_fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    except OSError:
        pass
    finally:
        os.close(dir_fd)


# --------------------------------------------------------------------------
# Salvage


@dataclasses.dataclass(frozen=True)
class SegmentSalvage:
    """
    What salvage found in one MCAP file.

    Attributes
    ----------
    path : Path
        The input file.
    size_bytes : int
        Its size [bytes].
    complete : bool
        True when the footer was reached (the file had been closed).
    messages : int
        Messages recovered and written to the clean bag.
    partial_chunk_messages : int
        Of those, messages recovered from a chunk cut by the truncation
        (possible with ``compression='none'`` only; a cut zstd or lz4 block
        cannot be decompressed).
    orphan_messages : int
        Intact messages dropped because their channel or schema was lost.
    bytes_discarded : int
        Bytes that are not part of an intact record: the cut tail and any
        chunk that failed its CRC or decompression [bytes].
    last_log_time_ns : int or None
        Log time of the latest recovered message [ns].
    problem : str
        Why reading stopped before the footer ('' when complete).

    """

    path: Path
    size_bytes: int
    complete: bool
    messages: int
    partial_chunk_messages: int
    orphan_messages: int
    bytes_discarded: int
    last_log_time_ns: Optional[int]
    problem: str


@dataclasses.dataclass(frozen=True)
class SalvageReport:
    """
    Result of :func:`salvage`.

    Attributes
    ----------
    source : Path
        Broken bag folder or MCAP file.
    out_dir : Path
        The clean bag written.
    segments : tuple of SegmentSalvage
        One entry per input file, in reading order.
    messages_per_topic : dict
        Topic name -> messages recovered.
    first_log_time_ns, last_log_time_ns : int or None
        Range of recovered log times [ns].

    """

    source: Path
    out_dir: Path
    segments: tuple
    messages_per_topic: dict
    first_log_time_ns: Optional[int]
    last_log_time_ns: Optional[int]

    @property
    def message_count(self) -> int:
        return sum(self.messages_per_topic.values())

    @property
    def bytes_discarded(self) -> int:
        return sum(seg.bytes_discarded for seg in self.segments)

    def summary(self) -> str:
        """Human-readable multi-line summary."""
        lines = [f'salvaged {self.message_count} messages from {len(self.segments)} '
                 f'file(s) of {self.source} into {self.out_dir}']
        for topic, count in sorted(self.messages_per_topic.items()):
            lines.append(f'  {topic}: {count}')
        if self.last_log_time_ns is not None:
            span = (self.last_log_time_ns - self.first_log_time_ns) * 1e-9
            lines.append(f'  last message at {self.last_log_time_ns * 1e-9:.9f} s '
                         f'(log time), {span:.3f} s recorded')
        lines.append(f'  {self.bytes_discarded} bytes discarded')
        for seg in self.segments:
            state = 'complete' if seg.complete else f'truncated ({seg.problem})'
            extra = []
            if seg.partial_chunk_messages:
                extra.append(f'{seg.partial_chunk_messages} from a cut chunk')
            if seg.orphan_messages:
                extra.append(f'{seg.orphan_messages} without channel dropped')
            more = f' ({", ".join(extra)})' if extra else ''
            lines.append(f'  {seg.path.name}: {state}, {seg.messages} messages{more}, '
                         f'{seg.bytes_discarded} bytes discarded')
        return '\n'.join(lines)


class _CountingReader:
    """Read-only file wrapper that counts bytes and notices short reads."""

    def __init__(self, stream):
        self._stream = stream
        self.count = 0
        self.short = False

    def read(self, size=-1):
        data = self._stream.read(size)
        self.count += len(data)
        if size is not None and size > 0 and len(data) < size:
            self.short = True
        return data


def _decompress(compression: str, data: bytes, uncompressed_size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=uncompressed_size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise RecordingError(f'unsupported chunk compression {compression!r}')


def _decompress_prefix(compression: str, data: bytes) -> bytes:
    """Decompress as much as possible of a cut compressed chunk."""
    try:
        if compression == '':
            return data
        if compression == 'zstd':
            import zstandard
            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        if compression == 'lz4':
            import lz4.frame
            return lz4.frame.LZ4FrameDecompressor().decompress(data)
    except Exception:  # noqa: BLE001 - any codec error means nothing usable
        return b''
    return b''


def _inner_records(data: bytes) -> Iterator[object]:
    """Yield the complete Schema, Channel and Message records of chunk data."""
    pos = 0
    end = len(data)
    while pos + RECORD_PREFIX.size <= end:
        opcode, length = RECORD_PREFIX.unpack_from(data, pos)
        stop = pos + RECORD_PREFIX.size + length
        if stop > end:
            return
        stream = ReadDataStream(io.BytesIO(data[pos + RECORD_PREFIX.size:stop]))
        try:
            if opcode == Opcode.MESSAGE:
                yield Message.read(stream, length)
            elif opcode == Opcode.CHANNEL:
                yield Channel.read(stream)
            elif opcode == Opcode.SCHEMA:
                yield Schema.read(stream)
        except (McapError, struct.error, UnicodeDecodeError):
            return
        pos = stop


class _SegmentScanner:
    """Sequential reader of one possibly truncated, footer-less MCAP file."""

    def __init__(self, path: Path):
        self.path = path
        self.size = path.stat().st_size
        self.complete = False
        self.problem = ''
        self.good_end = 0
        self.corrupt_bytes = 0
        self.partial_messages = 0

    def records(self) -> Iterator[tuple[object, bool]]:
        """Yield (record, from_cut_chunk) for Schema, Channel, Message records."""
        with open(self.path, 'rb') as stream:
            counting = _CountingReader(stream)
            reader = StreamReader(counting, emit_chunks=True,
                                  record_size_limit=SALVAGE_RECORD_LIMIT)
            iterator = reader.records
            in_data_section = True
            while True:
                before = counting.count
                try:
                    record = next(iterator)
                except StopIteration:
                    break
                except (McapError, struct.error, UnicodeDecodeError, ValueError) as exc:
                    self.problem = self._describe(exc, counting.short)
                    break
                if counting.short:
                    self.problem = 'file ends inside a record'
                    break
                self.good_end = counting.count
                if isinstance(record, Footer):
                    self.complete = True
                    continue
                if isinstance(record, DataEnd):
                    in_data_section = False
                if not in_data_section:
                    continue
                if isinstance(record, Chunk):
                    try:
                        data = _decompress(record.compression, record.data,
                                           record.uncompressed_size)
                        if record.uncompressed_crc and zlib.crc32(data) != record.uncompressed_crc:
                            raise RecordingError('chunk CRC mismatch')
                    except Exception:  # noqa: BLE001 - a bad chunk is skipped, not fatal
                        self.corrupt_bytes += self.good_end - before
                        continue
                    for inner in _inner_records(data):
                        yield inner, False
                elif isinstance(record, (Schema, Channel, Message)):
                    yield record, False
            if not self.complete and self.good_end < self.size and self.good_end > 0:
                stream.seek(self.good_end)
                for inner in self._cut_chunk(stream.read()):
                    yield inner, True

    def _describe(self, exc: Exception, short_read: bool) -> str:
        if isinstance(exc, InvalidMagic) or self.good_end == 0:
            return 'not an MCAP file (bad magic or no header)'
        if self.good_end == self.size:
            return 'no footer (the recording was not closed)'
        if short_read or isinstance(exc, EndOfFile):
            return 'file ends inside a record'
        return f'damaged record ({type(exc).__name__}: {exc})'

    def _cut_chunk(self, tail: bytes) -> Iterator[object]:
        """Recover complete records from a chunk cut by the end of the file."""
        if len(tail) < RECORD_PREFIX.size:
            return
        opcode, _ = RECORD_PREFIX.unpack_from(tail, 0)
        if opcode != Opcode.CHUNK:
            return
        body = tail[RECORD_PREFIX.size:]
        try:
            pos = CHUNK_HEAD.size
            (name_length,) = struct.unpack_from('<I', body, pos)
            pos += 4
            compression = body[pos:pos + name_length].decode('utf-8')
            pos += name_length
            (data_length,) = struct.unpack_from('<Q', body, pos)
            pos += 8
        except (struct.error, UnicodeDecodeError):
            return
        data = _decompress_prefix(compression, body[pos:pos + data_length])
        for inner in _inner_records(data):
            if isinstance(inner, Message):
                self.partial_messages += 1
            yield inner


def _segment_files(folder: Path) -> list[Path]:
    """MCAP files of a bag folder in segment order (``_<i>.mcap`` index)."""
    def key(path: Path):
        match = _SEGMENT_INDEX.search(path.name)
        return (int(match.group(1)) if match else sys.maxsize, path.name)
    return sorted((p for p in folder.iterdir() if p.suffix == '.mcap' and p.is_file()), key=key)


def _has_magic(path: Path) -> bool:
    with open(path, 'rb') as stream:
        return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def _spec_from_records(topic: str, schema: Schema, channel: Channel) -> TopicSpec:
    text = schema.data.decode('utf-8', errors='replace')
    digest = ''
    try:
        known_text, known_digest = message_definition(schema.name)
        if known_text == text:
            digest = known_digest
    except ConfigError:
        pass
    qos = load_qos_profiles(channel.metadata.get('offered_qos_profiles', ''))
    return TopicSpec(topic, schema.name, text, digest, qos)


def salvage(broken, out_dir, *, compression: str = 'zstd',
            chunk_size: int = 16 * DEFAULT_CHUNK_SIZE) -> SalvageReport:
    """
    Recover every intact message of a broken recording into a clean bag.

    Parameters
    ----------
    broken : str or Path
        A bag folder (every ``*.mcap`` in it, in segment order) or one MCAP
        file, possibly truncated and without footer.
    out_dir : str or Path
        Folder of the clean bag to write; must not exist or be empty.
    compression, chunk_size
        Options of the output :class:`BagRecorder`.

    Returns
    -------
    SalvageReport
        Per-topic counts, time range and per-file findings.

    Raises
    ------
    RecordingError
        When ``broken`` does not exist or holds no MCAP file at all.

    """
    source = Path(broken)
    out = Path(out_dir)
    if not source.exists():
        raise RecordingError(f'{source} does not exist')
    files = _segment_files(source) if source.is_dir() else [source]
    if not files:
        raise RecordingError(f'no .mcap file in {source}')
    readable = [path for path in files if _has_magic(path)]
    if not readable:
        raise RecordingError(f'no MCAP data in {source} (bad magic in every file)')
    if out.exists() and out.resolve() == (source if source.is_dir() else source.parent).resolve():
        raise RecordingError('the output folder must differ from the broken bag')

    # Offline: chunks close by size only (flush_interval_s=None).
    recorder = BagRecorder(out, {}, chunk_size=chunk_size, compression=compression,
                           flush_interval_s=None, background_flush=False)
    per_topic: dict[str, int] = {}
    segments = []
    first = last = None
    try:
        for path in files:
            scanner = _SegmentScanner(path)
            schemas: dict[int, Schema] = {}
            channels: dict[int, Channel] = {}
            recovered = orphans = 0
            seg_last = None
            recorder.split()  # one output segment per input file (no-op when empty)
            for record, _from_cut in scanner.records():
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                else:
                    channel = channels.get(record.channel_id)
                    schema = schemas.get(channel.schema_id) if channel else None
                    if channel is None or schema is None:
                        orphans += 1
                        continue
                    known = recorder.topics.get(channel.topic)
                    if known is None:
                        recorder.add_topic(_spec_from_records(channel.topic, schema, channel))
                    elif known.type != schema.name:
                        orphans += 1
                        continue
                    recorder.write(channel.topic, record.data, record.log_time,
                                   record.publish_time)
                    recovered += 1
                    per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
                    stamp = record.log_time
                    seg_last = stamp if seg_last is None else max(seg_last, stamp)
                    first = stamp if first is None else min(first, stamp)
                    last = stamp if last is None else max(last, stamp)
            discarded = (0 if scanner.complete else scanner.size - scanner.good_end)
            segments.append(SegmentSalvage(
                path=path, size_bytes=scanner.size, complete=scanner.complete,
                messages=recovered, partial_chunk_messages=scanner.partial_messages,
                orphan_messages=orphans,
                bytes_discarded=discarded + scanner.corrupt_bytes,
                last_log_time_ns=seg_last,
                problem='' if scanner.complete else (scanner.problem or 'no footer')))
    finally:
        recorder.close()
    return SalvageReport(source=source, out_dir=out, segments=tuple(segments),
                         messages_per_topic=per_topic, first_log_time_ns=first,
                         last_log_time_ns=last)


def salvage_main(argv: Optional[Sequence[str]] = None) -> int:
    """
    ``acbb salvage BROKEN OUT``: recover a killed or cut recording.

    Prints the report and returns 0; prints ``ERROR: …`` to stderr and
    returns 1 on bad input.
    """
    parser = argparse.ArgumentParser(
        prog='acbb salvage',
        description='Recover every intact message of a broken MCAP bag into a clean bag.')
    parser.add_argument('broken', help='bag folder or .mcap file (may be truncated)')
    parser.add_argument('out', help='folder for the clean bag (must not exist or be empty)')
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return 0 if exc.code in (0, None) else 1
    try:
        report = salvage(args.broken, args.out)
    except (AcbbError, OSError) as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    print(report.summary())
    return 0


# --------------------------------------------------------------------------
# rclpy edge

#: History depth of the recording subscriptions: room for about 1 s of a
#: 100 Hz topic while the executor is busy elsewhere.
SUBSCRIPTION_DEPTH = 100


def qos_profile_to_dict(profile) -> dict:
    """
    Convert an rclpy ``QoSProfile`` to a rosbag2 v9 offered-QoS dict.

    Enum values become lower-case names (``'keep_last'``, ``'reliable'``),
    durations become ``{'sec', 'nsec'}``.  Duck-typed: no rclpy import.
    """
    def duration(value) -> dict:
        nanoseconds = int(value.nanoseconds)
        return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}

    return {
        'history': profile.history.name.lower(),
        'depth': int(profile.depth),
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(),
        'deadline': duration(profile.deadline),
        'lifespan': duration(profile.lifespan),
        'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': duration(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def message_class(msgtype: str):
    """Import the Python class of ``'pkg/msg/Name'`` (e.g. ``std_msgs.msg.Float64``)."""
    import importlib

    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        raise ConfigError('type', f'expected pkg/msg/Name, got {msgtype!r}')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError) as exc:
        raise ConfigError('type', f'cannot import message type {msgtype!r}: {exc}') from exc


def compatible_qos(publishers, depth: int = SUBSCRIPTION_DEPTH):
    """
    Subscription QoS that matches every known publisher (rosbag2's rule).

    Reliable unless some publisher is best effort; transient-local only if
    every publisher is (so latched data is received); volatile and reliable
    when no publisher is known yet.  ``publishers`` is what
    ``node.get_publishers_info_by_topic`` returns.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = all(info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                   for info in publishers)
    latched = bool(publishers) and all(
        info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for info in publishers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


def attach_recorder(node, recorder: BagRecorder, topics: Optional[Iterable[str]] = None, *,
                    qos=None) -> list:
    """
    Record topics of a running node into ``recorder``.

    Parameters
    ----------
    node : rclpy.node.Node
        Node on which the raw subscriptions are created.
    recorder : BagRecorder
        Target bag; it must know every topic (by fully qualified name).
    topics : iterable of str, optional
        Topic names, relative ones resolved in the node's namespace;
        default: every topic of the recorder.
    qos : rclpy.qos.QoSProfile, optional
        Subscription QoS; default: reliable unless a known publisher is best
        effort, transient-local only if every known publisher is.

    Returns
    -------
    list of rclpy.subscription.Subscription
        Keep them alive for as long as recording should go on.

    Notes
    -----
    Log time is the node clock at the callback [ns]; publish time is the
    DDS source timestamp.  The publishers' offered QoS is read from the
    graph when the first message of a topic arrives and written to the bag.
    Messages arriving after ``recorder.close()`` are dropped silently.

    """
    known = recorder.topics
    names = list(known) if topics is None else list(topics)
    subscriptions = []
    for name in names:
        full_name = node.resolve_topic_name(name)
        bag_topic = full_name if full_name in known else name
        spec = known.get(bag_topic)
        if spec is None:
            raise RecordingError(f'topic {full_name} is not recorded by {recorder.directory}')
        publishers = node.get_publishers_info_by_topic(full_name)
        profile = qos if qos is not None else compatible_qos(publishers)
        callback = _recording_callback(node, recorder, bag_topic, full_name)
        subscriptions.append(node.create_subscription(
            message_class(spec.type), full_name, callback, profile, raw=True))
    return subscriptions


def _recording_callback(node, recorder: BagRecorder, bag_topic: str, full_name: str):
    clock = node.get_clock()
    state = {'qos_done': recorder.has_messages(bag_topic)}

    def on_message(data, info):
        if recorder.closed:
            return
        if not state['qos_done']:
            state['qos_done'] = True
            offered = [qos_profile_to_dict(p.qos_profile)
                       for p in node.get_publishers_info_by_topic(full_name)]
            if offered and not recorder.has_messages(bag_topic):
                recorder.set_offered_qos(bag_topic, offered)
        sent = info.get('source_timestamp') if isinstance(info, Mapping) else None
        try:
            recorder.write(bag_topic, data, clock.now().nanoseconds, sent or None)
        except RecordingError:
            if not recorder.closed:
                raise

    return on_message
