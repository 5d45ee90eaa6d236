"""Issue 11's speed figures, each against the code before the speed work, in one run.

Both sides run as separate processes pinned to the same CPU, interleaved
(new, baseline, new, baseline, ...) so that the load of the shared machine
falls on both alike; figures are medians of ``--repeats`` runs, in wall time
and in CPU time (the CPU time is the steadier on a loaded machine: it leaves
out the time the process waited for a core). The baseline is commit
:data:`_baseline.BASELINE_COMMIT`, extracted by :mod:`_baseline`.

* **replay, in-process**: :func:`replay_bag` of a 60 s rig bag (20 kHz
  vibration, 100 Hz load and speed), no report, imports excluded; bag seconds
  per second (target >= 100 x).
* **replay, command line**: ``acbb replay`` of a 120 s bag with the report,
  the whole process (start-up, imports, plots); target >= 50 x.
* **replay, command line, CPU split**: the same command run inside a
  script that times its parts: interpreter start-up, the subcommand's
  imports, the replay in-process, the report (its imports included), the rest.
* **sweep --json**: a 3600-step ``acbb sweep ... --json``, the whole
  process (target <= 0.6 s); and ``--npz`` (new only).

Both sides' ``acbb_ros`` are byte-compiled first, as ``pip install`` does for
the installed command: with ``PYTHONDONTWRITEBYTECODE`` set (this machine's
sessions set it) a source tree on ``PYTHONPATH`` has no ``.pyc`` otherwise,
and every run compiled its ~50 modules again (~0.1 s of the command line's
imports that an installed ``acbb`` never pays).

    python benchmarks/bench_speed.py [--repeats 3] [--cpu N]
"""

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _baseline as baseline  # noqa: E402

IN_PROCESS = """
import sys, time
from acbb_ros.replay.engine import replay_bag
import acbb_ros.diagnosis.fault  # imports are not in-process throughput (the CLI has them)
started = time.process_time()
result = replay_bag(sys.argv[1], sys.argv[2], report=False)
print(result.duration_s, result.elapsed_s, time.process_time() - started)
"""
# ``acbb replay BAG --out OUT --no-progress`` in this process, its CPU time split:
# interpreter start-up, imports of the subcommand and of the diagnosis (imported
# at the first diagnosis otherwise, inside the replay), the replay in-process
# (report excluded), the report (its imports included: matplotlib), the rest
# (summary printing).
CLI_SPLIT = """
import contextlib, io, sys, time
startup = time.process_time()  # the interpreter and site, before this line
import acbb_ros.cli.main as cli
import acbb_ros.cli.replay
import acbb_ros.diagnosis.fault  # scipy.signal: any bag with vibration needs it, at any time
imports = time.process_time() - startup
import acbb_ros.replay.engine as engine, acbb_ros.replay.fleet as fleet
spent = {'report': 0.0, 'replay': 0.0}
def timed(key, function):
    def run(*args, **kwargs):
        started = time.process_time()
        try:
            return function(*args, **kwargs)
        finally:
            spent[key] += time.process_time() - started
    return run
engine.write_report = timed('report', engine.write_report)
fleet.replay_bag = timed('replay', fleet.replay_bag)
began = time.process_time()
with contextlib.redirect_stdout(io.StringIO()):
    cli.main(['replay', sys.argv[1], '--out', sys.argv[2], '--no-progress'])
total = time.process_time()
rest = total - began - spent['replay']
print(startup, imports, spent['replay'] - spent['report'], spent['report'], rest, total)
"""
CLI_SPLIT_PARTS = ('start-up', 'imports', 'replay in-process', 'report', 'rest', 'total')
SWEEP = [
    *('sweep', '--bearing', 'b218', '--defect', 'fig14', '--fx', '200', '--fy', '200'),
    *('--fz', '1000', '--speed-rpm', '2000', '--cage-angle-deg', '0:36:3600'),
]


