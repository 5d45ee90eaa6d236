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

Write errors never escape :meth:`BagRecorder.write`: a full disk (ENOSPC,
EDQUOT), a permission or an I/O error stops the recording, and the data
already written stays a readable bag:

* a segment's bytes reach its file in whole pieces (a chunk, a record group);
  a piece the disk refuses halfway is cut off again (``ftruncate``), so the
  file is always a prefix of complete records;
* a *reserve* file of ``reserve_bytes`` (grown with what closing the segment
  needs: the chunk in progress, the summary's chunk indexes, metadata.yaml)
  is deleted when the disk is full, which makes room to finish the segment
  and rewrite metadata.yaml: every segment listed there is complete;
* while stopped, each message offered is counted as lost (per topic, bytes);
  :attr:`BagRecorder.health` says what happened; with ``resume_on_space``
  the recording goes on in a new segment once the disk has room again.

Stamps are integer nanoseconds [ns] throughout, like rosbag2 and MCAP.
"""

from __future__ import annotations

import dataclasses
import errno
import functools
import os
import threading
import time
from pathlib import Path
from typing import Mapping, Optional, Sequence, Union

import yaml
from mcap import __version__ as _MCAP_VERSION
from mcap.writer import CompressionType, Writer

import numpy as np

from acbb_ros.bag.mcap_fast import add_message_run, channel_groups, chunk_room, use_fast_chunks

from acbb_ros.errors import AcbbError, ConfigError
from acbb_ros.bag.cdr import definition_store, typestore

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
#: zstd level of bags written offline (replay output): one of zstd's fast levels. On a 60 s
#: replay's 36 1-MiB chunks (names, doubles and the copied vibration samples, which do not
#: compress): level 3 (the library's) 83 ms, 14.9 MB; 1: 50 ms, 14.9 MB; -3: 23 ms, 15.6 MB
#: (decompressing 10 ms instead of 30-47): +4 % of file for half the compression time.
OFFLINE_ZSTD_LEVEL = -3
#: zstd levels :class:`BagRecorder` takes (zstd's fast levels go lower; these suffice).
ZSTD_LEVELS = range(-7, 23)
#: Default upper bound on the age of data not yet handed to the OS [s].
DEFAULT_FLUSH_INTERVAL_S = 0.5
#: Bytes an MCAP Message record adds around the payload: opcode (1), record
#: length (8), channel id (2), sequence (4), log time (8), publish time (8).
MESSAGE_RECORD_OVERHEAD = 31
#: Runs shorter than this go to :meth:`BagRecorder.write_many` message by message: its fixed
#: cost (~20 numpy calls, ~30 us) is that of a few write() calls (~8 us each).
BULK_MIN_MESSAGES = 8
#: A write to a segment file of this many bytes or more (a compressed chunk) is kept as its
#: own piece until committed instead of being copied into the buffer of small writes.
_SEPARATE_PIECE = 64 * 1024
#: Pieces handed to one os.writev at most (IOV_MAX is 1024 on Linux).
_WRITEV_PIECES = 512
#: Shortest sleep of the flush thread [s], so that it never spins.
MIN_FLUSH_WAIT_S = 0.001
#: How often free space is checked (low-space warning, resuming) [s]:
#: a statvfs costs microseconds, so once a second is free and fast enough.
SPACE_CHECK_PERIOD_S = 1.0
#: Name of the reserve file inside the bag folder (hidden; readers list
#: metadata.yaml's files or ``*.mcap`` only).
RESERVE_FILENAME = '.acbb_reserve'
#: Default reserve [bytes]: four default chunks (the one in progress, its
#: compression worst case, the summary and metadata of a short segment).
DEFAULT_RESERVE_BYTES = 4 * DEFAULT_CHUNK_SIZE
#: What finishing a segment writes per chunk written so far [bytes]: a chunk
#: index record (about 90 bytes) plus 10 bytes per channel, rounded up.
CHUNK_INDEX_BYTES = 128
#: Fixed part of finishing a segment and rewriting metadata.yaml [bytes]:
#: summary records, footer, the rosbag2 metadata record, the temporary copy of
#: metadata.yaml; measured at 3-6 kB for ten topics, doubled.
FINISH_FIXED_BYTES = 16 * 1024
#: What ends a segment that cannot take its summary: a DataEnd record (opcode
#: 0x0F, length 4, CRC 0), a Footer with no summary (opcode 0x02, length 20,
#: summary start 0, summary offset start 0, CRC 0) and the magic. 50 bytes:
#: the MCAP readers (mcap, rosbags) then read the file by scanning it.
MCAP_TAIL_WITHOUT_SUMMARY = (
    b'\x0f'
    + (4).to_bytes(8, 'little')
    + bytes(4)
    + b'\x02'
    + (20).to_bytes(8, 'little')
    + bytes(20)
    + b'\x89MCAP0\r\n'
)
#: Errors that mean "no space": the recording may resume when space returns.
SPACE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})
_COMPRESSION = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}


class RecordingError(AcbbError):
    """A recording cannot be written or a broken one cannot be salvaged."""


#: libyaml's emitter and parser where PyYAML was built with them (its wheels are): the same
#: text and values as ``yaml.safe_dump`` / ``yaml.safe_load`` (test_bag_metadata compares the
#: texts), ~5x faster; a recording dumps its metadata at start, per segment and at close.
_YAML_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def dump_yaml(data) -> str:
    """``yaml.safe_dump(data, sort_keys=False, default_flow_style=False)``, with libyaml."""
    return yaml.dump(data, Dumper=_YAML_DUMPER, sort_keys=False, default_flow_style=False)


def load_yaml(text):
    """``yaml.safe_load(text)``, with libyaml (raises yaml.YAMLError)."""
    return yaml.load(text, Loader=_YAML_LOADER)


# --------------------------------------------------------------------------
# Topics, message definitions and QoS text


@functools.lru_cache(maxsize=128)  # the Jazzy type store is fixed: one text per type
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
    store = definition_store()
    if msgtype not in store.fielddefs:
        store = typestore()
    if msgtype not in store.fielddefs:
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
    plain = [dict(p) for p in profiles]
    key = repr(plain)  # the values are plain data: equal reprs, equal texts
    text = _QOS_TEXTS.get(key)
    if text is None:
        text = dump_yaml(plain)
        if len(_QOS_TEXTS) < _QOS_TEXTS_KEPT:
            _QOS_TEXTS[key] = text
    return text


#: Texts of :func:`dump_qos_profiles` by the repr of their profiles: a bag's topics have a few
#: kinds of QoS, and each topic's text is made for every segment's channel.
_QOS_TEXTS = {}
#: Most texts kept (a process records a few kinds of publishers).
_QOS_TEXTS_KEPT = 256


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
            value = load_yaml(value)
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


@dataclasses.dataclass(frozen=True)
class RecorderHealth:
    """
    What a recording is doing, for a diagnostic status.

    Attributes
    ----------
    state : {'recording', 'paused', 'stopped', 'closed'}
        ``'paused'``: the disk was full and the recording resumes when it
        has room again; ``'stopped'``: a write error ended it for good.
    reason : str
        The last write error (``''`` if none), e.g. ``'[Errno 28] No space
        left on device (writing bag_0.mcap)'``.
    free_bytes : int or None
        Free space of the bag's file system at the last check [bytes].
    low_space : bool
        ``free_bytes`` is below ``min_free_bytes``.
    written : dict
        Topic -> messages written.
    lost : dict
        Topic -> messages offered but not in the bag (refused while paused or
        stopped, or in the part of a segment the disk refused).
    lost_bytes : int
        Serialized size of those messages plus record overhead [bytes].
    failures : int
        Write errors that stopped the recording.
    resumes : int
        Times the recording went on in a new segment after a full disk.
    segments : int
        Complete segments listed in metadata.yaml.

    """

    state: str
    reason: str
    free_bytes: Optional[int]
    low_space: bool
    written: dict
    lost: dict
    lost_bytes: int
    failures: int
    resumes: int
    segments: int

    @property
    def lost_messages(self) -> int:
        return sum(self.lost.values())


class _SegmentFile:
    """
    The file of one segment, written in whole pieces.

    The MCAP writer writes into memory; :meth:`commit` hands the pieces to
    the operating system and, if the disk refuses part of them, cuts the
    file back to where it was, so the file always ends after a complete
    record. What was not committed stays buffered. Small writes are
    gathered in one buffer; a large one (a compressed chunk) is kept as it
    is, not copied, and handed over with the others in one ``writev``.
    """

    def __init__(self, path: Path):
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self.committed = 0  #: bytes in the file [bytes]
        self._pieces = []  # bytes not yet committed, in order, the last one may be _tail
        self._tail = None  # the bytearray small writes go into (the last piece), or None
        self._pending = 0

    def write(self, data) -> int:
        size = len(data)
        if size >= _SEPARATE_PIECE and type(data) is bytes:  # immutable: kept, not copied
            self._pieces.append(data)
            self._tail = None
        else:
            if self._tail is None:
                self._tail = bytearray()
                self._pieces.append(self._tail)
            self._tail += data
        self._pending += size
        return size

    def tell(self) -> int:
        return self.committed + self._pending

    def flush(self) -> None:
        """Nothing: the recorder commits (the MCAP writer calls this in ``flush``)."""

    @property
    def pending(self) -> int:
        """Bytes written by the MCAP writer but not yet committed [bytes]."""
        return self._pending

    def commit(self) -> None:
        """Write the pieces to the file; on an error cut back to the old end, keep them, raise."""
        if not self._pending:
            return
        written = 0
        views = [memoryview(piece) for piece in self._pieces]
        try:
            while views:
                done = os.writev(self._fd, views[:_WRITEV_PIECES])
                written += done
                while views and done >= len(views[0]):  # drop what went out whole
                    done -= len(views.pop(0))
                if done:
                    views[0] = views[0][done:]
        except OSError:
            if written:
                try:
                    os.ftruncate(self._fd, self.committed)
                    os.lseek(self._fd, self.committed, os.SEEK_SET)
                except OSError:
                    pass
            raise
        finally:
            for view in views:
                view.release()
        self.committed += written
        self._pieces, self._tail, self._pending = [], None, 0

    def end_with(self, data: bytes) -> None:
        """Drop what is not committed and commit ``data`` after the last complete piece."""
        self._pieces, self._tail, self._pending = [], None, 0
        self.write(bytes(data))
        self.commit()

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)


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


@dataclasses.dataclass
class _Run:
    """Messages given to :meth:`BagRecorder.write_many`, as arrays."""

    names: list  #: the topics, by code
    codes: np.ndarray  #: each message's topic code
    datas: list
    sizes: np.ndarray  #: whole MCAP records [bytes]
    ends: np.ndarray  #: cumulative sum of sizes: where each record ends in the run [bytes]
    log_times: np.ndarray  #: uint64 [ns]
    publish_times: Optional[np.ndarray]  #: uint64 [ns], None: the log times


def _code_type(count):
    """Return the smallest unsigned integer type that numbers ``count`` topics (numpy dtype)."""
    return np.uint8 if count <= 1 << 8 else np.uint16 if count <= 1 << 16 else np.intp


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
        Segment ends and metadata rewrites are fsynced unless ``durable`` is off.
    durable : bool
        Fsync segment ends and metadata.yaml rewrites (default). False for
        bags written offline (replay output), which a crash or power loss
        leaves to be written again: the writes are the same, the operating
        system puts them on disk when it will (~20 ms of waiting for a 15 MB
        replay output saved); metadata.yaml is still replaced atomically.
    reserve_bytes : int, optional
        Size of the reserve file released when the disk is full, so that
        the segment in progress and metadata.yaml can still be finished
        [bytes]; grown as the segment's summary grows. Default
        :data:`DEFAULT_RESERVE_BYTES` when flushing on time (live
        recording), else 0 (no reserve).
    min_free_bytes : int
        :attr:`health` reports ``low_space`` when the file system has less
        free space than this [bytes] (0: never).
    resume_on_space : bool
        After a full disk, go on in a new segment once there is room again
        (``min_free_bytes`` plus the reserve plus one chunk); else the
        recording stays stopped.
    zstd_level : int, optional
        zstd level of the chunks (``compression='zstd'``); default the
        ``mcap`` library's (3). :data:`OFFLINE_ZSTD_LEVEL` for bags written
        offline.
    chunk_crc : bool
        Give each chunk the CRC32 of its records (default). False, with zstd:
        the chunks' zstd frames carry zstd's content checksum instead (the
        CRC field is 0, "none" for MCAP readers; every zstd decompressor
        checks the frame's), which costs a fraction of the CRC32 (bags written
        offline); with another compression, False is ignored.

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
        durable: bool = True,
        reserve_bytes: Optional[int] = None,
        min_free_bytes: int = 0,
        resume_on_space: bool = False,
        zstd_level: Optional[int] = None,
        chunk_crc: bool = True,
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
        if reserve_bytes is None:
            reserve_bytes = DEFAULT_RESERVE_BYTES if flush_interval_s is not None else 0
        if reserve_bytes < 0:
            raise ConfigError('reserve_bytes', f'must be >= 0, got {reserve_bytes}')
        if min_free_bytes < 0:
            raise ConfigError('min_free_bytes', f'must be >= 0, got {min_free_bytes}')
        if zstd_level is not None and (
            isinstance(zstd_level, bool)
            or not isinstance(zstd_level, int)
            or zstd_level not in ZSTD_LEVELS
        ):
            raise ConfigError(
                'zstd_level',
                f'must be a whole number from {ZSTD_LEVELS[0]} to {ZSTD_LEVELS[-1]} '
                f'or None, got {zstd_level!r}',
            )
        self._zstd_level = zstd_level
        self._chunk_crc = bool(chunk_crc)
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
        self._durable = bool(durable)
        self._reserve_minimum = int(reserve_bytes)
        self._min_free_bytes = int(min_free_bytes)
        self._resume_on_space = bool(resume_on_space)

        self._lock = threading.RLock()
        self._closed = False
        self._state = 'recording'
        self._reason = ''
        self._failures = 0
        self._resumes = 0
        self._free_bytes: Optional[int] = None
        self._last_space_check = -float('inf')
        self._lost: dict[str, int] = {name: 0 for name in self._specs}
        self._lost_bytes = 0
        self._uncommitted: dict[str, list] = {}  # topic -> [messages, bytes] not yet on disk
        self._reserve_size = 0
        self._chunks = 0  # pieces committed to the current segment (chunk index estimate)
        self._next_index = 0
        self._counts: dict[str, int] = {name: 0 for name in self._specs}
        self._finished: list[_Segment] = []
        self._segment: Optional[_Segment] = None
        self._file: Optional[_SegmentFile] = None
        self._writer: Optional[Writer] = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._segment_counts: dict[str, int] = {}
        self._pending_bytes = 0
        self._pending_count = 0
        self._flushed_bytes = 0
        self._finishing = False  # the writer's finish() ran; its bytes may await a commit
        self._fast = False  # the open segment's writer takes runs (write_many)
        self._run_end = 0  # write_many: messages of the run taken so far
        self._last_flush = time.monotonic()

        try:
            if self.directory.exists():
                if not self.directory.is_dir() or any(self.directory.iterdir()):
                    raise RecordingError(f'{self.directory} exists and is not an empty folder')
            self.directory.mkdir(parents=True, exist_ok=True)
            with self._lock:
                self._grow_reserve()
                self._open_segment()
                self._write_metadata()
        except OSError as exc:
            raise RecordingError(f'cannot record to {self.directory}: {exc}') from exc
        self._check_space(force=True)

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

    @property
    def health(self) -> RecorderHealth:
        """State, last error, free space and losses (a snapshot)."""
        with self._lock:
            state = 'closed' if self._closed else self._state
            low = (
                self._free_bytes is not None
                and self._min_free_bytes > 0
                and self._free_bytes < self._min_free_bytes
            )
            return RecorderHealth(
                state=state,
                reason=self._reason,
                free_bytes=self._free_bytes,
                low_space=low,
                written=dict(self._counts),
                lost=dict(self._lost),
                lost_bytes=self._lost_bytes,
                failures=self._failures,
                resumes=self._resumes,
                segments=len(self._finished),
            )

    def count_lost(self, topic: str, messages: int = 1, nbytes: int = 0) -> None:
        """Count messages of ``topic`` that never reached :meth:`write` (a full queue)."""
        with self._lock:
            if topic in self._lost:
                self._lost[topic] += int(messages)
                self._lost_bytes += int(nbytes)

    def add_topic(self, spec: TopicSpec) -> None:
        """Add a topic while recording; the name must be new."""
        with self._lock:
            self._check_open()
            if spec.name in self._specs:
                raise RecordingError(f'topic {spec.name} is already recorded')
            self._specs[spec.name] = spec
            self._counts[spec.name] = 0
            self._lost[spec.name] = 0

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
    ) -> bool:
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

        Returns
        -------
        bool
            Whether the message was taken; False while the recording is
            paused or stopped by a write error (the message is counted as
            lost). Write errors are never raised.

        """
        log_time_ns = int(log_time_ns)
        with self._lock:
            self._check_open()
            if topic not in self._specs:
                raise RecordingError(f'topic {topic} is not recorded by this bag')
            size = len(data) + MESSAGE_RECORD_OVERHEAD
            if self._state != 'recording' or time.monotonic() >= (
                self._last_space_check + SPACE_CHECK_PERIOD_S
            ):
                self._check_space()
            if self._state != 'recording':
                self._lost[topic] += 1
                self._lost_bytes += size
                return False
            try:
                self._write_locked(topic, data, log_time_ns, publish_time_ns, size)
            except OSError as exc:
                self._fail(exc)
            return True

    def _write_locked(self, topic, data, log_time_ns, publish_time_ns, size) -> None:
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
        waiting = self._uncommitted.setdefault(topic, [0, 0])
        waiting[0] += 1
        waiting[1] += size
        self._pending_bytes += size
        self._pending_count += 1
        self._flush_if_due()

    def _flush_if_due(self):
        """Close the chunk when it is full or the flush interval is over; commit a closed one."""
        if self._pending_bytes >= self._chunk_size or (
            self._flush_interval_s is not None
            and time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self._flush_locked()
        elif self._file.pending:  # the writer closed a chunk by itself
            self._commit()

    def write_many(self, topics, datas, log_times_ns, publish_times_ns=None) -> int:
        """
        Record a run of serialized messages, in order, as :meth:`write` of each would.

        The same file contents, chunk boundaries, commits and crash-safety
        rules as writing them one by one (each piece handed to the OS is
        whole; a write error stops or pauses the recording and the rest of
        the run is counted as lost), at a fraction of the cost: a run of
        messages that fall into one chunk is added in one piece
        (:func:`acbb_ros.bag.mcap_fast.add_message_run`). With segment
        rotation (``max_bytes``, ``max_duration_s``) the messages are
        written one by one. With ``flush_interval_s`` the flush clock is
        read once per chunk's run instead of per message.

        Parameters
        ----------
        topics : sequence of str
            The topic of each message (known topics).
        datas : sequence of bytes
            Serialized CDR messages.
        log_times_ns : sequence of int
            Receive times [ns].
        publish_times_ns : sequence of int, optional
            Send times [ns]; default the log times.

        Returns
        -------
        int
            Messages taken (the others are counted as lost).

        """
        count = len(datas)
        if len(topics) != count or len(log_times_ns) != count:
            raise ValueError('topics, datas and log_times_ns must have the same length')
        if publish_times_ns is not None and len(publish_times_ns) != count:
            raise ValueError('publish_times_ns must have one entry per message')
        if not count:
            return 0
        with self._lock:
            self._check_open()
            if count < BULK_MIN_MESSAGES:
                for topic in topics:
                    self._spec(topic)  # all known, or nothing written
                publish = publish_times_ns or (None,) * count
                return sum(
                    self.write(*message)
                    for message in zip(topics, datas, log_times_ns, publish, strict=True)
                )
            names = list(dict.fromkeys(topics))
            for topic in names:
                if topic not in self._specs:
                    raise RecordingError(f'topic {topic} is not recorded by this bag')
            code_of = {topic: k for k, topic in enumerate(names)}
            sizes = np.fromiter(map(len, datas), np.int64, count) + MESSAGE_RECORD_OVERHEAD
            run = _Run(
                names,
                # Bytes where they can: a stable sort of bytes is a radix sort (channel_groups).
                np.fromiter(map(code_of.__getitem__, topics), _code_type(len(names)), count),
                list(datas),
                sizes,
                np.cumsum(sizes),
                np.array(log_times_ns, dtype=np.uint64),
                None if publish_times_ns is None else np.array(publish_times_ns, np.uint64),
            )
            taken = start = 0
            while start < count:
                if self._state != 'recording' or time.monotonic() >= (
                    self._last_space_check + SPACE_CHECK_PERIOD_S
                ):
                    self._check_space()
                if self._state != 'recording':
                    lost = run.codes[start:]
                    for code, topic in enumerate(names):
                        self._lost[topic] += int(np.count_nonzero(lost == code))
                    self._lost_bytes += int(run.sizes[start:].sum())
                    break
                self._run_end = start
                try:
                    if self._fast and self._max_bytes is None and self._max_duration_ns is None:
                        self._write_run(run, start)
                    else:
                        self._write_one(run, start)
                except OSError as exc:
                    self._fail(exc)
                taken += self._run_end - start
                start = self._run_end
            return taken

    def _write_one(self, run, k) -> None:
        """Write message ``k`` of ``run`` as :meth:`write` does (OSError)."""
        log_ns = int(run.log_times[k])
        publish = None if run.publish_times is None else int(run.publish_times[k])
        topic = run.names[run.codes[k]]
        self._run_end = k + 1  # taken, even if the write fails (then counted as lost)
        self._write_locked(topic, run.datas[k], log_ns, publish, int(run.sizes[k]))

    def _write_run(self, run, start) -> None:
        """Write ``run`` from ``start`` up to the message that closes a chunk (OSError)."""
        end = len(run.datas)
        # A topic without a channel yet is registered right before its first message,
        # as write() does: the run stops there (the channel record goes into the chunk).
        for code, topic in enumerate(run.names):
            if topic not in self._channel_ids:
                first = start + int(np.argmax(run.codes[start:] == code))
                if run.codes[first] == code:
                    if first == start:
                        self._register(topic)
                    else:
                        end = min(end, first)
        # Where the records from start on end, counted from the run's start: the bytes from
        # start on are ends - before (one cumulative sum a run, not one a chunk).
        ends = run.ends[start:end]
        before = int(run.ends[start - 1]) if start else 0
        # The writer closes its chunk once it holds more than chunk_size; the recorder
        # flushes once its pending bytes reach chunk_size: the first of the two ends the run.
        closes = min(
            int(np.searchsorted(ends, before + chunk_room(self._writer), side='right')),
            int(
                np.searchsorted(ends, before + self._chunk_size - self._pending_bytes, side='left')
            ),
        )
        end = min(end, start + closes + 1)
        sizes = run.sizes[start:end]
        codes = run.codes[start:end]
        log_times = run.log_times[start:end]
        publish = log_times if run.publish_times is None else run.publish_times[start:end]
        # Per topic (in the order of its first message): its messages' positions in the run.
        by_code = channel_groups(codes)
        sequences = np.empty(len(codes), dtype=np.int64)
        channel_of = np.zeros(len(run.names), dtype=np.uint16)
        groups = []
        for code, where in by_code:
            topic = run.names[code]
            sequences[where] = np.arange(
                self._counts[topic] + 1, self._counts[topic] + 1 + len(where)
            )
            channel_of[code] = channel = self._channel_ids[topic]
            groups.append((channel, where))
        add_message_run(
            self._writer,
            channel_of[codes],
            (sequences & 0xFFFFFFFF).astype(np.uint32),
            log_times,
            publish,
            sizes,
            run.datas[start:end],
            groups,
        )
        self._run_end = end
        # The recorder's book-keeping, as write() keeps it per message.
        segment = self._segment
        first, last = int(log_times.min()), int(log_times.max())
        if segment.start_ns is None or first < segment.start_ns:
            segment.start_ns = first
        if segment.end_ns is None or last > segment.end_ns:
            segment.end_ns = last
        segment.count += end - start
        nbytes = np.bincount(codes, weights=sizes, minlength=len(run.names)).tolist()
        for code, where in by_code:
            topic, taken = run.names[code], len(where)
            self._counts[topic] += taken
            self._segment_counts[topic] = self._segment_counts.get(topic, 0) + taken
            waiting = self._uncommitted.setdefault(topic, [0, 0])
            waiting[0] += taken
            waiting[1] += int(nbytes[code])
        self._pending_bytes += int(run.ends[end - 1]) - before
        self._pending_count += end - start
        self._flush_if_due()

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS now."""
        with self._lock:
            if not self._closed and self._state == 'recording':
                try:
                    self._flush_locked()
                except OSError as exc:
                    self._fail(exc)

    def split(self) -> None:
        """Finish the current segment now and start the next (no-op if it is empty)."""
        with self._lock:
            self._check_open()
            if self._state == 'recording' and self._segment.count:
                try:
                    self._rotate()
                except OSError as exc:
                    self._fail(exc)

    def close(self) -> None:
        """Finish the last segment and write the final metadata.yaml (idempotent)."""
        thread = None
        with self._lock:
            if self._closed:
                return
            self._stop.set()
            thread = self._thread
            if self._state == 'recording':
                try:
                    if self._segment.count == 0 and self._finished:
                        self._discard_empty_segment()
                    else:
                        self._finish_segment()
                except OSError as exc:
                    self._fail(exc)
            self._closed = True
            try:
                self._write_metadata()
            except OSError as exc:
                self._reason = self._reason or _describe(exc, METADATA_FILENAME)
            self._drop_reserve()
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
        index = self._next_index
        path = self.directory / f'{self.directory.name}_{index}.mcap'
        self._file = _SegmentFile(path)
        self._next_index += 1
        self._writer = Writer(
            self._file, chunk_size=self._chunk_size, compression=self._compression
        )
        # The same bytes, ~2x faster per message; runs of messages in one piece.
        self._fast = use_fast_chunks(self._writer, self._zstd_level, self._chunk_crc)
        self._writer.start(profile='ros2', library=f'acbb_ros recording, mcap {_MCAP_VERSION}')
        self._segment = _Segment(path)
        self._schema_ids = {}
        self._channel_ids = {}
        self._segment_counts = {}
        self._uncommitted = {}
        self._chunks = 0
        self._pending_bytes = 0
        self._pending_count = 0
        # Header and magic go to the file at once: an empty segment is a
        # valid (footer-less) MCAP that the salvage reader accepts.
        self._commit()
        self._flushed_bytes = self._file.tell()
        self._last_flush = time.monotonic()

    def _commit(self) -> None:
        """Hand what the MCAP writer wrote to the file (OSError on a write error)."""
        if self._file.pending:
            size = self._file.pending
            self._file.commit()
            if self._free_bytes is not None:  # kept current between checks
                self._free_bytes = max(self._free_bytes - size, 0)
            self._chunks += 1
            self._uncommitted = {}
            self._grow_reserve()

    # -- reserve, free space, failing and resuming ---------------------------

    def _finish_bytes(self) -> int:
        """Upper estimate of what finishing the open segment writes [bytes]."""
        pending = self._file.pending if self._file is not None else 0
        return (
            pending
            + self._chunk_size
            + self._chunks * CHUNK_INDEX_BYTES
            + sum(len(spec.message_definition) + 256 for spec in self._specs.values())
            + FINISH_FIXED_BYTES
        )

    def _grow_reserve(self) -> None:
        """Keep the reserve at least as large as finishing the segment needs (OSError)."""
        if not self._reserve_minimum:
            return
        needed = self._reserve_minimum
        if self._file is not None:
            needed = max(needed, self._finish_bytes())
        if needed <= self._reserve_size:
            return
        # Grow in steps of a quarter of the minimum so this runs rarely.
        target = needed + self._reserve_minimum // 4
        fd = os.open(self.directory / RESERVE_FILENAME, os.O_WRONLY | os.O_CREAT, 0o644)
        try:
            os.posix_fallocate(fd, 0, target)
        finally:
            os.close(fd)
        self._reserve_size = target

    def _drop_reserve(self) -> None:
        try:
            (self.directory / RESERVE_FILENAME).unlink()
        except OSError:
            pass
        self._reserve_size = 0

    def _check_space(self, force: bool = False) -> None:
        """Measure free space; resume a paused recording when there is room."""
        now = time.monotonic()
        if not force and now < self._last_space_check + SPACE_CHECK_PERIOD_S:
            return
        self._last_space_check = now
        try:
            stat = os.statvfs(self.directory)
        except OSError:
            self._free_bytes = None
            return
        self._free_bytes = stat.f_bavail * stat.f_frsize
        if self._state == 'paused' and not self._closed:
            needed = self._min_free_bytes + self._reserve_minimum + 2 * self._chunk_size
            if self._free_bytes >= needed:
                self._resume()

    def _resume(self) -> None:
        """Go on in a new segment after a full disk (stay paused if it is still full)."""
        try:
            self._grow_reserve()
            self._open_segment()
            self._write_metadata()
        except OSError as exc:
            self._reason = _describe(exc, 'resuming')
            self._abandon_segment()
            self._drop_reserve()
            return
        self._state = 'recording'
        self._resumes += 1

    def _fail(self, exc: OSError) -> None:
        """
        Stop recording after a write error, keeping what is on disk readable.

        The reserve is released (a full disk then has room), the segment in
        progress finished if possible, else cut at its last complete piece
        and left out of metadata.yaml (``acbb salvage`` reads it); messages
        not on disk are counted as lost.
        """
        self._failures += 1
        name = self._segment.path.name if self._segment is not None else METADATA_FILENAME
        self._reason = _describe(exc, name)
        space = exc.errno in SPACE_ERRNOS
        if space:
            self._drop_reserve()
        if self._segment is not None:
            try:
                if self._segment.count == 0:
                    self._discard_empty_segment()
                else:
                    self._finish_segment()
            except OSError:
                if not self._end_without_summary():
                    self._abandon_segment()
        self._state = 'paused' if space and self._resume_on_space else 'stopped'
        try:
            self._write_metadata()
        except OSError:
            pass  # the previous metadata.yaml stays (atomic replace), listing complete segments
        if not space:
            self._drop_reserve()
        self._last_space_check = time.monotonic()

    def _end_without_summary(self) -> bool:
        """
        End the open segment after its last complete piece, without a summary.

        What did not reach the file is counted as lost; the segment is then a
        complete, listed MCAP file (readers scan it). False if even the 50
        bytes of :data:`MCAP_TAIL_WITHOUT_SUMMARY` cannot be written.
        """
        segment, stream = self._segment, self._file
        try:
            stream.end_with(MCAP_TAIL_WITHOUT_SUMMARY)
            stream.fsync()
        except OSError:
            return False
        stream.close()
        for topic, (count, size) in self._uncommitted.items():
            self._counts[topic] -= count
            self._lost[topic] += count
            self._lost_bytes += size
            segment.count -= count
        self._segment, self._writer, self._file = None, None, None
        self._finishing = False
        self._segment_counts = {}
        self._uncommitted = {}
        if segment.count > 0:
            self._finished.append(segment)
        else:
            try:
                segment.path.unlink()
            except OSError:
                pass
        return True

    def _abandon_segment(self) -> None:
        """Close the open segment as it is on disk; count what it holds as lost."""
        segment, self._segment = self._segment, None
        stream, self._file, self._writer = self._file, None, None
        self._finishing = False
        if stream is not None:
            stream.close()
        if segment is None:
            return
        for topic, count in self._segment_counts.items():
            self._counts[topic] -= count
            self._lost[topic] += count
        self._lost_bytes += sum(size for _, size in self._uncommitted.values())
        self._segment_counts = {}
        self._uncommitted = {}
        if segment.count == 0 or stream is None or stream.committed == 0:
            try:
                segment.path.unlink()
            except OSError:
                pass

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
            self._commit()
            if self._fsync:
                self._file.fsync()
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
                self._check_space()
                if self._state != 'recording':
                    timeout = SPACE_CHECK_PERIOD_S
                    continue
                if time.monotonic() - self._last_flush >= self._flush_interval_s:
                    try:
                        self._flush_locked()
                    except OSError as exc:
                        self._fail(exc)
                        timeout = SPACE_CHECK_PERIOD_S
                        continue
                timeout = min(
                    max(
                        self._last_flush + self._flush_interval_s - time.monotonic(),
                        MIN_FLUSH_WAIT_S,
                    ),
                    SPACE_CHECK_PERIOD_S,
                )

    def _finish_segment(self) -> None:
        """Write the segment's summary and footer; on OSError it stays open, unlisted."""
        segment = self._segment
        if segment is None:
            return
        writer, stream = self._writer, self._file
        if not self._finishing:
            # The whole-bag metadata, as rosbag2's MCAP plugin embeds it, so a
            # single segment file still says what it belongs to (computed as
            # if this segment were finished already).
            open_counts = self._segment_counts
            self._finished.append(segment)
            self._segment, self._segment_counts = None, {}
            try:
                text = dump_yaml(self._metadata()['rosbag2_bagfile_information'])
            finally:
                self._finished.pop()
                self._segment, self._segment_counts = segment, open_counts
            writer.add_metadata('rosbag2', {'serialized_metadata': text})
            writer.finish()
            self._finishing = True
        stream.commit()  # a retry after an error commits what finish() wrote before
        if self._durable:
            stream.fsync()
        stream.close()
        self._finishing = False
        self._finished.append(segment)
        self._segment, self._writer, self._file = None, None, None
        self._segment_counts = {}
        self._uncommitted = {}

    def _discard_empty_segment(self) -> None:
        """Drop the open segment that never got a message (after a split)."""
        segment, self._segment = self._segment, None
        stream, self._file, self._writer = self._file, None, None
        self._finishing = False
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
        text = dump_yaml(self._metadata())
        _atomic_write(self.directory / METADATA_FILENAME, text, self._durable)


def _describe(exc: OSError, doing: str) -> str:
    """One line for a write error: ``'[Errno 28] No space left on device (bag_0.mcap)'``."""
    if exc.errno is not None:
        return f'[Errno {exc.errno}] {exc.strerror or os.strerror(exc.errno)} ({doing})'
    return f'{exc} ({doing})'


def _atomic_write(path: Path, text: str, durable: bool = True) -> None:
    """Replace ``path`` by ``text`` so that readers see old or new, never half.

    ``durable``: fsync the file and its folder (so that a power loss leaves old or new too).
    """
    tmp = path.with_name(path.name + '.tmp')
    try:
        with open(tmp, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            if durable:
                os.fsync(stream.fileno())
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    os.replace(tmp, path)
    if not durable:
        return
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
