"""
The messages of an open rosbags ``AnyReader``, in batches, read from the MCAP chunks directly.

rosbags' ``AnyReader.messages`` yields one message per ``next`` through a
merge of per-chunk generators, each message parsed through a ``BytesIO``;
for the ~13 000 messages of a 60 s rig bag that is ~0.2 s of CPU, about as
much as the replay spends on solving them. :func:`message_batches` gives the
same messages in the same order, as lists (one per run of chunks that
overlap in time): the chunks that rosbags indexed when it opened the bag
are read and decompressed once each (with rosbags' own ``decompress``, so
sizes and CRCs are checked the same way) and their message records parsed
in one loop.

The order is rosbags': within one file, messages by log time, ties in the
order of their chunk's offset and then of their place in the chunk; files
one after the other as metadata.yaml lists them. Whatever this route does
not cover -- sqlite3 storage, unindexed MCAP files, compression per message
or per file, more than one bag -- goes through ``AnyReader.messages``
(batched the same way).
"""

from __future__ import annotations

import struct
import weakref
import zlib

import numpy as np

try:
    import zstandard
except ImportError:  # pragma: no cover - a dependency of mcap; rosbags decompresses then
    zstandard = None

#: Messages per batch from the general route (rosbags' iterator).
GENERAL_BATCH = 512
#: MCAP opcode of a Message record.
_MESSAGE = 0x05
#: Bytes before a record's body: opcode (1) and length (8).
_RECORD_HEAD = 9
#: Bytes of a message record's body before the data: channel, sequence, log and publish time.
_MESSAGE_FIELDS = 22
_LENGTH = struct.Struct('<Q')
#: A message record up to its log time: opcode, length, channel, (sequence: skipped), log time.
_MESSAGE_HEAD = struct.Struct('<BQH4xQ')
_CRC = struct.Struct('<I')
#: Offset of a chunk record's CRC field from the record's start: opcode and length (9),
#: message start and end time and uncompressed size (24).
_CHUNK_CRC_AT = 9 + 24
#: Offset of the compression string's text: after the CRC (4) and the string's length (4),
#: as rosbags counts it (9 + 40 + the compression's length is where the data starts).
_CHUNK_DATA_AT = 9 + 40
#: Most bytes of decompressed chunks kept per reader for its next reading (``keep``): the
#: replay's first chunks, which measuring the vibration rate read (10 s of a rig bag: two
#: 1 MiB chunks), are not read and decompressed twice; a bag with larger chunks keeps fewer.
KEEP_BYTES = 4 << 20
#: reader -> {(file, chunk offset): the chunk's records, decompressed and checked}
_KEPT = weakref.WeakKeyDictionary()


def message_batches(reader, connections, keep=False):
    """
    Yield lists of ``(connection, log_time [ns], raw CDR bytes)`` of ``connections``.

    Together, in order, the messages of ``reader.messages(connections=connections)``.

    Parameters
    ----------
    reader : rosbags.highlevel.AnyReader
        An open reader.
    connections : list
        Connections of ``reader`` (not empty).
    keep : bool
        Keep the chunks decompressed here (up to :data:`KEEP_BYTES`) for the
        next reading of ``reader`` (of any connections), which takes them
        instead of reading them again: for a first look at the start of a bag.

    Raises
    ------
    Exception
        What reading a damaged chunk raises (rosbags' ``ReaderError`` for a
        bad size or CRC); the batches before it were yielded.

    """
    plan = _plan(reader, connections)
    if plan is None:
        yield from _batched(reader.messages(connections=connections), GENERAL_BATCH)
        return
    kept = _KEPT.get(reader)
    if keep and kept is None:
        kept = _KEPT[reader] = {}
    for path, channels, chunks in plan:
        with open(path, 'rb') as stream:
            source = _ChunkFile(stream, path, kept, keep)
            for group in _overlapping(chunks):
                batch = _read_group(source, group, channels)
                if batch:
                    yield batch


def fast_route(reader, connections):
    """Return whether :func:`message_batches` reads the chunks itself (else via rosbags)."""
    return _plan(reader, connections) is not None


