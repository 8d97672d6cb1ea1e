"""The slider study's figure in the GENEA papers' style: per question, box plots and a significance matrix.

Drawn from analysis.sliders_report's tables; analysis/report.py saves it as figure.png and figure.svg.
"""

from __future__ import annotations

import numpy as np
from matplotlib.colors import ListedColormap

from analysis.plotting import HIGHER_COLOUR, LOWER_COLOUR, NEUTRAL_COLOUR, PALETTE, REFERENCE_COLOUR, plt
from analysis.ratings import Ratings
from analysis.sliders import SliderQuestion


def figure_order(ratings: Ratings, sq: SliderQuestion) -> list[str]:
    """References first (in their order), then the systems by median, highest first: the question's
    conditions only."""
    return [*(c for c in ratings.references if c in sq.conditions), *sq.ranking]


def significance_matrix(sq: SliderQuestion, order: list[str]) -> np.ndarray:
    """(k, k): +1 where the row is rated significantly higher than the column, -1 lower, 0 not
    significant, NaN on the diagonal."""
    index = {c: i for i, c in enumerate(order)}
    matrix = np.zeros((len(order), len(order)))
    np.fill_diagonal(matrix, np.nan)
    for row in sq.wilcoxon.itertuples():
        if not row.significant:
            continue
        hi, lo = (row.a, row.b) if row.higher == row.a else (row.b, row.a)
        matrix[index[hi], index[lo]], matrix[index[lo], index[hi]] = 1.0, -1.0
    return matrix


def _box_panel(ax, ratings: Ratings, sq: SliderQuestion, order: list[str], alpha: float) -> None:
    rows = ratings.question_data(sq.question)
    summary = sq.summary.set_index("condition").loc[order]
    values = [rows.loc[rows["condition"] == c, "rating"].to_numpy() for c in order]
    intervals = [
        None if np.isnan(lo) else (lo, hi)
        for lo, hi in zip(summary["median_ci_low"], summary["median_ci_high"], strict=True)
    ]
    x = np.arange(1, len(order) + 1)
    boxes = ax.boxplot(
        values,
        positions=x,
        widths=0.6,
        notch=True,
        conf_intervals=intervals,
        patch_artist=True,
        showfliers=True,
        flierprops={"markersize": 2, "alpha": 0.4},
        medianprops={"color": "black"},
    )
    for patch, c in zip(boxes["boxes"], order, strict=True):
        patch.set_facecolor(REFERENCE_COLOUR if c in ratings.references else PALETTE[0])
        patch.set_alpha(0.85)
    ax.plot(x, summary["mean"], "D", color="white", markeredgecolor="black", markersize=4, label="mean")
    ax.set_xticks(x, order, rotation=45 if len(order) > 6 else 0)
    ax.set_ylim(ratings.scale.min - 2, ratings.scale.max + 2)
    ax.set_ylabel(f"rating ({ratings.scale.min}..{ratings.scale.max})")
    ax.set_title(f"{sq.question}: ratings (notch: median {100 * (1 - alpha):g} % CI)", fontsize=9)
    ax.spines[["top", "right"]].set_visible(False)


def _matrix_panel(ax, sq: SliderQuestion, order: list[str], alpha: float) -> None:
    matrix = significance_matrix(sq, order)
    cmap = ListedColormap([LOWER_COLOUR, NEUTRAL_COLOUR, HIGHER_COLOUR])
    cmap.set_bad(REFERENCE_COLOUR)
    ax.imshow(np.ma.masked_invalid(matrix), cmap=cmap, vmin=-1.5, vmax=1.5)
    k = len(order)
    ax.set_xticks(range(k), order, rotation=90, fontsize=8)
    ax.set_yticks(range(k), order, fontsize=8)
    ax.set_xticks(np.arange(-0.5, k), minor=True)
    ax.set_yticks(np.arange(-0.5, k), minor=True)
    ax.grid(which="minor", color="white", linewidth=1)
    ax.tick_params(which="minor", length=0)
    ax.set_title(f"row vs column (Holm, alpha = {alpha:g})", fontsize=9)


def draw_sliders_figure(
    ratings: Ratings, questions: dict[str, SliderQuestion], *, alpha: float
) -> plt.Figure:
    """One row per question: box plots sorted by median (references first), then the significance matrix."""
    k = max(len(sq.conditions) for sq in questions.values())
    fig, axes = plt.subplots(
        len(questions),
        2,
        figsize=(4.0 + 0.9 * k, 0.6 + 3.8 * len(questions)),
        layout="constrained",
        squeeze=False,
        gridspec_kw={"width_ratios": [1.6, 1.0]},
    )
    for (box_ax, matrix_ax), sq in zip(axes, questions.values(), strict=True):
        order = figure_order(ratings, sq)
        _box_panel(box_ax, ratings, sq, order, alpha)
        _matrix_panel(matrix_ax, sq, order, alpha)
    handles = [
        plt.Rectangle((0, 0), 1, 1, color=HIGHER_COLOUR, label="row rated higher"),
        plt.Rectangle((0, 0), 1, 1, color=LOWER_COLOUR, label="row rated lower"),
        plt.Rectangle((0, 0), 1, 1, color=NEUTRAL_COLOUR, label="not significant"),
    ]
    fig.legend(handles=handles, loc="outside lower right", ncols=3, frameon=False, fontsize=8)
    fig.suptitle(
        f"n = {ratings.n_participants} participants; Wilcoxon signed-rank on same-page pairs, Holm",
        fontsize=8,
    )
    return fig
