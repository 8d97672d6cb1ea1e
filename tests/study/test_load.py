"""The short load run of CI: bench/load.py with 50 concurrent participants against gunicorn on SQLite and on
PostgreSQL, think times compressed, then its check from the database. Latency is reported, never asserted here
(speed is measured by the bench itself).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from pg_server import skip_unless_reachable

REPO = Path(__file__).resolve().parents[2]
N_PARTICIPANTS = 50


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sqlite", "postgres"])
def test_short_load_run_loses_and_duplicates_nothing(kind, tmp_path):
    if kind == "postgres":
        skip_unless_reachable()
    out = tmp_path / "load.json"
    run = subprocess.run(
        [
            sys.executable,
            str(REPO / "bench" / "load.py"),
            f"--participants={N_PARTICIPANTS}",
            f"--db={kind}",
            "--think-scale=0.02",
            "--ramp-s=3",
            "--max-duration-s=420",
            f"--out={out}",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    # 0: verified and fast enough; 2: verified, only the p99 target missed (a loaded CI machine); 1: a failure
    assert run.returncode in (0, 2), run.stdout[-4000:] + run.stderr[-4000:]
    result = json.loads(out.read_text())["results"][0]
    assert result["database"] == kind
    assert not result["failures"], result["failures"]
    states = result["participants"]
    assert set(states) <= {"completed", "abandoned"} and sum(states.values()) == N_PARTICIPANTS, states
    assert states.get("completed", 0) >= N_PARTICIPANTS * 3 // 4, states
    # the run exercised what it claims to: resubmissions, double clicks, reloads and second tabs
    behaviour = result["behaviour"]
    for name in ("duplicates", "double_clicks", "reloads", "second_tabs"):
        assert behaviour[name] > 0, behaviour
    v = result["verification"]
    assert v["passed"], {name: ok for name, ok in v["checks"].items() if not ok} | v["examples"]
    assert v["lost"] == 0 and v["duplicated"] == 0
    assert v["confirmed_answers"] == v["stored_answers"] >= 135 * states["completed"]
    assert v["participants_in_db"] == N_PARTICIPANTS
    assert max(v["live_per_list"]) - min(v["live_per_list"]) <= 1
    submit = result["client_latency"]["POST /p/trial/<i>"]
    assert submit["n"] >= 15 * states["completed"] and submit["failed_attempts"] == 0
