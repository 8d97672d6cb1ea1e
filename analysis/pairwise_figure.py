"""The pairwise study's figure: per question, the conditions' strengths with intervals, the win-rate matrix.

Drawn from analysis.pairwise_report's tables; analysis/report.py saves it as figure.png and figure.svg.
"""

from __future__ import annotations

import numpy as np

from analysis.plotting import PALETTE, REFERENCE_COLOUR, plt
from analysis.preference import PairwiseQuestion
from analysis.ratings import Ratings


def _strength_panel(ax, ratings: Ratings, pq: PairwiseQuestion) -> list[str]:
    table = pq.strengths.sort_values("worth", ascending=False).reset_index(drop=True)
    y = np.arange(len(table))[::-1]
    colours = [REFERENCE_COLOUR if c in ratings.references else PALETTE[0] for c in table["condition"]]
    ax.errorbar(
        table["worth"],
        y,
        xerr=[table["worth"] - table["worth_ci_low"], table["worth_ci_high"] - table["worth"]],
        fmt="none",
        ecolor="black",
        elinewidth=1,
        capsize=3,
    )
    ax.scatter(table["worth"], y, c=colours, s=40, zorder=3, edgecolors="black", linewidths=0.5)
    ax.axvline(1 / len(table), color="grey", lw=0.8, ls="--")
    ax.set_yticks(y, table["condition"])
    ax.set_xlim(0, min(1.0, float(table["worth_ci_high"].max()) * 1.15 + 0.02))
    ax.set_xlabel("worth (Bradley-Terry share; dashed: all equal)")
    ax.set_title(f"{pq.question}: strengths, bootstrap CI", fontsize=9)
    ax.spines[["top", "right"]].set_visible(False)
    return list(table["condition"])


def _matrix_panel(ax, pq: PairwiseQuestion, order: list[str]) -> None:
    index = [list(pq.conditions).index(c) for c in order]
    rate = pq.win_rate[np.ix_(index, index)]
    image = ax.imshow(np.ma.masked_invalid(rate), cmap="RdBu", vmin=0, vmax=1)
    for (r, c), value in np.ndenumerate(rate):
        if np.isfinite(value):
            ax.text(c, r, f"{value:.2f}", ha="center", va="center", fontsize=7,
                    color="white" if abs(value - 0.5) > 0.3 else "black")  # fmt: skip
    ax.set_xticks(range(len(order)), order, rotation=90, fontsize=8)
    ax.set_yticks(range(len(order)), order, fontsize=8)
    ax.set_title("share of comparisons the row won (ties half)", fontsize=9)
    plt.colorbar(image, ax=ax, shrink=0.8)


def draw_pairwise_figure(ratings: Ratings, questions: dict[str, PairwiseQuestion]) -> plt.Figure:
    """One row per question: strengths (worth with bootstrap CI), then the win-rate matrix."""
    k = max(len(pq.conditions) for pq in questions.values())
    fig, axes = plt.subplots(
        len(questions),
        2,
        figsize=(3.5 + 0.9 * k, 0.6 + (1.2 + 0.45 * k) * len(questions)),
        layout="constrained",
        squeeze=False,
    )
    for (strength_ax, matrix_ax), pq in zip(axes, questions.values(), strict=True):
        order = _strength_panel(strength_ax, ratings, pq)
        _matrix_panel(matrix_ax, pq, order)
    fig.suptitle(f"n = {ratings.n_participants} participants", fontsize=8)
    return fig
