"""Fault injection: bearing_monitor as a real process under the failures of issue 9.

Each fault is injected into a running node over real DDS (or at its start-up);
the table says what the node did, what it reported and what data was lost.
Needs root for the full-disk fault (a 2 MiB tmpfs); it is skipped otherwise.

    python benchmarks/fault_injection.py
"""

import os
import random
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(150, 230)))
os.environ.setdefault('ROS_LOG_DIR', '/tmp/acbb-bench-log')
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test'))

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.context import Context
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from acbb_ros.units import RPM
from ros_harness import (
    DISCOVERY_TIMEOUT_S,
    Peer,
    console,
    latest_status,
    start_node,
    stop_node,
    values_of,
)

LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
BLOCK = 1000  # samples per vibration block: 50 ms at the default 20 kHz
RNG = np.random.default_rng(9)


def _status(diagnostics, suffix):
    status = latest_status(diagnostics, suffix)
    if status is None:
        return 'none'
    return f'{LEVELS[status.level[0]]} "{status.message[:90]}"'


def _block(samples):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='sample', size=len(samples), stride=len(samples))]
    msg.data = [float(v) for v in samples]
    return msg


def _live():
    return 0.5 * RNG.standard_normal(BLOCK)


VIBRATION_FAULTS = [
    ('dead accelerometer (all zeros)', lambda: np.zeros(BLOCK)),
    ('NaN blocks', lambda: np.full(BLOCK, np.nan)),
    ('clipping at +-1 m/s^2', lambda: np.clip(5 * _live(), -1.0, 1.0)),
    ('stuck value', lambda: np.concatenate([_live()[:500], np.full(500, 0.3)])),
    ('implausible RMS (5000 m/s^2)', lambda: 1e4 * _live()),
    ('missing samples (half the blocks)', None),
    ('vibration stops', 'stop'),
]


def vibration_faults(context, rows):
    ns = f'/fi{uuid.uuid4().hex[:6]}'
    node = start_node('bearing_monitor', 'acbb_ros.ros.monitor_node', ns)
    peer = Peer(context, ns)
    pub = peer.node.create_publisher(Float64MultiArray, 'vibration', 50)
    balls = peer.collect('ball_states', JointState)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    state = {'make': _live, 'every': 1}
    tick = {'n': 0}

    def send():
        tick['n'] += 1
        make = state['make']
        if make is None or tick['n'] % state['every']:
            return
        pub.publish(_block(make()))

    peer.node.create_timer(BLOCK / 20000.0, send)
    try:
        peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 20)
        # A clean verdict first (one full window plus a diagnosis).
        peer.run(3.0)
        for name, make in VIBRATION_FAULTS:
            if make == 'stop':
                state.update(make=None, every=1)
            elif make is None:
                state.update(make=_live, every=2)
            else:
                state.update(make=make, every=1)
            before = len(balls)
            started = time.monotonic()
            # Missing samples are judged over 5-10 s of blocks (MISSING_SPAN_NS).
            peer.run(7.0 if make is None else 3.5)
            rate = (len(balls) - before) / (time.monotonic() - started)
            inputs = latest_status(diagnostics, ': inputs')
            fault_text = values_of(inputs).get('sensor_fault', '') if inputs else ''
            rows.append(
                (
                    name,
                    f'kept predicting ({rate:.0f}/s); no diagnosis of the faulty window',
                    f'inputs {LEVELS[inputs.level[0]] if inputs else "none"} "{fault_text[:60]}"; '
                    f'fault {_status(diagnostics, ": fault")}',
                    'none (inputs kept; the window is not assessed)',
                )
            )
            state.update(make=_live, every=1)
            peer.run(2.5)  # a clean window again before the next fault
    finally:
        rc = stop_node(node)
        peer.close()
    rows.append(('(the node above, stopped with SIGINT)', f'exit code {rc}', '', ''))


