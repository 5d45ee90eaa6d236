"""
A faster message path for the ``mcap`` writer: the same bytes, one ``struct.pack`` per message.

``mcap``'s :class:`~mcap._chunk_builder.ChunkBuilder` writes a message record
field by field (seven small writes and a seek back to patch the length), which
is ~60 % of the cost of recording a message from Python. A replay writes ~500
messages per second of bag, so this shows. :class:`FastChunkBuilder` keeps
the builder's bookkeeping (times, message indexes) and writes the record in
one piece; :func:`use_fast_chunks` puts one into a :class:`mcap.writer.Writer`.
The bytes are those of the library's path (``test_recording`` compares the
two files), and with any other ``mcap`` layout than the pinned one it changes
nothing.
"""

import struct

from mcap._chunk_builder import ChunkBuilder
from mcap.opcode import Opcode
from mcap.records import MessageIndex

#: A message record's opcode, length, channel id, sequence, log and publish time.
_MESSAGE_HEADER = struct.Struct('<BQHIQQ')
#: Bytes of a message record after its length field, besides the data.
_MESSAGE_FIELDS = 22


class FastChunkBuilder(ChunkBuilder):
    """A :class:`ChunkBuilder` whose :meth:`add_message` writes each record in one piece."""

    def add_message(self, message):
        log_time = message.log_time
        if self.num_messages == 0 or log_time < self.message_start_time:
            self.message_start_time = log_time
        if log_time > self.message_end_time:
            self.message_end_time = log_time
        channel_id = message.channel_id
        index = self.message_indices.get(channel_id)
        if index is None:
            index = self.message_indices[channel_id] = MessageIndex(
                channel_id=channel_id, records=[]
            )
        buffer = self.record_writer._buffer  # replaced at every chunk's end: look it up
        index.records.append((log_time, buffer.tell()))
        self.num_messages += 1
        data = message.data
        buffer.write(
            _MESSAGE_HEADER.pack(
                Opcode.MESSAGE,
                _MESSAGE_FIELDS + len(data),
                channel_id,
                message.sequence,
                log_time,
                message.publish_time,
            )
        )
        buffer.write(data)


def use_fast_chunks(writer):
    """Give a chunking :class:`mcap.writer.Writer` a :class:`FastChunkBuilder` (before ``start``).

    Returns whether it did: False for a writer without chunks, or an ``mcap``
    whose writer or builder is laid out differently from the pinned version.
    """
    attribute = '_Writer__chunk_builder'
    builder = getattr(writer, attribute, None)
    if type(builder) is not ChunkBuilder or not hasattr(builder.record_writer, '_buffer'):
        return False
    setattr(writer, attribute, FastChunkBuilder())
    return True
