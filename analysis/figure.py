"""The study's figure, after the paper's figure 3: mean rating per condition per question with brackets.

Drawn from analysis.results.StudyResults; analysis/report.py writes it as figure.png and figure.svg.
"""

from __future__ import annotations

import textwrap

import numpy as np

from analysis.plotting import HATCHES, PALETTE, plt
from analysis.results import StudyResults

ERROR_BARS = "95 % within-subject CI (Cousineau-Morey) of the participant means"
BRACKETS = "Bonferroni-corrected paired t-tests on participant means"


def stars(p: float) -> str:
    """The paper's significance marks: *** p < .001, ** p < .01, * p < .05, '' otherwise."""
    if p < 0.001:
        return "***"
    if p < 0.01:
        return "**"
    if p < 0.05:
        return "*"
    return ""


def draw_figure(results: StudyResults, *, width_in: float | None = None) -> plt.Figure:
    """Grouped bars: one group per question, one bar per condition; brackets for significant pairs."""
    conditions = list(results.ratings.conditions)
    questions = list(results.questions)
    k = len(conditions)
    rating_min, rating_max = results.ratings.scale.min, results.ratings.scale.max
    bar_w = 0.8 / k
    width_in = width_in or max(5.5, 1.1 + len(questions) * (0.45 * k + 0.5))
    fig, ax = plt.subplots(figsize=(width_in, 4.6), layout="constrained")
    step = (rating_max - rating_min) * 0.055  # vertical space per bracket
    top = float(rating_max)
    for qi, q in enumerate(questions):
        qr = results.questions[q]
        desc = qr.descriptives.set_index("condition").loc[conditions]
        x = qi + (np.arange(k) - (k - 1) / 2) * bar_w  # (k,) bar centres
        mean = desc["mean"].to_numpy()
        low, high = desc["ws_ci_low"].to_numpy(), desc["ws_ci_high"].to_numpy()
        for ci, cond in enumerate(conditions):
            ax.bar(
                x[ci],
                mean[ci] - rating_min,
                bottom=rating_min,
                width=bar_w * 0.92,
                color=PALETTE[ci % len(PALETTE)],
                hatch=HATCHES[ci % len(HATCHES)],
                edgecolor="white",
                linewidth=0.6,
                label=cond if qi == 0 else None,
            )
        ax.errorbar(
            x, mean, yerr=[mean - low, high - mean], fmt="none", ecolor="black", elinewidth=1, capsize=3
        )
        level = high.max() + step * 0.6
        pairs = qr.pairwise_t.assign(
            span=lambda t: [
                abs(conditions.index(a) - conditions.index(b)) for a, b in zip(t.a, t.b, strict=True)
            ]
        )
        for row in pairs.sort_values("span").itertuples():
            mark = stars(row.p_bonf)
            if not mark:
                continue
            xa, xb = x[conditions.index(row.a)], x[conditions.index(row.b)]
            ax.plot(
                [xa, xa, xb, xb],
                [level, level + step * 0.3, level + step * 0.3, level],
                color="black",
                lw=0.9,
            )
            ax.text((xa + xb) / 2, level + step * 0.25, mark, ha="center", va="bottom", fontsize=10)
            level += step
        top = max(top, level + step * 0.3)
    ax.set_xticks(range(len(questions)), questions)
    ax.set_xlim(-0.6, len(questions) - 0.4)
    ax.set_ylim(rating_min, top)
    ax.set_yticks(range(rating_min, rating_max + 1))
    ax.set_ylabel(
        f"mean rating ({rating_min} = strongly disagree, {rating_max} = strongly agree)", fontsize=9
    )
    ax.spines[["top", "right"]].set_visible(False)
    ax.legend(frameon=False, ncols=k, loc="upper center", bbox_to_anchor=(0.5, -0.08), fontsize=9)
    n = results.ratings.n_participants
    sentences = (
        f"n = {n} participants. Error bars: {ERROR_BARS}.",
        f"Brackets: {BRACKETS}; * p < .05, ** p < .01, *** p < .001.",
    )
    # about 16 characters of 7.5 pt text per inch of width
    lines = [line for s in sentences for line in textwrap.wrap(s, width=int(width_in * 16))]
    fig.suptitle("\n".join(lines), fontsize=7.5, y=0.01, va="bottom")
    fig.get_layout_engine().set(rect=(0, 0.02 + 0.035 * len(lines), 1, 0.98 - 0.035 * len(lines)))
    return fig
