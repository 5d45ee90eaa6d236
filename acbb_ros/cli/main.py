"""The ``acbb`` command line: a thin ``main(argv) -> int`` over the pure model.

Engineering units on the command line (N, N m, rpm, degrees), SI in every
output. Exit codes: 0 success, 1 bad input (``ERROR: ...`` on stderr), 2 a
solve that did not converge (its result is still printed).
"""

import collections
import json
import math
import sys
import time
import types
from pathlib import Path

import numpy as np

from acbb_ros.commandline import (
    EXIT_BAD_INPUT,
    EXIT_OK,
    ArgumentParser,
    parse_arguments,
    report_error,
)
from acbb_ros.errors import AcbbError, ConfigError
from acbb_ros.checks import excerpt
from acbb_ros.units import RPM

EXIT_NOT_CONVERGED = 2
MAX_SPEED_RPM = 300_000.0  # well above the fastest spindle bearings (DmN ~ 3e6 mm/min)
#: Largest force component asked about [N]: 100 MN is beyond the static capacity of
#: any ball bearing (large slewing rings reach tens of MN).
MAX_FORCE_N = 1e8
#: Largest moment component [N m]: 100 MN at a 1 m pitch radius.
MAX_MOMENT_NM = 1e8
#: Most sweep steps parsed before any memory estimate (an array of them is built).
MAX_SWEEP_STEPS = 10_000_000
#: Share of the available memory a sweep may plan to use [-]: the solver needs
#: work arrays beside the results, and the machine other processes.
SWEEP_MEMORY_SHARE = 0.5
#: Peak memory of a sweep per step [bytes] = SWEEP_STEP_BYTES + SWEEP_BALL_BYTES x balls:
#: measured with tracemalloc for b218 with fig14 (16 balls), 500 and 2000 steps: 1.6 kB
#: per step kept, 22.3 kB per step at the peak (the solver's work arrays); 512 + 16 x 1408
#: = 23.0 kB covers it.
SWEEP_STEP_BYTES = 512
SWEEP_BALL_BYTES = 1408


def _model_arguments(parser):
    parser.add_argument(
        '--bearing',
        required=True,
        help='bundled bearing name (b218, rpf7039, fag_b7014ac) or YAML path',
    )
    parser.add_argument(
        '--defect', help='bundled defect name (fig14) or YAML path (default: healthy bearing)'
    )
    for name, unit in (('fx', 'N'), ('fy', 'N'), ('fz', 'N'), ('mx', 'N m'), ('my', 'N m')):
        parser.add_argument(
            f'--{name}', type=float, default=0.0, help=f'load on the inner ring [{unit}]'
        )
    parser.add_argument('--speed-rpm', type=float, default=0.0, help='inner-ring speed [rpm]')
    parser.add_argument(
        '--option',
        action='append',
        default=[],
        metavar='KEY=VALUE',
        help='modelling option (gyro_sign, include_zp, hertz, drop_law, drop_direction)',
    )


def build_parser():
    parser = ArgumentParser(
        prog='acbb',
        description='Angular-contact ball bearing with a localized '
        'outer-raceway defect: quasi-static model, ROS 2 monitor and tools.',
    )
    sub = parser.add_subparsers(dest='command', required=True)

    solve = sub.add_parser(
        'solve', help='equilibrium, contact forces and stiffness at one cage angle'
    )
    _model_arguments(solve)
    solve.add_argument(
        '--cage-angle-deg',
        type=float,
        default=0.0,
        help='cage angle [deg]; ball 1 at azimuth 0 at 0',
    )
    solve.add_argument('--json', action='store_true', help='print the result as JSON (SI units)')

    sweep = sub.add_parser('sweep', help='the state as the cage turns (time-varying curves)')
    _model_arguments(sweep)
    sweep.add_argument(
        '--cage-angle-deg',
        required=True,
        metavar='START:STOP:STEPS',
        help='STEPS cage angles from START to STOP inclusive [deg]',
    )
    out = sweep.add_mutually_exclusive_group()
    out.add_argument('--json', action='store_true', help='print every step as JSON (SI units)')
    out.add_argument('--csv', metavar='FILE', help='write one row per step to FILE')
    sweep.add_argument(
        '--npz',
        metavar='FILE.npz',
        help='write every step column by column to FILE.npz (numpy.load; for large sweeps)',
    )
    sweep.add_argument(
        '--plot', metavar='FILE.png', help='draw the paper-style figures to FILE.png'
    )
    sweep.add_argument(
        '--ball', type=int, default=3, help='ball (1-based) whose angles and forces are plotted'
    )

    for name, help_text in (
        ('salvage', 'turn a killed recording into a readable bag'),
        ('topic', 'list / info / echo / hz of ROS topics (ros2 topic for pip installs)'),
        ('demo', 'run the simulated rig and the monitor, record, summarise'),
        ('replay', 'run the model and diagnosis over recorded bags'),
        ('validate', 'validate the monitor on measured data (validate mfpt)'),
    ):
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


# Subcommands that live in modules importing rclpy / mcap: imported only when used.
_DELEGATED = {
    'salvage': ('acbb_ros.cli.salvage', 'salvage_main'),
    'topic': ('acbb_ros.ros.topic_tools', 'topic_main'),
    'demo': ('acbb_ros.cli.demo', 'demo_main'),
    'replay': ('acbb_ros.cli.replay', 'replay_main'),
    'validate': ('acbb_ros.cli.validate', 'validate_main'),
}


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in _DELEGATED:
        import importlib

        module_name, function = _DELEGATED[argv[0]]
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            print(f'ERROR: acbb {argv[0]} is not available: {exc}', file=sys.stderr)
            return EXIT_BAD_INPUT
        return getattr(module, function)(argv[1:])
    args, code = parse_arguments(build_parser(), argv)
    if args is None:
        return code
    try:
        if args.command == 'solve':
            return _solve(args)
        return _sweep(args)
    except (AcbbError, ValueError) as exc:
        return report_error(exc)


def load_model(bearing, defect=None, options=()):
    """BearingModel from a bearing name/path, an optional defect path and KEY=VALUE options."""
    from acbb_ros.model.bearing import load_bearing
    from acbb_ros.model.defect import load_defect
    from acbb_ros.model.options import ModelOptions, parse_option_assignments
    from acbb_ros.model.solver import BearingModel

    model_options = ModelOptions().with_overrides(parse_option_assignments(options))
    defect_value = load_defect(defect) if defect else None
    return BearingModel(load_bearing(bearing), defect_value, model_options)


def _load(args):
    from acbb_ros.model.solver import Load

    for name in ('fx', 'fy', 'fz', 'mx', 'my', 'speed_rpm'):
        if not math.isfinite(getattr(args, name)):
            raise ConfigError(f'--{name.replace("_", "-")}', 'must be finite')
    for names, limit, unit in (
        (('fx', 'fy', 'fz'), MAX_FORCE_N, 'N'),
        (('mx', 'my'), MAX_MOMENT_NM, 'N m'),
    ):
        for name in names:
            if abs(getattr(args, name)) > limit:
                raise ConfigError(
                    f'--{name}',
                    f'|{getattr(args, name):g}| {unit} is beyond any ball bearing '
                    f'(limit {limit:g} {unit})',
                )
    # A modelling tool may be asked about any load (an impossible one is reported as
    # not converged), but not about speeds no ball bearing reaches.
    if abs(args.speed_rpm) > MAX_SPEED_RPM:
        raise ConfigError(
            '--speed-rpm',
            f'|{args.speed_rpm:g}| rpm is beyond any ball bearing (limit {MAX_SPEED_RPM:g})',
        )
    return Load(args.fx, args.fy, args.fz, args.mx, args.my)


def _solve(args):
    from acbb_ros.model.results import solution_to_dict

    model = load_model(args.bearing, args.defect, args.option)
    if not math.isfinite(args.cage_angle_deg):
        raise ConfigError('--cage-angle-deg', 'must be finite')
    solution = model.solve(_load(args), args.speed_rpm * RPM, math.radians(args.cage_angle_deg))
    if args.json:
        print(json.dumps(solution_to_dict(solution), indent=2))
    else:
        print(_solution_text(model, solution))
    _warn_if_outside_model(solution)
    return EXIT_OK if solution.converged else EXIT_NOT_CONVERGED


def _warn_if_outside_model(solution):
    from acbb_ros.monitor.inputs import solution_problem

    problem = solution.converged and solution_problem(solution)
    if problem:
        print(
            f'WARNING: the equilibrium is outside what the model describes: {problem}',
            file=sys.stderr,
        )


def _warn_if_sweep_outside_model(sweep):
    """Warn, as ``solve`` does, for converged steps outside what the model describes."""
    from acbb_ros.monitor.inputs import solution_problem

    outside, first = 0, None
    for k in np.flatnonzero(sweep.converged).tolist():
        # The rule reads a solution's status only: each step's, without building its Solution
        # (3600 of them took 0.09 s, issue 11).
        status = types.SimpleNamespace(
            status=sweep.status[k], status_message=sweep.status_message[k]
        )
        problem = solution_problem(status)
        if problem:
            outside += 1
            if first is None:
                first = (int(k), problem)
    if outside:
        angle = math.degrees(sweep.cage_angle[first[0]])
        print(
            f'WARNING: {outside} of {len(sweep)} steps are outside what the model describes; '
            f'first at cage angle {angle:.3f} deg: {first[1]}',
            file=sys.stderr,
        )


