"""CDR encoding of the monitor's output messages with the rosbags type store (no rclpy)."""

from __future__ import annotations

import functools
import struct
import numpy as np
from rosbags.typesys import Stores, get_typestore

# --------------------------------------------------------------------------
# Message encoding (rosbags type store; no rclpy)


@functools.lru_cache(maxsize=1)
def typestore():
    """Return the rosbags type store of ROS 2 Jazzy, loaded once (~0.1 s CPU)."""
    return get_typestore(Stores.ROS2_JAZZY)


@functools.lru_cache(maxsize=1)
def message_store():
    """Return a type store of the monitor's own types alone (:mod:`.jazzy_subset`).

    The same definitions, digests and serialization as :func:`typestore` for
    those types, for ~0.01 s instead of ~0.1 s: what a replay or a recorder
    needs. Other types need :func:`typestore`.
    """
    from acbb_ros.bag.jazzy_subset import FIELDDEFS

    store = get_typestore(Stores.EMPTY)
    store.register(FIELDDEFS)
    return store


@functools.lru_cache(maxsize=1)
def definition_store():
    """Return a type store that knows the monitor's types' field definitions alone.

    Enough for message definitions and digests (``generate_msgdef``,
    ``hash_rihs01``: they read ``fielddefs`` only), without what
    :func:`message_store` makes when it registers them (a Python class a
    type, ~10-15 ms in a fresh process): a recorder that opens with
    these types never needs more. The test suite compares its texts and
    digests with the whole store's.
    """
    from acbb_ros.bag.jazzy_subset import FIELDDEFS

    store = get_typestore(Stores.EMPTY)
    store.fielddefs.update(FIELDDEFS)
    return store


class JazzyOnDemand:
    """The Jazzy type store as rosbags' ``AnyReader(default_typestore=...)``, loaded on use.

    ``AnyReader`` falls back on its default store only for a bag that carries
    no message definitions (rosbag2 writes them into every MCAP file, and
    Iron and later into sqlite3 bags too), and then reads only its
    ``fielddefs``: most bags open without loading the whole store.
    """

    def __bool__(self):
        return True

    @property
    def fielddefs(self):
        return typestore().fielddefs


def _stamp(ts, stamp_ns):
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return ts.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def _header(ts, stamp_ns, frame_id):
    return ts.types['std_msgs/msg/Header'](stamp=_stamp(ts, stamp_ns), frame_id=frame_id)


