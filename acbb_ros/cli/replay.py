"""``acbb replay``: the command line of the offline monitor."""

from __future__ import annotations

import sys
from acbb_ros.commandline import ArgumentParser, parse_arguments
from acbb_ros.errors import AcbbError, ConfigError
from acbb_ros.monitor.settings import DEFAULTS
from acbb_ros.replay.engine import BATCH_STEPS, EXIT_FAILED, EXIT_OK, _output_name
from acbb_ros.replay.fleet import expand_bags, replay_many, summary_table
from acbb_ros.replay.progress import ProgressBar
from acbb_ros.replay.report import verdict_lines
from acbb_ros.replay.settings import DEFAULT_PUBLISH_WAIT_S, replay_settings
from acbb_ros.replay.topics import parse_topics_option

# --------------------------------------------------------------------------
# The command line


def build_parser():
    p = ArgumentParser(
        prog='acbb replay',
        description='Run the bearing monitor over recorded rosbag2 bags, offline and as '
        'fast as the CPU allows (or play their inputs into a live ROS graph with --publish).',
    )
    p.add_argument(
        'bags',
        nargs='+',
        metavar='BAG',
        help='bag folder, .mcap or .db3 file, or a folder of bags',
    )
    p.add_argument(
        '--out',
        default='out/replay',
        help='output folder; one subfolder per bag (default: out/replay)',
    )
    p.add_argument(
        '--bearing', help='bundled bearing name or YAML path (default: the monitor default, b218)'
    )
    p.add_argument(
        '--defect',
        help='defect YAML path or bundled name (fig14); default: the monitor\'s defect settings',
    )
    p.add_argument(
        '--params-file', help='a bearing_monitor parameters YAML (config/monitor.yaml form)'
    )
    p.add_argument(
        '--topics',
        help='input topics: speed=NAME,load=NAME,vibration=NAME (absolute, or relative '
        'to the namespace; default speed, load, vibration)',
    )
    p.add_argument(
        '--namespace', help='namespace of the inputs when the bag has several (default: detected)'
    )
    p.add_argument(
        '--vibration-rate',
        type=float,
        metavar='HZ',
        help='vibration sample rate [Hz] (default: measured in each bag, samples per second '
        'of log time; a given rate that differs from the bag\'s by more than 1 %% is warned '
        f'about; {DEFAULTS["vibration_sample_rate_hz"]:g} when it cannot be measured)',
    )
    p.add_argument(
        '--static-load',
        metavar='FX,FY,FZ[,MX,MY]',
        help='no load topic: this load on the inner ring in every cycle [N, N m] '
        '(cycles on a timer at rate_hz; a load topic in the bag is ignored)',
    )
    p.add_argument(
        '--option',
        action='append',
        default=[],
        metavar='KEY=VALUE',
        help='any monitor setting (cycle_trigger=timer, rate_hz=50.0, diagnosis.enabled=false, '
        'model.hertz=..., or a model option by its short name); repeatable',
    )
    p.add_argument(
        '--jobs', type=int, default=1, metavar='N', help='bags replayed in parallel (processes)'
    )
    p.add_argument(
        '--scheduler',
        metavar='ADDRESS',
        help='run the bags as tasks on the dask.distributed cluster whose scheduler is at '
        'ADDRESS (e.g. tcp://127.0.0.1:8786; workers: dask worker ADDRESS); bags and --out '
        'must be on a file system the workers share. Needs the extra acbb_ros[fleet]',
    )
    p.add_argument(
        '--no-report', action='store_true', help='write only the output bag (no plots, no summary)'
    )
    p.add_argument(
        '--no-batch',
        action='store_true',
        help='solve every cycle on its own, as the live node does '
        f'(default: up to {BATCH_STEPS} cycles in one batched solve; '
        'same results to solver tolerance)',
    )
    bar = p.add_mutually_exclusive_group()
    bar.add_argument(
        '--progress', action='store_true', default=None, help='always show the progress bar'
    )
    bar.add_argument('--no-progress', action='store_false', dest='progress', help='never show it')
    p.add_argument(
        '--publish',
        action='store_true',
        help='publish the input topics into the ROS graph instead',
    )
    p.add_argument(
        '--rate',
        type=float,
        default=1.0,
        metavar='X',
        help='--publish: speed, x real time (default 1)',
    )
    p.add_argument(
        '--wait',
        type=float,
        default=DEFAULT_PUBLISH_WAIT_S,
        metavar='S',
        help='--publish: wait up to S s for subscribers first '
        f'(default {DEFAULT_PUBLISH_WAIT_S:g})',
    )
    p.add_argument(
        '--subscribers',
        type=int,
        default=1,
        metavar='N',
        help='--publish: subscriptions each input must have before playing starts (default 1)',
    )
    p.add_argument(
        '--clock',
        action='store_true',
        help='--publish: also publish /clock (bag time), for use_sim_time consumers',
    )
    return p


