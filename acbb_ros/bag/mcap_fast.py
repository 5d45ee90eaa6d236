"""
A faster message path for the ``mcap`` writer: the same bytes, one ``struct.pack`` per message.

``mcap``'s :class:`~mcap._chunk_builder.ChunkBuilder` writes a message record
field by field (seven small writes and a seek back to patch the length);
with the :class:`~mcap.records.Message` object the writer builds first, that
is ~70 % of the cost of recording a message from Python. A replay writes
~500 messages per second of bag, so this shows. :class:`FastChunkBuilder`
keeps the builder's bookkeeping (times, message indexes) and writes each
record in one piece; :func:`use_fast_chunks` puts one into a
:class:`mcap.writer.Writer`, together with an ``add_message`` that keeps the
writer's statistics without building the Message. The bytes are the
library's (``test_mcap_fast`` compares the two files); with an ``mcap`` laid
out differently from the pinned one, nothing is changed.

:func:`add_message_run` adds a run of messages at once (what the replay
writes per batch of cycles): the fixed-size record headers are one numpy
structured array, the records one ``bytes`` join, the message indexes one
array per channel; the bytes are again those of adding them one by one.
"""

import functools
import struct
import types
import zlib

import numpy as np
from mcap._chunk_builder import ChunkBuilder
from mcap.opcode import Opcode
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.writer import CompressionType, IndexType

try:
    import zstandard
except ImportError:  # pragma: no cover - a dependency of mcap
    zstandard = None

#: The zstd level of the ``mcap`` writer (``zstandard.compress``'s default).
LIBRARY_ZSTD_LEVEL = 3
#: A message record's opcode, length, channel id, sequence, log and publish time.
_MESSAGE_HEADER = struct.Struct('<BQHIQQ')
#: Bytes of a message record after its length field, besides the data.
_MESSAGE_FIELDS = 22
#: The fields of :data:`_MESSAGE_HEADER` as a packed numpy record (31 bytes, no padding).
_HEADER_DTYPE = np.dtype(
    [
        ('opcode', 'u1'),
        ('length', '<u8'),
        ('channel', '<u2'),
        ('sequence', '<u4'),
        ('log_time', '<u8'),
        ('publish_time', '<u8'),
    ]
)
#: Bytes of a message record besides the data: opcode, length and the fields.
MESSAGE_HEADER_SIZE = _HEADER_DTYPE.itemsize
#: A header as one opaque item: a void array's tolist gives one ``bytes`` object per item.
_HEADER_BYTES = np.dtype(f'V{MESSAGE_HEADER_SIZE}')
#: A message index record's opcode, length, channel id and records' byte length.
_INDEX_HEADER = struct.Struct('<BQHI')
#: Bytes of a message index record after its length field, besides the entries.
_INDEX_FIELDS = 6
#: A chunk record up to its compression string: opcode, length, message start and end time,
#: uncompressed size and CRC, the compression string's length.
_CHUNK_HEAD = struct.Struct('<BQQQQII')
#: Bytes of a chunk record after its length field, besides the compression string and data:
#: the three times and sizes (24), the CRC (4), the string's length (4), the data's (8).
_CHUNK_FIELDS = 40
_LENGTH = struct.Struct('<Q')


class FastMessageIndex(MessageIndex):
    """
    A :class:`MessageIndex` that takes runs of entries as arrays and writes itself in one piece.

    ``records`` takes single ``(log_time, offset)`` tuples as the library's
    does; :meth:`extend` takes a ``(n, 2)`` uint64 array of them. The order
    of the entries is the order they came in.
    """

    def __init__(self, channel_id, records):
        super().__init__(channel_id=channel_id, records=records)
        self.parts = []  #: (n, 2) uint64 arrays, each after the tuples before it

    def extend(self, entries):
        if self.records:
            self.parts.append(np.array(self.records, dtype='<u8').reshape(-1, 2))
            self.records.clear()
        self.parts.append(entries)

    def entries(self):
        """All entries in order, as one ``(n, 2)`` little-endian uint64 array."""
        parts = list(self.parts)
        if self.records:
            parts.append(np.array(self.records, dtype='<u8').reshape(-1, 2))
        if not parts:
            return np.zeros((0, 2), dtype='<u8')
        return np.concatenate(parts).astype('<u8', copy=False)

    def write(self, stream):
        stream.write(self.record())

    def record(self):
        """Return the message index record's bytes (what :meth:`write` writes)."""
        entries = self.entries()
        size = entries.nbytes
        return (
            _INDEX_HEADER.pack(Opcode.MESSAGE_INDEX, _INDEX_FIELDS + size, self.channel_id, size)
            + entries.tobytes()
        )