def _batched(iterator, size):
    batch = []
    try:
        for item in iterator:
            batch.append(item)
            if len(batch) >= size:
                yield batch
                batch = []
    except Exception:
        if batch:
            yield batch  # what came before the damage, then the error
        raise
    if batch:
        yield batch


def _plan(reader, connections):
    """[(path, {channel id: connection}, chunks)] per MCAP file, or None: rosbags reads."""
    try:
        from rosbags.rosbag2.reader import DirectoryReader
        from rosbags.rosbag2.storage_mcap import McapReader, decompress  # noqa: F401
    except ImportError:
        return None
    readers = getattr(reader, 'readers', None)
    if not connections or not readers or len(readers) != 1:
        return None
    top = getattr(readers[0], 'storage', None)
    if isinstance(top, DirectoryReader):
        if getattr(top.metadata, 'compression_mode', None):
            return None  # messages or the files compressed: rosbags decompresses them
        storages = list(top.storages)
        owned = [c for c in connections if c.owner is top]
    elif isinstance(top, McapReader):
        storages = [top]
        owned = [c for c in connections if c.owner is top]
    else:
        return None
    if len(owned) != len(connections):
        return None
    plan = []
    for storage in storages:
        if not isinstance(storage, McapReader) or not getattr(storage, 'chunks', None):
            return None  # no chunk index: rosbags scans the file
        if storage is top:
            channels = {c.id: c for c in owned}
        else:
            channels = _channel_map(storage, owned)
        chunks = [
            chunk
            for chunk in storage.chunks
            if any(chunk.channel_count.get(cid, 0) for cid in channels)
        ]
        if channels and chunks:
            plan.append((storage.path, channels, chunks))
    return plan


def _channel_map(storage, connections):
    """{channel id of the file: connection}, matched as rosbags' DirectoryReader matches them."""
    out = {}
    for x in storage.connections:
        match = next(
            (
                y
                for y in connections
                if y.topic == x.topic
                and y.msgtype == x.msgtype
                and y.ext == x.ext
                and (not x.digest or not y.digest or y.digest == x.digest)
            ),
            None,
        )
        if match is not None:
            out[x.id] = match
    return out


def _overlapping(chunks):
    """Yield lists of chunks in order of start time whose time ranges overlap one another.

    No message of a later list can come before one of an earlier list.
    """
    chunks = sorted(chunks, key=lambda c: (c.message_start_time, c.chunk_start_offset))
    group, end = [], None
    for chunk in chunks:
        if group and chunk.message_start_time > end:
            yield group
            group, end = [], None
        group.append(chunk)
        end = chunk.message_end_time if end is None else max(end, chunk.message_end_time)
    if group:
        yield group


def _decompress(data, compression, size, crc):
    """Return a chunk's records, checked as rosbags checks them (size, CRC; else ReaderError).

    zstd through ``zstandard`` (the ``mcap`` writer's compressor), ~2x faster
    than the decompressor rosbags uses; anything else through rosbags.
    """
    if compression == 'zstd' and zstandard is not None:
        raw = zstandard.decompress(data, max_output_size=size)
    elif compression == '':
        raw = data
    else:
        from rosbags.rosbag2.storage_mcap import decompress

        return decompress(data, compression, size, crc)
    if len(raw) != size:
        raise _reader_error(f'size mismatch: expected {size} bytes, got {len(raw)}')
    if crc and zlib.crc32(raw) != crc:
        raise _reader_error('checksum mismatch')
    return raw


def _read_group(source, group, channels):
    """Return the messages of a group of chunks in rosbags' order (time, chunk offset, place).

    ``source``: the :class:`_ChunkFile` of their file.
    """
    parts = []
    for chunk in sorted(group, key=lambda c: c.chunk_start_offset):
        raw = source.records(chunk)
        parts.append(_messages(raw, channels, chunk.message_start_time, chunk.message_end_time))
    if len(parts) == 1:
        messages, times = parts[0]
        if times is None:  # in order of log time already
            return messages
        order = np.argsort(np.array(times, dtype=np.uint64), kind='stable')
        return [messages[k] for k in order.tolist()]
    messages = [m for part, _ in parts for m in part]
    times = np.array([m[1] for m in messages], dtype=np.uint64)
    # A stable sort of the messages in (chunk offset, place) order by log time is
    # rosbags' merge by (log time, chunk offset) of chunks sorted by log time.
    order = np.argsort(times, kind='stable')
    return [messages[k] for k in order.tolist()]


