"""Checkpoints: the file format training writes (final.pt, best.pt, last.pt; docs/model.md), the input/output
normaliser stored in it, and the loaded model inference runs (`GestureGenerator`, from `load_checkpoint`).

generator/train.py writes checkpoints; generator/infer.py, evaluate.py and stimuli.py load them and check that
one fits the dataset they use it on (`check_fits`).
"""

from __future__ import annotations

import logging
import math
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from generator.bvh import OFFSET_ATOL, Motion, Skeleton
from generator.errors import InputError
from generator.files import atomic_path
from generator.model import GestureNet
from generator.presets import Preset
from generator.runtime import choose_device
from generator.targets import predicted_joints

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "gesturelab.generator.checkpoint"
# 2: the preset's target and train sections gained normalise, unwrap and model_checkpoint; the history has the
# columns of train_report.HISTORY_COLUMNS; final.pt; constant_channels. Version 1 files load for inference.
CHECKPOINT_VERSION = 2
READABLE_VERSIONS = (1, 2)
_STD_FLOOR = 1e-6  # channels constant over the training set are left un-scaled rather than divided by ~0
# what a checkpoint holds besides the plain metadata that GestureGenerator.info keeps
_NOT_INFO = {"model_state", "optimizer_state", "normaliser", "template_values", "skeleton", "rng"}


class CheckpointError(InputError):
    """A file that is not a generator checkpoint, or a checkpoint that does not fit the data it is used on."""


@dataclass
class Normaliser:
    """z-score statistics fitted on the training utterances only."""

    input_mean: torch.Tensor  # (n_mfcc,)
    input_std: torch.Tensor  # (n_mfcc,)
    output_mean: torch.Tensor  # (n_out,)
    output_std: torch.Tensor  # (n_out,)
    position_scale: float = 1.0  # RMS spread of FK joint positions, scales the position loss

    def to_dict(self) -> dict[str, Any]:
        return {
            "input_mean": self.input_mean.cpu(),
            "input_std": self.input_std.cpu(),
            "output_mean": self.output_mean.cpu(),
            "output_std": self.output_std.cpu(),
            "position_scale": float(self.position_scale),
        }

    def to(self, device: torch.device) -> Normaliser:
        return Normaliser(
            self.input_mean.to(device), self.input_std.to(device), self.output_mean.to(device),
            self.output_std.to(device), self.position_scale,
        )  # fmt: skip

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Normaliser:
        return cls(d["input_mean"], d["input_std"], d["output_mean"], d["output_std"], d["position_scale"])

    @classmethod
    def fit(
        cls, features: list[np.ndarray], targets: list[np.ndarray], *, outputs: bool = True
    ) -> Normaliser:
        """Input statistics always; output statistics with `outputs`, else the identity (mean 0, std 1), so
        that the network regresses the targets themselves (TargetConfig.normalise = False, the paper)."""
        x = np.concatenate(features).astype(np.float64)
        x_std = x.std(axis=0)
        n_out = targets[0].shape[1]
        y_mean, y_std = np.zeros(n_out), np.ones(n_out)
        if outputs:
            y = np.concatenate(targets).astype(np.float64)
            y_mean, y_std = y.mean(axis=0), y.std(axis=0)
        return cls(
            torch.as_tensor(x.mean(axis=0), dtype=torch.float32),
            torch.as_tensor(np.where(x_std > _STD_FLOOR, x_std, 1.0), dtype=torch.float32),
            torch.as_tensor(y_mean, dtype=torch.float32),
            torch.as_tensor(np.where(y_std > _STD_FLOOR, y_std, 1.0), dtype=torch.float32),
        )


def checkpoint_fields(
    preset: Preset,
    skeleton: Skeleton,
    joints: Sequence[int],
    *,
    norm: Normaliser,
    template: np.ndarray,
    seed: int,
    dataset: str | None,
    split: dict[str, list[str]],
    mean_pose: tuple[float, float],
    constant_channels: Sequence[str] = (),
) -> dict[str, Any]:
    """What every checkpoint holds besides the weights: the run's configuration, data and decoding.

    `mean_pose`: the constant training-mean predictor's (euler_mse_deg2, wrapped_euler_mse_deg2) on the
    validation frames; `constant_channels`: labels of the channels that never change over the training
    recordings (the stimuli hold them fixed in every condition).
    """
    return {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "preset": preset.to_dict(),
        "seed": seed,
        "dataset": dataset,
        "split": split,
        "normaliser": norm.to_dict(),
        "skeleton": skeleton.to_dict(),
        "predicted_joints": [skeleton.names[j] for j in joints],
        "excluded_joints": [n for n in skeleton.names if preset.target.excludes(n)],
        "template_values": torch.as_tensor(template),
        "frame_time_s": 1.0 / preset.features.fps,
        "n_out": len(joints) * preset.target.width,
        "mean_pose_val_euler_mse_deg2": float(mean_pose[0]),
        "mean_pose_val_wrapped_euler_mse_deg2": float(mean_pose[1]),
        "constant_channels": list(constant_channels),
    }


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """torch.save through a temporary file: never a half-written checkpoint behind a Ctrl-C."""
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The plain dict of a checkpoint file (torch.load(weights_only=True), on the CPU), format checked."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive; torch's own message is a page long
        raise CheckpointError(f"{path}: not a torch checkpoint (not the zip archive torch.save writes)")
    try:
        ckpt = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises many types for a file that is not a checkpoint
        first_line = next((line for line in str(exc).splitlines() if line.strip()), type(exc).__name__)
        raise CheckpointError(f"{path}: not a readable torch checkpoint: {first_line}") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a generator checkpoint (format {CHECKPOINT_FORMAT!r} expected)")
    if ckpt.get("format_version") not in READABLE_VERSIONS:
        raise CheckpointError(
            f"{path}: checkpoint format version {ckpt.get('format_version')!r}; this generator reads "
            f"versions {', '.join(map(str, READABLE_VERSIONS))}"
        )
    return ckpt


