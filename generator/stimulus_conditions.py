"""The conditions of a stimulus set beyond the paper's three (docs/manifest.md): our other checkpoints
(`--extra NAME=CKPT`), our network untrained (`--untrained NAME`) and other systems' BVH folders (`--system
NAME=DIR`), as generator/stimuli.py takes them from its command line, in the order given, with the roles and
origins the manifest lists them under.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from contracts import MISMATCHED, NATURAL, SYSTEM
from generator.bvh import Motion
from generator.checkpoint import GestureGenerator, load_checkpoint
from generator.errors import InputError
from generator.files import sha256_file
from generator.infer import predict_for_audio
from generator.model import GestureNet
from generator.system_motion import load_system_motion

# the paper's conditions, in the order every set lists them first: (name, role)
PAPER_CONDITIONS = (("original", NATURAL), ("predicted", SYSTEM), ("mismatched", MISMATCHED))
SOURCES = ("checkpoint", "untrained", "files")  # what an extra condition is made from
# a condition name on the command line: it names files and the study definition's conditions
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,49}")


class ConditionError(InputError):
    """An extra condition that cannot be made: a bad or repeated name, a bad option."""


@dataclass(frozen=True)
class ExtraCondition:
    """One system condition beyond `predicted`: NAME made from a checkpoint, our untrained network, or a
    folder of another system's files (`path` is None for untrained)."""

    name: str
    source: str
    path: Path | None = None

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ConditionError(f"an extra condition comes from one of {SOURCES}, got {self.source!r}")
        if not _NAME.fullmatch(self.name):
            raise ConditionError(
                f"condition name {self.name!r}: letters, digits, _ . + - (starting with a letter or digit), "
                "at most 50 characters"
            )
        if (self.path is None) != (self.source == "untrained"):
            raise ConditionError(f"condition {self.name!r}: a {self.source} condition needs a path")


def check_names(extras: Sequence[ExtraCondition]) -> None:
    """Every condition name once, the paper's included."""
    taken = [name for name, _ in PAPER_CONDITIONS]
    for extra in extras:
        if extra.name in taken:
            raise ConditionError(
                f"condition name {extra.name!r} is used twice (the set has {', '.join(taken)}); each "
                "condition needs its own name"
            )
        taken.append(extra.name)


def parse_named_path(option: str, value: str) -> tuple[str, Path]:
    """NAME=PATH of --extra and --system."""
    name, sep, path = value.partition("=")
    if not sep or not name or not path:
        raise ConditionError(f"{option} {value!r}: expected NAME=PATH, e.g. {option} rnn=runs/rnn/final.pt")
    return name, Path(path)


class AppendExtra(argparse.Action):
    """--extra, --untrained and --system all append to one list, so the command line's order is the set's."""

    def __init__(self, *args: Any, source: str, **kwargs: Any) -> None:
        self.source = source
        super().__init__(*args, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # type: ignore[override]
        try:
            if self.source == "untrained":
                extra = ExtraCondition(str(values), "untrained")
            else:
                name, path = parse_named_path(option_string or "", str(values))
                extra = ExtraCondition(name, self.source, path)
        except ConditionError as exc:
            parser.error(str(exc))
        extras = list(getattr(namespace, self.dest, None) or [])
        setattr(namespace, self.dest, [*extras, extra])


def untrained_like(gen: GestureGenerator, *, seed: int) -> GestureGenerator:
    """`gen` with its network's weights freshly initialised (seeded; torch's global random state is left as
    it was): the same architecture, normalisation, template pose and decoding, no training."""
    cfg, features = gen.preset.model, gen.preset.features
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = GestureNet(cfg, n_mfcc=features.n_mfcc, context=features.context, n_out=gen.model.n_out)
    model.to(gen.device).eval()
    info = {**gen.info, "epoch": 0, "history": [], "untrained_seed": seed}
    return dataclasses.replace(gen, model=model, info=info)


def condition_entry(name: str, role: str, origin: dict[str, Any]) -> dict[str, Any]:
    """One `conditions[]` entry of the manifest."""
    return {"name": name, "role": role, "origin": origin}


@dataclass(frozen=True)
class Condition:
    """One condition while a set is made: its manifest entry and the motion it gives each utterance (at the
    display fps, exactly the frames of that utterance's audio)."""

    name: str
    role: str
    origin: dict[str, Any]
    motion_for: Callable[[str], Motion]


@dataclass(frozen=True, eq=False)
class Prediction:
    """How every model of a set predicts: from each utterance's recorded audio, `need` frames at `fps`, with
    one post-processing."""

    audio: Mapping[str, np.ndarray]
    sr: Mapping[str, int]
    need: Mapping[str, int]
    fps: float
    postprocess: str
    keyframe_fps: float

    def by(self, gen: GestureGenerator) -> Callable[[str], Motion]:
        """utterance -> `gen`'s motion for its audio."""

        def motion_for(name: str) -> Motion:
            return predict_for_audio(
                gen, self.audio[name], sr=self.sr[name], fps=self.fps, n_frames=self.need[name],
                postprocess=self.postprocess, keyframe_fps=self.keyframe_fps,
            )  # fmt: skip

        return motion_for


def extra_conditions(
    extras: Sequence[ExtraCondition],
    gen: GestureGenerator,
    checkpoint_sha256: str,
    predict: Prediction,
    *,
    fit: Callable[[GestureGenerator], None],
    seed: int,
    selected: Sequence[str],
    reference: Path,
    max_system_cut_s: float,
) -> list[Condition]:
    """The system conditions beyond `predicted`, each checked before any motion is made: a checkpoint must
    `fit` the dataset as the set's own does; another system's files are read, checked and fitted here."""
    audio_s = {name: predict.audio[name].size / predict.sr[name] for name in selected}
    conditions = []
    for extra in extras:
        if extra.source == "checkpoint":
            other = load_checkpoint(extra.path)
            fit(other)
            origin = {"type": "checkpoint", "checkpoint_sha256": sha256_file(extra.path),
                      "preset": other.preset.name, "postprocess": predict.postprocess}  # fmt: skip
            conditions.append(Condition(extra.name, SYSTEM, origin, predict.by(other)))
        elif extra.source == "untrained":
            origin = {"type": "untrained", "architecture_sha256": checkpoint_sha256, "seed": seed,
                      "preset": gen.preset.name, "postprocess": predict.postprocess}  # fmt: skip
            conditions.append(
                Condition(extra.name, SYSTEM, origin, predict.by(untrained_like(gen, seed=seed)))
            )
        else:
            motions, origin = load_system_motion(
                extra.name, extra.path, selected, skeleton=gen.skeleton, skeleton_source=str(reference),
                fps=predict.fps, n_frames=predict.need, audio_s=audio_s, max_cut_s=max_system_cut_s,
            )  # fmt: skip
            conditions.append(Condition(extra.name, SYSTEM, origin, motions.__getitem__))
    return conditions
