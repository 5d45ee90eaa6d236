"""``acbb demo``: the simulated rig and the monitor as real processes over real DDS.

Starts ``bearing_rig`` and ``bearing_monitor`` (recording to MCAP), lets them
run, stops both with SIGINT, then reads the bag back and prints a summary and
writes plots. Everything stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE).
"""

import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from acbb_ros.diagnosis.hypotheses import FAULT_TYPES
from acbb_ros.commandline import ArgumentParser, parse_arguments
from rosbags.highlevel import AnyReader

EXIT_OK, EXIT_FAILED = 0, 1
STOP_TIMEOUT_S = 10.0


def _command(script, module):
    found = shutil.which(script)
    return [found] if found else [sys.executable, '-m', module]


def ros_environment():
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(101, 200)))
    return env


def _stop(process):
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        return process.wait(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.terminate()
        return process.wait(timeout=STOP_TIMEOUT_S)


#: What a demo writes into ``--out``: only these may be replaced by a later demo.
DEMO_OUTPUTS = frozenset({'bag', 'monitor.log', 'rig.log', 'demo.png'})


def foreign_output(out):
    """
    Say why ``out`` must not be overwritten by a demo, or return None.

    A missing or empty folder is fine, and so is an earlier demo's output:
    only :data:`DEMO_OUTPUTS`, with ``bag`` (if present) a bag folder (its
    ``metadata.yaml``) or empty. Anything else is someone's data.
    """
    out = Path(out)
    if not out.exists():
        return None
    if not out.is_dir():
        return f'{out} exists and is not a folder'
    entries = {p.name for p in out.iterdir()}
    strangers = sorted(entries - DEMO_OUTPUTS)
    if strangers:
        shown = ', '.join(strangers[:3]) + (' ...' if len(strangers) > 3 else '')
        return f'{out} is not empty and not the output of an earlier demo (holds {shown})'
    bag = out / 'bag'
    if bag.exists() and (
        not bag.is_dir() or (not (bag / 'metadata.yaml').exists() and any(bag.iterdir()))
    ):
        return f'{bag} exists and is not a bag an earlier demo recorded'
    return None


def demo_main(argv):
    parser = ArgumentParser(prog='acbb demo', description=__doc__.splitlines()[0])
    parser.add_argument(
        '--duration', type=float, default=20.0, help='how long to run [s] (default 20)'
    )
    parser.add_argument('--out', default='out/demo', help='output directory (bag, plots)')
    parser.add_argument('--namespace', default='/rig/bearing', help='namespace of rig and monitor')
    args, code = parse_arguments(parser, argv)
    if args is None:
        return code
    if not (math.isfinite(args.duration) and args.duration > 0):
        print('ERROR: --duration must be a positive number of seconds', file=sys.stderr)
        return EXIT_FAILED
    out = Path(args.out)
    bag = out / 'bag'
    problem = foreign_output(out)
    if problem:
        print(f'ERROR: {problem}; choose another --out', file=sys.stderr)
        return EXIT_FAILED
    if bag.exists():
        shutil.rmtree(bag)
    out.mkdir(parents=True, exist_ok=True)
    env = ros_environment()
    ns = ['--ros-args', '-r', f'__ns:={args.namespace}']
    monitor = subprocess.Popen(
        _command('bearing_monitor', 'acbb_ros.ros.monitor_node')
        + ns
        + ['-p', 'recording.enabled:=true', '-p', f'recording.directory:={bag}'],
        env=env,
        stdout=open(out / 'monitor.log', 'w'),
        stderr=subprocess.STDOUT,
    )
    rig = subprocess.Popen(
        _command('bearing_rig', 'acbb_ros.ros.rig_node') + ns,
        env=env,
        stdout=open(out / 'rig.log', 'w'),
        stderr=subprocess.STDOUT,
    )
    print(
        f'demo: rig (pid {rig.pid}) and monitor (pid {monitor.pid}) '
        f'running for {args.duration:g} s '
        f'in {args.namespace}, ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}'
    )
    started = time.monotonic()
    try:
        while time.monotonic() - started < args.duration:
            if monitor.poll() is not None or rig.poll() is not None:
                break
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    rig_rc = _stop(rig)
    monitor_rc = _stop(monitor)
    if monitor_rc != 0 or rig_rc not in (0, -signal.SIGINT):
        print(
            f'ERROR: monitor exited {monitor_rc}, rig exited {rig_rc}; '
            f'see {out}/monitor.log, {out}/rig.log',
            file=sys.stderr,
        )
        return EXIT_FAILED
    try:
        summary = summarise(bag, out, args.namespace)
    except Exception as exc:  # report, with the logs, rather than a traceback
        print(f'ERROR: could not read the recording {bag}: {exc}', file=sys.stderr)
        return EXIT_FAILED
    print(summary)
    return EXIT_OK


def read_named(bag, topics):
    """{topic: (times [s], names, values (n, k))} of JointState topics in a bag."""
    series = {t: ([], None, []) for t in topics}
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            times, _, values = series[connection.topic]
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            times.append(stamp)
            values.append(np.asarray(msg.position, dtype=float))
            series[connection.topic] = (times, list(msg.name), values)
    return {t: (np.array(v[0]), v[1], np.array(v[2])) for t, v in series.items()}


def read_operating_point(bag, ns):
    """One line: mean speed [rpm] and load [N, N m] over the recording."""
    speeds, loads = [], []
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections if c.topic in (f'{ns}/speed', f'{ns}/load')]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic.endswith('/speed'):
                speeds.append(msg.data)
            else:
                w = msg.wrench
                loads.append((w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y))
    if not speeds or not loads:
        return 'operating point: no inputs recorded'
    mean = np.mean(loads, axis=0)
    spread = np.ptp(loads, axis=0)
    return (
        f'operating point: {np.mean(speeds) * 60 / (2 * math.pi):.0f} rpm, '
        f'Fx {mean[0]:.0f} N, Fy {mean[1]:.0f} N, '
        f'Fz {mean[2]:.0f} N (+-{spread[2] / 2:.0f} N), Mx {mean[3]:.2f} N m, My {mean[4]:.2f} N m'
    )


