"""The fast chunk builder writes the bytes the ``mcap`` library writes (issue 11)."""

import io

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from acbb_ros.bag.mcap_fast import LIBRARY_ZSTD_LEVEL, FastChunkBuilder, use_fast_chunks


def _write(fast, chunk_size, compression, **options):
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=chunk_size, compression=compression)
    if fast:
        assert use_fast_chunks(writer, **options)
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


@pytest.mark.parametrize('chunk_size', [1024, 64 * 1024, 1024 * 1024])
def test_own_chunk_records_are_the_librarys_at_its_zstd_level(chunk_size):
    """Chunks compressed here and written straight to the stream: the library's file.

    At the library's zstd level (3) and with chunk CRCs, every byte (the chunk
    records, message indexes, summary offsets) is the library's.
    """
    slow = _write(False, chunk_size, CompressionType.ZSTD)
    fast = _write(True, chunk_size, CompressionType.ZSTD, zstd_level=LIBRARY_ZSTD_LEVEL)
    assert fast == slow


def test_own_chunks_reuse_one_buffer_and_write_the_librarys_bytes():
    """Each chunk written over the last one's records (shorter ones too): the library's file."""
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=1024, compression=CompressionType.ZSTD)
    assert use_fast_chunks(writer, zstd_level=LIBRARY_ZSTD_LEVEL)
    builder = writer._Writer__chunk_builder
    buffer = builder.record_writer._buffer
    assert builder.reuse_buffer
    writer.start(profile='ros2', library='test')
    schema = writer.register_schema('std_msgs/msg/Float64', 'ros2msg', b'float64 data')
    channel = writer.register_channel('/t', 'cdr', schema)
    # Chunks of 3000, 2015, 3201 and 3 bytes of data: each but the third shorter than the last.
    sizes = [3000, 10, 5, 2000, 1, 0, 700, 2500, 3]
    for i, size in enumerate(sizes):
        writer.add_message(channel, 1_000 + i, bytes([i + 1]) * size, 1_000 + i, sequence=i)
    writer.finish()
    assert builder.record_writer._buffer is buffer and writer._Writer__statistics.chunk_count == 4
    library = io.BytesIO()
    slow = Writer(library, chunk_size=1024, compression=CompressionType.ZSTD)
    slow.start(profile='ros2', library='test')
    schema = slow.register_schema('std_msgs/msg/Float64', 'ros2msg', b'float64 data')
    channel = slow.register_channel('/t', 'cdr', schema)
    for i, size in enumerate(sizes):
        slow.add_message(channel, 1_000 + i, bytes([i + 1]) * size, 1_000 + i, sequence=i)
    slow.finish()
    assert stream.getvalue() == library.getvalue()


@pytest.mark.parametrize('chunk_size', [1024, 1024 * 1024])
def test_offline_chunks_read_back_whole(chunk_size):
    """zstd at a fast level, no chunk CRC (the replay's output): every message read back."""
    data = _write(True, chunk_size, CompressionType.ZSTD, zstd_level=-3, chunk_crc=False)
    messages = list(make_reader(io.BytesIO(data)).iter_messages(log_time_order=False))
    assert [m.sequence for _, _, m in messages] == list(range(500))
    assert [m.data for _, _, m in messages] == [
        bytes([i % 251]) * (i * 37 % 3000) for i in range(500)
    ]


def test_installed_only_into_a_chunking_writer():
    chunking = Writer(io.BytesIO(), chunk_size=1024)
    assert use_fast_chunks(chunking)
    assert isinstance(chunking._Writer__chunk_builder, FastChunkBuilder)
    assert not use_fast_chunks(Writer(io.BytesIO(), use_chunking=False))
