"""Replay throughput on one core, as a multiple of real time.

Writes a 60 s input bag the way ``tools/make-sample-bags`` does (the rig's
signal code: speed and load at 100 Hz, vibration at 20 kHz in blocks of
1000, the fig14 defect at 2000 rpm, load varying +-5 %) into a temporary
folder, then replays it with :func:`acbb_ros.replay.replay_bag` in the
default ``cycle_trigger: load`` mode (one solve per load message, i.e. 100
solves per second of bag, signature and diagnosis inline), twice: batched
(the default: cycles solved together by ``BearingModel.solve_batch``) and
unbatched (``--no-batch``: one ``model.solve`` per cycle, as the live node),
and prints:

* the bag (size, messages) and how long writing it took;
* for each replay, its wall time and bag time per wall second (target >= 100 x
  for the batched one; issue 11) and where the time goes: model solves (begin, solve,
  finish of every cycle), signature sweeps, diagnoses, reading +
  deserializing, writing outputs, the rest;
* how far the two replays' predictions are apart (they must agree to solver
  tolerance);
* the batched replay with the report (plots, summary) separately;
* the bag input and output paths alone (CPU time, median of ``--io-repeats``
  runs, the old and the new way alternating in the same run): reading and
  decoding the input bag with rosbags' ``AnyReader.messages`` one message at
  a time and with :func:`acbb_ros.bag.fast_read.message_batches`; writing the
  batched replay's output messages with one ``BagRecorder.write`` each and
  with ``BagRecorder.write_many`` in runs (of :data:`IO_RUN`, about a solve
  batch's output); encoding its JointStates with ``JointStateEncoder.encode``
  each and ``encode_many`` per run. ``--io-only`` prints just these.

The batched replay runs first, so it alone pays the first import of
scipy.signal (in "diagnoses"), as a command-line replay does; the unbatched
figure is the more flattering for that.

The process is pinned to one CPU (``sched_setaffinity``) and numerical
libraries to one thread, so the figure is a per-core throughput; ``--jobs``
in ``acbb replay`` multiplies it across bags. The machine is shared: figures
are noisy. This is not a test; nothing asserts a time.

    python benchmarks/bench_replay.py [--seconds 60] [--keep DIR] [--io-only] [--io-repeats 5]
"""

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

# One thread in numerical libraries, set before numpy is imported.
os.environ.update(OMP_NUM_THREADS='1', OPENBLAS_NUM_THREADS='1', MKL_NUM_THREADS='1')

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np
from rosbags.highlevel import AnyReader

from acbb_ros.replay.engine import BATCH_STEPS, replay_bag
from acbb_ros.sim.sample_bags import synthesize_rig_bag

TARGET_SPEEDUP = 100.0  # issue 11 (was 20 x before it)
#: Messages per write_many / encode_many run in the I/O figures: a 60 s replay writes
#: 31332 messages in 73 solve batches, ~430 a batch.
IO_RUN = 430
PREDICTION_TOPICS = ('/ball_states', '/stiffness', '/displacement')


def print_replay(label, result):
    t = result.timing
    solve = t['cycle']
    rest = result.elapsed_s - sum(t.values())
    met = 'met' if result.speedup >= TARGET_SPEEDUP else 'NOT met'
    target = f' (target >= {TARGET_SPEEDUP:g} x: {met})' if result.batches else ''
    print(
        f'{label}: {result.predictions} predictions, {result.signatures} signatures, '
        f'{len(result.diagnoses)} diagnoses; '
        f'{result.elapsed_s:.2f} s wall for {result.duration_s:.2f} s of bag '
        f'= {result.speedup:.1f} x real time{target}'
    )
    for name, seconds in (
        ('model solves (begin + solve + finish of each cycle)', solve),
        ('signature sweeps', t['signature']),
        ('diagnoses (incl. a first scipy.signal import)', t['diagnosis']),
        ('read + deserialize', t['read']),
        ('write outputs', t['write']),
        ('rest (input checks, copies, diagnostics, bag open/close)', rest),
    ):
        print(f'  {name:58s} {seconds:7.2f} s  {100 * seconds / result.elapsed_s:5.1f} %')
    batches = (
        f'in {result.batches} batched solves '
        f'({result.cycles / max(result.batches, 1):.0f} cycles each on average)'
        if result.batches
        else 'one solve each'
    )
    print(
        f'  per cycle: {1e3 * solve / max(result.cycles, 1):.3f} ms solving, {batches}; '
        f'with nothing but the solves the replay would run at '
        f'{result.duration_s / solve:.0f} x real time'
    )