class FastChunkBuilder(ChunkBuilder):
    """
    A :class:`ChunkBuilder` whose messages are written in one piece each.

    With ``reuse_buffer`` (what :func:`_finalize_chunk` sets: it takes the
    records with :meth:`records_view`, never :meth:`end`) the records'
    buffer is kept from chunk to chunk: each chunk is written over the last
    one's memory instead of ~1 MiB of fresh pages (~250 page faults) a chunk.
    """

    reuse_buffer = False

    def records_view(self):
        """Return the chunk's records so far: a memoryview of the buffer (release it after use)."""
        buffer = self.record_writer._buffer
        with buffer.getbuffer() as whole:
            return whole[: buffer.tell()]

    def reset(self):
        if not self.reuse_buffer:
            super().reset()
            return
        self.message_end_time = 0
        self.message_indices.clear()
        self.message_start_time = 0
        self.record_writer._buffer.seek(0)  # overwritten by the next chunk, up to its tell()
        self.num_messages = 0

    def add_message(self, message):
        self.add_fields(
            message.channel_id,
            message.log_time,
            message.data,
            message.publish_time,
            message.sequence,
        )

    def add_fields(self, channel_id, log_time, data, publish_time, sequence):
        """Add a message given by its fields (no :class:`~mcap.records.Message` built)."""
        if self.num_messages == 0 or log_time < self.message_start_time:
            self.message_start_time = log_time
        if log_time > self.message_end_time:
            self.message_end_time = log_time
        index = self._index(channel_id)
        buffer = self.record_writer._buffer  # replaced at every chunk's end: look it up
        index.records.append((log_time, buffer.tell()))
        self.num_messages += 1
        buffer.write(
            _MESSAGE_HEADER.pack(
                Opcode.MESSAGE,
                _MESSAGE_FIELDS + len(data),
                channel_id,
                sequence,
                log_time,
                publish_time,
            )
        )
        buffer.write(data)

    def _index(self, channel_id):
        index = self.message_indices.get(channel_id)
        if index is None:
            index = self.message_indices[channel_id] = FastMessageIndex(channel_id, [])
        return index

    def add_run(self, channel_ids, sequences, log_times, publish_times, sizes, datas, groups=None):
        """Add messages given as arrays of their fields (sizes: whole records [bytes]).

        The same bytes and index entries as :meth:`add_fields` of each in turn.
        ``groups``: :func:`channel_groups` of ``channel_ids``, if known.
        """
        count = len(datas)
        if not count:
            return
        buffer = self.record_writer._buffer
        base = buffer.tell()
        header = np.empty(count, dtype=_HEADER_DTYPE)
        header['opcode'] = Opcode.MESSAGE
        header['length'] = sizes - (MESSAGE_HEADER_SIZE - _MESSAGE_FIELDS)
        header['channel'] = channel_ids
        header['sequence'] = sequences
        header['log_time'] = log_times
        header['publish_time'] = publish_times
        entries = np.empty((count, 2), dtype='<u8')  # (log time, offset in the chunk)
        entries[:, 0] = log_times
        entries[:, 1] = np.cumsum(sizes) - sizes + base
        first, last = int(log_times.min()), int(log_times.max())
        if self.num_messages == 0 or first < self.message_start_time:
            self.message_start_time = first
        if last > self.message_end_time:
            self.message_end_time = last
        if groups is None:
            groups = channel_groups(channel_ids)
        if len(groups) == 1:
            self._index(groups[0][0]).extend(entries)
        else:
            for channel, where in groups:
                self._index(channel).extend(entries[where])
        self.num_messages += count
        # One bytes object a header, not a memoryview: bytes are not tracked by the garbage
        # collector, whose collections tens of thousands of new memoryviews trigger (~10x the
        # cost). The records as opaque (void) items: tolist makes them in one C loop, ~7x
        # cheaper than slicing the header block in Python.
        pieces = [None] * (2 * count)
        pieces[0::2] = header.view(_HEADER_BYTES).tolist()
        pieces[1::2] = datas
        buffer.writelines(pieces)  # one copy (a join would be two)


def channel_groups(channel_ids):
    """
    Split a run by channel: ``[(channel id, positions of its messages)]``.

    The channels in the order of their first message (the order the
    message indexes, dicts, take them in), each one's positions ascending:
    one stable sort of the run instead of a mask per channel.
    """
    channel_ids = np.asarray(channel_ids)
    if not len(channel_ids):
        return []
    order = np.argsort(channel_ids, kind='stable')
    ordered = channel_ids[order]
    starts = np.flatnonzero(np.concatenate(([True], ordered[1:] != ordered[:-1])))
    bounds = np.append(starts, len(order)).tolist()
    channels = ordered[starts].tolist()
    return [
        (channels[g], order[bounds[g] : bounds[g + 1]])
        for g in np.argsort(order[starts]).tolist()  # by each channel's first message
    ]


