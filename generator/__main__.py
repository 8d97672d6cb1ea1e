"""Command line of the generator: `python -m generator COMMAND ...`.

Each command lives in the module that owns it, as a pair of functions `add_<command>_arguments(parser)` and
`run_<command>(args) -> int` (dashes become underscores). Only the chosen command's module is imported, so a
data command does not pay for importing torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo-corpus": ("generator.democorpus", "write the deterministic synthetic demo dataset"),
    "segment": ("generator.segment", "cut long recordings into utterances at pauses"),
    "dataset-info": ("generator.dataset", "summarise a dataset folder and its problems"),
    "train": ("generator.train", "train the BiLSTM or simple-RNN model on a dataset"),
    "generate": ("generator.infer", "generate a BVH from a speech WAV with a checkpoint"),
    "evaluate": ("generator.evaluate", "objective metrics of checkpoints on held-out utterances"),
    "stimuli": ("generator.stimuli", "write the study's stimuli and manifest"),
    "check-stimuli": ("generator.stimuli", "re-verify a stimulus folder against its manifest"),
}


def _usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: python -m generator COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "python -m generator COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in {"-h", "--help"}:
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, help_ = COMMANDS[name]
    module = importlib.import_module(module_name)
    attr = name.replace("-", "_")
    parser = argparse.ArgumentParser(prog=f"python -m generator {name}", description=help_)
    getattr(module, f"add_{attr}_arguments")(parser)
    args = parser.parse_args(rest)
    return int(getattr(module, f"run_{attr}")(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
