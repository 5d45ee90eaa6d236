"""The fast chunk builder writes the bytes the ``mcap`` library writes (issue 11)."""

import io

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from acbb_ros.bag.mcap_fast import FastChunkBuilder, use_fast_chunks


def _write(fast, chunk_size, compression):
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=chunk_size, compression=compression)
    if fast:
        assert use_fast_chunks(writer)
    writer.start(profile='ros2', library='test')
    schema = writer.register_schema('std_msgs/msg/Float64', 'ros2msg', b'float64 data')
    channels = [writer.register_channel(f'/t{k}', 'cdr', schema) for k in range(3)]
    # Out-of-order log times, empty and large payloads, several channels, many chunks.
    for i in range(500):
        data = bytes([i % 251]) * (i * 37 % 3000)
        log = 1_000_000_000 + (i * 7919 % 500) * 1000
        writer.add_message(channels[i % 3], log, data, log + 5, sequence=i)
    writer.finish()
    return stream.getvalue()


@pytest.mark.parametrize('compression', [CompressionType.NONE, CompressionType.ZSTD])
@pytest.mark.parametrize('chunk_size', [1024, 64 * 1024, 1024 * 1024])
def test_same_bytes_as_the_library(chunk_size, compression):
    slow = _write(False, chunk_size, compression)
    fast = _write(True, chunk_size, compression)
    assert fast == slow
    # And the library reads it back, in order, whole.
    messages = list(make_reader(io.BytesIO(fast)).iter_messages(log_time_order=False))
    assert len(messages) == 500
    assert [m.sequence for _, _, m in messages] == list(range(500))


def test_installed_only_into_a_chunking_writer():
    chunking = Writer(io.BytesIO(), chunk_size=1024)
    assert use_fast_chunks(chunking)
    assert isinstance(chunking._Writer__chunk_builder, FastChunkBuilder)
    assert not use_fast_chunks(Writer(io.BytesIO(), use_chunking=False))
