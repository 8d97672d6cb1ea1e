"""The command line's one convention (generator/cli.py): every command's --help, its inputs and -o/--out, and
the exit status and one-line message of a failing call; logging and progress bars in a non-terminal log."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from generator import dataset_info
from generator.bvh import write_bvh
from generator.cli import COMMANDS, main
from generator.democorpus import DemoConfig, synthesize

REPO = Path(__file__).resolve().parents[2]

# per command: its positional inputs, whether it writes (-o/--out), whether it is long (--no-progress), and
# whether it takes a model (--checkpoint)
CONVENTION = {
    "demo-corpus": ((), True, True, False),
    "segment": (("src",), True, True, False),
    "dataset-info": (("dataset",), False, True, False),
    "train": (("dataset",), True, True, False),
    "generate": (("speech",), True, False, True),
    "evaluate": (("dataset",), True, True, True),
    "stimuli": (("dataset",), True, True, True),
    "check-stimuli": (("folder",), False, False, False),
    "spoken-checks": ((), True, False, False),
    "render": (("inputs",), True, True, False),
    "evaluate-systems": ((), True, True, False),
}


def _parser(command: str) -> argparse.ArgumentParser:
    module = importlib.import_module(COMMANDS[command][0])
    parser = argparse.ArgumentParser(prog=command)
    getattr(module, f"add_{command.replace('-', '_')}_arguments")(parser)
    return parser


def test_every_command_follows_the_convention() -> None:
    assert set(CONVENTION) == set(COMMANDS)
    for command, (inputs, writes, long, model) in CONVENTION.items():
        actions = _parser(command)._actions
        positional = tuple(a.dest for a in actions if not a.option_strings)
        options = {s for a in actions for s in a.option_strings}
        assert positional == inputs, command
        assert {"-o", "--out"} <= options if writes else not {"-o", "--out"} & options, command
        assert ("--no-progress" in options) == long, command
        assert ("--checkpoint" in options) == model, command


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_lists_the_options(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: python -m generator {command}")
    for action in _parser(command)._actions:
        for option in action.option_strings or [action.metavar or action.dest]:
            assert option in text, (command, option)


def _not_a_checkpoint(tmp_path: Path) -> Path:
    path = tmp_path / "best.pt"
    path.write_bytes(b"not a torch file")
    return path


def _not_a_demo_corpus(tmp_path: Path) -> Path:
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("keep")
    return folder


# per command: (argv after the command, the path the message must name), given tmp_path
FAILING_CALLS = {
    "demo-corpus": lambda t: (["-o", str(_not_a_demo_corpus(t)), "--n", "20"], t / "mine"),
    "segment": lambda t: ([str(t / "absent"), "-o", str(t / "out")], t / "absent"),
    "dataset-info": lambda t: ([str(t / "absent")], t / "absent"),
    "train": lambda t: ([str(t / "absent"), "-o", str(t / "run"), "--no-progress"], t / "absent"),
    "generate": lambda t: (
        [str(t / "speech.wav"), "--checkpoint", str(_not_a_checkpoint(t)), "-o", str(t / "x.bvh")],
        t / "best.pt",
    ),
    "evaluate": lambda t: (
        [str(t / "absent"), "--checkpoint", str(t / "best.pt"), "-o", str(t / "eval")],
        t / "absent" / "split.json",
    ),
    "stimuli": lambda t: (
        [str(t / "absent"), "--checkpoint", str(t / "best.pt"), "-o", str(t / "stimuli")],
        t / "absent" / "split.json",
    ),
    "check-stimuli": lambda t: ([str(t)], t / "manifest.json"),
    "spoken-checks": lambda t: (["-o", str(t / "absent")], t / "absent"),
    "render": lambda t: ([str(t / "speech.wav"), str(t / "m.bvh"), "-o", str(t / "v.mp4")], t / "speech.wav"),
    "evaluate-systems": lambda t: (
        ["--reference", str(t / "absent"), "--system", f"a={t}", "-o", str(t / "eval")],
        t / "absent",
    ),
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_failing_call_exits_1_with_one_line_naming_the_problem(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv, named = FAILING_CALLS[command](tmp_path)
    assert main([command, *argv]) == 1
    err = capsys.readouterr().err
    assert str(named) in err
    assert "Traceback" not in err
    if command != "check-stimuli":  # check-stimuli lists every problem, then a count
        assert err.startswith("error: ") and err.count("\n") == 1, err


def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main(["stimuli", "data"])  # no --checkpoint, no -o
    assert done.value.code == 2
    assert "--checkpoint" in capsys.readouterr().err
    assert main(["tran"]) == 2
    assert "unknown command 'tran'" in capsys.readouterr().err


def test_ctrl_c_exits_130(tmp_path: Path, monkeypatch, capsys: pytest.CaptureFixture[str]) -> None:
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(dataset_info, "dataset_report", interrupted)
    assert main(["dataset-info", str(tmp_path)]) == 130
    assert capsys.readouterr().err == "interrupted\n"


def test_segment_logs_what_it_did(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    audio, motion = synthesize(6.0, cfg=DemoConfig(), rng=np.random.default_rng(0))
    (tmp_path / "src").mkdir()
    sf.write(tmp_path / "src" / "take.wav", audio, 16000, subtype="PCM_16")
    write_bvh(motion.slice_frames(0, motion.n_frames - 3), tmp_path / "src" / "take.bvh")  # 0.05 s shorter
    assert main(["segment", str(tmp_path / "src"), "-o", str(tmp_path / "out"), "--no-progress"]) == 0
    assert "take: audio 6.000 s, motion 5.950 s: segmenting the first 5.950 s" in capsys.readouterr().err


def test_the_module_in_a_pipe_logs_lines_and_draws_no_bars(tmp_path: Path) -> None:
    """`python -m generator` as CI or a piped `make demo` runs it: stderr is not a terminal."""
    out = tmp_path / "corpus"
    done = subprocess.run(
        [sys.executable, "-m", "generator", "demo-corpus", "-o", str(out), "--n", "20"],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines() == [f"{out}: 20 utterances, {_minutes(out)} min"]  # no bar, no \r
    missing = subprocess.run(
        [sys.executable, "-m", "generator", "dataset-info", str(tmp_path / "absent")],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert (missing.returncode, missing.stdout) == (1, "")
    assert missing.stderr == f"error: {tmp_path / 'absent'}: not a directory\n"


def _minutes(corpus: Path) -> str:
    total_s = sum(sf.info(str(p)).duration for p in (corpus / "speech").glob("*.wav"))
    return f"{total_s / 60:.1f}"
