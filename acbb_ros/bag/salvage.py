"""
Salvage of broken recordings: every intact record of a killed or cut MCAP bag, into a clean bag.

The reader is sequential (no index, no footer needed); see
:mod:`acbb_ros.bag.writer` for the layout it recovers.
"""

from __future__ import annotations

import dataclasses
import io
import re
import struct
import sys
import zlib
from pathlib import Path
from typing import Iterator, Optional

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from acbb_ros.errors import ConfigError


from acbb_ros.bag.writer import (
    DEFAULT_CHUNK_SIZE,
    BagRecorder,
    RecordingError,
    TopicSpec,
    load_qos_profiles,
    message_definition,
)

#: MCAP file magic, at the start (and after the footer) of every file.
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: Opcode (1 byte) and record length (8 bytes) that start every MCAP record.
RECORD_PREFIX = struct.Struct('<BQ')
#: Chunk record fixed head: start, end, uncompressed size, uncompressed crc.
CHUNK_HEAD = struct.Struct('<QQQI')
#: Largest record the salvage reader accepts [bytes]; a larger length field
#: in a damaged file is garbage and must not make us allocate gigabytes.
SALVAGE_RECORD_LIMIT = 1 << 30

_SEGMENT_INDEX = re.compile(r'_(\d+)\.mcap$')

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
    damaged_chunks : tuple of str
        One text per chunk skipped because it was damaged.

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
    damaged_chunks: tuple = ()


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
        lines = [
            f'salvaged {self.message_count} messages from {len(self.segments)} '
            f'file(s) of {self.source} into {self.out_dir}'
        ]
        for topic, count in sorted(self.messages_per_topic.items()):
            lines.append(f'  {topic}: {count}')
        if self.last_log_time_ns is not None:
            span = (self.last_log_time_ns - self.first_log_time_ns) * 1e-9
            lines.append(
                f'  last message at {self.last_log_time_ns * 1e-9:.9f} s '
                f'(log time), {span:.3f} s recorded'
            )
        lines.append(f'  {self.bytes_discarded} bytes discarded')
        for seg in self.segments:
            state = 'complete' if seg.complete else f'truncated ({seg.problem})'
            extra = []
            if seg.partial_chunk_messages:
                extra.append(f'{seg.partial_chunk_messages} from a cut chunk')
            if seg.orphan_messages:
                extra.append(f'{seg.orphan_messages} without channel dropped')
            more = f' ({", ".join(extra)})' if extra else ''
            lines.append(
                f'  {seg.path.name}: {state}, {seg.messages} messages{more}, '
                f'{seg.bytes_discarded} bytes discarded'
            )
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
        stream = ReadDataStream(io.BytesIO(data[pos + RECORD_PREFIX.size : stop]))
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
    """
    Sequential reader of one possibly truncated, footer-less or damaged MCAP file.

    The one recovery route for every kind of damage. Records are read in
    order, so a file cut short or never closed yields everything before the
    cut. A chunk that fails its CRC or does not decompress is skipped. When
    the file was closed, its summary section (read first, through the
    footer) supplies the schemas and channels, so messages after a lost
    channel record are not orphans, and its chunk index lets the reading
    resume at the next chunk after a record whose framing is damaged.
    """

    def __init__(self, path: Path):
        self.path = path
        self.size = path.stat().st_size
        self.complete = False
        self.problem = ''
        self.good_end = 0
        self.corrupt_bytes = 0
        self.partial_messages = 0
        self.damaged_chunks = []  #: one text per chunk skipped
        self.summary = _closed_file_summary(path)
        starts = self.summary.chunk_indexes if self.summary is not None else ()
        self._chunk_starts = sorted(index.chunk_start_offset for index in starts)

    def records(self) -> Iterator[tuple[object, bool]]:
        """Yield (record, from_cut_chunk) for Schema, Channel, Message records."""
        if self.summary is not None:
            yield from ((schema, False) for schema in self.summary.schemas.values())
            yield from ((channel, False) for channel in self.summary.channels.values())
        with open(self.path, 'rb') as stream:
            start, skip_magic = 0, False
            while start is not None:
                start = yield from self._read_from(stream, start, skip_magic)
                skip_magic = True
            if not self.complete and self.good_end < self.size and self.good_end > 0:
                stream.seek(self.good_end)
                for inner in self._cut_chunk(stream.read()):
                    yield inner, True

    def _read_from(self, stream, offset, skip_magic):
        """Read records from byte ``offset``; return where to resume after damage, or None."""
        stream.seek(offset)
        counting = _CountingReader(stream)
        reader = StreamReader(
            counting,
            skip_magic=skip_magic,
            emit_chunks=True,
            record_size_limit=SALVAGE_RECORD_LIMIT,
        )
        iterator = reader.records
        in_data_section = True
        while True:
            before = offset + counting.count
            try:
                record = next(iterator)
            except StopIteration:
                return None
            except (McapError, struct.error, UnicodeDecodeError, ValueError) as exc:
                resume = self._next_chunk_after(before)
                if resume is None:
                    self.problem = self._describe(exc, counting.short)
                    return None
                self._skip_chunk(before, resume, f'{type(exc).__name__}: {exc}')
                return resume
            if counting.short:
                resume = self._next_chunk_after(before)
                if resume is None:
                    self.problem = 'file ends inside a record'
                    return None
                self._skip_chunk(before, resume, 'record longer than its chunk')
                return resume
            self.good_end = offset + counting.count
            if isinstance(record, Footer):
                self.complete = True
                return None
            if isinstance(record, DataEnd):
                in_data_section = False  # the summary follows (read first, through the footer)
            if not in_data_section:
                continue
            if isinstance(record, Chunk):
                try:
                    data = _decompress(record.compression, record.data, record.uncompressed_size)
                    if record.uncompressed_crc and zlib.crc32(data) != record.uncompressed_crc:
                        raise RecordingError('chunk CRC mismatch')
                except Exception as exc:  # noqa: BLE001 - a bad chunk is skipped, not fatal
                    self._skip_chunk(before, self.good_end, f'{type(exc).__name__}: {exc}')
                    continue
                for inner in _inner_records(data):
                    yield inner, False
            elif isinstance(record, (Schema, Channel, Message)):
                yield record, False

    def _next_chunk_after(self, position):
        """Start of the first indexed chunk after ``position`` [bytes], or None."""
        for start in self._chunk_starts:
            if start > position:
                return start
        return None

    def _skip_chunk(self, start, end, reason):
        self.corrupt_bytes += end - start
        self.damaged_chunks.append(f'chunk at byte {start} damaged ({reason}), skipped')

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
        body = tail[RECORD_PREFIX.size :]
        try:
            pos = CHUNK_HEAD.size
            (name_length,) = struct.unpack_from('<I', body, pos)
            pos += 4
            compression = body[pos : pos + name_length].decode('utf-8')
            pos += name_length
            (data_length,) = struct.unpack_from('<Q', body, pos)
            pos += 8
        except (struct.error, UnicodeDecodeError):
            return
        data = _decompress_prefix(compression, body[pos : pos + data_length])
        for inner in _inner_records(data):
            if isinstance(inner, Message):
                self.partial_messages += 1
            yield inner


