"""The report command: ratings export (CSV or study database) in, statistics report directory out.

`python analysis/report.py ratings.csv -o report/`, `python -m analysis report ...` or `--db URL`; the one
implementation of both (analysis.cli runs it). The export's data dictionary (or --protocol) picks the
analysis: side-by-side (analysis.results), sliders (analysis.sliders_report) or pairwise
(analysis.pairwise_report); see docs/analysis.md.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import replace
from pathlib import Path

from analysis.cli import Command, add_progress_argument, progress_disable, run_command
from analysis.document import Report, ReportOptions, stack, to_html, to_markdown
from analysis.errors import AnalysisError
from analysis.figure import draw_figure
from analysis.pairwise_report import pairwise_report
from analysis.plotting import save_figure
from analysis.protocols import (
    DEFAULT_SCALES,
    PAIRWISE,
    PROTOCOLS,
    SIDE_BY_SIDE,
    SLIDERS,
    Design,
    dictionary_path,
    for_protocol,
    read_dictionary,
)
from analysis.ratings import Ratings, read_ratings, read_ratings_db
from analysis.render import report_blocks
from analysis.results import StudyResults, analyse, to_json_dict
from analysis.sliders_report import sliders_report
from analysis.stats import ENGINES

log = logging.getLogger("analysis.report")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "ratings", nargs="?", type=Path, help="ratings CSV written by `flask --app study export`"
    )
    source.add_argument(
        "--db", metavar="URL", help="SQLAlchemy URL of the study database (reads its ratings_export view)"
    )
    parser.add_argument(
        "-o", "--out", type=Path, required=True, help="directory for the report (created if absent)"
    )
    parser.add_argument(
        "--dictionary",
        type=Path,
        help="the export's data dictionary (default: RATINGS.dictionary.json beside the CSV, if there)",
    )
    parser.add_argument(
        "--protocol", choices=PROTOCOLS, help="analyse as this protocol (overrides the dictionary's)"
    )
    parser.add_argument(
        "--conditions",
        help="comma-separated conditions in analysis order (default: the dictionary's, else "
        "original,predicted,mismatched for side-by-side and the data's own for the other protocols)",
    )
    parser.add_argument(
        "--alpha",
        type=float,
        help="sliders and pairwise: the test level (default 0.01 sliders, 0.05 pairwise)",
    )
    parser.add_argument(
        "--engine", choices=ENGINES, default="pingouin", help="RM ANOVA / paired t implementation"
    )
    parser.add_argument(
        "--ordinal",
        action="store_true",
        help="also fit the model: cumulative-link (side-by-side) or beta regression (sliders); slow",
    )
    parser.add_argument("--bootstrap", type=int, default=1000, help="pairwise: bootstrap replicates (1000)")
    parser.add_argument("--seed", type=int, default=0, help="pairwise: the bootstrap's seed (0)")
    add_progress_argument(parser)


def resolve_design(*, dictionary: Path | None, protocol: str | None, csv: Path | None) -> Design:
    """The dictionary (named, or beside the CSV), with --protocol overriding its protocol; else defaults."""
    if dictionary is None and csv is not None and dictionary_path(csv).is_file():
        dictionary = dictionary_path(csv)
    if dictionary is None:
        return for_protocol(protocol) if protocol else Design()
    design = read_dictionary(dictionary)
    if protocol is None or protocol == design.protocol:
        return design
    return replace(
        design,
        protocol=protocol,
        scale=DEFAULT_SCALES[protocol],
        source=f"{design.source}, --protocol {protocol}",
    )


def sidebyside_report(ratings: Ratings, options: ReportOptions) -> Report:
    """The paper's design: analysis.results' tables, analysis.render's blocks, analysis.figure's figure."""
    if options.alpha is not None:
        raise AnalysisError(
            "--alpha applies to slider and pairwise studies; a side-by-side report gives p values"
        )
    results: StudyResults = analyse(
        ratings, engine=options.engine, ordinal=options.ordinal, disable_progress=options.disable_progress
    )
    return Report(
        results=to_json_dict(results),
        tables=stack({q: qr.tables() for q, qr in results.questions.items()}),
        blocks=lambda figure: report_blocks(results, figure=figure),
        figure=lambda: draw_figure(results),
    )


REPORTS = {SIDE_BY_SIDE: sidebyside_report, SLIDERS: sliders_report, PAIRWISE: pairwise_report}


def write_report(report: Report, out_dir: Path) -> dict[str, Path]:
    """Write report.md, report.html, figure.png (200 dpi), figure.svg, results.json and tables/*.csv."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"figure.png": out_dir / "figure.png", "figure.svg": out_dir / "figure.svg"}
    save_figure(report.figure(), paths["figure.png"], paths["figure.svg"])
    blocks = report.blocks(paths["figure.png"].name)
    for name, text in (("report.md", to_markdown(blocks)), ("report.html", to_html(blocks))):
        paths[name] = out_dir / name
        paths[name].write_text(text, encoding="utf-8")
    paths["results.json"] = out_dir / "results.json"
    paths["results.json"].write_text(json.dumps(report.results, indent=2, allow_nan=False) + "\n")
    tables_dir = out_dir / "tables"
    tables_dir.mkdir(exist_ok=True)
    for name, table in report.tables.items():
        paths[f"tables/{name}.csv"] = tables_dir / f"{name}.csv"
        table.to_csv(paths[f"tables/{name}.csv"], index=False)
    return paths


def build_report(ratings: Ratings, options: ReportOptions) -> Report:
    return REPORTS[ratings.protocol](ratings, options)


def run(args: argparse.Namespace) -> None:
    """Read and check the export, analyse every question, write the report; errors leave no report."""
    conditions = tuple(c.strip() for c in args.conditions.split(",")) if args.conditions else None
    design = resolve_design(dictionary=args.dictionary, protocol=args.protocol, csv=args.ratings)
    if args.db:
        ratings = read_ratings_db(args.db, conditions=conditions, design=design)
    else:
        ratings = read_ratings(args.ratings, conditions=conditions, design=design)
    if args.alpha is not None and not 0 < args.alpha < 1:
        raise AnalysisError(f"--alpha must be between 0 and 1, got {args.alpha}")
    if args.bootstrap < 1:
        raise AnalysisError(f"--bootstrap must be at least 1, got {args.bootstrap}")
    options = ReportOptions(
        engine=args.engine,
        ordinal=args.ordinal,
        alpha=args.alpha,
        n_bootstrap=args.bootstrap,
        seed=args.seed,
        disable_progress=progress_disable(args),
    )
    paths = write_report(build_report(ratings, options), args.out)
    log.info(
        "%s study: %d participants analysed, %d excluded (%d rows); report in %s",
        ratings.protocol,
        ratings.n_participants,
        len(ratings.excluded_participants),
        ratings.n_rows_excluded,
        paths["report.md"].parent,
    )


COMMAND = Command(
    name="report",
    help="statistics report of a ratings export (CSV or the study database)",
    add_arguments=add_arguments,
    run=run,
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="analysis/report.py")


if __name__ == "__main__":
    sys.exit(main())
