"""``acbb salvage BROKEN OUT``."""

import argparse
import sys
from typing import Optional, Sequence

from acbb_ros.bag.salvage import salvage
from acbb_ros.errors import AcbbError


def salvage_main(argv: Optional[Sequence[str]] = None) -> int:
    """
    ``acbb salvage BROKEN OUT``: recover a killed or cut recording.

    Prints the report and returns 0; prints ``ERROR: …`` to stderr and
    returns 1 on bad input.
    """
    parser = argparse.ArgumentParser(
        prog='acbb salvage',
        description='Recover every intact message of a broken MCAP bag into a clean bag.',
    )
    parser.add_argument('broken', help='bag folder or .mcap file (may be truncated)')
    parser.add_argument('out', help='folder for the clean bag (must not exist or be empty)')
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return 0 if exc.code in (0, None) else 1
    try:
        report = salvage(args.broken, args.out)
    except (AcbbError, OSError) as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    print(report.summary())
    return 0
