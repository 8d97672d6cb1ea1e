"""`evaluate`: one row per system on the demo corpus's held-out utterances, and its CSV / Markdown output."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from generator import evaluate as ev
from generator.checkpoint import load_checkpoint
from generator.cli import main
from generator.split import load_split

EXPECTED_COLUMNS = [
    "system", "kind", "postprocess", "euler_mse_deg2", "wrapped_euler_mse_deg2", "geodesic_deg", "ape",
    "jerk", "jerk_true", "acceleration", "acceleration_true", "speed_hellinger", "beat_consistency",
    "beat_consistency_true",
]  # fmt: skip


@pytest.fixture(scope="module")
def table(demo_run) -> pd.DataFrame:
    corpus, checkpoint = demo_run
    return ev.evaluate([checkpoint], corpus, progress=False)


def test_one_row_per_system_with_the_documented_columns(table, demo_run):
    assert list(table.columns) == EXPECTED_COLUMNS
    run_name = demo_run[1].parent.name
    assert list(table["system"]) == [run_name, run_name, "mismatched", "mean_pose", "ground_truth"]
    assert list(table["kind"]) == ["checkpoint", "checkpoint", "control", "baseline", "reference"]
    assert list(table["postprocess"]) == [
        "none (the network's output)", "paper (keyframes at 10 fps, slerp between them)", "recorded",
        "held still", "recorded",
    ]  # fmt: skip


def test_the_papers_loss_is_reported_for_the_networks_output_only(table, demo_run):
    corpus, checkpoint = demo_run
    gen = load_checkpoint(checkpoint)
    expected = ev.network_euler_mse_deg2(gen, corpus, load_split(corpus).test)
    assert table["euler_mse_deg2"].iloc[0] == pytest.approx(expected) and expected > 0
    assert table["euler_mse_deg2"].iloc[1:].isna().all()
    # the raw output is rougher than the paper's keyframes + slerp, which removes frame-to-frame jitter
    raw, smooth = table.iloc[0], table.iloc[1]
    assert smooth["jerk"] < raw["jerk"]
    assert (table["wrapped_euler_mse_deg2"].iloc[:4] > 0).all()


def test_the_papers_loss_is_that_of_the_test_utterances_in_training_units(demo_run):
    """network_euler_mse_deg2 is the training log's val_euler_mse_deg2 when given the validation set."""
    corpus, checkpoint = demo_run
    gen = load_checkpoint(checkpoint)
    logged = gen.info["history"][-1][3]  # train.HISTORY_COLUMNS: val_euler_mse_deg2
    assert ev.network_euler_mse_deg2(gen, corpus, gen.info["split"]["val"]) == pytest.approx(logged, rel=1e-4)


def test_ground_truth_row_has_its_own_values_and_no_comparisons(table):
    gt = table.set_index("system").loc["ground_truth"]
    for column in ("euler_mse_deg2", "wrapped_euler_mse_deg2", "geodesic_deg", "ape", "speed_hellinger"):
        assert math.isnan(gt[column])
    assert gt["jerk"] == pytest.approx(gt["jerk_true"])
    assert gt["acceleration"] == pytest.approx(gt["acceleration_true"])
    assert gt["beat_consistency"] == pytest.approx(gt["beat_consistency_true"])
    assert gt["jerk"] > 0 and 0 < gt["beat_consistency"] <= 1


def test_reference_systems_behave_as_their_definitions_say(table):
    rows = table.set_index("system")
    mean, mismatched, gt = rows.loc["mean_pose"], rows.loc["mismatched"], rows.loc["ground_truth"]
    # a pose held still has no jerk, no acceleration and no speed minima, so no beat is ever near an onset
    assert mean["jerk"] == 0 and mean["acceleration"] == 0 and mean["beat_consistency"] == 0
    # all its speeds fall in the first bin: far from the recorded speed distribution, which the donors share
    assert mean["speed_hellinger"] > 0.5
    assert mismatched["speed_hellinger"] < mean["speed_hellinger"]
    # the mismatched and mean-pose rows cover the recorded frames : their *_true columns are the truth's
    for row in (mean, mismatched):
        assert row["jerk_true"] == pytest.approx(gt["jerk"])
        assert row["acceleration_true"] == pytest.approx(gt["acceleration"])
    for column in ("wrapped_euler_mse_deg2", "geodesic_deg", "ape"):
        assert mismatched[column] > 0 and mean[column] > 0
    assert 0 < mismatched["geodesic_deg"] <= 180


