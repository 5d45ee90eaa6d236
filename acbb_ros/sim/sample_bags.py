"""Input bags from the simulated rig's signal code (no ROS, deterministic).

The sample bags, and bags for the tests and benchmarks.
"""

from __future__ import annotations

import math
from pathlib import Path
import numpy as np
from acbb_ros.errors import ConfigError
from acbb_ros.bag.cdr import _header, typestore
from acbb_ros.bag.writer import OFFLINE_CHUNK_SIZE
from acbb_ros.monitor.contract import normalise_namespace
from acbb_ros.model.bearing import load_bearing
from acbb_ros.model.defect import load_defect
from acbb_ros.sim.rig import OrderTracker, rig_settings_from_mapping, spall_signal
from acbb_ros.sim.vibration import OuterRaceFaultSignal
from acbb_ros.bag.writer import BagRecorder, TopicSpec, offered_qos
from rosbags.rosbag2 import StoragePlugin, Writer

#: First stamp of the sample bags [ns]: 2026-01-01T00:00:00Z, fixed so that
#: regenerated bags are byte-identical.
SAMPLE_EPOCH_NS = 1_767_225_600_000_000_000


# --------------------------------------------------------------------------
# Input bags from the simulated rig's signal code (no ROS)


def synthesize_rig_bag(
    path,
    parameters=None,
    *,
    duration_s,
    start_ns=SAMPLE_EPOCH_NS,
    namespace='',
    storage='mcap',
    vibration=True,
    progress=None,
):
    """
    Write the input bag the simulated rig (``bearing_rig``) would publish, deterministically.

    Drives the rig's pure parts exactly as :class:`acbb_ros.ros.rig_node` does --
    speed and load profiles at ``rate_hz``, the ball-pass order re-solved by
    its :class:`~acbb_ros.rig.OrderTracker`, vibration blocks of
    ``vibration_block_size`` samples from
    :class:`~acbb_ros.vibration.OuterRaceFaultSignal` -- with bag time in
    place of the node clock: state message k at k / rate_hz, vibration block
    i when its last sample is due, (i + 1) n / fs after ``start_ns``. Log
    time = load stamp = that time; speed is written before the load of the
    same tick (the rig publishes it first).

    Parameters
    ----------
    path : str or Path
        Bag folder to create (must not exist, or be empty).
    parameters : mapping, optional
        Rig parameters (``config/rig.yaml`` names); validated by the rig's
        validator.
    duration_s : float
        Bag length [s].
    start_ns : int
        Time of the rig's start [ns].
    namespace : str
        Namespace of the topics ('' for the root).
    storage : {'mcap', 'sqlite3'}
        MCAP through :class:`acbb_ros.recording.BagRecorder`, sqlite3
        through rosbags' Writer.
    vibration : bool
        False: no vibration topic.

    Returns
    -------
    dict
        Messages written per topic.

    """
    if storage not in ('mcap', 'sqlite3'):
        raise ConfigError('storage', f"must be 'mcap' or 'sqlite3', got {storage!r}")
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ConfigError(
            'duration_s', f'must be a positive number of seconds, got {duration_s!r}'
        )
    s = rig_settings_from_mapping(dict(parameters or {}))
    bearing = load_bearing(s.bearing)
    defect = load_defect(s.defect) if s.defect_enabled else None
    orders = OrderTracker(bearing)
    # As the rig: entry and exit events of the spall, their separation from its geometry.
    signal = OuterRaceFaultSignal(spall_signal(s.signal, bearing, defect), orders.order, s.seed)
    ts = typestore()
    T = ts.types
    ns = normalise_namespace(namespace)
    names = {'speed': f'{ns}/speed', 'load': f'{ns}/load', 'vibration': f'{ns}/vibration'}
    types = {
        'speed': 'std_msgs/msg/Float64',
        'load': 'geometry_msgs/msg/WrenchStamped',
        'vibration': 'std_msgs/msg/Float64MultiArray',
    }
    roles = ('speed', 'load', 'vibration') if vibration else ('speed', 'load')
    fs, n = s.signal.sample_rate, s.block_size
    ticks = int(math.floor(duration_s * s.rate + 1e-9))
    blocks = int(math.floor(duration_s * fs / n + 1e-9)) if vibration else 0
    layout = T['std_msgs/msg/MultiArrayLayout'](
        dim=[T['std_msgs/msg/MultiArrayDimension'](label='samples', size=n, stride=n)],
        data_offset=0,
    )

    def state(k):
        t = k / s.rate
        stamp = start_ns + int(round(k * 1e9 / s.rate))
        load = s.load.at(t)
        vector3 = T['geometry_msgs/msg/Vector3']
        wrench = T['geometry_msgs/msg/WrenchStamped'](
            header=_header(ts, stamp, s.frame_id),
            wrench=T['geometry_msgs/msg/Wrench'](
                force=vector3(x=load.fx, y=load.fy, z=load.fz),
                torque=vector3(x=load.mx, y=load.my, z=0.0),
            ),
        )
        return [
            (
                stamp,
                'speed',
                ts.serialize_cdr(
                    T['std_msgs/msg/Float64'](data=float(s.speed.at(t))), types['speed']
                ),
            ),
            (stamp, 'load', ts.serialize_cdr(wrench, types['load'])),
        ]

    def block(i):
        times = (i * n + np.arange(n)) / fs
        middle = float(times[n // 2])
        signal.bpfo_per_shaft_hz = orders.update(s.speed.at(middle), s.load.at(middle))[0]
        data = signal.next_block(n, s.speed.at(times))
        msg = T['std_msgs/msg/Float64MultiArray'](
            layout=layout, data=np.ascontiguousarray(data, dtype=np.float64)
        )
        return (
            start_ns + int(round((i + 1) * n * 1e9 / fs)),
            'vibration',
            ts.serialize_cdr(msg, types['vibration']),
        )

    counts = {role: 0 for role in roles}
    path = Path(path)
    if storage == 'mcap':
        # Offered QoS as a live recording of the rig's publishers has it (reliable).
        recorder = BagRecorder(
            path,
            {names[r]: TopicSpec.from_type(names[r], types[r], [offered_qos()]) for r in roles},
            chunk_size=OFFLINE_CHUNK_SIZE,
            flush_interval_s=None,
            background_flush=False,
        )

        def write(role, stamp, data):
            recorder.write(names[role], data, stamp)

        close = recorder.close
    else:
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
        writer.open()
        connections = {r: writer.add_connection(names[r], types[r], typestore=ts) for r in roles}

        def write(role, stamp, data):
            writer.write(connections[role], stamp, data)

        close = writer.close
    try:
        k, i = 1, 0
        while k <= ticks or i < blocks:
            next_state = start_ns + int(round(k * 1e9 / s.rate)) if k <= ticks else None
            next_block = start_ns + int(round((i + 1) * n * 1e9 / fs)) if i < blocks else None
            if next_block is None or (next_state is not None and next_state <= next_block):
                messages, k = state(k), k + 1
            else:
                messages, i = [block(i)], i + 1
            for stamp, role, data in messages:
                write(role, stamp, data)
                counts[role] += 1
            if progress is not None and (k + i) % 200 == 0:
                progress((k / max(ticks, 1) + i / max(blocks, 1)) / (2 if blocks else 1))
    finally:
        close()  # try/finally, not `with`: rosbags' Writer aborts the bag on an exception
    return {names[r]: c for r, c in counts.items()}
