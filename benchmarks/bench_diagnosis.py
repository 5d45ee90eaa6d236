"""Cost of one diagnosis window (1 s at 20 kHz) of acbb_ros.diagnosis.fault, by processing chain.

b218 with the fig14 spall at the paper's load; the window comes from
acbb_ros.sim.vibration (default rig signal). Each figure is the median over
``--repeats`` runs on one window, in CPU time (the first call, which warms caches, is not
counted). Prints:

(a) the building blocks alone: squared-envelope spectrum in a fixed band, the
    fast kurtogram (levels 0-6), order tracking of the 1 s envelope;
(b) ``diagnose`` with a fixed band or the kurtogram, without and with order
    tracking (a 1500 -> 2500 rpm ramp), and with the size estimate (a spall
    with entry and exit events, with the size -> passage-time map); with the
    BPFO order alone (outer race and shaft hypotheses) or with all the
    characteristic orders (``FaultOrders``: outer race, inner race, rolling
    element, shaft); and once a 1 s window at the MFPT records' 97656 Hz;
(c) each as a fraction of real time (the window lasts 1 s);
(d) the replay of a 60 s rig bag (20 kHz vibration, 1 s windows, ~59 diagnoses), this
    tree against commit :data:`DIAGNOSIS_BASELINE` (the code before the diagnosis and
    vibration-input speed work) in the same run: CPU time of the replay's 'diagnosis'
    stage (making each job, ``diagnose``, accepting the result), of ``diagnose`` alone
    (also per window), of ``MonitorCore.on_vibration`` (the per-block input and
    sensor-health checks), and the stage's wall time as ``ReplayResult.timing`` has it;
    each side a separate process, interleaved, medians of
    ``--replays``; and whether the two sides' diagnoses agree (largest relative
    difference of the numbers, and whether every level, fault type and message is
    the same). Skipped without git or the commit (``--replays 0`` skips it too).

Run: ``python benchmarks/bench_diagnosis.py``. The machine is shared: figures
are noisy; this is not a test and asserts nothing.
"""

import argparse
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _baseline as baseline  # noqa: E402

from acbb_ros.cli.main import load_model
from acbb_ros.diagnosis.fault import (
    DiagnosisConfig,
    FaultOrders,
    PassageTimeModel,
    diagnose,
    envelope_spectrum,
    fast_kurtogram,
    order_track,
    squared_envelope,
)
from acbb_ros.model.solver import Load
from acbb_ros.sim.vibration import FaultSignalConfig, OuterRaceFaultSignal
from acbb_ros.units import RPM

ROOT = Path(__file__).resolve().parent.parent

FS = 20000.0
N = int(FS)
SPEED = 2000 * RPM
RAMP = np.linspace(1500, 2500, N) * RPM
BAND = (3000.0, 5000.0)  # fixed band around the generator's 4 kHz resonance
#: The MFPT records' higher rate: 1 s windows of 97656 = 2^3 3 13 313 samples, whose kurtogram
#: levels have no fast length at twice their bins (acbb_ros.diagnosis.fault._envelope_samples).
MFPT_RATE = 97656.0


#: main before the diagnosis / vibration-input speed work (issue 11), with the rest of the
#: speed work merged: the ratio in (d) is this work's alone.
DIAGNOSIS_BASELINE = '9f8addf'

