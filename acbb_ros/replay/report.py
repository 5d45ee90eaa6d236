"""The replay report: ``summary.md``, ``summary.json`` and the plots of one bag.

Imports what only the plots need (matplotlib, via :mod:`acbb_ros.model.plotting`)
and the diagnosis where they are used, so that ``acbb replay``
pays for neither before the report is drawn, and for the diagnosis not at all
when the bag has no vibration (issue 11).
"""

from __future__ import annotations

import dataclasses
import gc
import json
import math
import sys
import textwrap
from pathlib import Path

import numpy as np

from acbb_ros.model.solver import Load
from acbb_ros.monitor.settings import DEFECT_KEYS, STATIC_LOAD_KEYS
from acbb_ros.units import RPM

#: Cage-angle steps of the report's sweep over one defect passage: 0.2 deg
#: steps for 16 balls over two ball pitches.
REPORT_SWEEP_STEPS = 226
#: Ball whose passage the report's sweep plots (1-based; plot_sweep's default).
REPORT_BALL = 3
#: Top of the envelope figure's axes (fraction of its 5 in height) without a
#: title, and what each 9 pt title line takes off it (~1.3 lines of 9 pt).
ENVELOPE_TOP = 0.985
ENVELOPE_TITLE_LINE = 0.034
#: Resolution of the inputs (11 x 9 in: 990 x 810 px) and envelope (11 x 5 in)
#: figures [dots per inch].
INPUTS_DPI = 90
ENVELOPE_DPI = 90


# --------------------------------------------------------------------------
# The report


def _fmt(value, spec='.1f', none='-'):
    return (
        none
        if value is None or (isinstance(value, float) and not math.isfinite(value))
        else format(value, spec)
    )


def verdict_lines(result):
    """Return the verdict as a few lines of text (also for the console)."""
    v = result.verdict
    s = result.settings
    if 'vibration' not in result.topics:
        return ['no vibration topic in the bag: predictions only, no fault diagnosis']
    if not s.get('diagnosis.enabled', True):
        return ['diagnosis disabled (diagnosis.enabled: false): no fault diagnosis']
    if 'diagnosis' in result.job_failures:
        count, first = result.job_failures['diagnosis']
        failed = [f'diagnosis failed {count} time{"s" if count != 1 else ""}: {first}']
    else:
        failed = []
    if v is None and failed and not result.diagnoses:
        return failed + ['no verdict: no window could be diagnosed']
    faulty = (
        f'vibration sensor fault in {result.sensor_fault_blocks} of '
        f'{result.messages.get("vibration", 0)} blocks'
    )
    sensor = (
        [f'{faulty} (first: {result.sensor_fault}): the windows holding them were not assessed']
        if result.sensor_fault_blocks
        else []
    )
    if v is None:
        if result.diagnoses:
            reason = result.diagnoses[-1]['message']
        elif result.sensor_fault_blocks:
            reason = f'the vibration sensor failed ({result.sensor_fault})'
        else:
            reason = (
                f'no diagnosis (needs a full {s.get("diagnosis.window_s", 1.0):g} s '
                'vibration window with a prediction)'
            )
        return failed + [f'not assessed: {reason}'] + ([faulty] if sensor else [])
    counts = ', '.join(f'{v["counts"][level]} {level}' for level in ('fault', 'warn', 'ok'))
    fundamental = {'inner_race': 'BPFI', 'rolling_element': '2xBSF'}.get(
        v.get('hypothesis'), 'BPFO'
    )
    types = v.get('fault_type_counts') or {}
    lines = failed + [
        f'fault level: **{v["level"].upper()}** ({counts} of {v["windows"]} diagnosed windows)',
        f'fault type: **{v.get("fault_type", "none")}**'
        + (
            ' ('
            + ', '.join(f'{n} {t}' for t, n in sorted(types.items()))
            + ' of the fault windows)'
            if types
            else ''
        ),
        f'indicator: {v["indicator"]:.2f} (latest {v["level"]} window; '
        f'highest {v["max_indicator"]:.2f})',
        'indicators per hypothesis: '
        + ', '.join(
            f'{name} {_fmt(v.get(f"indicator_{name}"), ".2f")}'
            for name in ('outer_race', 'inner_race', 'rolling_element', 'shaft')
        )
        + ('' if v.get('dominance') is None else f' (dominance {v["dominance"]:.1f}x)'),
        f'{fundamental}: matched {_fmt(v["matched_frequency_hz"], ".2f")} Hz, predicted '
        f'{_fmt(v["predicted_frequency_hz"], ".2f")} Hz'
        + ('' if v['frequency_error'] is None else f' ({v["frequency_error"] * 100:+.2f} %)'),
        f'harmonics found: {v["harmonics_found"]}/{v["harmonics"]}',
    ]
    if v.get('frequency_source', 'loaded contact angle') != 'loaded contact angle':
        lines.append(f'WARNING: no model prediction: frequencies from the {v["frequency_source"]}')
    if v['size_estimate_deg'] is not None:
        model = (
            result.settings.get('defect.angular_length_deg')
            if result.settings.get('defect_enabled')
            else None
        )
        lines.append(
            f'size estimate: {v["size_estimate_deg"]:.2f} deg '
            f'+- {_fmt(v["size_uncertainty_deg"], ".2f")} deg'
            + ('' if model is None else f' (the model\'s defect: {model:g} deg)')
        )
    elif v['level'] == 'fault' and v.get('fault_type', 'outer_race') == 'outer_race':
        lines.append('size estimate: none (' + v['message'].split('no size: ')[-1] + ')')
    elif v['level'] == 'fault':
        lines.append('size estimate: none (outer-race defects only)')
    return lines + sensor


