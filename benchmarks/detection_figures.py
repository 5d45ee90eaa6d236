"""Detection figures of acbb_ros.diagnosis.fault on generated signals: the basis of its defaults.

b218 with the bundled fig14 spall, the paper's load, the predicted ball-pass
order from the model's loaded contact angle; 1 s windows at 20 kHz from
acbb_ros.sim.vibration (resonance 4 kHz, damping 0.05, noise rms 0.5 m/s^2, 1x
unbalance 0.2 m/s^2 at 2000 rpm, slip jitter 1 %). SNR = ring-down amplitude
A over noise rms (the rig's default A = 5 is 10, i.e. 20 dB). Prints:

(a) false-alarm rate ('fault' on healthy windows) and false-warn rate, at
    2000 rpm and through a 1500 -> 2500 rpm ramp, with the indicator's
    percentiles;
(b) hit rate against SNR at 2000 rpm, and through the ramp; against speed
    with the kurtogram and with a fixed band around the resonance;
(c) matched-frequency error (median and max |error|), with the generator at
    the predicted order and at 1.5 % slip below it;
(d) size-estimate error for spalls with entry and exit events, theta_b = 2, 4,
    6 deg at 1000, 2000, 3000 rpm (and through the ramp): median and max
    |error|, median stated uncertainty, coverage (|error| <= uncertainty) and
    the cases without an estimate, with their reasons.

Seeds are disjoint per population. ``--scale 0.2`` runs a fifth of the seeds.
Run: ``python benchmarks/detection_figures.py`` (about a minute on one core).
This is not a test; nothing here asserts.
"""

import argparse
import collections
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from acbb_ros.cli.main import load_model
from acbb_ros.diagnosis.fault import (
    DESIGN_FALSE_ALARM_RATE,
    DiagnosisConfig,
    PassageTimeModel,
    diagnose,
)
from acbb_ros.model.solver import Load
from acbb_ros.sim.vibration import FaultSignalConfig, OuterRaceFaultSignal
from acbb_ros.units import RPM

ROOT = Path(__file__).resolve().parent.parent

FS = 20000.0
N = int(FS)  # 1 s windows
LOAD = Load(fx=200.0, fy=200.0, fz=1000.0)
SPEED = 2000 * RPM
RAMP = np.linspace(1500, 2500, N) * RPM
NOISE = FaultSignalConfig().noise_rms
CONFIG = DiagnosisConfig()
FIXED = DiagnosisConfig(band=(3000.0, 5000.0))  # around the generator's 4 kHz resonance


def window(order, seed, speed, **config):
    return OuterRaceFaultSignal(FaultSignalConfig(**config), order, seed).next_block(N, speed)


def rates(order, seeds, speed, seed0):
    values, faults, warns = [], 0, 0
    for s in range(seeds):
        d = diagnose(
            window(order, seed0 + s, speed, defect_enabled=False), FS, speed, order, CONFIG
        )
        values.append(d.indicator)
        faults += d.level == 'fault'
        warns += d.level == 'warn'
    return np.array(values), faults, warns


def hit_rate(order, seeds, speed, amplitude, seed0, true_order=None):
    hits, errors = 0, []
    for s in range(seeds):
        x = window(true_order or order, seed0 + s, speed, impulse_amplitude=amplitude)
        d = diagnose(x, FS, speed, order, CONFIG)
        hits += d.level == 'fault'
        if d.level == 'fault' and d.frequency_error is not None:
            errors.append(d.frequency_error)
    return hits, np.array(errors)