#: (d), run by each side: one replay of the bag, the CPU time of every diagnose call and of
#: every on_vibration call summed, the diagnoses as rows (for the comparison).
REPLAY_STAGES = """
import json, sys, time
# Imports are not throughput (as in bench_speed's in-process figure): what a diagnosis may
# import when first used is loaded before timing, on both sides alike.
import scipy.interpolate, scipy.linalg, scipy.optimize, scipy.signal
import acbb_ros.diagnosis.fault as fault
from acbb_ros.monitor.core import MonitorCore
from acbb_ros.replay.engine import replay_bag

spent = {'diagnosis stage': 0.0, 'diagnose': 0.0, 'on_vibration': 0.0}
rows = []


def timed(name, function, keep=None):
    def wrapper(*args, **kwargs):
        started = time.process_time()
        result = function(*args, **kwargs)
        spent[name] += time.process_time() - started
        if keep is not None:
            keep.append(result)
        return result

    return wrapper


def job(self, now_ns):  # the replay's 'diagnosis' stage: making the job, running it, accepting
    started = time.process_time()
    work = diagnosis_job(self, now_ns)
    spent['diagnosis stage'] += time.process_time() - started
    return None if work is None else timed('diagnosis stage', work)


diagnoses = []
fault.diagnose = timed('diagnose', fault.diagnose, diagnoses)
diagnosis_job = MonitorCore.diagnosis_job
MonitorCore.diagnosis_job = job
MonitorCore.accept_diagnosis = timed('diagnosis stage', MonitorCore.accept_diagnosis)
MonitorCore.on_vibration = timed('on_vibration', MonitorCore.on_vibration)
result = replay_bag(sys.argv[1], sys.argv[2], report=False)
spent['diagnosis stage, wall'] = result.timing['diagnosis']
for d in diagnoses:
    rows.append({
        'level': d.level, 'fault_type': d.fault_type, 'message': d.message,
        'numbers': [d.indicator, d.matched_frequency or 0.0, d.size_estimate or 0.0,
                    d.size_uncertainty or 0.0, d.dominance or 0.0,
                    *d.indicators().values(), *d.harmonic_ratios, *d.noise_floor],
    })
print(json.dumps({'spent': spent, 'rows': rows}))
"""


def replay_comparison(replays, commit):
    """Print (d): diagnose and on_vibration CPU, this tree against ``commit``."""
    before = baseline.checkout(commit)
    if before is None:
        print(f'(d) skipped: commit {commit} not available (no git?)')
        return
    from acbb_ros.sim.sample_bags import synthesize_rig_bag

    sides = {'before': before, 'after': ROOT}
    work = Path(tempfile.mkdtemp(prefix='bench-diagnosis-'))
    try:
        bag = work / 'rig60'
        synthesize_rig_bag(str(bag), {'seed': 7}, duration_s=60.0)
        spent = {side: {} for side in sides}
        rows = {}
        for _ in range(replays):
            for side, source in sides.items():
                env = dict(os.environ, PYTHONPATH=str(source))
                env.update(OMP_NUM_THREADS='1', OPENBLAS_NUM_THREADS='1', MKL_NUM_THREADS='1')
                out = work / f'out-{side}'
                shutil.rmtree(out, ignore_errors=True)
                done = subprocess.run(
                    [sys.executable, '-c', REPLAY_STAGES, str(bag), str(out)],
                    env=env,
                    cwd=work,  # not the repository: PYTHONPATH decides which acbb_ros
                    capture_output=True,
                    text=True,
                    check=True,
                )
                found = json.loads(done.stdout.strip().splitlines()[-1])
                for name, value in found['spent'].items():
                    spent[side].setdefault(name, []).append(value)
                rows[side] = found['rows']
    finally:
        shutil.rmtree(work, ignore_errors=True)
    windows = len(rows['after'])
    print(
        f'(d) 60 s rig-bag replay, {windows} diagnoses; CPU medians of {replays} replays, '
        f'before = {commit}'
    )
    for name in ('diagnosis stage', 'diagnose', 'on_vibration', 'diagnosis stage, wall'):
        old, new = (statistics.median(spent[side][name]) for side in ('before', 'after'))
        per = f', {old / windows * 1e3:.2f} -> {new / windows * 1e3:.2f} ms a window' * (
            name == 'diagnose'
        )
        print(f'  {name:21s} {old:7.3f} s -> {new:7.3f} s ({old / new:4.2f}x){per}')
    same = len(rows['before']) == windows and all(
        (a['level'], a['fault_type'], a['message']) == (b['level'], b['fault_type'], b['message'])
        for a, b in zip(rows['before'], rows['after'], strict=True)
    )
    worst = max(
        (
            abs(x - y) / abs(x)
            for a, b in zip(rows['before'], rows['after'], strict=True)
            for x, y in zip(a['numbers'], b['numbers'], strict=True)
            if x != 0
        ),
        default=0.0,
    )
    print(
        f'  diagnoses: levels, fault types and messages {"the same" if same else "DIFFER"}; '
        f'numbers agree to {worst:.1e} relative'
    )


