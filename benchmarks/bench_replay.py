"""Replay throughput on one core, as a multiple of real time.

Writes a 60 s input bag the way ``tools/make-sample-bags`` does (the rig's
signal code: speed and load at 100 Hz, vibration at 20 kHz in blocks of
1000, the fig14 defect at 2000 rpm, load varying +-5 %) into a temporary
folder, then replays it with :func:`acbb_ros.replay.replay_bag` in the
default ``cycle_trigger: load`` mode (one solve per load message, i.e. 100
solves per second of bag, signature and diagnosis inline) and prints:

* the bag (size, messages) and how long writing it took;
* the replay's wall time and bag time per wall second (target >= 20 x);
* where the time goes: model solves (MonitorCore.cycle), signature sweeps,
  diagnoses, reading + deserializing, writing outputs, the rest;
* the report (plots, summary) separately.

The process is pinned to one CPU (``sched_setaffinity``) and numerical
libraries to one thread, so the figure is a per-core throughput; ``--jobs``
in ``acbb replay`` multiplies it across bags. The machine is shared: figures
are noisy. This is not a test; nothing asserts a time.

    python benchmarks/bench_replay.py [--seconds 60] [--keep DIR]
"""

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

for _variable in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_variable] = '1'       # before numpy is imported

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from acbb_ros.replay import replay_bag, synthesize_rig_bag  # noqa: E402

TARGET_SPEEDUP = 20.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=60.0, help='bag length [s] (default 60)')
    parser.add_argument('--keep', help='write the bag and the replay here instead of a temporary folder')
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
        print(f'bag: {args.seconds:g} s, {", ".join(f"{t} {c}" for t, c in counts.items())}; '
              f'{size / 1e6:.1f} MB MCAP, written in {written:.1f} s')
        print(f'pinned to CPU {cpu} (of {os.cpu_count()}), numerical libraries single-threaded')

        result = replay_bag(bag, work / 'replay' / 'bench', report=False)
        t = result.timing
        solve = t['cycle']
        rest = result.elapsed_s - sum(t.values())
        print(f'replay: {result.predictions} predictions, {result.signatures} signatures, '
              f'{len(result.diagnoses)} diagnoses; {result.elapsed_s:.2f} s wall for {result.duration_s:.2f} s of bag '
              f'= {result.speedup:.1f} x real time (target >= {TARGET_SPEEDUP:g} x: '
              f'{"met" if result.speedup >= TARGET_SPEEDUP else "NOT met"})')
        for label, seconds in (('model solves (MonitorCore.cycle)', solve), ('signature sweeps', t['signature']),
                               ('diagnoses (incl. first scipy.signal import)', t['diagnosis']),
                               ('read + deserialize', t['read']), ('write outputs', t['write']),
                               ('rest (input checks, copies, diagnostics, bag open/close)', rest)):
            print(f'  {label:58s} {seconds:7.2f} s  {100 * seconds / result.elapsed_s:5.1f} %')
        print(f'  per cycle: {1e3 * solve / max(result.cycles, 1):.3f} ms solving; with nothing but the solves '
              f'the replay would run at {result.duration_s / solve:.1f} x real time')

        started = time.perf_counter()
        replay_bag(bag, work / 'replay' / 'bench_report', report=True)
        with_report = time.perf_counter() - started
        print(f'with the report (plots, summary): {with_report:.2f} s = {args.seconds / with_report:.1f} x real time')
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
