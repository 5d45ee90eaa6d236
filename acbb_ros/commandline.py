"""
Command-line plumbing shared by every ``acbb`` subcommand: one parser class, one error path.

Exit codes: 0 success, 1 bad input (``ERROR: ...`` on stderr, no traceback).
argparse's own exit code 2 for a usage error would collide with ``acbb
solve``'s "did not converge", so usage errors are bad input too.
"""

import argparse
import re
import sys

EXIT_OK, EXIT_BAD_INPUT = 0, 1


class UsageError(Exception):
    """A command line argparse rejects; carries the (sub)parser that rejected it."""

    def __init__(self, parser, message):
        super().__init__(message)
        self.parser = parser


class ArgumentParser(argparse.ArgumentParser):
    """
    argparse that raises :class:`UsageError` and takes negative numbers as values.

    Plain argparse reads ``--fz -1e12`` or ``--cage-angle-deg -10:10:5`` as a
    missing value followed by an unknown option (its negative-number rule
    knows neither exponents nor ranges). No option of this package starts
    with a digit, so anything that starts with '-' and then a digit or a
    point is a value. Subparsers inherit the class.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r'^-\.?\d')

    def error(self, message):
        raise UsageError(self, message)


def parse_arguments(parser, argv):
    """
    Parse ``argv``; return (namespace, None), or (None, exit code) after ``--help`` or an error.

    A usage error prints the usage and ``ERROR: <prog>: <reason>`` to stderr.
    """
    try:
        return parser.parse_args(argv), None
    except UsageError as exc:
        exc.parser.print_usage(sys.stderr)
        print(f'ERROR: {exc.parser.prog}: {exc}', file=sys.stderr)
        return None, EXIT_BAD_INPUT
    except SystemExit as exc:  # --help, --version
        return None, EXIT_OK if exc.code in (0, None) else EXIT_BAD_INPUT


def report_error(exc):
    """Print ``ERROR: <exc>`` to stderr; return the bad-input exit code."""
    print(f'ERROR: {exc}', file=sys.stderr)
    return EXIT_BAD_INPUT