def median_time(function, repeats):
    """Median CPU time [s] of ``function`` (CPU: steadier than wall time on a shared machine)."""
    function()
    times = []
    for _ in range(repeats):
        start = time.process_time()
        function()
        times.append(time.process_time() - start)
    return statistics.median(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=30)
    parser.add_argument(
        '--replays', type=int, default=3, help='replays per side in (d); 0 skips (d)'
    )
    parser.add_argument('--before', default=DIAGNOSIS_BASELINE, help='baseline commit of (d)')
    args = parser.parse_args(argv)
    model = load_model('b218', str(ROOT / 'config/defects/fig14.yaml'))
    solution = model.solve(Load(fx=200.0, fy=200.0, fz=1000.0), SPEED)
    orders = FaultOrders.from_frequencies(solution.frequencies, SPEED / (2 * math.pi))
    order = orders.bpfo
    mapping = PassageTimeModel.from_model(model)
    steady = OuterRaceFaultSignal(FaultSignalConfig(), order, 1).next_block(N, SPEED)
    ramp = OuterRaceFaultSignal(FaultSignalConfig(), order, 2).next_block(N, RAMP)
    fraction = (
        mapping.effective_length(model.defect.angular_length)
        / mapping.cage_speed_ratio
        * order
        / (2 * math.pi)
    )
    spall = OuterRaceFaultSignal(
        FaultSignalConfig(spall_pitch_fraction=fraction), order, 3
    ).next_block(N, SPEED)
    spall_ramp = OuterRaceFaultSignal(
        FaultSignalConfig(spall_pitch_fraction=fraction), order, 4
    ).next_block(N, RAMP)
    mfpt_rate = OuterRaceFaultSignal(
        FaultSignalConfig(sample_rate=MFPT_RATE), order, 5
    ).next_block(int(MFPT_RATE), SPEED)
    envelope = squared_envelope(ramp, FS, BAND)
    fixed = DiagnosisConfig(band=BAND)
    print(
        f'python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}; '
        f'1 s windows at {FS:g} Hz ({N} samples), median of {args.repeats}'
    )
    cases = [
        ('(a) envelope_spectrum, fixed band', lambda: envelope_spectrum(steady, FS, BAND)),
        ('(a) fast_kurtogram, levels 0-6', lambda: fast_kurtogram(steady, FS)),
        ('(a) order_track of the envelope (ramp)', lambda: order_track(envelope, FS, RAMP)),
        ('(b) diagnose: fixed band', lambda: diagnose(steady, FS, SPEED, order, fixed)),
        ('(b) diagnose: kurtogram', lambda: diagnose(steady, FS, SPEED, order)),
        (
            '(b) diagnose: kurtogram, all 4 hypotheses',
            lambda: diagnose(steady, FS, SPEED, orders),
        ),
        (
            '(b) diagnose: kurtogram, all 4, 97656 Hz',
            lambda: diagnose(mfpt_rate, MFPT_RATE, SPEED, orders),
        ),
        (
            '(b) diagnose: kurtogram + tracking, all 4',
            lambda: diagnose(ramp, FS, RAMP, orders),
        ),
        (
            '(b) diagnose: kurtogram + size, all 4',
            lambda: diagnose(spall, FS, SPEED, orders, defect_passage_time=mapping),
        ),
        (
            '(b) diagnose: fixed band + order tracking',
            lambda: diagnose(ramp, FS, RAMP, order, fixed),
        ),
        ('(b) diagnose: kurtogram + order tracking', lambda: diagnose(ramp, FS, RAMP, order)),
        (
            '(b) diagnose: kurtogram + size',
            lambda: diagnose(spall, FS, SPEED, order, defect_passage_time=mapping),
        ),
        (
            '(b) diagnose: kurtogram + order tracking + size',
            lambda: diagnose(spall_ramp, FS, RAMP, order, defect_passage_time=mapping),
        ),
    ]
    for name, function in cases:
        cost = median_time(function, args.repeats)
        print(f'  {name:48s} {cost * 1e3:7.2f} ms   ({cost / (N / FS):.2%} of real time)')
    if args.replays > 0:
        replay_comparison(args.replays, args.before)
    return 0


if __name__ == '__main__':
    sys.exit(main())