#: Relative difference allowed between the new and the baseline sweep's values.
#: The new solver starts each step from a one-pitch reference sweep and stops
#: after fewer iterations, so its converged states differ from the baseline's by
#: the convergence tolerance (displacements ~3e-10 relative); the stiffness is the
#: Newton matrix of the last iterate, and K ~ delta^0.5 turns that into ~4e-7.
SWEEP_RTOL = 1e-6
#: Values below this (m, rad, N, ...) are compared absolutely (a drop of 0.0
#: against 1e-300 is no difference).
SWEEP_ATOL = 1e-12
#: Left out of the comparison: the residual norm is the solver's round-off
#: (~1e-9 N) and the iteration count its effort, not part of the answer.
SWEEP_SKIPPED = ('residual_norm', 'iterations')


def _numbers(value, out):
    if isinstance(value, dict):
        out.append(tuple(value))
        for key, item in value.items():
            if key not in SWEEP_SKIPPED:
                _numbers(item, out)
    elif isinstance(value, list):
        out.append(len(value))
        for item in value:
            _numbers(item, out)
    else:
        out.append(value)
    return out


def json_difference(new_text, old_text):
    """Largest relative difference of two JSON texts' numbers; None if their structure differs."""
    import json
    import math

    new, old = _numbers(json.loads(new_text), []), _numbers(json.loads(old_text), [])
    if len(new) != len(old):
        return None
    worst = 0.0
    for a, b in zip(new, old, strict=True):
        if isinstance(a, float) and isinstance(b, float):
            if math.isnan(a) and math.isnan(b):
                continue
            worst = max(worst, abs(a - b) / max(abs(b), SWEEP_ATOL))
        elif a != b:
            return None
    return worst


def byte_compile(tree):
    """Write the ``.pyc`` of ``tree``'s ``acbb_ros`` (``__pycache__``, ignored by git)."""
    subprocess.run(
        [sys.executable, '-m', 'compileall', '-q', str(Path(tree) / 'acbb_ros')], check=True
    )


