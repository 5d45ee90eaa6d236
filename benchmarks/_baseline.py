"""The code before the speed work (issue 11), for benchmarks that compare against it in one run.

:func:`checkout` extracts commit :data:`BASELINE_COMMIT` of this repository
(``git archive``) into a cache folder once and returns its path; a process
started with ``PYTHONPATH=<that path>`` (and a working directory outside the
repository) imports that version of ``acbb_ros``, configuration included (a
source checkout uses its own ``config/``). None when git or the commit is not
available (e.g. a source tarball): the benchmarks then print the new figures
alone.

:func:`environment` gives the environment for either side; :func:`measure`
runs a command several times, alternating the two sides so that the machine's
load (it is shared) falls on both alike, and returns the medians.
"""

import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: main without issue 11's speed work (and with everything else merged before it: the solver
#: status, the fault-type diagnosis), so that a ratio is the speed work's alone.
BASELINE_COMMIT = '06ce186'


def checkout(commit=BASELINE_COMMIT):
    """Path of the source tree of ``commit`` (extracted once); None without git or the commit."""
    target = Path(tempfile.gettempdir()) / f'acbb-baseline-{commit}'
    if (target / 'acbb_ros' / '__init__.py').exists():
        return target
    if shutil.which('git') is None:
        return None
    partial = Path(tempfile.mkdtemp(prefix='acbb-baseline-'))
    try:
        archive = subprocess.run(
            ['git', '-C', str(ROOT), 'archive', commit],
            capture_output=True,
            check=True,
        ).stdout
        subprocess.run(['tar', '-x', '-C', str(partial)], input=archive, check=True)
        partial.rename(target)
    except (subprocess.CalledProcessError, OSError):
        shutil.rmtree(partial, ignore_errors=True)
        return target if (target / 'acbb_ros').exists() else None
    return target


def environment(source):
    """os.environ with ``source`` (a source tree) first on PYTHONPATH, one thread in BLAS."""
    env = dict(os.environ)
    env['PYTHONPATH'] = str(source)
    env.update(OMP_NUM_THREADS='1', OPENBLAS_NUM_THREADS='1', MKL_NUM_THREADS='1')
    return env


def run_timed(command, env, cpu=None, cwd=None):
    """Run ``command``; return (wall [s], CPU of it and its children [s], stdout)."""
    if cpu is not None:
        command = ['taskset', '-c', str(cpu), *command]
    before = os.times()
    started = time.perf_counter()
    done = subprocess.run(
        command, env=env, cwd=cwd or tempfile.gettempdir(), capture_output=True, check=False
    )
    wall = time.perf_counter() - started
    after = os.times()
    if done.returncode not in (0, 2):
        raise RuntimeError(
            f'{" ".join(command)} failed ({done.returncode}): {done.stderr.decode()[-2000:]}'
        )
    used = (after.children_user - before.children_user) + (
        after.children_system - before.children_system
    )
    return wall, used, done.stdout


def measure(commands, repeats, cpu=None):
    """Run each of ``{label: (command, env)}`` ``repeats`` times, interleaved.

    Returns {label: (median wall [s], median CPU [s], last stdout)}.
    """
    walls = {label: [] for label in commands}
    cpus = {label: [] for label in commands}
    outputs = {}
    for _ in range(repeats):
        for label, (command, env) in commands.items():
            wall, used, out = run_timed(command, env, cpu)
            walls[label].append(wall)
            cpus[label].append(used)
            outputs[label] = out
    return {
        label: (statistics.median(walls[label]), statistics.median(cpus[label]), outputs[label])
        for label in commands
    }


def load_text():
    """The load averages (1, 5, 15 min) and the CPU count, for the record."""
    one, five, fifteen = os.getloadavg()
    return f'load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} CPUs'