def replay_main(argv=None) -> int:
    """``acbb replay ...``; returns the exit code (0 all good, 1 an error or a damaged bag)."""
    parser = build_parser()
    args, code = parse_arguments(parser, list(sys.argv[1:] if argv is None else argv))
    if args is None:
        return code
    try:
        if args.jobs < 1:
            raise ConfigError('--jobs', f'must be at least 1, got {args.jobs}')
        if args.scheduler is not None and (args.jobs > 1 or args.publish):
            raise ConfigError(
                '--scheduler', 'replays on a cluster: not together with --jobs or --publish'
            )
        topics = parse_topics_option(args.topics)
        bags = expand_bags(args.bags)
        if args.publish:
            return _publish_main(args, bags, topics)
        settings = replay_settings(
            params_file=args.params_file,
            bearing=args.bearing,
            defect=args.defect,
            vibration_rate=args.vibration_rate,
            options=args.option,
            static_load=args.static_load,
        )
    except (AcbbError, OSError) as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return EXIT_FAILED
    bar = ProgressBar('replay', enabled=args.progress)
    try:
        results = replay_many(
            bags,
            args.out,
            settings,
            topics=topics,
            namespace=args.namespace,
            jobs=args.jobs,
            report=not args.no_report,
            progress_bar=bar,
            batch_steps=0 if args.no_batch else BATCH_STEPS,
            scheduler=args.scheduler,
        )
    except AcbbError as exc:  # e.g. no scheduler at --scheduler
        bar.close()
        print(f'ERROR: {exc}', file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        bar.close()
        print('ERROR: interrupted', file=sys.stderr)
        return EXIT_FAILED
    bar.close()
    for r in results:
        if r.error:
            print(
                f'ERROR: {r.bag}: {r.error}'
                if not r.error.startswith(str(r.bag))
                else f'ERROR: {r.error}',
                file=sys.stderr,
            )
        elif r.damage:
            print(f'ERROR: {r.bag}: {r.damage}', file=sys.stderr)
        for text in r.notices:
            print(f'WARNING: {r.name}: {text}', file=sys.stderr)
        if r.trouble and not r.error:
            print(f'ERROR: {r.name}: {r.trouble}', file=sys.stderr)
    if len(results) == 1 and not results[0].error:
        r = results[0]
        print(
            f'{r.name}: {r.predictions} predictions from {r.duration_s:.1f} s of bag '
            f'in {r.elapsed_s:.1f} s ({r.speedup:.1f} x real time); '
            f'{sum(r.rejected.values())} rejected inputs, {r.failures} failures'
        )
        for line in verdict_lines(r):
            print('  ' + line.replace('**', ''))
        print(f'  output: {r.out_dir}/ (bag/, summary.md)')
    else:
        print(summary_table(results))
        print(f'output: {args.out}/<bag>/ (bag/, summary.md, plots)')
    return EXIT_OK if all(r.ok for r in results) else EXIT_FAILED


def _publish_main(args, bags, topics):
    # The one subcommand that needs ROS: rclpy is imported only when it runs.
    from acbb_ros.ros.publish import publish_bag

    status = EXIT_OK
    for bag in bags:
        bar = ProgressBar(f'publish {_output_name(bag)}', enabled=args.progress)
        try:
            count, damage = publish_bag(
                bag,
                topics=topics,
                namespace=args.namespace,
                rate=args.rate,
                wait_s=args.wait,
                subscribers=args.subscribers,
                clock=args.clock,
                progress=bar.update,
                log=lambda text: print(text, file=sys.stderr),
            )
        except (AcbbError, OSError) as exc:
            bar.close()
            print(f'ERROR: {exc}', file=sys.stderr)
            status = EXIT_FAILED
            continue
        bar.close()
        if damage:
            print(f'ERROR: {bag}: {damage}', file=sys.stderr)
            status = EXIT_FAILED
        print(f'{_output_name(bag)}: published {count} messages at {args.rate:g} x real time')
    return status