class _ChunkFile:
    """The chunks of one open MCAP file, read and decompressed one at a time.

    ``kept``: chunks decompressed before, {(path, offset): records}, taken from
    there instead of the file; with ``keep`` those read here are added to it.
    A zstd chunk's compressed bytes are read into one buffer used again for
    each (not ~1 MiB of fresh pages a chunk: page faults); the records are
    ``zstandard``'s own new ``bytes``.
    """

    def __init__(self, stream, path, kept, keep):
        self.stream, self.path, self.kept, self.keep = stream, path, kept, keep
        self._buffer = bytearray()

    def records(self, chunk):
        """Return a chunk's records, decompressed and checked (from ``kept`` if they are there)."""
        key, kept, stream = (self.path, chunk.chunk_start_offset), self.kept, self.stream
        if kept:
            raw = kept.get(key) if self.keep else kept.pop(key, None)
            if raw is not None:
                return raw
        stream.seek(chunk.chunk_start_offset + _CHUNK_CRC_AT)
        (crc,) = _CRC.unpack(_read_exact(stream, 4))
        stream.seek(chunk.chunk_start_offset + _CHUNK_DATA_AT + len(chunk.compression))
        size = chunk.compressed_size
        if chunk.compression == 'zstd' and zstandard is not None:
            if len(self._buffer) < size:
                self._buffer = bytearray(size)
            with memoryview(self._buffer) as whole, whole[:size] as data:
                got = stream.readinto(data)
                if got != size:
                    raise _reader_error(f'the file ends {size - got} bytes into a chunk')
                raw = _decompress(data, chunk.compression, chunk.uncompressed_size, crc)
        else:  # the records are (or come from) the bytes read: their own object
            data = _read_exact(stream, size)
            raw = _decompress(data, chunk.compression, chunk.uncompressed_size, crc)
        if self.keep and sum(map(len, kept.values())) + len(raw) <= KEEP_BYTES:
            kept[key] = raw
        return raw


def _messages(raw, channels, start, end):
    """Return the message records of ``channels`` in a chunk, in file order, and their times.

    Only those in the chunk's time range, as rosbags keeps them. The times are
    None when the records are in order of log time (most chunks).
    """
    messages = []
    append = messages.append
    ordered, previous = True, start
    size = len(raw)
    position = 0
    unpack, whole = _MESSAGE_HEAD.unpack_from, _MESSAGE_HEAD.size
    last = size - whole  # a record starting after this cannot be a whole message
    while position < size:
        if position <= last:
            opcode, length, channel, log_time = unpack(raw, position)
        elif position + _RECORD_HEAD <= size:
            opcode, length = raw[position], _LENGTH.unpack_from(raw, position + 1)[0]
        else:
            raise _reader_error('a chunk ends inside a record header')
        body = position + _RECORD_HEAD
        following = body + length
        if following > size:
            raise _reader_error('a record runs past the end of its chunk')
        if opcode == _MESSAGE:
            if length < _MESSAGE_FIELDS:
                raise _reader_error('a message record is too short')
            connection = channels.get(channel)
            if connection is not None and start <= log_time <= end:
                append((connection, log_time, raw[body + _MESSAGE_FIELDS : following]))
                if log_time < previous:
                    ordered = False
                previous = log_time
        position = following
    return messages, None if ordered else [m[1] for m in messages]


def _read_exact(stream, size):
    data = stream.read(size)
    if len(data) != size:
        raise _reader_error(f'the file ends {size - len(data)} bytes into a chunk')
    return data


def _reader_error(text):
    from rosbags.rosbag2.errors import ReaderError

    return ReaderError(f'Chunk is damaged: {text}.')
