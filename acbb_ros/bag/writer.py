"""
Crash-safe rosbag2 recording (MCAP storage).

:class:`BagRecorder` imports neither rclpy nor rosbag2: it takes serialized
CDR bytes and integer nanosecond stamps, writes MCAP with the ``mcap``
package and takes message definitions from the rosbags type store. Salvage
of broken recordings is :mod:`acbb_ros.bag.salvage`; recording a live node's
topics is :func:`acbb_ros.ros.recording.attach_recorder`.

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

import dataclasses
import os
import threading
import time
from pathlib import Path
from typing import Mapping, Optional, Sequence, Union

import yaml
from mcap import __version__ as _MCAP_VERSION
from mcap.writer import CompressionType, Writer

from acbb_ros.bag.mcap_fast import use_fast_chunks

from acbb_ros.errors import AcbbError, ConfigError
from acbb_ros.bag.cdr import typestore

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
#: Chunk size of bags written offline (replay output, recovered copies,
#: sample bags) [bytes]: no process can be killed mid-file, so no crash safety
#: is needed; 1 MiB chunks compress well and keep the index small.
OFFLINE_CHUNK_SIZE = 1 << 20
#: Default upper bound on the age of data not yet handed to the OS [s].
DEFAULT_FLUSH_INTERVAL_S = 0.5
#: Bytes an MCAP Message record adds around the payload: opcode (1), record
#: length (8), channel id (2), sequence (4), log time (8), publish time (8).
MESSAGE_RECORD_OVERHEAD = 31
#: Shortest sleep of the flush thread [s], so that it never spins.
MIN_FLUSH_WAIT_S = 0.001
_COMPRESSION = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}


class RecordingError(AcbbError):
    """A recording cannot be written or a broken one cannot be salvaged."""


# --------------------------------------------------------------------------
# Topics, message definitions and QoS text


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
    store = typestore()
    if msgtype not in store.types:
        raise ConfigError(
            'type', f'unknown message type {msgtype!r} (not in the ROS 2 Jazzy type store)'
        )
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
    return yaml.safe_dump([dict(p) for p in profiles], default_flow_style=False, sort_keys=False)


def load_qos_profiles(value) -> tuple[dict, ...]:
    """
    Parse ``offered_qos_profiles`` back to a tuple of dicts.

    ``value`` is a YAML text (MCAP channel metadata, metadata.yaml up to
    version 8) or already a list (metadata.yaml version 9).
    """
    if not value:
        return ()
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError:
            return ()
    if not isinstance(value, list):
        return ()
    return tuple(dict(item) for item in value if isinstance(item, dict))


#: ``{sec, nsec}`` of RMW_DURATION_INFINITE: what the ROS graph reports for a
#: publisher's unset deadline, lifespan and lease duration (Fast DDS, Jazzy).
INFINITE_DURATION = {'sec': 9_223_372_036, 'nsec': 854_775_807}


def offered_qos(reliability: str = 'reliable', durability: str = 'volatile') -> dict:
    """
    Return one offered-QoS mapping as a live Jazzy recording of such a publisher holds it.

    The graph reports a remote publisher's history as ``unknown`` with depth 0
    (history is not part of the DDS discovery data) and its unset durations as
    infinite; bags written offline (replay output, sample bags) say the same,
    so that they cannot be told from a live recording of the same topics.
    """
    return {
        'history': 'unknown',
        'depth': 0,
        'reliability': reliability,
        'durability': durability,
        'deadline': dict(INFINITE_DURATION),
        'lifespan': dict(INFINITE_DURATION),
        'liveliness': 'automatic',
        'liveliness_lease_duration': dict(INFINITE_DURATION),
        'avoid_ros_namespace_conventions': False,
    }


def qos_profile_list(profiles: Sequence[Mapping]) -> list[dict]:
    """
    Return ``offered_qos_profiles`` as metadata.yaml version 9 holds it: a list of mappings.

    Jazzy's rosbag2 (metadata version 9) writes, and parses, the field as a YAML
    sequence of QoS mappings -- ``history``, ``depth``, ``reliability``,
    ``durability``, ``deadline``, ``lifespan``, ``liveliness``,
    ``liveliness_lease_duration``, ``avoid_ros_namespace_conventions`` -- with
    the policies as lower-case names and the durations as ``{sec, nsec}``; a
    string there (the version 8 form) is refused with "bad conversion".
    """
    return [dict(p) for p in profiles]


def channel_metadata(spec: TopicSpec) -> dict[str, str]:
    """
    Return the MCAP channel metadata of ``spec`` as rosbag2's MCAP plugin writes it.

    ``offered_qos_profiles`` is the QoS list as YAML *text* (MCAP metadata
    values are strings), ``topic_type_hash`` the type's RIHS01 hash.
    """
    return {
        'offered_qos_profiles': dump_qos_profiles(spec.offered_qos),
        'topic_type_hash': spec.type_description_hash,
    }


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

    def __init__(
        self,
        directory,
        topics: Mapping[str, Union[str, TopicSpec]],
        *,
        max_bytes: Optional[int] = None,
        max_duration_s: Optional[float] = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: Optional[float] = DEFAULT_FLUSH_INTERVAL_S,
        compression: str = 'zstd',
        background_flush: bool = True,
        fsync: bool = False,
    ):
        if max_bytes is not None and max_bytes <= 0:
            raise ConfigError('max_bytes', f'must be positive, got {max_bytes}')
        if max_duration_s is not None and max_duration_s <= 0:
            raise ConfigError('max_duration_s', f'must be positive, got {max_duration_s}')
        if chunk_size <= 0:
            raise ConfigError('chunk_size', f'must be positive, got {chunk_size}')
        if flush_interval_s is not None and flush_interval_s < 0:
            raise ConfigError('flush_interval_s', f'must be >= 0, got {flush_interval_s}')
        if compression not in _COMPRESSION:
            raise ConfigError(
                'compression', f'must be one of {sorted(_COMPRESSION)}, got {compression!r}'
            )
        self.directory = Path(directory)
        self._specs: dict[str, TopicSpec] = {}
        for name, value in topics.items():
            self._specs[name] = _as_spec(name, value)
        self._max_bytes = max_bytes
        self._max_duration_ns = (
            None if max_duration_s is None else int(round(max_duration_s * 1e9))
        )
        self._chunk_size = int(chunk_size)
        self._flush_interval_s = None if flush_interval_s is None else float(flush_interval_s)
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
            self._thread = threading.Thread(
                target=self._flush_loop, name='acbb-bag-flush', daemon=True
            )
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
                spec, offered_qos=tuple(dict(p) for p in profiles)
            )

    def has_messages(self, topic: str) -> bool:
        with self._lock:
            return self._counts.get(topic, 0) > 0

    def write(
        self, topic: str, data, log_time_ns: int, publish_time_ns: Optional[int] = None
    ) -> None:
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
                channel_id=channel_id,
                log_time=log_time_ns,
                data=bytes(data),
                publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
                sequence=(self._counts[topic] + 1) & 0xFFFFFFFF,
            )
            self._segment.add(log_time_ns)
            self._counts[topic] += 1
            self._segment_counts[topic] = self._segment_counts.get(topic, 0) + 1
            self._pending_bytes += size
            self._pending_count += 1
            if self._pending_bytes >= self._chunk_size or (
                self._flush_interval_s is not None
                and time.monotonic() - self._last_flush >= self._flush_interval_s
            ):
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
        if (
            self._max_duration_ns is not None
            and log_time_ns - segment.start_ns >= self._max_duration_ns
        ):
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
        self._writer = Writer(
            self._file, chunk_size=self._chunk_size, compression=self._compression
        )
        use_fast_chunks(self._writer)  # the same bytes, ~2x faster per message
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
                name=spec.type, encoding='ros2msg', data=spec.message_definition.encode('utf-8')
            )
            self._schema_ids[spec.type] = schema_id
        channel_id = self._writer.register_channel(
            topic=topic,
            message_encoding='cdr',
            schema_id=schema_id,
            metadata=channel_metadata(spec),
        )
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
                timeout = max(
                    self._last_flush + self._flush_interval_s - time.monotonic(), MIN_FLUSH_WAIT_S
                )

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
            writer.add_metadata(
                'rosbag2',
                {
                    'serialized_metadata': yaml.safe_dump(
                        self._metadata()['rosbag2_bagfile_information'], sort_keys=False
                    )
                },
            )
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
            files.append(
                {
                    'path': seg.path.name,
                    'starting_time': {'nanoseconds_since_epoch': seg.start_ns or 0},
                    'duration': {'nanoseconds': (seg.end_ns - seg.start_ns) if seg.count else 0},
                    'message_count': seg.count,
                }
            )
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
        return {
            'rosbag2_bagfile_information': {
                'version': METADATA_VERSION,
                'storage_identifier': STORAGE_IDENTIFIER,
                'duration': {'nanoseconds': duration},
                'starting_time': {'nanoseconds_since_epoch': start},
                'message_count': sum(seg.count for seg in self._finished),
                'topics_with_message_count': [
                    {
                        'topic_metadata': {
                            'name': spec.name,
                            'type': spec.type,
                            'serialization_format': 'cdr',
                            'offered_qos_profiles': qos_profile_list(spec.offered_qos),
                            'type_description_hash': spec.type_description_hash,
                        },
                        'message_count': counts[spec.name],
                    }
                    for spec in self._specs.values()
                ],
                'compression_format': '',
                'compression_mode': '',
                'relative_file_paths': [seg.path.name for seg in self._finished],
                'files': files,
                'custom_data': custom,
                'ros_distro': ROS_DISTRO,
            }
        }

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
