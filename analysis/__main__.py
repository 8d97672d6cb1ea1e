"""`python -m analysis COMMAND ...`: the analysis's commands under one entry point (docs/analysis.md).

Each command lives in the module that owns it as `COMMAND` (an analysis.cli.Command); running one imports
only its module, so `simulate` does not pay for the report's plotting and statistics.
"""

from __future__ import annotations

import importlib
import sys

from analysis.cli import EXIT_USAGE, Command, run_command

COMMAND_MODULES = {"report": "analysis.report", "simulate": "analysis.simulate"}


def _command(name: str) -> Command:
    return importlib.import_module(COMMAND_MODULES[name]).COMMAND


def _usage() -> str:
    width = max(map(len, COMMAND_MODULES))
    lines = ["usage: python -m analysis COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {_command(name).help}" for name in COMMAND_MODULES]
    lines += ["", "python -m analysis COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in {"-h", "--help"}:
        print(_usage())
        return 0
    if not argv or argv[0] not in COMMAND_MODULES:
        problem = f"unknown command {argv[0]!r}" if argv else "no command given"
        print(f"error: {problem}\n\n{_usage()}", file=sys.stderr)
        return EXIT_USAGE
    name = argv[0]
    return run_command(_command(name), argv[1:], prog=f"python -m analysis {name}")


if __name__ == "__main__":
    sys.exit(main())
