"""``acbb validate mfpt``: the monitor on the MFPT measured bearing records, a confusion table."""

from __future__ import annotations

import json
import math
import sys
from acbb_ros.commandline import ArgumentParser, parse_arguments, report_error
from acbb_ros.errors import AcbbError, ConfigError

EXIT_OK, EXIT_FAILED, EXIT_TARGETS_MISSED = 0, 1, 2


def build_parser():
    p = ArgumentParser(
        prog='acbb validate',
        description='Validate the monitor on measured data. mfpt: the MFPT bearing fault '
        'records (CC BY-NC-SA 4.0; downloaded from PyPI into a cache at validation time, '
        'never part of this package), converted to bags (pure radial load, no thrust), '
        'replayed with the MFPT bearing; prints the confusion table (true x reported fault '
        'type) and the frequency errors. Exit code 0: every target met, 2: a target missed, '
        '1: an error.',
    )
    p.add_argument('dataset', choices=('mfpt',), help='data set (mfpt)')
    p.add_argument(
        '--cache',
        metavar='DIR',
        help='download and bag cache, outside the repository '
        '(default: $XDG_CACHE_HOME/acbb_ros/mfpt or ~/.cache/acbb_ros/mfpt)',
    )
    p.add_argument('--out', metavar='DIR', help='replay outputs (default: <cache>/replay)')
    p.add_argument(
        '--records',
        metavar='NAME,...',
        help='only these records (e.g. baseline_1,OuterRaceFault_1)',
    )
    p.add_argument(
        '--option',
        action='append',
        default=[],
        metavar='KEY=VALUE',
        help='a monitor setting over the validation\'s (as acbb replay --option); repeatable',
    )
    p.add_argument(
        '--thrust-n',
        type=float,
        default=0.0,
        metavar='N',
        help='an experiment: add this thrust [N] to the recorded radial loads (the MFPT rig has '
        'none; default 0)',
    )
    p.add_argument('--report', action='store_true', help='write each replay\'s summary and plots')
    p.add_argument('--json', metavar='FILE', help='also write the rows as JSON')
    p.add_argument(
        '--jobs', type=int, default=1, metavar='N', help='records replayed in parallel (processes)'
    )
    return p


def _options(items):
    from acbb_ros.replay.settings import _setting

    out = {}
    for item in items:
        key, sep, text = item.partition('=')
        if not sep or not key.strip():
            raise ConfigError('--option', f'expected KEY=VALUE, got {item!r}')
        setting = _setting(key.strip())
        out[setting.name] = setting.parse(text.strip())
    return out


def _jsonable(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def validate_main(argv=None) -> int:
    """``acbb validate mfpt ...``; returns the exit code."""
    import dataclasses

    from acbb_ros.replay import mfpt

    args, code = parse_arguments(build_parser(), list(sys.argv[1:] if argv is None else argv))
    if args is None:
        return code
    try:
        if args.jobs < 1:
            raise ConfigError('--jobs', f'must be at least 1, got {args.jobs}')
        if not math.isfinite(args.thrust_n):
            raise ConfigError('--thrust-n', f'must be a finite number of N, got {args.thrust_n}')
        names = [n.strip() for n in (args.records or '').split(',') if n.strip()]
        rows = mfpt.validate(
            args.cache,
            args.out,
            names=names or None,
            options=_options(args.option),
            report=args.report,
            jobs=args.jobs,
            thrust_n=args.thrust_n,
            log=lambda text: print(text, file=sys.stderr),
        )
    except (AcbbError, OSError) as exc:
        return report_error(exc)
    print(
        'MFPT bearing records (CC BY-NC-SA 4.0, MFPT Society), shaft 25 Hz, '
        + (f'radial load + {args.thrust_n:g} N thrust' if args.thrust_n else 'radial load only')
    )
    print()
    print(mfpt.confusion_table(rows))
    print()
    print(mfpt.records_table(rows))
    print()
    results = mfpt.targets(rows)
    for text, met, detail in results:
        print(f'{"MET   " if met else "MISSED"} {text}: {detail}')
    if args.json:
        data = [
            {
                **{k: _jsonable(v) for k, v in dataclasses.asdict(r).items()},
                'matched_error': _jsonable(r.matched_error),
                'predicted_error': _jsonable(r.predicted_error),
            }
            for r in rows
        ]
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump(
                {
                    'rows': data,
                    'confusion': mfpt.confusion(rows),
                    'targets': [{'target': t, 'met': m, 'detail': d} for t, m, d in results],
                },
                f,
                indent=2,
            )
    if any(r.status == 'error' for r in rows):
        return EXIT_FAILED
    return EXIT_OK if all(met for _, met, _ in results) else EXIT_TARGETS_MISSED
