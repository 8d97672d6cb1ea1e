"""The figure: one bar per condition and question, error bars, and a bracket only for a significant pair."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from analysis.figure import draw_figure, stars
from analysis.ratings import validate_ratings
from analysis.results import analyse
from analysis.simulation.side_by_side import SimulationConfig, no_effect, simulate_study


def _brackets(ax) -> list:
    # a bracket is the one 4-point line; the error bars are a LineCollection, not lines
    return [line for line in ax.get_lines() if len(line.get_xdata()) == 4]


@pytest.mark.parametrize(
    ("config", "expected"), [(SimulationConfig(seed=0), 9), (no_effect(SimulationConfig(seed=0)), 0)]
)
def test_brackets_mark_the_significant_pairs(config, expected):
    results = analyse(validate_ratings(simulate_study(config)), engine="numpy")
    fig = draw_figure(results)
    ax = fig.axes[0]
    significant = sum(int((qr.pairwise_t["p_bonf"] < 0.05).sum()) for qr in results.questions.values())
    assert significant == expected
    assert len(_brackets(ax)) == expected
    assert sum(t.get_text() in ("*", "**", "***") for t in ax.texts) == expected
    bars = ax.patches
    assert len(bars) == 3 * 3
    heights = np.array([b.get_y() + b.get_height() for b in bars])  # bars start at the scale minimum 1
    means = np.concatenate([results.questions[q].descriptives["mean"] for q in ("Q1", "Q2", "Q3")])
    np.testing.assert_allclose(np.sort(heights), np.sort(means))
    assert [t.get_text() for t in ax.get_xticklabels()] == ["Q1", "Q2", "Q3"]
    plt.close(fig)


def test_stars():
    assert [stars(p) for p in (0.0005, 0.005, 0.03, 0.05, 0.4)] == ["***", "**", "*", "", ""]
