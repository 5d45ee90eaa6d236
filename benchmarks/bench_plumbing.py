"""The replay's plumbing: its CPU time besides the solver, the signature and the diagnosis.

Replays a 60 s rig bag in-process (``replay_bag(..., report=False)``) and splits its CPU
time into ``solve_batch``, the signature jobs, the diagnosis jobs and the rest (reading,
writing, opening and closing the bags, feeding the inputs and beginning and finishing the
cycles), each the median of ``--replays`` replays after a warm-up one; with ``--baseline REV``
(default ``main``) the same in a checkout of REV, the two alternating in fresh processes for
``--rounds`` rounds. The machine is shared: the ratio "rest / (solve + signature + diagnosis)"
of the same replays is the steadier figure. The rest is split further by the replay's own
stages (``ReplayResult.timing``, its clock made the CPU clock here): read, write, the sensor
checks, feed (the message loop's other work) and other (opening and closing the bags, ...);
a stage a revision does not have shows as '-'. This is not a test; nothing asserts a time.

    python benchmarks/bench_plumbing.py [--baseline main] [--rounds 3] [--replays 3]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.update(OMP_NUM_THREADS='1', OPENBLAS_NUM_THREADS='1', MKL_NUM_THREADS='1')
sys.path.insert(0, str(Path(__file__).resolve().parent))

import _baseline as baseline  # noqa: E402

PARTS = ('total', 'solve', 'signature', 'diagnosis', 'rest')
#: The stages of ReplayResult.timing that are part of the rest (where a revision has them).
STAGES = ('read', 'write', 'checks', 'feed', 'other')


def measure(bag, replays):
    """The medians of PARTS over ``replays`` replays of ``bag`` in this process [s CPU]."""
    import types

    from acbb_ros.model import solver
    from acbb_ros.monitor import core
    from acbb_ros.replay import engine
    from acbb_ros.replay.engine import replay_bag

    # The replay's stage clock (perf_counter) made the CPU clock: its stages in CPU seconds.
    engine.time = types.SimpleNamespace(
        perf_counter=time.process_time, process_time=time.process_time, monotonic=time.monotonic
    )

    spent = dict.fromkeys(PARTS[1:4], 0.0)

    def timed(function, key):
        def run(*args, **kwargs):
            started = time.process_time()
            try:
                return function(*args, **kwargs)
            finally:
                spent[key] += time.process_time() - started

        return run

    def job(function, key):
        def make(*args, **kwargs):
            work = timed(function, key)(*args, **kwargs)
            return None if work is None else timed(work, key)

        return make

    solver.BearingModel.solve_batch = timed(solver.BearingModel.solve_batch, 'solve')
    core.MonitorCore.signature_job = job(core.MonitorCore.signature_job, 'signature')
    core.MonitorCore.diagnosis_job = job(core.MonitorCore.diagnosis_job, 'diagnosis')
    out = Path(tempfile.mkdtemp(prefix='bench-plumbing-'))
    rows = []
    for k in range(replays + 1):
        spent.update(dict.fromkeys(spent, 0.0))
        started = time.process_time()
        result = replay_bag(bag, out / 'out', report=False)
        total = time.process_time() - started
        if k:  # the first replay imports and warms up
            stages = {name: result.timing[name] for name in STAGES if name in result.timing}
            rows.append({'total': total, **spent, 'rest': total - sum(spent.values()), **stages})
    return {part: statistics.median(row[part] for row in rows) for part in rows[0]}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--baseline', default='main', help='commit to compare with (main)')
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--replays', type=int, default=3)
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--measure', help=argparse.SUPPRESS)  # a bag: measure it, print JSON
    args = parser.parse_args(argv)
    if args.measure:
        print(json.dumps(measure(args.measure, args.replays)))
        return 0
    from acbb_ros.sim.sample_bags import synthesize_rig_bag

    work = Path(tempfile.mkdtemp(prefix='bench-plumbing-'))
    bag = work / 'rig'
    synthesize_rig_bag(bag, {'seed': 7}, duration_s=args.seconds)
    sides = {'new': baseline.environment(baseline.ROOT)}
    if args.baseline:
        commit = subprocess.run(
            ['git', '-C', str(baseline.ROOT), 'rev-parse', '--short', args.baseline],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        tree = baseline.checkout(commit) if commit else None
        if tree is not None:
            sides = {f'baseline {commit}': baseline.environment(tree), **sides}
    print(f'{args.seconds:g} s rig bag, {args.replays} replays a process; {baseline.load_text()}')
    command = [sys.executable, str(Path(__file__).resolve()), '--replays', str(args.replays)]
    for round_ in range(1, args.rounds + 1):
        for label, env in sides.items():
            done = subprocess.run(
                [*command, '--measure', str(bag)],
                env=env,
                cwd=tempfile.gettempdir(),
                capture_output=True,
                text=True,
                check=True,
            )
            f = json.loads(done.stdout.strip().splitlines()[-1])
            model = f['solve'] + f['signature'] + f['diagnosis']
            print(
                f'  round {round_} {label:>16}: total {f["total"]:.3f}  solve {f["solve"]:.3f}  '
                f'signature {f["signature"]:.3f}  diagnosis {f["diagnosis"]:.3f}  '
                f'rest {f["rest"]:.3f}  rest/(solve+signature+diagnosis) {f["rest"] / model:.2f}'
            )
            print(
                f'  {"":>8} {"":>16}  rest: '
                + '  '.join(
                    f'{name} {f[name]:.3f}' if name in f else f'{name} -' for name in STAGES
                )
            )
    print(f'  {baseline.load_text()} at the end')
    return 0


if __name__ == '__main__':
    sys.exit(main())
