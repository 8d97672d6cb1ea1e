"""What the benches (bench/*.py) write beside their figures: the machine they were taken on (a line for the
console, a record for the report) and the JSON report itself, under bench/out/.
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path


def machine() -> dict[str, object]:
    """The machine now: its CPUs, platform and 1-minute load average (other work shares the CPUs)."""
    return {"cpus": os.cpu_count(), "platform": platform.platform(), "load_average_1m": os.getloadavg()[0]}


def machine_line() -> str:
    return f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}"


def write_report(path: Path, report: object) -> None:
    """`report` as indented JSON at `path`, its folder made if need be."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2) + "\n")
