"""Reading the ratings export: its contract (docs/export.md), clear errors on bad input, exclusions."""

from __future__ import annotations

import uuid
from pathlib import Path

import pandas as pd
import pytest
from pg_server import ADMIN_DSN, skip_unless_reachable
from sqlalchemy import create_engine, text

from analysis.ratings import RatingsError, read_ratings, read_ratings_db, validate_ratings
from analysis.simulation.side_by_side import SimulationConfig, simulate_study
from contracts import EXPORT_COLUMNS

SMALL = SimulationConfig(n_participants=4, n_trials=3, n_excluded=1, seed=5)


@pytest.fixture
def export() -> pd.DataFrame:
    return simulate_study(SMALL)


def _write(table: pd.DataFrame, path: Path) -> Path:
    table.to_csv(path, index=False)
    return path


def test_reads_a_csv_and_applies_the_exclusions(export, tmp_path):
    ratings = read_ratings(_write(export, tmp_path / "ratings.csv"))
    assert ratings.n_rows == 4 * 3 * 3 * 3
    assert ratings.excluded_participants == ("sim3",)
    assert ratings.n_rows_excluded == 27
    assert ratings.participants == ("sim0", "sim1", "sim2")
    assert set(ratings.data["participant_id"]) == {"sim0", "sim1", "sim2"}
    assert ratings.conditions == ("original", "predicted", "mismatched")
    assert ratings.questions == ("Q1", "Q2", "Q3")
    assert list(ratings.data["condition"].cat.categories) == list(ratings.conditions)
    assert ratings.data["condition"].cat.ordered
    assert ratings.data["rating"].between(1, 7).all()


def test_extra_columns_are_ignored_and_column_order_does_not_matter(export, tmp_path):
    shuffled = export[list(reversed(EXPORT_COLUMNS))].assign(comment="x")
    ratings = read_ratings(_write(shuffled, tmp_path / "r.csv"))
    assert ratings.n_participants == 3


def test_condition_order_is_the_default_whatever_order_the_rows_come_in(export, tmp_path):
    flipped = export.iloc[::-1]
    assert read_ratings(_write(flipped, tmp_path / "r.csv")).conditions == (
        "original",
        "predicted",
        "mismatched",
    )


def test_declared_conditions_allow_other_studies_and_set_the_order(export, tmp_path):
    renamed = export.assign(condition=export["condition"].map({"original": "human", "predicted": "lstm",
                                                               "mismatched": "random"}))  # fmt: skip
    path = _write(renamed, tmp_path / "r.csv")
    with pytest.raises(
        RatingsError, match=r"condition 'human' is not one of original, predicted, mismatched"
    ):
        read_ratings(path)
    ratings = read_ratings(path, conditions=("random", "human", "lstm"))
    assert ratings.conditions == ("random", "human", "lstm")


def test_two_conditions_are_enough(export, tmp_path):
    two = export[export["condition"] != "mismatched"]
    assert read_ratings(_write(two, tmp_path / "r.csv")).conditions == ("original", "predicted")


def _bad(export: pd.DataFrame, row: int, column: str, value: object) -> pd.DataFrame:
    bad = export.astype({column: object}).copy()
    bad.loc[row, column] = value
    return bad


# row 10 of the table is line 12 of the CSV (header on line 1, rows counted from 0)
@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("rating", 8, r"r\.csv:12: rating outside 1\.\.7: '8'"),
        ("rating", 0, r"r\.csv:12: rating outside 1\.\.7: '0'"),
        ("rating", 3.5, r"r\.csv:12: rating is not an integer: '3\.5'"),
        ("rating", "good", r"r\.csv:12: rating is not an integer: 'good'"),
        ("rating", "", r"r\.csv:12: rating is not an integer: ''"),
        ("trial_index", "x", r"r\.csv:12: trial_index is not an integer: 'x'"),
        (
            "position",
            "top",
            r"r\.csv:12: position 'top' is not one of left, centre-left, centre, centre-right, right",
        ),
        (
            "condition",
            "baseline",
            r"r\.csv:12: condition 'baseline' is not one of original, predicted, mismatched",
        ),
        ("excluded", "maybe", r"r\.csv:12: excluded is not true or false: 'maybe'"),
        ("participant_id", "", r"r\.csv:12: participant_id is empty"),
        ("question", "", r"r\.csv:12: question is empty"),
    ],
)
def test_bad_values_name_the_line_and_the_value(export, tmp_path, column, value, message):
    path = _write(_bad(export, 10, column, value), tmp_path / "r.csv")
    with pytest.raises(RatingsError, match=message):
        read_ratings(path)


def test_the_error_counts_all_bad_rows(export, tmp_path):
    bad = export.copy()
    bad.loc[[3, 5, 9], "rating"] = 9
    with pytest.raises(RatingsError, match=r"r\.csv:5: rating outside 1\.\.7: '9'; 3 of 108 rows"):
        read_ratings(_write(bad, tmp_path / "r.csv"))


def test_missing_columns_are_named(export, tmp_path):
    path = _write(export.drop(columns=["rating", "excluded"]), tmp_path / "r.csv")
    with pytest.raises(
        RatingsError, match=r"r\.csv: missing columns rating, excluded; the export has participant_id"
    ):
        read_ratings(path)


