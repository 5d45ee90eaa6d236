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
    """Return the rosbags type store of ROS 2 Jazzy, loaded once."""
    return get_typestore(Stores.ROS2_JAZZY)


def _stamp(ts, stamp_ns):
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return ts.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def _header(ts, stamp_ns, frame_id):
    return ts.types['std_msgs/msg/Header'](stamp=_stamp(ts, stamp_ns), frame_id=frame_id)


def serialize_joint_state(stamp_ns, frame_id, names, values):
    """CDR bytes of a ``sensor_msgs/JointState`` holding ``values`` in ``position``.

    The slow, general way.
    """
    ts = typestore()
    msg = ts.types['sensor_msgs/msg/JointState'](
        header=_header(ts, stamp_ns, frame_id),
        name=list(names),
        position=np.asarray(values, dtype=np.float64),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    return ts.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


class JointStateEncoder:
    """
    CDR bytes of JointStates whose frame and names never change: only the stamp and the values do.

    A replay writes three such messages per cycle with the same 96 + 25 + 5
    names each time; serializing the names again costs ~80 us a message. The
    bytes are a template made once by the general serializer, with the
    stamp (bytes 4..12) and the ``position`` doubles replaced. The layout is
    checked against the general serializer at construction (falling back to
    it if the check fails), and the test suite compares the two.
    """

    def __init__(self, frame_id, names):
        self.frame_id, self.names = frame_id, tuple(names)
        n = len(self.names)
        template = serialize_joint_state(0, frame_id, self.names, np.zeros(n))
        # After position: two empty sequences (velocity, effort), a uint32 count each.
        end = len(template) - 8
        self._head, self._middle, self._tail = (
            template[:4],
            template[12 : end - 8 * n],
            template[end:],
        )
        self._count = n
        probe = np.linspace(-1.5, 2.5, n)
        self.fast = self._encode(1_234_567_891_011, probe) == serialize_joint_state(
            1_234_567_891_011, frame_id, self.names, probe
        )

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
        if self.fast:
            return self._encode(stamp_ns, values)
        return serialize_joint_state(stamp_ns, self.frame_id, self.names, values)


def serialize_diagnostics(stamp_ns, statuses):
    """CDR bytes of a ``diagnostic_msgs/DiagnosticArray``.

    ``statuses``: (level, name, message, hardware_id, [(key, text)]).
    """
    ts = typestore()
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
