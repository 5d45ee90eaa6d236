"""Detection figures of acbb_ros.diagnosis.fault on generated signals: the basis of its defaults.

b218 with the bundled fig14 spall, the paper's load, the predicted ball-pass
order from the model's loaded contact angle; 1 s windows at 20 kHz from
acbb_ros.sim.vibration (resonance 4 kHz, damping 0.05, noise rms 0.5 m/s^2, 1x
unbalance 0.2 m/s^2 at 2000 rpm, slip jitter 1 %). SNR = ring-down amplitude
A over noise rms (the rig's default A = 5 is 10, i.e. 20 dB). Prints:

(a) false-alarm rate ('fault' of any type on healthy windows) and false-warn
    rate, with every hypothesis' indicator (outer race, inner race, rolling
    element, shaft): percentiles and the windows at or above its threshold, at
    2000 rpm, through a 1500 -> 2500 rpm ramp, at 500 and 6000 rpm, in 0.25 s
    windows, and for an alpha = 0 bearing like the MFPT rig's (8 balls, 0.235
    in on 1.245 in) at 25 Hz and 48.8 kHz;
(b) hit rate against SNR at 2000 rpm, and through the ramp; against speed
    with the kurtogram and with a fixed band around the resonance;
(c) matched-frequency error (median and max |error|), with the generator at
    the predicted order and at 1.5 % slip below it;
(d) size-estimate error for spalls with entry and exit events, theta_b = 2, 4,
    6 deg at 1000, 2000, 3000 rpm (and through the ramp): median and max
    |error|, median stated uncertainty, coverage (|error| <= uncertainty) and
    the cases without an estimate, with their reasons; then step-like entries
    (rise 0.1 and 0.3 ms) and 12 kHz sampling (1.3 deg ~ 0.5 mm unresolvable);
(e) confusion table (true type x reported fault type) on generated signals:
    healthy, outer race, inner race (load-zone modulated at 1x), rolling
    element (2 x BSF, modulated at FTF), shaft-locked rub (every shaft
    order), a line at exactly 7x shaft, a weak BPFO train beside a dominant
    inner-race fault; b218 at 2000 rpm and the MFPT-like bearing, at two
    SNRs; with the matched-frequency error of the correctly typed windows.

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
    FaultOrders,
    PassageTimeModel,
    diagnose,
)
from acbb_ros.diagnosis.hypotheses import FAULT_TYPES, HYPOTHESES
from acbb_ros.model.solver import Load
from acbb_ros.sim.vibration import (
    FaultSignalConfig,
    OuterRaceFaultSignal,
    inner_race_fault_config,
    rolling_element_fault_config,
)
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
#: An alpha = 0 bearing like the MFPT rig's (8 balls of 0.235 in on a 1.245 in
#: pitch): published BPFO 3.245, BPFI 4.755 x shaft.
MFPT_GAMMA = 0.235 / 1.245
MFPT = FaultOrders(
    bpfo=4 * (1 - MFPT_GAMMA),
    bpfi=4 * (1 + MFPT_GAMMA),
    bsf=1.245 / (2 * 0.235) * (1 - MFPT_GAMMA**2),
    ftf=(1 - MFPT_GAMMA) / 2,
    contact_angle=0.0,
)


def window(order, seed, speed, **config):
    return OuterRaceFaultSignal(FaultSignalConfig(**config), order, seed).next_block(N, speed)


def rates(orders, seeds, speed, seed0, fs=FS, n=N, resonance=4000.0):
    """Healthy windows: the indicators (seeds, 4), faults by type, warns."""
    values, faults, warns = [], {}, 0
    mean_speed = float(np.mean(speed))
    for s in range(seeds):
        config = FaultSignalConfig(
            sample_rate=fs,
            resonance_frequency=resonance,
            defect_enabled=False,
            unbalance_reference_speed=mean_speed,
        )
        x = OuterRaceFaultSignal(config, orders.bpfo, seed0 + s).next_block(n, speed)
        d = diagnose(x, fs, speed, orders, CONFIG)
        values.append([d.indicators()[h] for h in HYPOTHESES])
        if d.level == 'fault':
            faults[d.fault_type] = faults.get(d.fault_type, 0) + 1
        warns += d.level == 'warn'
    return np.array(values), faults, warns


def hit_rate(orders, seeds, speed, amplitude, seed0, true_order=None):
    """Outer-race windows reported 'outer_race' (every hypothesis tested), their errors."""
    hits, errors = 0, []
    for s in range(seeds):
        x = window(true_order or orders.bpfo, seed0 + s, speed, impulse_amplitude=amplitude)
        d = diagnose(x, FS, speed, orders, CONFIG)
        hits += d.fault_type == 'outer_race'
        if d.level == 'fault' and d.frequency_error is not None:
            errors.append(d.frequency_error)
    return hits, np.array(errors)


def size_cases(model, orders, mapping, theta_deg, speed, seeds, seed0, fs=FS, **config):
    theta = math.radians(theta_deg)
    order = orders.bpfo
    fraction = mapping.effective_length(theta) / mapping.cage_speed_ratio * order / (2 * math.pi)
    errors, uncertainties, reasons = [], [], collections.Counter()
    for s in range(seeds):
        x = OuterRaceFaultSignal(
            FaultSignalConfig(sample_rate=fs, spall_pitch_fraction=fraction, **config),
            order,
            seed0 + s,
        ).next_block(int(fs), speed)
        d = diagnose(x, fs, speed, orders, CONFIG, defect_passage_time=mapping)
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

    orders = FaultOrders.from_frequencies(solution.frequencies, SPEED / (2 * math.pi))
    thresholds = CONFIG.thresholds()
    print(
        f'  orders at the loaded contact angle: BPFO {orders.bpfo:.4f}, BPFI {orders.bpfi:.4f}, '
        f'2xBSF {2 * orders.bsf:.4f}, FTF {orders.ftf:.4f}; thresholds '
        + ', '.join(f'{h} {t:g}' for h, t in thresholds.items())
    )
    print('\n(a) healthy windows (every hypothesis tested)')
    mfpt_fs, mfpt_shaft = 48828.0, 25.0 * 2 * math.pi
    conditions = (
        ('b218 2000 rpm 1 s', orders, SPEED, 600, 100000, FS, N, 4000.0),
        ('b218 ramp 1500->2500', orders, RAMP, 300, 200000, FS, N, 4000.0),
        ('b218 500 rpm 1 s', orders, 500 * RPM, 200, 250000, FS, N, 4000.0),
        ('b218 6000 rpm 1 s', orders, 6000 * RPM, 200, 260000, FS, N, 4000.0),
        ('b218 2000 rpm 0.25 s', orders, SPEED, 300, 270000, FS, N // 4, 4000.0),
        ('MFPT-like 25 Hz 48.8k', MFPT, mfpt_shaft, 200, 280000, mfpt_fs, int(mfpt_fs), 10000.0),
    )
    pooled, pooled_faults, pooled_windows = [], {}, 0
    for name, o, speed, seeds, seed0, fs, n, resonance in conditions:
        seeds = max(1, int(seeds * scale))
        values, faults, warns = rates(o, seeds, speed, seed0, fs, n, resonance)
        pooled.append(values)
        pooled_windows += seeds
        for t, c in faults.items():
            pooled_faults[t] = pooled_faults.get(t, 0) + c
        total = sum(faults.values())
        print(
            f'  {name:22s} {seeds:4d} windows: false alarms {total}/{seeds} = '
            f'{total / seeds:.2%} {faults or ""}, '
            f'false warns {warns}/{seeds} = {warns / seeds:.2%}'
        )
        for j, h in enumerate(HYPOTHESES):
            v = values[:, j]
            p50, p99, p999 = np.percentile(v, [50, 99, 99.9])
            over = int(np.sum(v >= thresholds[h]))
            print(
                f'      {h:16s} median {p50:.2f}, sd {v.std():.2f}, p99 {p99:.2f}, '
                f'p99.9 {p999:.2f}, max {v.max():.2f}; >= {thresholds[h]:g}: {over}/{seeds}'
            )
    values = np.concatenate(pooled)
    total = sum(pooled_faults.values())
    print(
        f'  pooled {pooled_windows} windows: false alarms {total} = {total / pooled_windows:.2%} '
        f'{pooled_faults or ""}; per hypothesis (indicator >= its threshold): '
        + ', '.join(
            f'{h} {int(np.sum(values[:, j] >= thresholds[h]))} '
            f'({np.sum(values[:, j] >= thresholds[h]) / pooled_windows:.2%}, '
            f'max {values[:, j].max():.2f})'
            for j, h in enumerate(HYPOTHESES)
        )
    )

    print("\n(b) hit rate against SNR (A / noise rms): windows reported 'outer_race'")
    seeds = max(1, int(100 * scale))
    all_errors = []
    for amplitude in (0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 5.0):
        hits, errors = hit_rate(
            orders, seeds, SPEED, amplitude, 300000 + int(amplitude * 1000) * 1000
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
            orders,
            max(1, int(50 * scale)),
            RAMP,
            amplitude,
            400000 + int(amplitude * 1000) * 1000,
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
                        orders,
                        config,
                    ).fault_type
                    == 'outer_race'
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
    _, errors = hit_rate(orders, seeds, SPEED, 1.0, 500000, true_order=order * (1 + slip))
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
                orders,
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
    print('  step-like entries (centre-timed) and 12 kHz sampling, 2000 rpm:')
    for fs, rise_ms, theta_deg in (
        (FS, 0.1, 2.0),
        (FS, 0.1, 4.0),
        (FS, 0.3, 4.0),
        (FS, 0.3, 6.0),
        (12000.0, 0.0, 1.3),
        (12000.0, 0.3, 1.3),
        (12000.0, 0.0, 4.0),
        (12000.0, 0.3, 4.0),
    ):
        err, u, reasons = size_cases(
            model,
            orders,
            mapping,
            theta_deg,
            SPEED,
            seeds,
            700000 + int(rise_ms * 10) * 1000 + int(theta_deg * 10) + int(fs),
            fs=fs,
            resonance_frequency=min(4000.0, fs / 4),
            entry_rise_time=rise_ms * 1e-3,
        )
        tau = mapping(math.radians(theta_deg), SPEED) * fs
        case = (
            f'    {fs / 1000:4.0f} kHz rise {rise_ms:.1f} ms theta_b {theta_deg:.1f} deg '
            f'(tau {tau:4.1f} samples): '
        )
        if len(err):
            e, uu = np.degrees(np.abs(err)), np.degrees(u)
            print(
                case + f'{len(err):2d}/{seeds} estimated, |error| median {np.median(e):.3f} '
                f'deg, max {e.max():.3f} deg, uncertainty median {np.median(uu):.3f} deg, '
                f'coverage {np.mean(e <= uu):.0%}'
                + (f'; none: {dict(reasons)}' if reasons else '')
            )
        else:
            print(case + f'none estimated: {dict(reasons)}')

    print('\n(e) confusion table on generated signals (rows: true type; columns: reported)')
    for name, o, fs, speed, resonance in (
        ('b218 2000 rpm, 20 kHz', orders, FS, SPEED, 4000.0),
        ('MFPT-like 25 Hz, 48.8 kHz', MFPT, 48828.0, 25.0 * 2 * math.pi, 10000.0),
    ):
        for amplitude in (1.0, 2.5):
            confusion_table(name, o, fs, speed, resonance, amplitude, max(1, int(40 * scale)))
    print(f'\n{time.perf_counter() - started:.0f} s')
    return 0


def generated(kind, orders, fs, speed, resonance, amplitude, seed):
    """One window of the named kind of signal (see the module notes, (e))."""
    n = int(fs)
    base = dict(
        sample_rate=fs,
        resonance_frequency=resonance,
        unbalance_reference_speed=float(np.mean(speed)),
        impulse_amplitude=amplitude,
    )

    def make(config, order, s=seed):
        return OuterRaceFaultSignal(config, order, s).next_block(n, speed)

    if kind == 'healthy':
        return make(FaultSignalConfig(**base, defect_enabled=False), orders.bpfo)
    if kind == 'outer_race':
        return make(FaultSignalConfig(**base), orders.bpfo)
    if kind == 'inner_race':
        return make(inner_race_fault_config(**base), orders.bpfi)
    if kind == 'rolling_element':
        return make(rolling_element_fault_config(orders.ftf, **base), 2 * orders.bsf)
    if kind == 'shaft rub':
        return make(FaultSignalConfig(**base, slip_jitter=0.0), 1.0)
    if kind == '7x shaft line':
        return make(FaultSignalConfig(**base, slip_jitter=0.0), 7.0)
    if kind == 'weak BPFO + BPFI':
        weak = make(
            FaultSignalConfig(**{**base, 'impulse_amplitude': 0.4 * amplitude}), orders.bpfo
        )
        strong = dict(base, impulse_amplitude=2.4 * amplitude, noise_rms=0.0)
        strong['unbalance_amplitude'] = 0.0
        return weak + make(inner_race_fault_config(**strong), orders.bpfi, seed + 7)
    raise ValueError(kind)


#: What each generated kind should be reported as.
EXPECTED = {
    'healthy': 'none',
    'outer_race': 'outer_race',
    'inner_race': 'inner_race',
    'rolling_element': 'rolling_element',
    'shaft rub': 'none',
    '7x shaft line': 'none',
    'weak BPFO + BPFI': 'inner_race',
}


def confusion_table(name, orders, fs, speed, resonance, amplitude, seeds):
    print(f'  {name}, A/sigma {amplitude / NOISE:g}, {seeds} windows per row:')
    print('    ' + 'true / reported'.ljust(18) + ''.join(f'{t:>16s}' for t in FAULT_TYPES))
    for kind, expected in EXPECTED.items():
        if kind == '7x shaft line' and abs(7.0 / orders.bpfo - 1) > CONFIG.slip_tolerance:
            continue  # only where 7x lies in the BPFO slip band (b218)
        counts = dict.fromkeys(FAULT_TYPES, 0)
        errors = []
        for s in range(seeds):
            x = generated(kind, orders, fs, speed, resonance, amplitude, 800000 + s)
            d = diagnose(x, fs, speed, orders, CONFIG)
            counts[d.fault_type] += 1
            if d.fault_type == expected != 'none' and d.frequency_error is not None:
                errors.append(abs(d.frequency_error))
        error = f'   |freq error| median {np.median(errors):.3%}' if errors else ''
        print(
            '    '
            + f'{kind:18s}'
            + ''.join(f'{counts[t]:>16d}' for t in FAULT_TYPES)
            + f'   ({counts[expected]}/{seeds} as {expected}){error}'
        )


if __name__ == '__main__':
    sys.exit(main())