def _closed_file_summary(path: Path):
    """Read the summary section of a closed MCAP file (schemas, channels, chunk index), or None."""
    try:
        with open(path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
    except Exception:  # noqa: BLE001 - no readable footer or summary: read in sequence only
        return None
    return summary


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


def salvage(
    broken, out_dir, *, compression: str = 'zstd', chunk_size: int = 16 * DEFAULT_CHUNK_SIZE
) -> SalvageReport:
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
    recorder = BagRecorder(
        out,
        {},
        chunk_size=chunk_size,
        compression=compression,
        flush_interval_s=None,
        background_flush=False,
    )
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
                    recorder.write(
                        channel.topic, record.data, record.log_time, record.publish_time
                    )
                    recovered += 1
                    per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
                    stamp = record.log_time
                    seg_last = stamp if seg_last is None else max(seg_last, stamp)
                    first = stamp if first is None else min(first, stamp)
                    last = stamp if last is None else max(last, stamp)
            discarded = 0 if scanner.complete else scanner.size - scanner.good_end
            segments.append(
                SegmentSalvage(
                    path=path,
                    size_bytes=scanner.size,
                    complete=scanner.complete,
                    messages=recovered,
                    partial_chunk_messages=scanner.partial_messages,
                    orphan_messages=orphans,
                    bytes_discarded=discarded + scanner.corrupt_bytes,
                    last_log_time_ns=seg_last,
                    problem='' if scanner.complete else (scanner.problem or 'no footer'),
                    damaged_chunks=tuple(scanner.damaged_chunks),
                )
            )
    finally:
        recorder.close()
    return SalvageReport(
        source=source,
        out_dir=out,
        segments=tuple(segments),
        messages_per_topic=per_topic,
        first_log_time_ns=first,
        last_log_time_ns=last,
    )
