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
"""

import struct
import types

from mcap._chunk_builder import ChunkBuilder
from mcap.opcode import Opcode
from mcap.records import MessageIndex

#: A message record's opcode, length, channel id, sequence, log and publish time.
_MESSAGE_HEADER = struct.Struct('<BQHIQQ')
#: Bytes of a message record after its length field, besides the data.
_MESSAGE_FIELDS = 22


class FastChunkBuilder(ChunkBuilder):
    """A :class:`ChunkBuilder` whose messages are written in one piece each."""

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
        index = self.message_indices.get(channel_id)
        if index is None:
            index = self.message_indices[channel_id] = MessageIndex(
                channel_id=channel_id, records=[]
            )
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


def use_fast_chunks(writer):
    """Give a chunking :class:`mcap.writer.Writer` the fast message path (before ``start``).

    Its chunk builder becomes a :class:`FastChunkBuilder` and its
    ``add_message`` :func:`_add_message`. Returns whether it did: False for a
    writer without chunks, or an ``mcap`` whose writer or builder is laid out
    differently from the pinned version (then nothing is changed).
    """
    builder = getattr(writer, '_Writer__chunk_builder', None)
    if (
        type(builder) is not ChunkBuilder
        or not hasattr(builder.record_writer, '_buffer')
        or not all(hasattr(writer, name) for name in _WRITER_ATTRIBUTES)
    ):
        return False
    writer._Writer__chunk_builder = FastChunkBuilder()
    writer.add_message = types.MethodType(_add_message, writer)
    return True
