"""The short load run of CI: `python -m bench.load` with 50 concurrent participants against gunicorn on SQLite
and on PostgreSQL through the whole flow (the spoken sound check, every clip heard for its real length, the
in-trial and page checks), think times compressed, then its check from the database. Only what holds on any
machine is asserted (nothing lost or stored twice, every participant's answers a prefix with the checks in
place, balanced lists); speed is the bench's to measure and report, so a slow machine may cut participants
off at the run's deadline. About 2 minutes per database on 2 cores: the fixture's clips last 2-3 s.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from pg_server import skip_unless_reachable
from studyflow import DEFINITION, POSITIONS, QUESTIONS

REPO = Path(__file__).resolve().parents[2]
N_PARTICIPANTS = 50
MAX_DURATION_S = 420  # the bench stops each participant at this deadline and then verifies
MARGIN_S = 180  # starting gunicorn, the verification, the report


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_short_load_run_loses_and_duplicates_nothing(kind, tmp_path):
    if kind == "postgres":
        skip_unless_reachable()
    out = tmp_path / "load.json"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "bench.load",
            f"--participants={N_PARTICIPANTS}",
            f"--db={kind}",
            "--think-scale=0.02",
            "--ramp-s=3",
            f"--max-duration-s={MAX_DURATION_S}",
            f"--out={out}",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=MAX_DURATION_S + MARGIN_S,
    )
    # 0: verified and fast enough; 2: verified, only the p99 target missed (a loaded machine); 1: a failure
    assert run.returncode in (0, 2), run.stdout[-4000:] + run.stderr[-4000:]
    result = json.loads(out.read_text())["results"][0]
    assert result["database"] == kind
    assert not result["failures"], result["failures"]
    states = result["participants"]
    assert set(states) <= {"completed", "abandoned", "cut_off"}, states
    assert sum(states.values()) == N_PARTICIPANTS and states.get("completed", 0) >= 1, states
    # the run exercised what it claims to: resubmissions, double clicks, reloads and second tabs
    behaviour = result["behaviour"]
    for name in ("duplicates", "double_clicks", "reloads", "second_tabs"):
        assert behaviour[name] > 0, behaviour
    v = result["verification"]
    assert v["passed"], {name: ok for name, ok in v["checks"].items() if not ok} | v["examples"]
    assert v["lost"] == 0 and v["duplicated"] == 0 and v["stored_unconfirmed"] == 0
    per_page = len(POSITIONS) * len(QUESTIONS)
    completed = states["completed"]
    # a completed participant's pages: the rating trials, exported, and the in-trial checks, never exported
    assert v["confirmed_answers"] == v["stored_answers"] >= DEFINITION.n_pages * per_page * completed
    assert v["export_rows"] == v["stored_ratings"] >= DEFINITION.n_trials * per_page * completed
    assert v["attention_responses"] >= len(DEFINITION.attention_checks) * completed
    assert v["participants_in_db"] == N_PARTICIPANTS
    assert max(v["live_per_list"]) - min(v["live_per_list"]) <= 1
    # every confirmed trial was one answered submission (retries of a lost answer included)
    submit = result["client_latency"]["POST /p/trial/<i>"]
    assert submit["n"] >= v["confirmed_answers"] // per_page