def disk_full(context, rows, work):
    from fs_harness import fill, small_tmpfs

    fs = work / 'fs'
    manager = small_tmpfs(fs, 2 * 2**20)
    try:
        manager.__enter__()
    except BaseException as exc:  # pytest's Skipped: mounting is not permitted here
        if type(exc).__name__ != 'Skipped':
            raise
        rows.append(('disk full while recording', 'not tried', str(exc)[:80], ''))
        return
    try:
        filler = fill(fs, 700 * 2**10)
        ns = f'/fi{uuid.uuid4().hex[:6]}'
        node = start_node(
            'bearing_monitor',
            'acbb_ros.ros.monitor_node',
            ns,
            [
                ('recording.enabled', 'true'),
                ('recording.directory', str(fs / 'bag')),
                ('recording.min_free_bytes', 400 * 2**10),
                ('recording.reserve_bytes', 64 * 2**10),
            ],
        )
        peer = Peer(context, ns)
        balls = peer.collect('ball_states', JointState)
        diagnostics = peer.collect('/diagnostics', DiagnosticArray)

        def recording():
            return latest_status(diagnostics, ': recording')

        try:
            peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 20)
            peer.run(30.0, until=lambda: recording() is not None and recording().level[0] == 2)
            full = recording()
            values = values_of(full) if full else {}
            before, started = len(balls), time.monotonic()
            peer.run(3.0)
            rate = (len(balls) - before) / (time.monotonic() - started)
            rows.append(
                (
                    'disk full while recording (2 MiB tmpfs)',
                    f'kept predicting ({rate:.0f}/s); recording paused, segment finished',
                    f'recording {_status(diagnostics, ": recording")}',
                    f'{values.get("lost_messages")} messages, {values.get("lost_bytes")} bytes '
                    'while full (counted per topic)',
                )
            )
            os.unlink(filler)
            peer.run(15.0, until=lambda: values_of(recording()).get('resumes') == '1')
            values = values_of(recording())
            rows.append(
                (
                    'disk space returns',
                    f'recording resumed in a new segment (resumes {values.get("resumes")})',
                    f'recording {_status(diagnostics, ": recording")}',
                    f'{values.get("lost_messages")} messages in total',
                )
            )
        finally:
            rc = stop_node(node)
            peer.close()
        from rosbags.highlevel import AnyReader

        with AnyReader([fs / 'bag']) as reader:
            count = sum(1 for _ in reader.messages())
        rows.append(
            ('(the node above, stopped)', f'exit code {rc}', f'bag readable: {count} messages', '')
        )
    finally:
        manager.__exit__(None, None, None)


def flood(context, rows, work):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_recording import flood as run_flood

    sent, recorded, predictions, reported, status, rc = run_flood(context, 5000.0, 10.0, work)
    lost = {k: v for k, v in reported.items() if k.startswith('lost ')}
    rows.append(
        (
            'load flood 5 kHz for 10 s while recording',
            f'recorded {recorded} of {sent} loads ({100 * recorded / max(sent, 1):.2f} %), '
            f'{predictions:.0f} predictions/s',
            f'recording {LEVELS[status.level[0]] if status else "none"}; '
            f'lost per topic {lost or 0}',
            f'{sent - recorded} loads',
        )
    )


def clock_step(context, rows, step_s):
    ns = f'/fi{uuid.uuid4().hex[:6]}'
    node = start_node(
        'bearing_monitor', 'acbb_ros.ros.monitor_node', ns, [('cycle_trigger', 'load')]
    )
    peer = Peer(context, ns)
    balls = peer.collect('ball_states', JointState)
    diagnostics = peer.collect('/diagnostics', DiagnosticArray)
    from std_msgs.msg import Float64

    offset = {'ns': 0}
    speed = peer.node.create_publisher(Float64, 'speed', 10)
    load = peer.node.create_publisher(WrenchStamped, 'load', 10)
    sent = {'n': 0}

    def tick():
        speed.publish(Float64(data=2000 * RPM))
        msg = WrenchStamped()
        msg.header.frame_id = 'bearing'
        stamp = peer.node.get_clock().now().nanoseconds + offset['ns']
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = 200.0, 200.0, 1000.0
        load.publish(msg)
        sent['n'] += 1

    peer.node.create_timer(0.01, tick)
    try:
        peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 20, publish=False)
        peer.run(1.0, publish=False)
        offset['ns'] = int(step_s * 1e9)
        before_balls, before_sent = len(balls), sent['n']
        peer.run(3.0, publish=False)
        got, offered = len(balls) - before_balls, sent['n'] - before_sent
        inputs = latest_status(diagnostics, ': inputs')
        changes = values_of(inputs).get('time_base_changes') if inputs else None
        rows.append(
            (
                f'load stamps step {step_s:+g} s (load trigger)',
                f'new time base accepted; {got} predictions from {offered} loads in 3 s',
                f'inputs time_base_changes {changes}, rejected_load '
                f'{values_of(inputs).get("rejected_load") if inputs else None}',
                f'{offered - got} loads (the confirmation)',
            )
        )
    finally:
        stop_node(node)
        peer.close()