@dataclass(frozen=True, eq=False)
class GestureGenerator:
    """Everything inference needs from a checkpoint: the network (in eval mode) and how to decode it."""

    model: GestureNet
    preset: Preset
    normaliser: Normaliser
    skeleton: Skeleton
    joints: tuple[int, ...]  # predicted joints, indices into skeleton
    template: Motion  # one frame: values of every channel the network does not predict
    device: torch.device
    checkpoint_path: Path
    info: dict[str, Any]  # the checkpoint's plain metadata (seed, dataset, split, epoch, history...)

    @property
    def fps(self) -> float:
        """The network's frame rate (the feature rate)."""
        return self.preset.features.fps

    @property
    def orders(self) -> list[str]:
        return [self.skeleton.rotation_order(j) for j in self.joints]


def load_checkpoint(path: str | Path, *, device: str | torch.device | None = None) -> GestureGenerator:
    """Read a final.pt / best.pt / last.pt written by generator/train.py into a model ready for inference."""
    path = Path(path)
    ckpt = read_checkpoint(path)
    device = choose_device(device)
    preset = Preset.from_dict(ckpt["preset"])
    skeleton = Skeleton.from_dict(ckpt["skeleton"])
    joints = tuple(skeleton.joint_index(n) for n in ckpt["predicted_joints"])
    model = GestureNet(
        preset.model, n_mfcc=preset.features.n_mfcc, context=preset.features.context, n_out=int(ckpt["n_out"])
    )
    model.load_state_dict(ckpt["model_state"])
    model.to(device).eval()
    norm = Normaliser.from_dict(ckpt["normaliser"]).to(device)
    template_values = ckpt["template_values"].numpy().astype(np.float64)[None, :]
    template = Motion(skeleton, float(ckpt["frame_time_s"]), template_values, source=str(path))
    info = {k: v for k, v in ckpt.items() if k not in _NOT_INFO}
    return GestureGenerator(model, preset, norm, skeleton, joints, template, device, path, info)


def untrained_checkpoint(
    preset: Preset, skeleton: Skeleton, *, seed: int = 0, template_values: np.ndarray | None = None
) -> dict[str, Any]:
    """A checkpoint dict with freshly initialised weights, for timing and plumbing without a dataset.

    The normaliser is the identity and the template pose `template_values` (C,) (zeros if not given);
    save it with torch.save and load it with load_checkpoint like a trained one.
    """
    torch.manual_seed(seed)
    joints = predicted_joints(skeleton, preset)
    n_out = len(joints) * preset.target.width
    model = GestureNet(
        preset.model, n_mfcc=preset.features.n_mfcc, context=preset.features.context, n_out=n_out
    )
    n_mfcc = preset.features.n_mfcc
    template = (
        np.zeros(skeleton.n_channels) if template_values is None else np.asarray(template_values, float)
    )
    if template.shape != (skeleton.n_channels,):
        raise CheckpointError(
            f"template_values has shape {template.shape}, the skeleton has {skeleton.n_channels} channels"
        )
    norm = Normaliser(torch.zeros(n_mfcc), torch.ones(n_mfcc), torch.zeros(n_out), torch.ones(n_out))
    fields = checkpoint_fields(
        preset,
        skeleton,
        joints,
        norm=norm,
        template=template,
        seed=seed,
        dataset=None,
        split={"train": [], "val": [], "test": []},
        mean_pose=(math.nan, math.nan),
    )
    return fields | {"model_state": model.state_dict(), "epoch": 0, "history": []}


def check_fits(
    gen: GestureGenerator,
    *,
    skeleton: Skeleton,
    test: Sequence[str],
    held_out: Sequence[str],
    reference: Path,
) -> None:
    """Raise CheckpointError unless the checkpoint fits the dataset it is used on: it predicts on the
    dataset's skeleton (that of the BVH file `reference`), was trained with the same split.json test set
    `test`, and never trained or validated on an utterance of `held_out`."""
    checkpoint = gen.checkpoint_path
    if diff := gen.skeleton.difference(skeleton, offsets_atol=OFFSET_ATOL):
        raise CheckpointError(
            f"{checkpoint}: its training skeleton differs from the dataset's ({reference}): {diff}"
        )
    ckpt_split = gen.info.get("split") or {}
    if not ckpt_split:
        log.warning(
            "%s records no training split: cannot check that it never saw the held-out utterances", checkpoint
        )
    seen = sorted(set(held_out) & (set(ckpt_split.get("train", ())) | set(ckpt_split.get("val", ()))))
    if seen:
        raise CheckpointError(
            f"{checkpoint}: was trained or validated on held-out utterance(s) {seen[:5]} of this dataset "
            f"({len(seen)} in all): its split differs from the dataset's split.json"
        )
    if ckpt_split and tuple(sorted(ckpt_split.get("test", ()))) != tuple(sorted(test)):
        raise CheckpointError(
            f"{checkpoint}: its recorded test utterances ({len(ckpt_split.get('test', ()))}) differ from the "
            f"dataset's split.json ({len(test)}): it was trained on another split or dataset"
        )