def serialize_joint_state(stamp_ns, frame_id, names, values):
    """CDR bytes of a ``sensor_msgs/JointState`` holding ``values`` in ``position``.

    The slow, general way.
    """
    ts = message_store()
    msg = ts.types['sensor_msgs/msg/JointState'](
        header=_header(ts, stamp_ns, frame_id),
        name=list(names),
        position=np.asarray(values, dtype=np.float64),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    return ts.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


#: Range of the ``sec`` field of a ``builtin_interfaces/Time`` (int32).
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


class JointStateEncoder:
    """
    CDR bytes of JointStates whose frame and names never change: only the stamp and the values do.

    A replay writes three such messages per cycle with the same 96 + 25 + 5
    names each time; serializing the names again costs ~80 us a message. The
    bytes are a template written once field by field (:func:`_joint_state_template`),
    with the stamp (bytes 4..12) and the ``position`` doubles replaced; the
    test suite compares them with the general serializer's (any frame and
    names).
    """

    #: Every message is written from the template. (The template used to be checked against
    #: the general serializer at construction, with the general one as a fallback; it is now
    #: written field by field, which the test suite compares with it.)
    fast = True

    def __init__(self, frame_id, names):
        self.frame_id, self.names = frame_id, tuple(names)
        n = len(self.names)
        template = _joint_state_template(frame_id, self.names)
        # After position: two empty sequences (velocity, effort), a uint32 count each.
        end = len(template) - 8
        self._head, self._middle, self._tail = (
            template[:4],
            template[12 : end - 8 * n],
            template[end:],
        )
        self._count = n
        # The whole message with a zero stamp and zero values: encode_many's rows start as it.
        self._row = np.frombuffer(template, dtype=np.uint8)
        self._at_values = len(self._head) + 8 + len(self._middle)

    def _encode(self, stamp_ns, values):
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return b''.join(
            (
                self._head,
                struct.pack('<iI', sec, nanosec),
                self._middle,
                np.asarray(values, dtype='<f8').tobytes(),
                self._tail,
            )
        )

    def encode(self, stamp_ns, values):
        if len(values) != self._count:
            raise ValueError(f'expected {self._count} values, got {len(values)}')
        return self._encode(stamp_ns, values)

    def encode_many(self, stamps_ns, values):
        """
        CDR bytes of one message per row of ``values``, stamped with ``stamps_ns`` [ns].

        The same bytes as :meth:`encode` of each row, made with one numpy
        array of all the messages (:meth:`encode_rows`).

        Parameters
        ----------
        stamps_ns : sequence of int
            One stamp per message [ns].
        values : array_like, shape (messages, names)
            The ``position`` values of each message.

        Returns
        -------
        list of bytes

        """
        rows = self.encode_rows(stamps_ns, values)
        if rows is None:  # message by message (a stamp outside int32 seconds raises there)
            stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
            return [self.encode(int(t), row) for t, row in zip(stamps, values, strict=True)]
        size = rows.shape[1]
        raw = rows.tobytes()  # bytes slices: untracked by the garbage collector (memoryviews not)
        return [raw[k : k + size] for k in range(0, len(raw), size)]

    def encode_rows(self, stamps_ns, values):
        """
        Return the messages of :meth:`encode_many` as one array, a row each (None: cannot).

        None where the template does not apply (a stamp outside int32
        seconds, no messages): :meth:`encode_many` then
        takes the general serializer. This is what a writer that takes whole
        blocks of equally long messages wants: no ``bytes`` object a message.

        Returns
        -------
        numpy.ndarray of uint8, shape (messages, bytes) or None

        """
        values = np.asarray(values, dtype='<f8')
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        if values.ndim != 2 or values.shape[1] != self._count:
            raise ValueError(f'expected rows of {self._count} values, got shape {values.shape}')
        if len(stamps) != len(values):
            raise ValueError(f'expected {len(values)} stamps, got {len(stamps)}')
        sec, nanosec = np.divmod(stamps, 1_000_000_000)
        if not len(stamps) or sec.min() < _INT32_MIN or sec.max() > _INT32_MAX:
            return None
        at_values, end = self._at_values, self._at_values + 8 * self._count
        rows = np.empty((len(stamps), len(self._row)), dtype=np.uint8)
        # The template around the values (which are written next: not copied twice).
        rows[:, :at_values] = self._row[:at_values]
        rows[:, end:] = self._row[end:]
        # sec (int32, two's complement) and nanosec (uint32): one little-endian uint64 each.
        stamp = (sec & 0xFFFFFFFF).astype('<u8') | (nanosec.astype('<u8') << np.uint64(32))
        rows[:, 4:12] = stamp.view(np.uint8).reshape(-1, 8)
        rows[:, at_values:end] = np.ascontiguousarray(values).view(np.uint8)
        return rows


def _joint_state_template(frame_id, names):
    """CDR bytes of a ``sensor_msgs/JointState``: zero stamp, ``names``, zero positions.

    What ``serialize_joint_state(0, frame_id, names, zeros)`` gives, written
    field by field: the header, the names, ``position`` (its doubles 8-aligned
    when there are any), then the empty ``velocity`` and ``effort``.
    """
    out = [_CDR_HEADER, bytes(8)]  # the encapsulation header, then sec and nanosec
    size = _put_string(out, 8, frame_id)  # alignment is counted after the encapsulation
    size = _put_count(out, size, len(names))
    for name in names:
        size = _put_string(out, size, name)
    size = _put_count(out, size, len(names))
    if names:
        pad = -size % 8
        out.append(bytes(pad + 8 * len(names)))
        size += pad + 8 * len(names)
    size = _put_count(out, size, 0)  # velocity
    _put_count(out, size, 0)  # effort
    return b''.join(out)


def _put_count(out, size, count):
    """Append a sequence's uint32 length at ``size`` bytes (4-aligned); the new size."""
    pad = -size % 4
    out.append(b'\x00' * pad + _U32.pack(count))
    return size + pad + 4


def serialize_diagnostics(stamp_ns, statuses):
    """CDR bytes of a ``diagnostic_msgs/DiagnosticArray``.

    ``statuses``: (level, name, message, hardware_id, [(key, text)]).
    Written field by field (strings and their 4-byte alignment), ~10x cheaper
    than building the message objects for the general serializer; the same
    bytes (the test suite compares the two), which is used for what this
    does not take (a stamp outside int32 seconds, a level outside a byte).
    """
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    try:
        out = [_CDR_HEADER, _STAMP_FIELDS.pack(sec, nanosec)]
        size = 8  # bytes after the encapsulation header: alignment is counted from there
        size = _put_string(out, size, '')  # header.frame_id
        pad = -size % 4
        out.append(b'\x00' * pad + _U32.pack(len(statuses)))
        size += pad + 4
        # The strings through the caches directly (no Python call a string: ~90 a message).
        piece, pair, append = _string_piece, _pair_piece, out.append
        for level, name, message, hardware, values in statuses:
            append(_BYTE.pack(level))
            size += 1
            for text in (name, message, hardware):
                data = piece(text, -size % 4)
                append(data)
                size += len(data)
            pad = -size % 4
            append(b'\x00' * pad + _U32.pack(len(values)))
            size += pad + 4
            for key, text in values:
                data = pair(key, text, -size % 4)
                append(data)
                size += len(data)
    except struct.error:
        return _serialize_diagnostics_general(stamp_ns, statuses)
    return b''.join(out)


#: Little-endian plain CDR's encapsulation header.
_CDR_HEADER = b'\x00\x01\x00\x00'
_STAMP_FIELDS = struct.Struct('<iI')
_BYTE = struct.Struct('<B')


def _put_string(out, size, text):
    """Append a CDR string at ``size`` bytes (4-aligned length, UTF-8, NUL); the new size."""
    piece = _string_piece(text, -size % 4)
    out.append(piece)
    return size + len(piece)


#: The diagnostics of a replay repeat their names, keys and many values every second.
@functools.lru_cache(maxsize=2048)
def _string_piece(text, pad):
    """Return the bytes of a CDR string after ``pad`` bytes of alignment."""
    data = text.encode()
    return b'\x00' * pad + _U32.pack(len(data) + 1) + data + b'\x00'


#: A status's (key, value) pairs: most keys keep their value, and their place mod 4, for long.
@functools.lru_cache(maxsize=4096)
def _pair_piece(key, text, pad):
    """Return the bytes of a ``diagnostic_msgs/KeyValue`` after ``pad`` bytes of alignment."""
    first = _string_piece(key, pad)  # it starts at -pad mod 4 and ends at len(first) - pad
    return first + _string_piece(text, (pad - len(first)) % 4)


def _serialize_diagnostics_general(stamp_ns, statuses):
    """:func:`serialize_diagnostics` with the rosbags type store's serializer."""
    ts = message_store()
    status = ts.types['diagnostic_msgs/msg/DiagnosticStatus']
    key_value = ts.types['diagnostic_msgs/msg/KeyValue']
    msg = ts.types['diagnostic_msgs/msg/DiagnosticArray'](
        header=_header(ts, stamp_ns, ''),
        status=[
            status(
                level=int(level),
                name=name,
                message=message,
                hardware_id=hardware,
                values=[key_value(key=k, value=v) for k, v in values],
            )
            for level, name, message, hardware, values in statuses
        ],
    )
    return ts.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray')


# --------------------------------------------------------------------------
# Decoding of the monitor's input messages (replay): the few fields it reads

#: CDR encapsulation header of little-endian plain CDR (what ROS 2 writes on x86 and ARM).
#: The decoders test its two bytes one by one (no slice, no call a message).
_CDR_LE = (b'\x00\x01', 4)
_F64 = struct.Struct('<d')
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iII')  # sec, nanosec, then the frame_id string length
_WRENCH = struct.Struct('<6d')


def decode_float64(raw):
    """Return ``data`` of a little-endian CDR ``std_msgs/Float64`` (None: another encoding)."""
    if len(raw) < 12 or raw[0] != 0 or raw[1] != 1:  # not _CDR_LE
        return None
    return _F64.unpack_from(raw, 4)[0]


def decode_wrench_stamped(raw):
    """
    Read the fields of a ``geometry_msgs/WrenchStamped`` that the monitor uses.

    Returns ``(frame_id, (fx, fy, fz), (mx, my, mz), stamp_ns)`` from a
    little-endian CDR message, or None for another encoding or a message that
    does not parse (the caller then uses the general deserializer, which
    reports the error).
    """
    if len(raw) < 16 or raw[0] != 0 or raw[1] != 1:  # not _CDR_LE
        return None
    sec, nanosec, length = _STAMP.unpack_from(raw, 4)
    end = 16 + length  # the string (with its NUL) starts at 16 (4 header + 12)
    offset = 4 + (((end - 4) + 7) & ~7)  # the doubles: 8-aligned from the encapsulation end
    if length == 0 or len(raw) < offset + 48 or raw[end - 1] != 0:
        return None
    try:
        frame_id = bytes(raw[16 : end - 1]).decode()
    except UnicodeDecodeError:
        return None
    w = _WRENCH.unpack_from(raw, offset)
    return frame_id, w[:3], w[3:], sec * 1_000_000_000 + nanosec


def decode_float64_multi_array(raw):
    """
    Read ``(data, first dimension's size or None)`` of a ``std_msgs/Float64MultiArray``.

    ``data`` is a read-only float64 array over ``raw`` (no copy). None for
    another encoding or a message that does not parse.
    """
    if len(raw) < 16 or raw[0] != 0 or raw[1] != 1:  # not _CDR_LE
        return None
    size = len(raw)
    (dims,) = _U32.unpack_from(raw, 4)
    position = 8  # in the buffer; CDR alignment is counted from byte 4
    first = None
    for k in range(dims):
        if position + 4 > size:
            return None
        (length,) = _U32.unpack_from(raw, position)
        position += 4 + length
        position = 4 + (((position - 4) + 3) & ~3)
        if position + 8 > size:
            return None
        dim_size, _stride = struct.unpack_from('<II', raw, position)
        position += 8
        if k == 0:
            first = dim_size
    if position + 8 > size:
        return None
    _data_offset, count = struct.unpack_from('<II', raw, position)
    position += 8
    if count:
        position = 4 + (((position - 4) + 7) & ~7)
    if position + 8 * count > size:
        return None
    if not count:
        return np.zeros(0), first
    return np.frombuffer(raw, dtype='<f8', count=count, offset=position), first