def predictions(bag):
    """{(topic, stamp [ns]): values} of the prediction topics of an output bag."""
    out = {}
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections if c.topic in PREDICTION_TOPICS]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            out[connection.topic, stamp] = np.asarray(msg.position, dtype=float)
    return out


def largest_difference(first, second):
    """Largest |difference| of the two bags' predictions.

    Relative to the largest |value| of that message.
    """
    a, b = predictions(first), predictions(second)
    if a.keys() != b.keys():
        return None
    return max(float(np.abs(a[k] - b[k]).max() / max(np.abs(a[k]).max(), 1e-300)) for k in a)


def _cpu_median(functions, repeats):
    """Median CPU time [s] of each function, the functions called in turn, ``repeats`` rounds."""
    import statistics

    times = [[] for _ in functions]
    for _ in range(repeats):
        for k, function in enumerate(functions):
            started = time.process_time()
            function()
            times[k].append(time.process_time() - started)
    return [statistics.median(t) for t in times]


def _figure(label, count, before, after):
    print(
        f'  {label}: {before:.3f} s = {count / before:,.0f} msg/s -> {after:.3f} s = '
        f'{count / after:,.0f} msg/s ({before / after:.1f} x)'
    )


def bag_io_figures(bag, output_bag, work, repeats):
    """Print the read, write and encode figures (CPU time, old way and new way, same run)."""
    from acbb_ros.bag.cdr import JointStateEncoder, typestore
    from acbb_ros.bag.fast_read import fast_route, message_batches
    from acbb_ros.bag.writer import (
        OFFLINE_CHUNK_SIZE,
        OFFLINE_ZSTD_LEVEL,
        BagRecorder,
        TopicSpec,
    )
    from acbb_ros.replay.engine import _input_decoder

    with AnyReader([Path(bag)], default_typestore=typestore()) as reader:
        connections = list(reader.connections)
        decoders = {
            c.id: _input_decoder(c.topic.lstrip('/'), c.msgtype, reader.deserialize)
            for c in connections
        }
        count = sum(c.msgcount for c in connections)

        def rosbags_read():
            for connection, _, raw in reader.messages(connections=connections):
                decoders[connection.id](raw)

        def fast_read():
            for batch in message_batches(reader, connections):
                for connection, _, raw in batch:
                    decoders[connection.id](raw)

        before, after = _cpu_median([rosbags_read, fast_read], repeats)
    print(
        f'bag I/O, CPU time, median of {repeats} (old and new alternating; '
        f'fast read route taken: {fast_route(reader, connections)}):'
    )
    _figure(f'read + decode {count} input messages', count, before, after)

    with AnyReader([Path(output_bag)], default_typestore=typestore()) as reader:
        specs = {c.topic: TopicSpec.from_type(c.topic, c.msgtype) for c in reader.connections}
        messages = [(c.topic, bytes(raw), t) for c, t, raw in reader.messages()]
        joint_states = [
            (c.topic, reader.deserialize(raw, c.msgtype))
            for c, _, raw in reader.messages()
            if c.msgtype == 'sensor_msgs/msg/JointState'
        ]
    runs = [messages[k : k + IO_RUN] for k in range(0, len(messages), IO_RUN)]
    folders = iter(range(10**6))

    def recorder(**options):
        return BagRecorder(
            work / f'io_{next(folders)}',
            specs,
            chunk_size=OFFLINE_CHUNK_SIZE,
            flush_interval_s=None,
            background_flush=False,
            **options,
        )

    def timed(write, **options):
        """CPU time of the writes and the last chunk's flush (not opening and closing the bag)."""
        rec = recorder(**options)
        started = time.process_time()
        write(rec)
        rec.flush()
        spent = time.process_time() - started
        rec.close()
        return spent

    def one_by_one(rec):
        for message in messages:
            rec.write(*message)

    def in_runs(rec):
        for run in runs:
            rec.write_many(*zip(*run, strict=True))

    import statistics

    spent = {'before': [], 'after': []}
    for _ in range(repeats):
        spent['before'].append(timed(one_by_one))  # as before: zstd at the library's level 3
        # As the replay writes: its zstd level, frame checksums instead of chunk CRC32s.
        spent['after'].append(timed(in_runs, zstd_level=OFFLINE_ZSTD_LEVEL, chunk_crc=False))
    before, after = (statistics.median(spent[k]) for k in ('before', 'after'))
    _figure(
        f'write {len(messages)} output messages (write each, zstd 3 -> write_many, '
        f'zstd {OFFLINE_ZSTD_LEVEL}, no chunk CRC32)',
        len(messages),
        before,
        after,
    )
    spent = {'level 3': []}
    for _ in range(repeats):
        spent['level 3'].append(timed(in_runs))
    _figure(
        f'of which the zstd level and CRC32s (write_many at zstd 3 -> zstd {OFFLINE_ZSTD_LEVEL}, '
        'no chunk CRC32)',
        len(messages),
        statistics.median(spent['level 3']),
        after,
    )
    shutil.rmtree(work, ignore_errors=True)

    groups = {}
    for topic, msg in joint_states:
        groups.setdefault((topic, tuple(msg.name)), []).append(
            (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, msg.position)
        )
    encoders = {
        key: JointStateEncoder(msg_frame, key[1])
        for key, msg_frame in ((key, joint_states[0][1].header.frame_id) for key in groups)
    }

    def encode_each():
        for key, items in groups.items():
            for stamp, values in items:
                encoders[key].encode(stamp, values)

    def encode_runs():
        for key, items in groups.items():
            for k in range(0, len(items), IO_RUN // 3):
                run = items[k : k + IO_RUN // 3]
                encoders[key].encode_many([t for t, _ in run], [v for _, v in run])

    before, after = _cpu_median([encode_each, encode_runs], repeats)
    _figure(f'encode {len(joint_states)} JointStates', len(joint_states), before, after)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=60.0, help='bag length [s] (default 60)')
    parser.add_argument(
        '--keep', help='write the bag and the replay here instead of a temporary folder'
    )
    parser.add_argument(
        '--io-only', action='store_true', help='only the bag read/write figures (no timing runs)'
    )
    parser.add_argument(
        '--io-repeats', type=int, default=5, help='rounds of the bag I/O figures (default 5)'
    )
    args = parser.parse_args(argv)
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='acbb-bench-replay-'))
    try:
        bag = work / 'bench_input'
        if bag.exists():
            shutil.rmtree(bag)
        started = time.perf_counter()
        counts = synthesize_rig_bag(bag, {'seed': 7}, duration_s=args.seconds)
        written = time.perf_counter() - started
        size = sum(p.stat().st_size for p in bag.iterdir())
        print(
            f'bag: {args.seconds:g} s, {", ".join(f"{t} {c}" for t, c in counts.items())}; '
            f'{size / 1e6:.1f} MB MCAP, written in {written:.1f} s'
        )
        print(f'pinned to CPU {cpu} (of {os.cpu_count()}), numerical libraries single-threaded')

        batched = replay_bag(bag, work / 'replay' / 'batched', report=False)
        if args.io_only:
            bag_io_figures(bag, batched.output_bag, work / 'io', args.io_repeats)
            return 0
        print_replay(f'batched replay (up to {BATCH_STEPS} cycles per solve)', batched)
        single = replay_bag(bag, work / 'replay' / 'single', report=False, batch_steps=0)
        print_replay('unbatched replay (--no-batch)', single)
        difference = largest_difference(single.output_bag, batched.output_bag)
        print(
            f'batched / unbatched: {batched.speedup / single.speedup:.2f} x the throughput, '
            f'{single.timing["cycle"] / batched.timing["cycle"]:.1f} x faster solving; '
            'predictions apart by '
            + (
                'DIFFERENT STAMPS'
                if difference is None
                else f'<= {difference:.1e} of each message\'s largest value'
            )
        )

        started = time.perf_counter()
        replay_bag(bag, work / 'replay' / 'bench_report', report=True)
        with_report = time.perf_counter() - started
        print(
            f'batched, with the report (plots, summary): {with_report:.2f} s = '
            f'{args.seconds / with_report:.1f} x real time'
        )
        bag_io_figures(bag, batched.output_bag, work / 'io', args.io_repeats)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
