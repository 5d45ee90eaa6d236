"""``acbb salvage BROKEN OUT``."""

from typing import Optional, Sequence

from acbb_ros.bag.salvage import salvage
from acbb_ros.commandline import EXIT_OK, ArgumentParser, parse_arguments, report_error
from acbb_ros.errors import AcbbError


def salvage_main(argv: Optional[Sequence[str]] = None) -> int:
    """
    ``acbb salvage BROKEN OUT``: recover a killed or cut recording.

    Prints the report and returns 0; prints ``ERROR: …`` to stderr and
    returns 1 on bad input.
    """
    parser = ArgumentParser(
        prog='acbb salvage',
        description='Recover every intact message of a broken MCAP bag into a clean bag.',
    )
    parser.add_argument('broken', help='bag folder or .mcap file (may be truncated)')
    parser.add_argument('out', help='folder for the clean bag (must not exist or be empty)')
    args, code = parse_arguments(parser, argv)
    if args is None:
        return code
    try:
        report = salvage(args.broken, args.out)
    except (AcbbError, OSError) as exc:
        return report_error(exc)
    print(report.summary())
    return EXIT_OK