def test_cli_writes_csv_markdown_and_config(table, demo_run, tmp_path, capsys, monkeypatch):
    corpus, checkpoint = demo_run
    asked = {}

    def evaluate(checkpoints, dataset_dir, *, cfg, progress):  # the module's table, computed once above
        asked.update(checkpoints=checkpoints, dataset_dir=dataset_dir, cfg=cfg, progress=progress)
        return table

    monkeypatch.setattr(ev, "evaluate", evaluate)
    out = tmp_path / "eval"
    assert (
        main(["evaluate", str(corpus), "--checkpoint", str(checkpoint), "-o", str(out), "--no-progress"]) == 0
    )
    written = pd.read_csv(out / "metrics.csv")
    assert list(written.columns) == EXPECTED_COLUMNS and len(written) == 5
    markdown = (out / "metrics.md").read_text()
    assert markdown.splitlines()[2] == "| " + " | ".join(EXPECTED_COLUMNS) + " |"
    assert "| ground_truth | reference | recorded |  |  |  |  |" in markdown
    assert "euler_mse_deg2: the paper's loss (Table 1" in markdown
    assert "speed_hellinger: 50 equal bins" in markdown
    assert asked == {
        "checkpoints": [checkpoint],
        "dataset_dir": corpus,
        "cfg": ev.EvalConfig(),
        "progress": False,
    }
    assert json.loads((out / "evaluate.json").read_text())["config"]["speed_bins"] == 50
    assert "mean_pose" in capsys.readouterr().out


def test_cli_reports_a_missing_checkpoint(demo_run, tmp_path, capsys):
    corpus, _ = demo_run
    missing = tmp_path / "nope" / "best.pt"
    assert main(["evaluate", str(corpus), "--checkpoint", str(missing), "-o", str(tmp_path / "o")]) == 1
    assert f"{missing}: no such checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_markdown_table_formats_numbers_and_blanks():
    frame = pd.DataFrame({"system": ["a", "b"], "kind": ["x", "y"], "v": [1.23456, np.nan]})
    text = ev.to_markdown(frame, title="T", notes=["n1"])
    assert text.splitlines() == ["# T", "", "| system | kind | v |", "|---|---|---:|", "| a | x | 1.235 |",
                                 "| b | y |  |", "", "- n1"]  # fmt: skip


def test_config_validation():
    with pytest.raises(ev.EvaluateError, match="postprocess"):
        ev.EvalConfig(postprocess="blur")
    with pytest.raises(ev.EvaluateError, match="speed_bins"):
        ev.EvalConfig(speed_bins=1)
    with pytest.raises(ev.EvaluateError, match="keyframe_fps must be > 0"):
        ev.EvalConfig(keyframe_fps=0.0)


def test_audio_onsets_are_the_attacks_of_syllable_like_bursts():
    sr = 16000
    t = np.arange(2 * sr) / sr
    audio = np.random.default_rng(0).normal(scale=1e-4, size=t.size)
    for start in (0.5, 1.0, 1.5):  # a sharp attack, then a 40 ms decay, as a syllable
        on = t >= start
        audio[on] += 0.5 * np.exp(-(t[on] - start) / 0.04) * np.sin(2 * np.pi * 220 * t[on])
    onsets = ev.audio_onset_times_s(audio.astype(np.float32), sr=sr)
    np.testing.assert_allclose(onsets, [0.5, 1.0, 1.5], atol=0.02)


def test_system_names_come_from_run_folders(tmp_path):
    paths = [tmp_path / "bilstm" / "best.pt", tmp_path / "rnn" / "best.pt", tmp_path / "rnn" / "last.pt"]
    assert ev._system_names(paths) == ["bilstm", "rnn/best", "rnn/last"]