def _load_source(s):
    """Where the replay's loads came from, as a line of the summary."""
    if s.get('static_load.enabled'):
        given = ', '.join(f'{k.split(".", 1)[1]} {s[k]:g}' for k in STATIC_LOAD_KEYS if k in s)
        return f'static (no load topic): {given}'
    empty = ' (an empty frame_id taken as it)' if s.get('accept_empty_frame_id', True) else ''
    return f'the load topic, frame `{s.get("frame_id", "bearing")}`{empty}'


def summary_markdown(result):
    """``summary.md`` of one replay."""
    r = result
    rejected = sum(r.rejected.values())
    lines = [f'# Replay of `{r.bag}`', '']
    if r.damage:
        lines += [f'> **ERROR: {r.damage}**', '']
    if r.trouble:
        lines += [f'> **FAILED: {r.trouble}**', '']
    if r.notices:
        lines += ['## Warnings', ''] + [f'- {text}' for text in r.notices] + ['']
    lines += ['## Verdict', ''] + [f'- {line}' for line in verdict_lines(r)] + ['']
    lines += [
        '## Counts',
        '',
        '| what | count |',
        '|---|---|',
        f'| input messages | {", ".join(f"{k} {v}" for k, v in r.messages.items())} |',
        f'| other messages in the bag (not replayed) | {r.ignored_messages} |',
        f'| cycles | {r.cycles} |',
        f'| predictions | {r.predictions} |',
        f'| solver failures (no result) | {r.failures} |',
        f'| rejected inputs | {rejected} '
        f'({", ".join(f"{k} {v}" for k, v in r.rejected.items())}) |',
        f'| signatures | {r.signatures} |',
        f'| diagnosed windows | {len(r.diagnoses)} |',
    ]
    for kind, (count, first) in r.job_failures.items():
        lines.append(f'| {kind} failures | {count} (first: {first}) |')
    lines.append('')
    if r.rejection_examples:
        lines += (
            ['Rejected inputs (first ones):', '']
            + [f'- {text}' for text in r.rejection_examples]
            + ['']
        )
    s = r.settings
    defect = (
        'none (healthy model)'
        if not s['defect_enabled']
        else ', '.join(f'{k} {s[f"defect.{k}"]:g}' for k in DEFECT_KEYS)
    )
    lines += [
        '## Bag and settings',
        '',
        f'- storage {r.storage}, {r.duration_s:.2f} s of inputs, namespace `{r.namespace}`',
        '- topics: ' + ', '.join(f'{role} `{topic}`' for role, topic in r.topics.items()),
        f'- bearing {s["bearing"]}, defect {defect}',
        f'- load: {_load_source(s)}',
        f'- cycle trigger {s["cycle_trigger"]}'
        + (
            f' at {s["rate_hz"]:g} Hz'
            if s['cycle_trigger'] == 'timer'
            else ' (each load solved at its stamp)'
        ),
        f'- vibration sample rate {s["vibration_sample_rate_hz"]:g} Hz'
        + (f' ({r.vibration_rate_source})' if r.vibration_rate_source else '')
        + ', diagnosis window '
        f'{s["diagnosis.window_s"]:g} s every {s["diagnosis.period_s"]:g} s',
        f'- output bag: `{r.output_bag}` (MCAP, the live node\'s topics and types)',
        '',
    ]
    t = r.timing
    lines += [
        '## Timing',
        '',
        f'{r.elapsed_s:.2f} s for {r.duration_s:.2f} s of bag: {r.speedup:.1f} x real time '
        f'(solve {t.get("cycle", 0):.2f} s, signature {t.get("signature", 0):.2f} s, diagnosis '
        f'{t.get("diagnosis", 0):.2f} s, read {t.get("read", 0):.2f} s, '
        f'write {t.get("write", 0):.2f} s); '
        + (
            f'{r.predictions + r.failures} solved cycles in {r.batches} batched solves'
            if r.batches
            else 'each cycle solved on its own (--no-batch)'
        ),
        '',
    ]
    figures = [
        ('inputs.png', 'speed, load and fault indicator over time'),
        ('sweep.png', 'the model over a defect passage at the median operating point'),
        (
            'envelope.png',
            'envelope spectrum with the predicted BPFO harmonics and the peaks found',
        ),
    ]
    present = [(f, text) for f, text in figures if (Path(r.out_dir) / f).exists()]
    if present:
        lines += ['## Figures', ''] + [f'![{text}]({f})' for f, text in present] + ['']
    return '\n'.join(lines)