def size_cases(model, order, mapping, theta_deg, speed, seeds, seed0):
    theta = math.radians(theta_deg)
    fraction = mapping.effective_length(theta) / mapping.cage_speed_ratio * order / (2 * math.pi)
    errors, uncertainties, reasons = [], [], collections.Counter()
    for s in range(seeds):
        x = window(order, seed0 + s, speed, spall_pitch_fraction=fraction)
        d = diagnose(x, FS, speed, order, CONFIG, defect_passage_time=mapping)
        if d.size_estimate is None:
            reasons[d.size_note.split(':')[0] if d.size_note else '?'] += 1
            continue
        errors.append(d.size_estimate - theta)
        uncertainties.append(d.size_uncertainty)
    return np.array(errors), np.array(uncertainties), reasons


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        '--scale', type=float, default=1.0, help='fraction of the default seed counts'
    )
    args = parser.parse_args(argv)
    scale = args.scale
    started = time.perf_counter()
    model = load_model('b218', str(ROOT / 'config/defects/fig14.yaml'))
    solution = model.solve(LOAD, SPEED)
    order = solution.frequencies.bpfo / (SPEED / (2 * math.pi))
    mapping = PassageTimeModel.from_model(model)
    print(
        f'b218 fig14, load {LOAD.as_dict()} N, predicted order {order:.4f} '
        f'(BPFO {order * 2000 / 60:.2f} Hz '
        f'at 2000 rpm), 1 s windows at {FS:g} Hz, threshold {CONFIG.threshold:g} '
        f'(warn {CONFIG.warn_fraction * CONFIG.threshold:g}), design false-alarm rate '
        f'{DESIGN_FALSE_ALARM_RATE:.1%}'
    )

    print('\n(a) healthy windows')
    for name, speed, seeds, seed0 in (
        ('2000 rpm', SPEED, 600, 100000),
        ('ramp 1500->2500 rpm', RAMP, 300, 200000),
    ):
        seeds = max(1, int(seeds * scale))
        values, faults, warns = rates(order, seeds, speed, seed0)
        p50, p99, p999 = np.percentile(values, [50, 99, 99.9])
        print(
            f'  {name:20s} {seeds:4d} seeds: '
            f'false alarms {faults}/{seeds} = {faults / seeds:.2%}, '
            f'false warns {warns}/{seeds} = {warns / seeds:.2%}; indicator median {p50:.2f}, '
            f'p99 {p99:.2f}, p99.9 {p999:.2f}, max {values.max():.2f}'
        )

    print('\n(b) hit rate against SNR (A / noise rms)')
    seeds = max(1, int(100 * scale))
    all_errors = []
    for amplitude in (0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 5.0):
        hits, errors = hit_rate(
            order, seeds, SPEED, amplitude, 300000 + int(amplitude * 1000) * 1000
        )
        all_errors.append(errors)
        snr = amplitude / NOISE
        print(
            f'  2000 rpm  A/sigma {snr:5.2f} ({20 * math.log10(snr):+5.1f} dB): '
            f'hits {hits:3d}/{seeds} '
            f'= {hits / seeds:6.1%}'
        )
    for amplitude in (1.0, 5.0):
        hits, _ = hit_rate(
            order, max(1, int(50 * scale)), RAMP, amplitude, 400000 + int(amplitude * 1000) * 1000
        )
        print(
            f'  ramp      A/sigma {amplitude / NOISE:5.2f}: hits {hits}/{max(1, int(50 * scale))}'
        )
    print(
        '  against speed (the unbalance held at 0.2 m/s^2), kurtogram band / fixed band 3-5 kHz:'
    )
    few = max(1, int(40 * scale))
    for rpm in (500, 1000, 2000, 4000, 6000):
        row = []
        for amplitude in (1.0, 5.0):
            for config in (CONFIG, FIXED):
                hits = sum(
                    diagnose(
                        window(
                            order,
                            450000 + rpm * 10 + s,
                            rpm * RPM,
                            impulse_amplitude=amplitude,
                            unbalance_reference_speed=rpm * RPM,
                        ),
                        FS,
                        rpm * RPM,
                        order,
                        config,
                    ).level
                    == 'fault'
                    for s in range(few)
                )
                row.append(f'{hits:2d}')
        print(
            f'    {rpm:4d} rpm (BPFO {order * rpm / 60:6.1f} Hz): '
            f'A/sigma 2: {row[0]}/{few} / {row[1]}/{few}, '
            f'A/sigma 10: {row[2]}/{few} / {row[3]}/{few}'
        )

    print('\n(c) matched-frequency error of the detected windows')
    errors = np.abs(np.concatenate(all_errors))
    print(
        f'  generated at the predicted order: {len(errors)} windows, '
        f'|error| median {np.median(errors):.3%}, '
        f'max {errors.max():.3%} (bin = {1 / (order * 2000 / 60):.3%})'
    )
    slip = -0.015
    _, errors = hit_rate(order, seeds, SPEED, 1.0, 500000, true_order=order * (1 + slip))
    deviation = np.abs(errors - slip)
    print(
        f'  generated {slip:+.1%} below it: {len(errors)} windows, '
        f'error median {np.median(errors):+.3%}, '
        f'|error - slip| median {np.median(deviation):.3%}, max {deviation.max():.3%}'
    )

    print(
        '\n(d) size estimate '
        '(entry and exit events, entry at half the exit amplitude, A/sigma = 10)'
    )
    seeds = max(1, int(15 * scale))
    all_err, all_u, total = [], [], 0
    for rpm in (1000, 2000, 3000, 'ramp'):
        for theta_deg in (2.0, 4.0, 6.0):
            speed = RAMP if rpm == 'ramp' else rpm * RPM
            err, u, reasons = size_cases(
                model,
                order,
                mapping,
                theta_deg,
                speed,
                seeds,
                600000 + int(theta_deg) * 10000 + (0 if rpm == 'ramp' else rpm),
            )
            total += seeds
            all_err.append(err)
            all_u.append(u)
            label = f'{rpm} rpm' if rpm != 'ramp' else 'ramp 1500-2500'
            tau = mapping(math.radians(theta_deg), float(np.mean(speed))) * FS
            case = f'  {label:15s} theta_b {theta_deg:.0f} deg (tau {tau:5.1f} samples): '
            if len(err):
                e, uu = np.degrees(np.abs(err)), np.degrees(u)
                print(
                    case + f'{len(err):2d}/{seeds} estimated, '
                    f'|error| median {np.median(e):.3f} deg, max {e.max():.3f} deg, '
                    f'uncertainty median {np.median(uu):.3f} deg, coverage {np.mean(e <= uu):.0%}'
                    + (f'; none: {dict(reasons)}' if reasons else '')
                )
            else:
                print(case + f'none estimated: {dict(reasons)}')
    err, u = np.degrees(np.abs(np.concatenate(all_err))), np.degrees(np.concatenate(all_u))
    print(
        f'  all: {len(err)}/{total} estimated, |error| median {np.median(err):.3f} deg, '
        f'max {err.max():.3f} deg, '
        f'coverage {np.mean(err <= u):.1%}'
    )
    print(f'\n{time.perf_counter() - started:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
