"""The three packages meeting through their files: the generator's stimuli and manifest are loaded by the
study app, participants answer, the export feeds analysis/report.py, and the report finds their effect."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from sqlalchemy import select
from studyflow import POSITIONS, QUESTIONS, Walker

from study.db import get_session
from study.export import export_csv
from study.models import Participant, Trial
from study.testing import make_app

# the ratings the simulated participants give: original > mismatched > predicted, as in the paper
MEAN_RATING = {"original": 5.5, "mismatched": 4.0, "predicted": 2.5}
N_PARTICIPANTS = 12


def _conditions_by_trial(app, public_id: str) -> dict[int, dict[str, str]]:
    """trial_index -> position -> condition, as the study stored them for this participant."""
    with app.app_context():
        s = get_session()
        participant = s.scalars(select(Participant).where(Participant.public_id == public_id)).one()
        trials = s.scalars(select(Trial).where(Trial.participant_pk == participant.id)).all()
        return {t.trial_index: {slot.position: slot.stimulus.condition for slot in t.slots} for t in trials}


@pytest.mark.slow  # stimulus_set trains a small model first (tests/conftest.py)
def test_generated_stimuli_run_through_the_study_into_the_report(stimulus_set, demo_stimuli, tmp_path):
    manifest = stimulus_set[1]
    # the generator's folder with the checks' clips beside it; load-stimuli re-verifies every sha256
    app = make_app(f"sqlite:///{tmp_path / 'study.db'}", demo_stimuli)
    rng = np.random.default_rng(0)
    for p in range(N_PARTICIPANTS):
        walker = Walker(app, PROLIFIC_PID=f"pid{p:03d}", STUDY_ID="s", SESSION_ID=f"sess{p}")
        walker.start()
        conditions = _conditions_by_trial(app, walker.public_id())

        def rate(index: int, conditions=conditions) -> dict:
            return {
                pos: {
                    q: int(np.clip(round(MEAN_RATING[conditions[index][pos]] + rng.normal(0, 1)), 1, 7))
                    for q in QUESTIONS
                }
                for pos in POSITIONS
            }

        assert walker.complete(answers_for=rate) == "/p/end"

    export = tmp_path / "ratings.csv"
    with app.app_context():
        export_csv(export)
    utterances = {u["utterance"] for u in manifest["utterances"]}
    rows = export.read_text(encoding="utf-8").splitlines()
    assert len(rows) == 1 + N_PARTICIPANTS * 135
    assert {line.split(",")[3] for line in rows[1:]} == utterances

    out = tmp_path / "report"
    done = subprocess.run(
        [sys.executable, "analysis/report.py", str(export), "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=app.root_path + "/..",
    )
    assert done.returncode == 0, done.stderr
    results = json.loads((out / "results.json").read_text(encoding="utf-8"))
    for q in QUESTIONS:
        rm = results["questions"][q]["rm_anova"]
        assert (rm["df1"], rm["df2"]) == (2, 2 * (N_PARTICIPANTS - 1))
        assert rm["p_gg"] < 0.001
        means = {row["condition"]: row["mean"] for row in results["questions"][q]["descriptives"]}
        assert means["original"] > means["mismatched"] > means["predicted"]