def parse_sweep_range(text, max_steps=MAX_SWEEP_STEPS):
    parts = text.split(':')
    try:
        start, stop, steps = float(parts[0]), float(parts[1]), int(parts[2])
        if len(parts) != 3:
            raise ValueError
    except (ValueError, IndexError):
        raise ConfigError(
            '--cage-angle-deg',
            f'expected START:STOP:STEPS (degrees, degrees, count), got {excerpt(text)}',
        ) from None
    if not (math.isfinite(start) and math.isfinite(stop)) or steps < 1:
        raise ConfigError(
            '--cage-angle-deg', f'needs finite angles and at least 1 step, got {excerpt(text)}'
        )
    if steps > max_steps:
        raise ConfigError(
            '--cage-angle-deg', f'{steps} steps: more than this machine can hold ({max_steps})'
        )
    return np.radians(np.linspace(start, stop, steps))


def available_memory():
    """MemAvailable of /proc/meminfo [bytes], or None where there is none."""
    try:
        with open('/proc/meminfo', encoding='ascii') as stream:
            for line in stream:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def sweep_memory_limit(text, ball_count):
    """Return the most steps memory allows a sweep here; a ConfigError if ``text`` asks more."""
    per_step = SWEEP_STEP_BYTES + SWEEP_BALL_BYTES * ball_count
    available = available_memory()
    if available is None:
        return MAX_SWEEP_STEPS
    allowed = int(available * SWEEP_MEMORY_SHARE // per_step)
    try:
        steps = int(text.split(':')[2])
    except (IndexError, ValueError):
        return allowed  # parse_sweep_range says what is wrong
    if steps > allowed:
        raise ConfigError(
            '--cage-angle-deg',
            f'{steps} steps need about {steps * per_step / 2**20:.0f} MiB, more than '
            f'{SWEEP_MEMORY_SHARE:.0%} of the {available / 2**20:.0f} MiB available; '
            f'use at most {allowed} steps',
        )
    return allowed


def _sweep(args):
    from acbb_ros.model.results import sweep_json, write_sweep_csv, write_sweep_npz

    model = load_model(args.bearing, args.defect, args.option)
    allowed = sweep_memory_limit(args.cage_angle_deg, model.bearing.ball_count)
    cage = parse_sweep_range(args.cage_angle_deg, min(allowed, MAX_SWEEP_STEPS))
    if not 1 <= args.ball <= model.bearing.ball_count:
        raise ConfigError('--ball', f'must lie in 1..{model.bearing.ball_count}, got {args.ball}')
    started = time.perf_counter()
    sweep = model.sweep(_load(args), args.speed_rpm * RPM, cage)
    elapsed = time.perf_counter() - started
    if args.json:
        sys.stdout.write(sweep_json(sweep))  # = json.dumps(sweep_to_dict(sweep))
        sys.stdout.write('\n')  # not text + '\n': a copy of ~16 MB
    else:
        print(_sweep_text(model, sweep, elapsed, args.ball))
    _warn_if_sweep_outside_model(sweep)
    if args.npz:
        try:
            write_sweep_npz(sweep, args.npz)
        except OSError as exc:
            raise ConfigError('--npz', f'cannot write {args.npz}: {exc.strerror or exc}') from exc
        print(f'wrote {args.npz}', file=sys.stderr if args.json else sys.stdout)
    if args.csv:
        try:
            write_sweep_csv(sweep, args.csv)
        except OSError as exc:
            raise ConfigError('--csv', f'cannot write {args.csv}: {exc.strerror or exc}') from exc
        print(f'wrote {args.csv}', file=sys.stderr if args.json else sys.stdout)
    if args.plot:
        from acbb_ros.model.plotting import plot_sweep  # matplotlib: only when plotting

        try:
            Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
            plot_sweep(sweep, args.plot, ball=args.ball)
        except OSError as exc:
            raise ConfigError(
                '--plot', f'cannot write {args.plot}: {exc.strerror or exc}'
            ) from exc
        except ValueError as exc:  # matplotlib: an unsupported file type
            raise ConfigError('--plot', f'cannot write {args.plot}: {exc}') from exc
        print(f'wrote {args.plot}', file=sys.stderr if args.json else sys.stdout)
    return EXIT_OK if sweep.all_converged else EXIT_NOT_CONVERGED


def _solution_text(model, s):
    lines = [
        f'bearing {model.bearing.name}, {"converged" if s.converged else "NOT CONVERGED"} after '
        f'{s.iterations} Newton evaluations, ring residual {s.residual_norm:.3g}',
        f'status {s.status.value}: {s.status_message}',
        'displacement: '
        + ', '.join(
            f'{n} {v * 1e6:.3f} um' for n, v in zip('xyz', s.displacement[:3], strict=True)
        )
        + f', theta_x {s.displacement[3] * 1e3:.4f} mrad'
        f', theta_y {s.displacement[4] * 1e3:.4f} mrad',
        'stiffness diagonal: '
        + ', '.join(
            f'{n} {v:.4g}'
            for n, v in zip(
                ('Kxx [N/m]', 'Kyy [N/m]', 'Kzz [N/m]', 'Ktx [N m/rad]', 'Kty [N m/rad]'),
                np.diag(s.stiffness),
                strict=True,
            )
        ),
        'frequencies [Hz]: '
        + ', '.join(f'{k.upper()} {v:.3f}' for k, v in s.frequencies.as_dict().items())
        + f' (loaded contact angle {math.degrees(s.loaded_contact_angle):.3f} deg)',
        ' ball  azimuth[deg]  a_i[deg]  a_o[deg]   Q_i[N]     Q_o[N]   drop[um]',
    ]
    for j in range(len(s.azimuth)):
        lines.append(
            f'{j + 1:5d} {math.degrees(s.azimuth[j]):11.3f} '
            f'{math.degrees(s.contact_angle_inner[j]):9.3f} '
            f'{math.degrees(s.contact_angle_outer[j]):9.3f} '
            f'{s.force_inner[j]:9.2f} {s.force_outer[j]:10.2f} '
            f'{s.defect_drop[j] * 1e6:9.3f}'
        )
    return '\n'.join(lines)


def _sweep_text(model, sweep, elapsed, ball):
    diagonal = np.diagonal(sweep.stiffness, axis1=1, axis2=2)
    ok = sweep.converged
    j = ball - 1
    first = sweep.step(0)
    lines = [
        f'bearing {model.bearing.name}, defect {"none" if model.defect is None else "yes"}, '
        f'{len(sweep)} steps in {elapsed:.3f} s, {int(ok.sum())} converged, '
        f'median {int(np.median(sweep.iterations))} Newton evaluations per step',
        'status: '
        + ', '.join(
            f'{status.value} {count}'
            for status, count in sorted(
                collections.Counter(sweep.status).items(), key=lambda item: item[0].value
            )
        ),
        'cage angle {:.3f} .. {:.3f} deg'.format(*np.degrees(sweep.cage_angle[[0, -1]]))
        + (
            ''
            if not np.isfinite(sweep.time).all()
            else ', time {:.3f} .. {:.3f} ms'.format(*(sweep.time[[0, -1]] * 1e3))
        ),
        'frequencies at the first step [Hz]: '
        + ', '.join(f'{k.upper()} {v:.3f}' for k, v in first.frequencies.as_dict().items()),
    ]
    if ok.any():
        for name, values, unit, scale in (
            ('inner contact angle', sweep.contact_angle_inner[:, j], 'deg', 180 / math.pi),
            ('outer contact angle', sweep.contact_angle_outer[:, j], 'deg', 180 / math.pi),
            ('inner contact force', sweep.force_inner[:, j], 'N', 1.0),
            ('outer contact force', sweep.force_outer[:, j], 'N', 1.0),
        ):
            lines.append(
                f'ball {ball} {name}: {values[ok].min() * scale:.4f} .. '
                f'{values[ok].max() * scale:.4f} {unit}'
            )
        for k, (name, unit, scale) in enumerate(
            (
                ('Kxx', 'N/um', 1e-6),
                ('Kyy', 'N/um', 1e-6),
                ('Kzz', 'N/um', 1e-6),
                ('Ktx', 'N m/mrad', 1e-3),
                ('Kty', 'N m/mrad', 1e-3),
            )
        ):
            lines.append(
                f'{name}: {diagonal[ok, k].min() * scale:.4f} .. '
                f'{diagonal[ok, k].max() * scale:.4f} {unit}'
            )
    over = sweep.defect_drop[:, j] > 0
    if over.any():
        lines.append(
            (
                'ball {} over the defect from {:.3f} to {:.3f} deg cage angle, max drop {:.3f} um'
            ).format(
                ball,
                *np.degrees(sweep.cage_angle[over][[0, -1]]),
                sweep.defect_drop[:, j].max() * 1e6,
            )
        )
    return '\n'.join(lines)


def console_main():
    """Entry point of the console script: also quiet when piped into ``head``."""
    try:
        return main()
    except BrokenPipeError:
        sys.stderr.close()
        return EXIT_OK


if __name__ == '__main__':
    sys.exit(console_main())
