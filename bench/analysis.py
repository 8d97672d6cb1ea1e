"""Benchmark of the analysis: the paper's design at 10,000 participants (pingouin and numpy side by side),
and GENEA 2020's slider study (125 participants x 10 pages x 8 conditions) through the whole report.

Run from the repository root: `python -m bench.analysis [--participants 10000] [--repeats 3]`;
prints a table and writes bench/out/analysis.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from collections.abc import Callable
from itertools import combinations
from pathlib import Path

import pingouin as pg

from analysis import stats
from analysis.document import ReportOptions, software_versions
from analysis.ratings import read_ratings, validate_ratings
from analysis.report import build_report, write_report
from analysis.results import analyse
from analysis.simulate import write_simulated_export
from analysis.simulation.pairwise import PairwiseConfig
from analysis.simulation.side_by_side import SimulationConfig, simulate_study
from analysis.simulation.sliders import SliderConfig
from analysis.stats.core import means_long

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


def whole_report_s(config: SliderConfig | PairwiseConfig, repeats: int) -> float:
    """Seconds from the export CSV on disk to the written report (read, check, statistics, figure, files)."""
    with tempfile.TemporaryDirectory() as tmp:
        csv, _, _ = write_simulated_export(config, Path(tmp) / "ratings.csv")

        def report() -> None:
            write_report(build_report(read_ratings(csv), ReportOptions()), Path(tmp) / "report")

        report()  # imports and first-call costs (matplotlib's fonts) out of the timing
        return best_of(report, repeats)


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
    pg_long = means_long(long_means)  # the long table analysis.stats hands to pingouin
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
    sliders = SliderConfig()  # GENEA 2020: 125 participants x 10 pages x 8 conditions
    timings["sliders 125 x 10 pages x 8 conditions, whole report"] = whole_report_s(sliders, args.repeats)
    pairwise = PairwiseConfig()
    timings["pairwise 40 x 5 conditions x 2 repeats, whole report (1000 bootstraps)"] = whole_report_s(
        pairwise, args.repeats
    )
    slider_s = timings["sliders 125 x 10 pages x 8 conditions, whole report"]
    slider_verdict = "within" if slider_s < BUDGET_S else "OVER"
    print(
        f"slider study (GENEA 2020's size), CSV to written report: {slider_s:.2f} s, {slider_verdict} the "
        f"{BUDGET_S:.0f} s budget; pairwise study: "
        f"{timings['pairwise 40 x 5 conditions x 2 repeats, whole report (1000 bootstraps)']:.2f} s"
    )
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
    return 0 if full < BUDGET_S and slider_s < BUDGET_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
