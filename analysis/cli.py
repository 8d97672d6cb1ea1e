"""One command-line convention for every analysis command: logging, progress bars, errors to exit codes.

`python -m analysis report|simulate` (analysis/__main__.py), `python analysis/report.py` and
`python -m analysis.simulate` all run their command through run_command, so each behaves the same.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from analysis.errors import AnalysisError

EXIT_OK = 0
EXIT_INPUT_ERROR = 1  # the data or a file: one line `error: ...` on stderr, no traceback
EXIT_USAGE = 2  # argparse's own code for a bad command line
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports Ctrl-C
LOG_FORMAT = "%(levelname)s %(name)s: %(message)s"
# what a user can fix: our own errors and files that are missing, unreadable or unwritable
INPUT_ERRORS = (AnalysisError, OSError)


@dataclass(frozen=True)
class Command:
    """One analysis command: its name, one-line help, and the two functions that make it."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], None]


def setup_logging() -> None:
    """INFO and above to stderr in one format; a no-op when logging is already configured (pytest)."""
    logging.basicConfig(level=logging.INFO, format=LOG_FORMAT, stream=sys.stderr)


def add_progress_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="never draw progress bars (they are drawn only when stderr is a terminal anyway)",
    )


def progress_disable(args: argparse.Namespace) -> bool | None:
    """tqdm's `disable`: True with --no-progress, else None, which tqdm reads as 'only on a terminal'."""
    return True if args.no_progress else None


def build_parser(command: Command, *, prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=command.help)
    command.add_arguments(parser)
    return parser


def run_command(command: Command, argv: Sequence[str] | None, *, prog: str) -> int:
    """Parse argv (usage errors exit 2), set up logging, run the command, map its errors to exit codes."""
    args = build_parser(command, prog=prog).parse_args(argv)
    setup_logging()
    try:
        command.run(args)
    except INPUT_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_INPUT_ERROR
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK
