"""Cost of one diagnosis window (1 s at 20 kHz) of acbb_ros.diagnosis.fault, by processing chain.

b218 with the fig14 spall at the paper's load; the window comes from
acbb_ros.sim.vibration (default rig signal). Each figure is the median over
``--repeats`` runs on one window (the first call, which warms caches, is not
counted). Prints:

(a) the building blocks alone: squared-envelope spectrum in a fixed band, the
    fast kurtogram (levels 0-6), order tracking of the 1 s envelope;
(b) ``diagnose`` with a fixed band or the kurtogram, without and with order
    tracking (a 1500 -> 2500 rpm ramp), and with the size estimate (a spall
    with entry and exit events, with the size -> passage-time map); with the
    BPFO order alone (outer race and shaft hypotheses) or with all the
    characteristic orders (``FaultOrders``: outer race, inner race, rolling
    element, shaft);
(c) each as a fraction of real time (the window lasts 1 s).

Run: ``python benchmarks/bench_diagnosis.py``. The machine is shared: figures
are noisy; this is not a test and asserts nothing.
"""

import argparse
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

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


def median_time(function, repeats):
    function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=30)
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
    return 0


if __name__ == '__main__':
    sys.exit(main())