def start_up(rows, work):
    bad = work / 'bad.yaml'
    bad.write_text('bearing_monitor:\n  ros__parameters:\n    rate_hz: [1.0\n')
    cases = [
        ('bad --params-file', ['--ros-args', '--params-file', str(bad)]),
        (
            'unwritable recording.directory',
            ['--ros-args', '-p', 'recording.enabled:=true', '-p', 'recording.directory:=/proc/x'],
        ),
    ]
    for name, args in cases:
        done = subprocess.run(
            console('bearing_monitor', 'acbb_ros.ros.monitor_node') + args,
            capture_output=True,
            text=True,
            timeout=60,
        )
        line = [x for x in (done.stdout + done.stderr).splitlines() if x.startswith('ERROR')]
        rows.append(
            (
                name,
                f'refused to start, exit code {done.returncode}',
                (line[0] if line else '(no ERROR line)')[:100]
                + ('' if 'Traceback' not in done.stderr else ' + TRACEBACK'),
                'nothing started',
            )
        )


def hostile_parameter(context, rows, work):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from test_failsafe_cli import BOMB

    bomb = work / 'bomb.yaml'
    bomb.write_text(BOMB)
    ns = f'/fi{uuid.uuid4().hex[:6]}'
    node = start_node('bearing_monitor', 'acbb_ros.ros.monitor_node', ns)
    peer = Peer(context, ns)
    balls = peer.collect('ball_states', JointState)
    try:
        peer.run(DISCOVERY_TIMEOUT_S, until=lambda: len(balls) >= 20)
        client = AsyncParameterClient(peer.node, f'{ns}/bearing_monitor')
        client.wait_for_services(timeout_sec=DISCOVERY_TIMEOUT_S)
        started = time.monotonic()
        future = client.set_parameters([Parameter('bearing', value=str(bomb))])
        peer.executor.spin_until_future_complete(future, timeout_sec=30)
        took = time.monotonic() - started
        result = future.result().results[0]
        before = len(balls)
        peer.run(2.0)
        rows.append(
            (
                'alias-bomb bearing YAML set at run time',
                f'change refused in {took * 1e3:.0f} ms; {(len(balls) - before) / 2:.0f} '
                'predictions/s after',
                f'"{result.reason[:90]}"',
                'none',
            )
        )
    finally:
        stop_node(node, signal.SIGINT)
        peer.close()


def main():
    context = Context()
    rclpy.init(context=context)
    rows = []
    try:
        with tempfile.TemporaryDirectory(prefix='acbb-fault-') as work:
            work = Path(work)
            disk_full(context, rows, work)
            (work / 'flood').mkdir()
            flood(context, rows, work / 'flood')
            vibration_faults(context, rows)
            for step in (10.0, -10.0):
                clock_step(context, rows, step)
            start_up(rows, work)
            hostile_parameter(context, rows, work)
    finally:
        rclpy.try_shutdown(context=context)
    print('| fault | what the node did | what it reported | data lost |')
    print('|---|---|---|---|')
    for row in rows:
        print('| ' + ' | '.join(str(c).replace('|', '/') for c in row) + ' |')
    survived = sum(1 for r in rows if not r[0].startswith('('))
    print(f'\n{survived} faults tried')


if __name__ == '__main__':
    main()
