"""The simulated-study generator: export layout, balance, and the significance pattern it must produce."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from analysis import stats
from analysis.ratings import validate_ratings
from analysis.simulate import config_from_dict
from analysis.simulate import main as simulate_main
from analysis.simulation.common import SimulationError
from analysis.simulation.side_by_side import SimulationConfig, no_effect, simulate_study
from contracts import EXPORT_COLUMNS


def test_layout_is_the_export():
    table = simulate_study(SimulationConfig(n_participants=6, n_excluded=2))
    assert tuple(table.columns[: len(EXPORT_COLUMNS)]) == EXPORT_COLUMNS
    assert (table["other_condition"] == "").all()  # only pairwise rows name another condition
    assert (
        len(table) == 6 * 15 * 3 * 3
    )  # participants x trials x positions x questions, as docs/export.md says
    assert set(table["excluded"]) == {"true", "false"}
    assert table["rating"].between(1, 7).all()
    assert table["submitted_at"].str.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00").all()
    ratings = validate_ratings(table)
    assert ratings.excluded_participants == ("sim4", "sim5")


def test_each_condition_five_times_at_each_position():
    table = simulate_study(SimulationConfig(n_participants=4))
    one_question = table[table["question"] == "Q1"]
    counts = one_question.groupby(["participant_id", "condition", "position"]).size()
    assert (counts == 5).all() and len(counts) == 4 * 3 * 3
    # and every trial shows each condition once, each at its own position
    per_trial = one_question.groupby(["participant_id", "trial_index"])
    assert (per_trial["condition"].nunique() == 3).all() and (per_trial["position"].nunique() == 3).all()


def test_same_seed_same_study_and_another_seed_another():
    a, b = simulate_study(SimulationConfig(seed=4)), simulate_study(SimulationConfig(seed=4))
    assert a.equals(b)
    assert not a["rating"].equals(simulate_study(SimulationConfig(seed=5))["rating"])


def test_known_effects_give_the_expected_significance_pattern():
    # 20 participants x 15 trials; predicted 1 point below original, mismatched 0.5 below (seed 0)
    ratings = validate_ratings(simulate_study(SimulationConfig(n_participants=20, n_trials=15, seed=0)))
    for q in ratings.questions:
        rows = ratings.data[ratings.data["question"] == q]
        rm = stats.rm_anova(rows).iloc[0]
        assert (rm["df1"], rm["df2"]) == (2, 38)
        assert rm["p_gg"] < 0.001
        pairs = stats.pairwise_t(rows)
        assert (pairs["p_bonf"] < 0.05).all(), q
        means = stats.descriptives(rows).set_index("condition")["mean"]
        assert means.idxmin() == "predicted" and means.idxmax() == "original"
        assert stats.friedman(rows).iloc[0]["p"] < 0.001


def test_no_effect_gives_no_significant_main_effect():
    ratings = validate_ratings(
        simulate_study(no_effect(SimulationConfig(n_participants=20, n_trials=15, seed=0)))
    )
    for q in ratings.questions:
        rows = ratings.data[ratings.data["question"] == q]
        assert stats.rm_anova(rows).iloc[0]["p_gg"] > 0.05, q
        assert stats.friedman(rows).iloc[0]["p"] > 0.05, q


def test_the_between_subjects_anova_rejects_too_often_under_the_null():
    # statistics.md: 25.8 % vs 4.6 % in 4,000 simulations; 100 here, seeds 1000..1099
    config = SimulationConfig(effects=(("Q1", (0.0, 0.0, 0.0)),))
    rejections = np.zeros(2, dtype=int)
    for seed in range(1000, 1100):
        rows = validate_ratings(simulate_study(replace(config, seed=seed))).data
        rejections += [
            stats.rm_anova(rows, engine="numpy").iloc[0]["p"] < 0.05,
            stats.oneway_anova(rows).iloc[0]["p"] < 0.05,
        ]
    assert rejections[0] <= 12  # binomial(100, .05): P(X > 12) < .002
    assert rejections[1] > rejections[0]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"n_participants": 0}, r"need at least 1 participant and 1 trial, got 0 and 15"),
        ({"conditions": ("a",), "effects": (("Q1", (0.0,)),)}, r"2 to 4 conditions can be simulated, got 1"),
        ({"effects": (("Q1", (0.0, 1.0)),)}, r"effects for Q1 have 2 values, there are 3 conditions"),
        ({"effects": ()}, r"effects names no question"),
        ({"residual_sd": -1.0}, r"residual_sd must be >= 0, got -1.0"),
        ({"n_excluded": 30}, r"n_excluded 30 is not in 0..20"),
    ],
)
def test_bad_configs_are_refused(changes, message):
    with pytest.raises(SimulationError, match=message):
        SimulationConfig(**changes)


def test_two_conditions():
    config = SimulationConfig(
        n_participants=3, conditions=("original", "predicted"), effects=(("Q1", (0.0, -1.0)),)
    )
    table = simulate_study(config)
    assert set(table["position"]) == {"left", "right"}
    assert validate_ratings(table).conditions == ("original", "predicted")


def test_command_writes_the_export_and_its_config(tmp_path):
    out = tmp_path / "sim" / "ratings.csv"
    assert (
        simulate_main([str(out), "--participants", "5", "--trials", "4", "--excluded", "1", "--seed", "2"])
        == 0
    )
    config = config_from_dict(json.loads(out.with_suffix(".config.json").read_text()))
    assert config == SimulationConfig(n_participants=5, n_trials=4, n_excluded=1, seed=2)
    again = simulate_study(config)
    written = pd.read_csv(out, dtype={"excluded": str})
    assert written["rating"].tolist() == again["rating"].tolist()
    assert validate_ratings(written).excluded_participants == ("sim4",)