def last_diagnostics(bag):

    latest = {}
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections if c.topic == '/diagnostics']
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            for status in msg.status:
                latest[status.name] = {kv.key: kv.value for kv in status.values} | {
                    '_level': status.level,
                    '_message': status.message,
                }
    return latest


def summarise(bag, out, namespace):
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    ns = namespace.rstrip('/')
    topics = [
        f'{ns}/ball_states',
        f'{ns}/stiffness',
        f'{ns}/signature',
        f'{ns}/displacement',
        f'{ns}/fault',
    ]
    data = read_named(bag, topics)
    balls_t, ball_names, balls = data[topics[0]]
    stiff_t, stiff_names, stiff = data[topics[1]]
    sig_t, sig_names, sig = data[topics[2]]
    if len(balls_t) == 0:
        raise RuntimeError('the monitor published no predictions')
    fault_t, fault_names, fault = data[topics[4]]
    diag = last_diagnostics(bag)
    solver = next((v for k, v in diag.items() if k.endswith(': solver')), {})
    inputs = next((v for k, v in diag.items() if k.endswith(': inputs')), {})
    diagonal = stiff[
        :, [stiff_names.index(f'k_{d}_{d}') for d in ('x', 'y', 'z', 'theta_x', 'theta_y')]
    ]
    signature = dict(zip(sig_names, sig[-1], strict=False)) if len(sig) else {}

    t0 = balls_t[0]
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), constrained_layout=True)
    # 100 Hz samples of a 230 Hz ball passage alias in time; against the ball's
    # azimuth they show the load zone and the defect directly.
    azimuth = np.degrees(np.mod(balls[:, ball_names.index('ball_03/azimuth')], 2 * np.pi))
    for quantity in ('force_inner', 'force_outer'):
        axes[0].plot(
            azimuth,
            balls[:, ball_names.index(f'ball_03/{quantity}')],
            '.',
            ms=2,
            label=f'ball 3 {quantity}',
        )
    over = balls[:, ball_names.index('ball_03/defect_drop')] > 0
    if over.any():
        axes[0].axvspan(
            azimuth[over].min(), azimuth[over].max(), color='tab:red', alpha=0.15, label='defect'
        )
    axes[0].set_xlabel('ball 3 azimuth [deg]')
    axes[0].set_ylabel('contact force [N]')
    axes[0].legend()
    for k, label in enumerate(('Kxx', 'Kyy', 'Kzz')):
        axes[1].plot(stiff_t - t0, diagonal[:, k] / 1e6, '.', ms=2, label=label)
    axes[1].set_ylabel('stiffness [N/um]')
    axes[1].legend()
    if signature:
        harmonics = [
            [signature[f'stiffness_{d}_h{k}'] / 1e6 for k in range(1, 6)] for d in ('x', 'y', 'z')
        ]
        for label, values in zip(('Kxx', 'Kyy', 'Kzz'), harmonics, strict=True):
            axes[2].plot(np.arange(1, 6), values, 'o-', label=label)
        axes[2].set_xlabel('harmonic of the ball-pass frequency')
        axes[2].set_ylabel('predicted stiffness amplitude [N/um]')
        axes[2].legend()
    axes[1].set_xlabel('time [s]')
    for ax in axes[:2]:
        ax.grid(alpha=0.3)
    plot = Path(out) / 'demo.png'
    fig.suptitle('acbb demo: live predictions read back from the recorded bag')
    fig.savefig(plot, dpi=100)
    plt.close(fig)

    operating = read_operating_point(bag, ns)
    lines = [
        operating,
        f'predictions: {len(balls_t)} ball_states messages over {balls_t[-1] - t0:.1f} s '
        f'({len(balls_t) / max(balls_t[-1] - t0, 1e-9):.1f} Hz)',
        f"solver (last diagnostics): cycles {solver.get('cycles', '?')}, "
        f"predictions {solver.get('predictions', '?')}, "
        f"failures {solver.get('failures', '?')}, "
        f"last cycle {solver.get('cycle_time_ms', '?')} ms",
        f"inputs: rejected speed {inputs.get('rejected_speed', '?')}, "
        f"load {inputs.get('rejected_load', '?')}, "
        f"vibration {inputs.get('rejected_vibration', '?')}; "
        f"vibration blocks {inputs.get('vibration_blocks', '?')}",
    ]
    if signature:
        lines.append(
            f"predicted defect frequencies: BPFO {signature['bpfo_hz']:.2f} Hz, BPFI "
            f"{signature['bpfi_hz']:.2f} Hz, FTF {signature['ftf_hz']:.2f} Hz, "
            f"BSF {signature['bsf_hz']:.2f} Hz"
        )
    for k, label in enumerate(('Kxx', 'Kyy', 'Kzz')):
        lines.append(
            f'{label}: {diagonal[:, k].min() / 1e6:.3f} .. {diagonal[:, k].max() / 1e6:.3f} N/um'
        )
    if len(fault):
        last = dict(zip(fault_names, fault[-1], strict=False))
        verdict = {0.0: 'ok', 1.0: 'warn', 2.0: 'FAULT'}.get(last['level'], '?')
        code = last.get('fault_type', math.nan)
        if np.isfinite(code) and last['level'] > 0:
            verdict += f' {FAULT_TYPES[int(code)]}'
        size = last['size_estimate_deg']
        lines.append(
            f"diagnosis ({len(fault)} windows, last): {verdict}, "
            f"indicator {last['indicator']:.2f}, matched "
            f"{last['matched_frequency_hz']:.2f} Hz "
            f"vs predicted {last['predicted_frequency_hz']:.2f} Hz, "
            f"{int(last['harmonics_found'])} harmonics"
            + (
                ''
                if not np.isfinite(size)
                else f", defect length {size:.2f} +- {last['size_uncertainty_deg']:.2f} deg"
            )
        )
    else:
        lines.append('diagnosis: no window diagnosed (needs 1 s of vibration)')
    lines += [f'bag: {bag} (MCAP; read with rosbags AnyReader, mcap, Foxglove)', f'plot: {plot}']
    return '\n'.join(lines)
