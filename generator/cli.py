"""The command line of the generator, `python -m generator COMMAND ...` (generator/__main__.py runs `main`).

One convention for every command: inputs are positional, what it writes is `-o/--out`, a model is
`--checkpoint`; long commands take `--no-progress` (bars are drawn only on a terminal anyway). Log lines go to
stderr as INFO in one format. Exit status: 0 done; 1 the input is unusable (`error: MESSAGE` on stderr, no
traceback) or, for dataset-info and check-stimuli, problems were found; 2 a usage error (argparse); 130
interrupted. Each command lives in the module that owns it, as `add_<command>_arguments(parser)` and
`run_<command>(args) -> int` (dashes become underscores).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from tqdm.contrib.logging import logging_redirect_tqdm

from generator.errors import InputError

# command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo-corpus": ("generator.democorpus", "write the deterministic synthetic demo dataset"),
    "segment": ("generator.segment", "cut long recordings into utterances at pauses"),
    "dataset-info": ("generator.dataset_info", "summarise a dataset folder and its problems"),
    "train": ("generator.train", "train the BiLSTM or simple-RNN model on a dataset"),
    "generate": ("generator.infer", "generate a BVH from a speech WAV with a checkpoint"),
    "evaluate": ("generator.evaluate", "objective metrics of checkpoints on held-out utterances"),
    "evaluate-systems": ("generator.evaluate_systems", "numerical metrics of any systems' BVH folders"),
    "stimuli": ("generator.stimuli", "write the study's stimuli and manifest"),
    "check-stimuli": ("generator.manifest", "re-verify a stimulus folder against its manifest"),
    "render": ("generator.render", "render stimuli or trials to video as participants see them"),
    "spoken-checks": ("generator.spoken_checks", "write the study's spoken sound and attention checks"),
}

# errors that mean "this input cannot be used", reported in one line: ours, and the file system's about paths
INPUT_ERRORS = (
    InputError,
    FileNotFoundError,
    FileExistsError,
    NotADirectoryError,
    IsADirectoryError,
    PermissionError,
)


class _StderrHandler(logging.StreamHandler):
    """A handler on whatever sys.stderr is when a record is written (a redirected stderr gets the lines)."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:  # StreamHandler.__init__ sets it; the property always reads sys.stderr
        pass


class _Formatter(logging.Formatter):
    """INFO lines as they are; warnings and errors prefixed like the `error:` line of a failed command."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return text if record.levelno < logging.WARNING else f"{record.levelname.lower()}: {text}"


def configure_logging() -> None:
    """INFO and above of every generator module to stderr, once however often the CLI runs in one process."""
    logger = logging.getLogger("generator")
    logger.setLevel(logging.INFO)
    if not any(isinstance(h, _StderrHandler) for h in logger.handlers):
        handler = _StderrHandler()
        handler.setFormatter(_Formatter("%(message)s"))
        logger.addHandler(handler)


def _usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: python -m generator COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "python -m generator COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (see the module docstring). argparse exits 2 on bad usage."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in {"-h", "--help"}:
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, help_ = COMMANDS[name]
    # only the chosen command's module is imported: dataset-info and check-stimuli never load torch
    module = importlib.import_module(module_name)
    attr = name.replace("-", "_")
    parser = argparse.ArgumentParser(prog=f"python -m generator {name}", description=help_)
    getattr(module, f"add_{attr}_arguments")(parser)
    args = parser.parse_args(rest)
    configure_logging()
    try:
        with logging_redirect_tqdm(loggers=[logging.getLogger("generator")]):  # log lines above any bar
            return int(getattr(module, f"run_{attr}")(args) or 0)
    except INPUT_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
