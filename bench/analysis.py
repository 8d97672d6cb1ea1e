"""Benchmark of the analysis: full statistics of a large simulated study, pingouin and numpy side by side.

Run from the repository root: `python -m bench.analysis [--participants 10000] [--repeats 3]`
(or `python -P bench/analysis.py`); prints a table and writes bench/out/analysis.json.
"""

from __future__ import annotations

if __name__ == "analysis":
    # `python bench/analysis.py` puts bench/ first on sys.path, so this file would stand in for the package
    raise ImportError("bench/analysis.py shadows the analysis package: run it as `python -m bench.analysis`")

import argparse
import json
import platform
import time
from collections.abc import Callable
from itertools import combinations
from pathlib import Path

import pandas as pd
import pingouin as pg

from analysis import stats
from analysis.ratings import validate_ratings
from analysis.results import analyse, software_versions
from analysis.simulate import SimulationConfig, simulate_study

BUDGET_S = 5.0
OUT = Path(__file__).resolve().parent / "out" / "analysis.json"


def best_of(fn: Callable[[], object], repeats: int) -> float:
    """Fastest of `repeats` runs in seconds (the least disturbed by other work on the machine)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=10_000)
    parser.add_argument("--trials", type=int, default=15)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--skip-slow", action="store_true", help="leave out pingouin's non-parametric pairwise path"
    )
    args = parser.parse_args(argv)

    config = SimulationConfig(n_participants=args.participants, n_trials=args.trials, seed=0)
    start = time.perf_counter()
    export = simulate_study(config)
    simulate_s = time.perf_counter() - start
    ratings = validate_ratings(export, source="simulated")
    q1 = ratings.data[ratings.data["question"] == "Q1"]
    long_means = stats.participant_means(q1)
    pg_long = long_means.reset_index().melt(id_vars="participant_id", var_name="condition", value_name="mean")
    pg_long["condition"] = pd.Categorical(
        pg_long["condition"], categories=list(long_means.columns), ordered=True
    )
    pg_long = pg_long.rename(columns={"participant_id": "subject"})
    y = long_means.to_numpy(dtype=float)  # (participants, conditions)
    stats.rm_anova(q1, engine="pingouin")  # imports and first-call costs out of the timings

    timings: dict[str, float] = {
        "validate export": best_of(lambda: validate_ratings(export, source="simulated"), args.repeats),
        "full statistics, 3 questions, engine numpy": best_of(
            lambda: analyse(ratings, engine="numpy"), args.repeats
        ),
        "full statistics, 3 questions, engine pingouin": best_of(
            lambda: analyse(ratings, engine="pingouin"), args.repeats
        ),
        "participant means (1 question)": best_of(lambda: stats.participant_means(q1), args.repeats),
        "RM ANOVA + GG + Mauchly, numpy, on the means matrix": best_of(
            lambda: stats.rm_anova_matrix(y), args.repeats
        ),
        "RM ANOVA + GG + Mauchly, pg.rm_anova(correction=True), on the means": best_of(
            lambda: pg.rm_anova(
                data=pg_long, dv="mean", within="condition", subject="subject", correction=True
            ),
            args.repeats,
        ),
        "paired t x 3, numpy, on the means matrix": best_of(
            lambda: stats.paired_t_matrix(y, list(combinations(range(y.shape[1]), 2))), args.repeats
        ),
        "paired t x 3, pg.pairwise_tests, on the means": best_of(
            lambda: pg.pairwise_tests(data=pg_long, dv="mean", within="condition", subject="subject"),
            args.repeats,
        ),
        "stats.rm_anova(engine=numpy) from long rows": best_of(
            lambda: stats.rm_anova(q1, engine="numpy"), args.repeats
        ),
        "stats.rm_anova(engine=pingouin) from long rows": best_of(
            lambda: stats.rm_anova(q1, engine="pingouin"), args.repeats
        ),
        "Wilcoxon x 3, scipy (stats.wilcoxon) from long rows": best_of(
            lambda: stats.wilcoxon(q1), args.repeats
        ),
        "Friedman, stats.friedman from long rows": best_of(lambda: stats.friedman(q1), args.repeats),
        "Friedman, pg.friedman on the means": best_of(
            lambda: pg.friedman(data=pg_long, dv="mean", within="condition", subject="subject"), args.repeats
        ),
    }
    if not args.skip_slow:
        timings["Wilcoxon x 3, pg.pairwise_tests(parametric=False) on the means"] = best_of(
            lambda: pg.pairwise_tests(
                data=pg_long, dv="mean", within="condition", subject="subject", parametric=False
            ),
            1,
        )
    width = max(map(len, timings))
    print(
        f"{args.participants} participants x {args.trials} trials x 3 conditions x 3 questions "
        f"= {len(export)} ratings (simulated in {simulate_s:.2f} s); best of {args.repeats}"
    )
    for name, seconds in timings.items():
        print(f"  {name:<{width}}  {seconds * 1000:9.1f} ms")
    full = max(timings["full statistics, 3 questions, engine numpy"],
               timings["full statistics, 3 questions, engine pingouin"])  # fmt: skip
    verdict = "within" if full < BUDGET_S else "OVER"
    print(f"full statistics: {full:.2f} s, {verdict} the {BUDGET_S:.0f} s budget")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(
        json.dumps(
            {
                "participants": args.participants,
                "trials": args.trials,
                "ratings": len(export),
                "repeats": args.repeats,
                "seconds": timings,
                "machine": {"processor": platform.processor(), "machine": platform.machine()},
                "software": software_versions(),
            },
            indent=2,
        )
        + "\n"
    )
    return 0 if full < BUDGET_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