def test_a_participant_missing_a_condition_is_named(export, tmp_path):
    hole = export[~((export["participant_id"] == "sim1") & (export["condition"] == "mismatched")
                    & (export["question"] == "Q2"))]  # fmt: skip
    with pytest.raises(
        RatingsError, match=r"participant sim1 has no rating of condition mismatched on question Q2"
    ):
        read_ratings(_write(hole, tmp_path / "r.csv"))


def test_an_excluded_participant_may_be_incomplete(export, tmp_path):
    partial = export[~((export["participant_id"] == "sim3") & (export["condition"] == "original"))]
    assert read_ratings(_write(partial, tmp_path / "r.csv")).excluded_participants == ("sim3",)


def test_a_duplicate_answer_is_an_error(export, tmp_path):
    doubled = pd.concat([export, export.iloc[[7]]], ignore_index=True)
    with pytest.raises(RatingsError, match=r"r\.csv:110: participant sim0 answered .* twice"):
        read_ratings(_write(doubled, tmp_path / "r.csv"))


def test_exclusion_is_per_participant(export, tmp_path):
    mixed = _bad(export, 2, "excluded", "true")
    with pytest.raises(
        RatingsError, match=r"r\.csv:4: participant sim0 is marked excluded here but not at .*r\.csv:2"
    ):
        read_ratings(_write(mixed, tmp_path / "r.csv"))


def test_everyone_excluded_is_an_error(export, tmp_path):
    with pytest.raises(RatingsError, match=r"all 4 participants are excluded"):
        read_ratings(_write(export.assign(excluded="true"), tmp_path / "r.csv"))


def test_one_condition_is_an_error(export, tmp_path):
    one = export[export["condition"] == "original"]
    with pytest.raises(
        RatingsError, match=r"rated 1 condition\(s\) \(original\); comparing conditions needs at least 2"
    ):
        read_ratings(_write(one, tmp_path / "r.csv"))


def test_files_that_are_not_exports(tmp_path):
    with pytest.raises(RatingsError, match=r"nope\.csv: no such file"):
        read_ratings(tmp_path / "nope.csv")
    empty = tmp_path / "empty.csv"
    empty.write_text(",".join(EXPORT_COLUMNS) + "\n")
    with pytest.raises(RatingsError, match=r"empty\.csv: the export has a header but no rows"):
        read_ratings(empty)
    latin = tmp_path / "latin.csv"
    latin.write_bytes(b"participant_id\n\xe9\xff\n")
    with pytest.raises(RatingsError, match=r"latin\.csv: not a readable UTF-8 CSV"):
        read_ratings(latin)


def test_validate_accepts_the_database_types(export):
    # a database view gives integers and booleans rather than text
    typed = export.assign(excluded=export["excluded"] == "true", rating=export["rating"].astype("int64"))
    ratings = validate_ratings(typed, source="db")
    assert ratings.excluded_participants == ("sim3",)
    with pytest.raises(RatingsError, match=r"db: row 11: rating outside 1\.\.7: '8'"):
        validate_ratings(_bad(typed, 10, "rating", 8), source="db")


def test_reads_the_study_database_view(export, tmp_path):
    url = f"sqlite:///{tmp_path / 'study.db'}"
    engine = create_engine(url)
    typed = export.assign(excluded=(export["excluded"] == "true").astype(int))
    typed.to_sql("answers", engine, index=False)
    with engine.begin() as conn:
        conn.execute(text("CREATE VIEW ratings_export AS SELECT * FROM answers"))
    engine.dispose()
    ratings = read_ratings_db(url)
    assert ratings.n_rows == len(export)
    assert ratings.excluded_participants == ("sim3",)
    assert "view ratings_export" in ratings.source


def test_a_database_without_the_view_is_a_clear_error(tmp_path):
    with pytest.raises(RatingsError, match=r"cannot read view ratings_export"):
        read_ratings_db(f"sqlite:///{tmp_path / 'empty.db'}")


@pytest.mark.postgres
def test_reads_the_view_from_postgresql(export):
    psycopg = pytest.importorskip("psycopg")
    skip_unless_reachable()
    conn = psycopg.connect(ADMIN_DSN, autocommit=True, connect_timeout=3)
    name = f"analysis_test_{uuid.uuid4().hex[:10]}"
    conn.execute(f"CREATE DATABASE {name}")
    url = f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    try:
        engine = create_engine(url)
        # the study's view gives excluded as 'true' / 'false' text and the numbers as integers
        export.astype({"list_id": int, "trial_index": int, "rating": int}).to_sql(
            "answers", engine, index=False
        )
        with engine.begin() as c:
            c.execute(text("CREATE VIEW ratings_export AS SELECT * FROM answers"))
        engine.dispose()
        ratings = read_ratings_db(url)
        assert ratings.n_rows == len(export)
        assert ratings.excluded_participants == ("sim3",)
        assert ratings.conditions == ("original", "predicted", "mismatched")
    finally:
        conn.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")
        conn.close()