def chunk_room(writer):
    """Bytes the chunk in progress of a fast writer takes before it closes [bytes].

    The writer closes a chunk once it holds more than its chunk size.
    """
    return writer._Writer__chunk_size - writer._Writer__chunk_builder.count


def add_message_run(
    writer, channel_ids, sequences, log_times, publish_times, sizes, datas, groups=None
):
    """
    Add a run of messages to a writer that :func:`use_fast_chunks` set up.

    The same statistics and bytes as its ``add_message`` of each message in
    turn, provided the chunk in progress does not close inside the run:
    the caller ends a run at the first message after which it holds more than
    the chunk size (:func:`chunk_room`); that chunk is closed here.

    Parameters
    ----------
    writer : mcap.writer.Writer
    channel_ids, sequences, log_times, publish_times, sizes : numpy.ndarray
        One entry per message; ``sizes`` are whole records: data plus
        :data:`MESSAGE_HEADER_SIZE` [bytes]. Times as uint64 [ns].
    datas : list of bytes
        The serialized messages.
    groups : list, optional
        :func:`channel_groups` of ``channel_ids``, if the caller has it.

    """
    if not len(datas):
        return
    statistics = writer._Writer__statistics
    first, last = int(log_times.min()), int(log_times.max())
    if statistics.message_count == 0 or first < statistics.message_start_time:
        statistics.message_start_time = first
    if last > statistics.message_end_time:
        statistics.message_end_time = last
    per_channel = statistics.channel_message_counts
    if groups is None:
        groups = channel_groups(channel_ids)
    for channel, where in groups:
        per_channel[channel] = per_channel.get(channel, 0) + len(where)
    statistics.message_count += len(datas)
    builder = writer._Writer__chunk_builder
    builder.add_run(channel_ids, sequences, log_times, publish_times, sizes, datas, groups)
    if builder.count > writer._Writer__chunk_size:
        writer._Writer__finalize_chunk()


def _add_message(self, channel_id, log_time, data, publish_time, sequence=0):
    """:meth:`mcap.writer.Writer.add_message` of a chunking writer, without the Message object.

    The same statistics, chunk contents and chunk boundaries as the library's.
    """
    statistics = self._Writer__statistics
    if statistics.message_count == 0 or log_time < statistics.message_start_time:
        statistics.message_start_time = log_time
    if log_time > statistics.message_end_time:
        statistics.message_end_time = log_time
    statistics.channel_message_counts[channel_id] += 1
    statistics.message_count += 1
    builder = self._Writer__chunk_builder
    builder.add_fields(channel_id, log_time, data, publish_time, sequence)
    if builder.count > self._Writer__chunk_size:
        self._Writer__finalize_chunk()


#: Private attributes of mcap's Writer that :func:`_add_message` uses.
_WRITER_ATTRIBUTES = (
    '_Writer__statistics',
    '_Writer__chunk_builder',
    '_Writer__chunk_size',
    '_Writer__finalize_chunk',
)


#: Private attributes of mcap's Writer that :func:`_finalize_chunk` uses besides those.
_FINALIZE_ATTRIBUTES = (
    '_Writer__compression',
    '_Writer__enable_crcs',
    '_Writer__flush',
    '_Writer__stream',
    '_Writer__record_builder',
    '_Writer__index_types',
    '_Writer__chunk_indices',
)


