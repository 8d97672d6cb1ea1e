"""The side-by-side study's statistics: one question's long ratings in, tidy DataFrames out.

Sits between analysis.ratings (validated export rows) and analysis.results (every question, every table).
Modules: core (condition order, participant means, pairs, p adjustment), descriptive, within (the
repeated-measures primary analysis), between (one-way ANOVA and pooled-SD t: the paper's analysis on the
means), nonparametric (Friedman, Wilcoxon). Functions on the means take means=participant_means(long).
"""

from analysis.stats.between import oneway_anova, pairwise_between, paper_oneway_anova, paper_pairwise_t
from analysis.stats.core import (
    CI_LEVEL,
    DEFAULT_CONDITION_ORDER,
    ENGINES,
    Engine,
    StatsError,
    bonferroni,
    holm,
    order_conditions,
    participant_means,
)
from analysis.stats.descriptive import descriptives, within_subject_ci
from analysis.stats.nonparametric import friedman, wilcoxon
from analysis.stats.within import paired_t_matrix, pairwise_t, rm_anova, rm_anova_matrix

__all__ = [
    "CI_LEVEL",
    "DEFAULT_CONDITION_ORDER",
    "ENGINES",
    "Engine",
    "StatsError",
    "bonferroni",
    "descriptives",
    "friedman",
    "holm",
    "oneway_anova",
    "order_conditions",
    "paired_t_matrix",
    "pairwise_between",
    "paper_oneway_anova",
    "paper_pairwise_t",
    "pairwise_t",
    "participant_means",
    "rm_anova",
    "rm_anova_matrix",
    "wilcoxon",
    "within_subject_ci",
]