def _median_operating_point(replayer, speeds, loads):
    """(median speed [rad/s], median Load) of the replay's inputs, (None, None) without them.

    ``speeds``: (n,) [rad/s]; ``loads``: (m, 5) Fx Fy Fz [N] Mx My [N m] (the
    arrays :func:`write_report` made of ``replayer.history`` for its figure).
    """
    static = replayer.core.static_load
    if static is not None:
        loads = np.array([[static.fx, static.fy, static.fz, static.mx, static.my]])
    if not len(speeds) or not len(loads):
        return None, None
    return float(np.median(speeds)), Load(*np.median(loads, axis=0))


def write_report(result, replayer):
    """Write plots and ``summary.md`` / ``summary.json`` into the result's folder.

    Returns the paths written. Python's cyclic garbage collector is paused
    meanwhile (and its state put back after): importing matplotlib and building
    the figures allocate so many objects that it ran full collections, each
    walking the whole replay's heap, ~0.05 s of a report's ~0.55 s CPU (issue 11).
    The figures' own cycles are freed at the next collection after the report.
    """
    collecting = gc.isenabled()
    gc.disable()
    try:
        return _write_report(result, replayer)
    finally:
        if collecting:
            gc.enable()


def _write_report(result, replayer):
    from acbb_ros.model.plotting import (
        envelope_points,
        light_axes,
        new_figure,
        plot_sweep,
        save_figure,
    )

    out = Path(result.out_dir)
    files = []
    start = result.start_ns
    # Speed, load, fault indicator over time.
    # Fixed margins, not constrained layout: that measures every text to place
    # the axes and cost more than drawing them (issue 11).
    fig = new_figure(11, 9, dpi=INPUTS_DPI)
    axes = fig.subplots(3, 1, sharex=True)
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.06, top=0.955, hspace=0.06)
    # The inputs' histories as arrays once: the figure and the median operating point use them.
    # Speeds: (n, 2) [t_ns, rad/s] as floats; loads: (m, 5) Fx Fy Fz Mx My of the wrenches
    # (flat, six numbers each: see _Replayer.history) and their times [ns].
    speed_ns, speeds = replayer.history['speed']
    speed = np.column_stack((np.array(speed_ns, dtype=float), np.array(speeds, dtype=float)))
    load_ns, wrenches = replayer.history['load']
    values = np.array(wrenches, dtype=float).reshape(-1, 6)[:, :5]
    if len(speed):
        axes[0].plot(*envelope_points((speed[:, 0] - start) * 1e-9, speed[:, 1] / RPM), lw=1)
    axes[0].set_ylabel('speed [rpm]')
    if load_ns:
        t = (np.array(load_ns) - start) * 1e-9
        for k, label in enumerate(('Fx', 'Fy', 'Fz')):
            axes[1].plot(*envelope_points(t, values[:, k]), lw=1, label=label)
        axes[1].legend(loc='best', fontsize=8)
    axes[1].set_ylabel('force [N]')
    if result.diagnoses:
        rows = result.diagnoses
        colours = {'ok': 'tab:green', 'warn': 'tab:orange', 'fault': 'tab:red'}
        # Each window's reported hypothesis against its own threshold (they differ by type).
        margins = [
            r['indicator'] / (r['threshold'] if 'threshold' in r else _default_threshold())
            for r in rows
        ]
        axes[2].scatter(
            [r['time_s'] for r in rows],
            margins,
            c=[colours[r['level']] for r in rows],
            zorder=3,
        )
        axes[2].plot([r['time_s'] for r in rows], margins, color='0.6', lw=1)
        try:
            axes[2].axhline(1.0, color='tab:red', ls='--', lw=1, label='fault threshold')
            axes[2].legend(loc='best', fontsize=8)
        except Exception:  # noqa: BLE001 - the plot does without the line
            pass
    else:
        axes[2].text(
            0.5, 0.5, 'no diagnosis', ha='center', va='center', transform=axes[2].transAxes
        )
    axes[2].set_ylabel('indicator / threshold [-]')
    axes[2].set_xlabel('bag time [s]')
    light_axes(axes, grid_alpha=0.3, x_labels=axes[-1:])  # x tick labels under the lowest
    fig.suptitle(f'{result.name}: inputs and diagnosis')
    files.append(save_figure(fig, out / 'inputs.png'))
    del fig, axes

    # The model over one defect passage at the median operating point.
    speed_value, load = _median_operating_point(replayer, speed[:, 1], values)
    if result.predictions and speed_value is not None:
        model = replayer.core.model
        pitch = 2 * math.pi / model.bearing.ball_count
        centre = (
            (model.defect.center_azimuth - (REPORT_BALL - 1) * pitch)
            if model.defect is not None
            else 0.0
        )
        cage = centre + np.linspace(-pitch, pitch, REPORT_SWEEP_STEPS)
        try:
            sweep = model.sweep(load, speed_value, cage)
            plot_sweep(
                sweep,
                out / 'sweep.png',
                ball=REPORT_BALL,
                title=f'{result.name}: median operating point {abs(speed_value) / RPM:.0f} rpm, '
                f'Fx {load.fx:.0f} N, Fy {load.fy:.0f} N, Fz {load.fz:.0f} N; '
                'shaded: over the defect',
            )
            files.append(out / 'sweep.png')
        except Exception as exc:  # noqa: BLE001 - a report without this figure is still a report
            print(f'WARNING: {result.name}: no sweep figure: {exc}', file=sys.stderr)

    # Envelope spectrum of the verdict's window.
    v = result.verdict
    chosen = replayer.latest_diagnosis.get(v['level']) if v else None
    if chosen is not None:
        d, _ = chosen
        spectrum = getattr(d, 'spectrum', None)
        if spectrum is None:
            try:
                from acbb_ros.diagnosis.fault import envelope_spectrum

                samples, _speeds = replayer.core.vibration.contents()
                spectrum = envelope_spectrum(samples, replayer.core.vibration.sample_rate, d.band)
            except Exception:  # noqa: BLE001
                spectrum = None
        if spectrum is not None:
            files.append(_plot_envelope(out / 'envelope.png', result.name, d, spectrum))

    (out / 'summary.json').write_text(
        json.dumps(_jsonable(dataclasses.asdict(result)), indent=1) + '\n', encoding='utf-8'
    )
    files.append(out / 'summary.json')
    (out / 'summary.md').write_text(summary_markdown(result) + '\n', encoding='utf-8')
    files.append(out / 'summary.md')
    return [str(f) for f in files]