def _finalize_chunk(self, compressor, crc=True):
    """``Writer.__finalize_chunk`` of mcap 1.6 with zstd at ``compressor``'s level.

    The library's steps and records (chunk, message indexes, chunk index);
    only the compressed bytes differ from its ``zstandard.compress`` (level 3).
    Without ``crc`` the chunk's CRC field is 0 (MCAP: not computed); the
    compressor then writes its frames' content checksum instead.
    """
    builder = self._Writer__chunk_builder
    if builder.num_messages == 0:
        return
    self._Writer__statistics.chunk_count += 1
    if builder.reuse_buffer:  # the records where they are, not a copy (see FastChunkBuilder)
        chunk_data = builder.records_view()
    else:
        chunk_data = builder.end()
    try:
        compressed = compressor.compress(chunk_data)
        chunk = Chunk(
            compression='zstd',
            data=compressed,
            message_start_time=builder.message_start_time,
            message_end_time=builder.message_end_time,
            uncompressed_crc=zlib.crc32(chunk_data) if crc and self._Writer__enable_crcs else 0,
            uncompressed_size=len(chunk_data),
        )
    finally:
        if builder.reuse_buffer:
            chunk_data.release()  # the buffer takes the next chunk's records over these
    flush, stream, records = (
        self._Writer__flush,
        self._Writer__stream,
        self._Writer__record_builder,
    )
    flush()
    chunk_start_offset = stream.tell()
    if getattr(self, '_Writer__enable_data_crcs', True):  # the CRC is taken in flush()
        chunk.write(records)
        flush()
        chunk_length = stream.tell() - chunk_start_offset
    else:
        chunk_length = _write_chunk(stream, chunk)
    index = ChunkIndex(
        message_start_time=chunk.message_start_time,
        message_end_time=chunk.message_end_time,
        chunk_start_offset=chunk_start_offset,
        chunk_length=chunk_length,
        message_index_offsets={},
        message_index_length=0,
        compression=chunk.compression,
        compressed_size=len(compressed),
        uncompressed_size=chunk.uncompressed_size,
    )
    flush()
    index_start = stream.tell()
    if self._Writer__index_types & IndexType.MESSAGE:
        at = index_start + records.count
        pieces = []
        for channel_id, message_index in builder.message_indices.items():
            index.message_index_offsets[channel_id] = at
            pieces.append(message_index.record())
            at += len(pieces[-1])
        records.write(b''.join(pieces))  # the chunk's message indexes in one piece
    index.message_index_length = records.count
    flush()
    self._Writer__chunk_indices.append(index)
    builder.reset()


def _write_chunk(stream, chunk):
    """Write ``chunk``'s record as ``Chunk.write`` does, straight to ``stream``; its length.

    The compressed bytes are not copied into a record builder and out again.
    """
    name = chunk.compression.encode()
    head = _CHUNK_HEAD.pack(
        Opcode.CHUNK,
        _CHUNK_FIELDS + len(name) + len(chunk.data),
        chunk.message_start_time,
        chunk.message_end_time,
        chunk.uncompressed_size,
        chunk.uncompressed_crc,
        len(name),
    )
    stream.write(head + name + _LENGTH.pack(len(chunk.data)))
    stream.write(chunk.data)
    return len(head) + len(name) + _LENGTH.size + len(chunk.data)


def use_fast_chunks(writer, zstd_level=None, chunk_crc=True):
    """Give a chunking :class:`mcap.writer.Writer` the fast message path (before ``start``).

    Its chunk builder becomes a :class:`FastChunkBuilder` and its
    ``add_message`` :func:`_add_message`; with ``zstd_level`` (a zstd
    writer), chunks are compressed at that level (the library: 3). Without
    ``chunk_crc`` (a zstd writer) the chunks carry no CRC32 of their records
    (the field is 0, which MCAP readers take as "none": ~0.6 ms a MiB saved)
    and their zstd frames the format's content checksum instead (XXH64,
    checked by every zstd decompressor when it decompresses the chunk, at a
    fraction of the cost), so a damaged chunk is still found. Returns
    whether it did: False for a writer without chunks, or an ``mcap`` whose
    writer or builder is laid out differently from the pinned version (then
    nothing is changed).
    """
    builder = getattr(writer, '_Writer__chunk_builder', None)
    if (
        type(builder) is not ChunkBuilder
        or not hasattr(builder.record_writer, '_buffer')
        or not all(hasattr(writer, name) for name in _WRITER_ATTRIBUTES)
    ):
        return False
    if (
        (zstd_level is not None or not chunk_crc)
        and zstandard is not None
        and getattr(writer, '_Writer__compression', None) == CompressionType.ZSTD
        and all(hasattr(writer, name) for name in _FINALIZE_ATTRIBUTES)
    ):
        level = LIBRARY_ZSTD_LEVEL if zstd_level is None else int(zstd_level)
        # Writer calls self.__finalize_chunk(), i.e. this instance attribute.
        writer._Writer__finalize_chunk = types.MethodType(
            functools.partial(
                _finalize_chunk,
                compressor=zstandard.ZstdCompressor(level=level, write_checksum=not chunk_crc),
                crc=chunk_crc,
            ),
            writer,
        )
        reuse = True
    else:
        reuse = False
    writer._Writer__chunk_builder = builder = FastChunkBuilder()
    builder.reuse_buffer = reuse
    writer.add_message = types.MethodType(_add_message, writer)
    return True
