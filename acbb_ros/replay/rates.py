"""The vibration sample rate of a bag, from its messages: samples per second of log time."""

from __future__ import annotations

import dataclasses
import math

from acbb_ros.bag.cdr import decode_float64_multi_array
from acbb_ros.bag.fast_read import message_batches

#: Log time over which the rate is measured [s]: long enough that the jitter
#: of a live recording's log times (~1 ms per message) is < 0.1 % of it, short
#: enough that a long bag is not read twice.
RATE_SPAN_S = 10.0
#: A given rate that differs from the bag's by more than this is warned about.
RATE_TOLERANCE = 0.01
#: The measured rate is rounded to this [Hz]: log times are whole nanoseconds,
#: so a bag written at exactly 20 kHz gives 20000.0000001; the rounding returns
#: the rate it was written at, far below any effect on the diagnosis.
RATE_RESOLUTION_HZ = 1e-3


@dataclasses.dataclass(frozen=True)
class MeasuredRate:
    """The sample rate a bag's vibration messages show."""

    rate_hz: float  #: NaN when it cannot be told (fewer than two messages, no time between)
    blocks: int  #: messages measured over
    span_s: float  #: log time between the first and the last of them [s]
    reason: str = ''  #: why there is no rate


def measure_vibration_rate(reader, connection, span_s=RATE_SPAN_S):
    """
    Measure the vibration sample rate of one topic of a bag from its log times.

    A block is logged when its last sample is taken, so the samples of
    every block after the first fill the log time from the first block to the
    last: rate = (samples - samples of the first block) / (t_last - t_first),
    over the first ``span_s`` of the topic.

    Parameters
    ----------
    reader : rosbags.highlevel.AnyReader
        The open bag.
    connection : rosbags connection
        The vibration topic's connection.
    span_s : float
        Log time measured over [s].

    Returns
    -------
    MeasuredRate

    """
    first_ns = last_ns = None
    first_size = total = blocks = 0
    limit_ns = int(span_s * 1e9)
    for conn, log_ns, raw in _messages(reader, connection):
        size = _samples(reader, conn, raw)
        if first_ns is None:
            first_ns, first_size = log_ns, size
        elif log_ns - first_ns > limit_ns:
            break
        last_ns = log_ns
        total += size
        blocks += 1
    if blocks < 2 or last_ns <= first_ns:
        return MeasuredRate(
            math.nan,
            blocks,
            0.0,
            'fewer than two vibration messages at distinct log times',
        )
    span = (last_ns - first_ns) * 1e-9
    rate = (total - first_size) / span
    return MeasuredRate(round(rate / RATE_RESOLUTION_HZ) * RATE_RESOLUTION_HZ, blocks, span)


def _messages(reader, connection):
    """Yield the messages of ``connection`` in order, read as the replay reads them."""
    for batch in message_batches(reader, [connection], keep=True):
        yield from batch


def _samples(reader, connection, raw):
    """Return the samples in a vibration message: its ``data``'s length."""
    if connection.msgtype == 'std_msgs/msg/Float64MultiArray':
        decoded = decode_float64_multi_array(raw)  # the replay's decoder (None: it declines)
        if decoded is not None:
            return len(decoded[0])
    return len(reader.deserialize(raw, connection.msgtype).data)
