"""The analysis command: ratings export (CSV or study database) in, statistics report directory out.

`python analysis/report.py ratings.csv --out report/` or `--db URL`; see docs/analysis.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

from analysis.figure import save_figure
from analysis.ratings import RatingsError, read_ratings, read_ratings_db
from analysis.render import report_blocks, to_html, to_markdown
from analysis.results import StudyResults, analyse, to_json_dict
from analysis.stats import ENGINES, StatsError


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "ratings", nargs="?", type=Path, help="ratings CSV written by `flask --app study export`"
    )
    source.add_argument(
        "--db", metavar="URL", help="SQLAlchemy URL of the study database (reads its ratings_export view)"
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="directory for the report (created if absent)"
    )
    parser.add_argument(
        "--conditions",
        help="comma-separated conditions in analysis order (default: original,predicted,mismatched)",
    )
    parser.add_argument(
        "--engine", choices=ENGINES, default="pingouin", help="RM ANOVA / paired t implementation"
    )
    parser.add_argument("--ordinal", action="store_true", help="also fit the cumulative-link model (slow)")


def write_tables(results: StudyResults, out_dir: Path) -> list[Path]:
    """One CSV per table in out_dir/tables, the questions stacked with a leading `question` column."""
    tables_dir = out_dir / "tables"
    tables_dir.mkdir(parents=True, exist_ok=True)
    stacked: dict[str, list[pd.DataFrame]] = {}
    for q, qr in results.questions.items():
        for name, table in qr.tables().items():
            stacked.setdefault(name, []).append(table.assign(question=q)[["question", *table.columns]])
    paths = []
    for name, parts in stacked.items():
        path = tables_dir / f"{name}.csv"
        pd.concat(parts, ignore_index=True).to_csv(path, index=False)
        paths.append(path)
    return paths


def write_report(results: StudyResults, out_dir: Path) -> dict[str, Path]:
    """Write report.md, report.html, figure.png, figure.svg, results.json and tables/*.csv."""
    out_dir.mkdir(parents=True, exist_ok=True)
    png, svg = save_figure(results, out_dir)
    blocks = report_blocks(results, figure=png.name)
    paths = {"figure.png": png, "figure.svg": svg}
    for name, text in (("report.md", to_markdown(blocks)), ("report.html", to_html(blocks))):
        paths[name] = out_dir / name
        paths[name].write_text(text, encoding="utf-8")
    paths["results.json"] = out_dir / "results.json"
    paths["results.json"].write_text(json.dumps(to_json_dict(results), indent=2, allow_nan=False) + "\n")
    write_tables(results, out_dir)
    return paths


def run_report(args: argparse.Namespace) -> int:
    conditions = tuple(c.strip() for c in args.conditions.split(",")) if args.conditions else None
    try:
        if args.db:
            ratings = read_ratings_db(args.db, conditions=conditions)
        else:
            ratings = read_ratings(args.ratings, conditions=conditions)
        results = analyse(ratings, engine=args.engine, ordinal=args.ordinal, progress=True)
    except (RatingsError, StatsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    paths = write_report(results, args.out)
    excluded = len(ratings.excluded_participants)
    print(
        f"{ratings.n_participants} participants analysed, {excluded} excluded "
        f"({ratings.n_rows_excluded} rows); report in {paths['report.md'].parent}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="analysis/report.py", description=__doc__.splitlines()[0])
    add_report_arguments(parser)
    return run_report(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