def ratio(new, old):
    return f'{old / new:.2f} x faster' if new > 0 else 'n/a'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=3, help='runs of each side (median)')
    parser.add_argument('--cpu', type=int, default=None, help='CPU to pin to (default: lowest)')
    parser.add_argument(
        '--baseline',
        metavar='COMMIT',
        default=baseline.BASELINE_COMMIT,
        help=f'commit to compare with (default {baseline.BASELINE_COMMIT}: before the speed work)',
    )
    args = parser.parse_args(argv)
    baseline.BASELINE_COMMIT = args.baseline
    cpu = min(os.sched_getaffinity(0)) if args.cpu is None else args.cpu
    old_tree = baseline.checkout()
    sides = {'new': baseline.environment(baseline.ROOT)}
    if old_tree is not None:
        sides['baseline'] = baseline.environment(old_tree)
    for tree in (baseline.ROOT, old_tree):
        if tree is not None:
            byte_compile(tree)
    print(
        f'speed: pinned to CPU {cpu}; {args.repeats} runs per side (medians); '
        f'baseline {baseline.BASELINE_COMMIT if old_tree else "not available (no git)"}; '
        f'{baseline.load_text()}'
    )
    work = Path(tempfile.mkdtemp(prefix='acbb-bench-speed-'))
    python = sys.executable
    try:
        from acbb_ros.sim.sample_bags import synthesize_rig_bag

        bags = {}
        for seconds in (60, 120):
            bags[seconds] = work / f'rig_{seconds}s'
            synthesize_rig_bag(bags[seconds], {'seed': 7}, duration_s=float(seconds))

        # Replay in-process (no report).
        commands = {
            side: ([python, '-c', IN_PROCESS, str(bags[60]), str(work / f'in_{side}')], env)
            for side, env in sides.items()
        }
        results = baseline.measure(commands, args.repeats, cpu)
        figures = {}
        for side, (_, _, out) in results.items():
            duration, elapsed, used = map(float, out.split())
            figures[side] = (duration / elapsed, duration / used, elapsed, used)
        for side, (speed, cpu_speed, elapsed, used) in figures.items():
            print(
                f'  replay in-process, 60 s bag, {side:8s}: {elapsed:6.2f} s wall = '
                f'{speed:6.1f} x real time; {used:6.2f} s CPU = {cpu_speed:6.1f} x '
                '(target >= 100 x)'
            )
        if 'baseline' in figures:
            print(
                f'    new / baseline: {figures["new"][0] / figures["baseline"][0]:.2f} x (wall), '
                f'{figures["new"][1] / figures["baseline"][1]:.2f} x (CPU)'
            )

        # Replay from the command line, with the report.
        commands = {
            side: (
                [python, '-m', 'acbb_ros.cli.main', 'replay', str(bags[120])]
                + ['--out', str(work / f'cli_{side}'), '--no-progress'],
                env,
            )
            for side, env in sides.items()
        }
        results = baseline.measure(commands, args.repeats, cpu)
        for side, (wall, used, _) in results.items():
            print(
                f'  acbb replay 120 s bag + report, {side:8s}: {wall:6.2f} s wall = '
                f'{120 / wall:6.1f} x; {used:6.2f} s CPU = {120 / used:6.1f} x (target >= 50 x)'
            )
        if 'baseline' in results:
            print(
                f'    new / baseline: {results["baseline"][0] / results["new"][0]:.2f} x (wall), '
                f'{results["baseline"][1] / results["new"][1]:.2f} x (CPU)'
            )

        # Where the command line's time goes (CPU, medians of the runs).
        splits = {side: [] for side in sides}
        for _ in range(args.repeats):
            for side, env in sides.items():
                out = work / f'split_{side}'
                _, _, text = baseline.run_timed(
                    [python, '-c', CLI_SPLIT, str(bags[120]), str(out)], env, cpu
                )
                splits[side].append([float(v) for v in text.split()])
        for side, rows in splits.items():
            medians = [statistics.median(column) for column in zip(*rows, strict=True)]
            print(
                f'  acbb replay 120 s, CPU split, {side:8s}: '
                + ', '.join(
                    f'{name} {value:.2f} s'
                    for name, value in zip(CLI_SPLIT_PARTS, medians, strict=True)
                )
            )

        # Sweep, the whole process.
        commands = {
            side: ([python, '-m', 'acbb_ros.cli.main', *SWEEP, '--json'], env)
            for side, env in sides.items()
        }
        commands['new --npz'] = (
            [python, '-m', 'acbb_ros.cli.main', *SWEEP, '--npz', str(work / 'sweep.npz')],
            sides['new'],
        )
        results = baseline.measure(commands, args.repeats, cpu)
        if 'baseline' in results:
            difference = json_difference(results['new'][2], results['baseline'][2])
            if difference is None:
                print('  WARNING: sweep --json printed a different structure than the baseline')
            elif difference > SWEEP_RTOL:
                print(f'  WARNING: sweep --json values differ from the baseline: {difference:.1e}')
            else:
                print(f'  sweep --json values: within {difference:.1e} (relative) of the baseline')
        for side, (wall, used, out) in results.items():
            size = (
                f'{len(out) / 1e6:.1f} MB JSON'
                if 'npz' not in side
                else (f'{(work / "sweep.npz").stat().st_size / 1e6:.1f} MB .npz')
            )
            print(
                f'  acbb sweep 3600 steps, {side:9s}: {wall:5.2f} s wall, {used:5.2f} s CPU, '
                f'{size} (target <= 0.6 s)'
            )
        if 'baseline' in results:
            print(
                f'    --json new / baseline: {ratio(results["new"][0], results["baseline"][0])} '
                f'(wall), {ratio(results["new"][1], results["baseline"][1])} (CPU)'
            )
        print(f'  {baseline.load_text()} at the end')
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
