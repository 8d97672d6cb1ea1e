"""The analysis commands' one convention: --help, usage errors exit 2, input errors exit 1 in one line."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from analysis.__main__ import main as analysis_main
from analysis.cli import EXIT_INPUT_ERROR, EXIT_INTERRUPTED, EXIT_USAGE, Command, run_command
from analysis.report import main as report_main
from analysis.simulate import main as simulate_main
from analysis.simulation.side_by_side import SimulationConfig, simulate_study

REPO = Path(__file__).resolve().parents[2]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=120, check=False
    )


@pytest.mark.parametrize(
    ("entry", "options"),
    [
        (("-m", "analysis", "report"), ("--out", "--db", "--conditions", "--engine", "--no-progress")),
        (("analysis/report.py",), ("-o OUT, --out OUT", "--db", "--no-progress")),
        (("-m", "analysis", "simulate"), ("--participants", "--seed", "--no-effect")),
        (("-m", "analysis.simulate"), ("--participants", "--seed", "--no-effect")),
    ],
)
def test_help_lists_the_options(entry, options):
    done = _run(*entry, "--help")
    assert done.returncode == 0, done.stderr
    for option in options:
        assert option in done.stdout, option


def test_the_entry_point_lists_its_commands_and_refuses_others(capsys):
    assert analysis_main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "report" in out and "simulate" in out
    assert analysis_main(["reprot"]) == EXIT_USAGE
    assert "error: unknown command 'reprot'" in capsys.readouterr().err
    assert analysis_main([]) == EXIT_USAGE
    assert "error: no command given" in capsys.readouterr().err


def test_a_missing_file_is_one_line_and_exit_1_from_the_script(tmp_path):
    missing = tmp_path / "nope.csv"
    done = _run("analysis/report.py", str(missing), "-o", str(tmp_path / "out"))
    assert done.returncode == EXIT_INPUT_ERROR
    assert done.stderr.strip() == f"error: {missing}: no such file"
    assert not (tmp_path / "out").exists()


def test_a_missing_column_names_it(tmp_path, capsys):
    path = tmp_path / "r.csv"
    simulate_study(SimulationConfig(n_participants=2, n_trials=3)).drop(columns="question").to_csv(path)
    assert analysis_main(["report", str(path), "-o", str(tmp_path / "out")]) == EXIT_INPUT_ERROR
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: missing columns question;") and "Traceback" not in err
    assert report_main([str(path), "--out", str(tmp_path / "out")]) == EXIT_INPUT_ERROR
    assert "missing columns question" in capsys.readouterr().err


def test_usage_errors_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        report_main([str(tmp_path / "r.csv")])  # no --out
    assert exit_.value.code == EXIT_USAGE
    assert "-o/--out" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        simulate_main([str(tmp_path / "s.csv"), "--participants", "many"])
    assert exit_.value.code == EXIT_USAGE
    assert "--participants: invalid int value: 'many'" in capsys.readouterr().err


def test_simulate_bad_values_and_unwritable_output(tmp_path, capsys):
    assert simulate_main([str(tmp_path / "s.csv"), "--participants", "0"]) == EXIT_INPUT_ERROR
    assert "error: need at least 1 participant and 1 trial, got 0 and 15" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert analysis_main(["simulate", str(blocker / "s.csv")]) == EXIT_INPUT_ERROR
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(blocker) in err


def test_simulate_writes_through_either_entry(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert simulate_main([str(a), "--participants", "3", "--seed", "4"]) == 0
    assert analysis_main(["simulate", str(b), "--participants", "3", "--seed", "4"]) == 0
    pd.testing.assert_frame_equal(pd.read_csv(a), pd.read_csv(b))


def test_interrupt_exits_130(capsys):
    def interrupted(args: argparse.Namespace) -> None:
        raise KeyboardInterrupt

    command = Command(name="x", help="x", add_arguments=lambda parser: None, run=interrupted)
    assert run_command(command, [], prog="x") == EXIT_INTERRUPTED
    assert capsys.readouterr().err == "error: interrupted\n"


def test_a_bug_is_not_turned_into_an_input_error():
    def broken(args: argparse.Namespace) -> None:
        raise TypeError("a bug")

    command = Command(name="x", help="x", add_arguments=lambda parser: None, run=broken)
    with pytest.raises(TypeError, match="a bug"):
        run_command(command, [], prog="x")