_FUNDAMENTALS = {'outer_race': 'BPFO', 'inner_race': 'BPFI', 'rolling_element': '2xBSF'}


def _default_threshold():
    """Return the diagnosis' default fault threshold (for windows that carry none)."""
    from acbb_ros.diagnosis.fault import DiagnosisConfig

    return DiagnosisConfig().threshold


def _plot_envelope(path, name, d, spectrum):
    from acbb_ros.model.plotting import envelope_points, light_axes, new_figure, save_figure

    harmonics = len(d.harmonic_ratios)
    predicted = d.predicted_frequency
    top = (harmonics + 1.5) * predicted
    f = np.asarray(spectrum.frequency)
    a = np.asarray(spectrum.amplitude)
    keep = (f > 0) & (f <= top)
    title = textwrap.fill(f'{name}: {d.message}', 150)
    fig = new_figure(11, 5, dpi=ENVELOPE_DPI)
    ax = fig.subplots()
    # Fixed margins (see write_report); the top leaves room for the title's lines.
    top = ENVELOPE_TOP - ENVELOPE_TITLE_LINE * (title.count('\n') + 1)
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.1, top=top)
    ax.plot(
        *envelope_points(f[keep], a[keep]), lw=0.8, color='0.3', label='squared-envelope spectrum'
    )
    for k in range(1, harmonics + 1):
        ax.axvline(
            k * predicted,
            color='tab:blue',
            ls='--',
            lw=1,
            label=f'predicted k x {_FUNDAMENTALS.get(d.hypothesis, "BPFO")} ({d.hypothesis})'
            if k == 1
            else None,
        )
    if d.matched_frequency is not None:
        ks = np.arange(1, harmonics + 1)
        ax.plot(
            ks * d.matched_frequency,
            d.harmonic_amplitudes,
            'v',
            color='tab:red',
            ms=9,
            label='peaks found (k x matched)',
        )
        for k, ratio, amplitude in zip(ks, d.harmonic_ratios, d.harmonic_amplitudes, strict=True):
            ax.annotate(
                f'{ratio:.1f}x floor',
                (k * d.matched_frequency, amplitude),
                textcoords='offset points',
                xytext=(4, 6),
                fontsize=8,
            )
    ax.set_xlabel(
        'frequency [Hz]' + (' (order-tracked, at the mean speed)' if d.order_tracked else '')
    )
    ax.set_ylabel('amplitude [(m/s^2)^2]')

    ax.set_title(title, fontsize=9)
    light_axes([ax], grid_alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    return save_figure(fig, path)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (np.floating, np.integer)):
        return _jsonable(value.item())
    return value
