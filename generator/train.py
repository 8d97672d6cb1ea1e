"""Training of the gesture network: dataset folder + Preset -> runs/NAME/{best.pt, last.pt, config.json, ...}.

Reads utterances through generator/dataset.py (split by utterance, stored in the dataset folder), fits the
normaliser on training utterances only, trains generator/model.py's network, and writes the checkpoints that
generator/infer.py loads. Also holds the target encoding (Euler / 6-D / quaternion) that inference decodes.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import sys
import time
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn.utils.rnn import pad_sequence

from generator import rotations
from generator.bvh import Motion, Skeleton
from generator.model import GestureNet, frame_mask
from generator.presets import PRESETS, REPRESENTATION_WIDTH, Preset, get_preset

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "gesturelab.generator.checkpoint"
CHECKPOINT_VERSION = 1
HISTORY_COLUMNS = ("epoch", "train_loss", "val_loss", "val_euler_deg2", "seconds")
_STD_FLOOR = 1e-6  # channels constant over the training set are left un-scaled rather than divided by ~0


class TrainError(ValueError):
    """A dataset, output folder or checkpoint that training cannot use."""


# --------------------------------------------------------------------------------------------------------
# targets: per-joint rotations <-> the network's output columns


def predicted_joints(skeleton: Skeleton, preset: Preset) -> tuple[int, ...]:
    """Joints whose rotation the network predicts: those with three rotation channels, minus the excluded."""
    joints = []
    for j, name in enumerate(skeleton.names):
        n_rot = sum(ch.lower().endswith("rotation") for ch in skeleton.channels[j])
        if n_rot == 3 and not preset.target.excludes(name):
            joints.append(j)
    if not joints:
        raise TrainError(
            f"no joint to predict: {skeleton.n_joints} joints, none with 3 rotation channels outside the "
            f"excluded pattern {preset.target.exclude_joints!r}"
        )
    return tuple(joints)


def euler_to_matrices(euler_deg: np.ndarray, orders: Sequence[str]) -> np.ndarray:
    """(F, J, 3) degrees, joint j in orders[j] -> (F, J, 3, 3)."""
    return rotations.euler_to_matrix_joints(euler_deg, orders)


def matrices_to_euler(m: np.ndarray, orders: Sequence[str]) -> np.ndarray:
    """(F, J, 3, 3) -> (F, J, 3) degrees, joint j in orders[j], continuous in time (unwrapped)."""
    return rotations.unwrap_deg(rotations.matrix_to_euler_joints(m, orders), axis=0)


def encode_targets(euler_deg: np.ndarray, orders: Sequence[str], representation: str) -> np.ndarray:
    """One utterance's rotations (F, J, 3) degrees -> network targets (F, J * width) float32.

    euler: unwrapped in time, then each joint angle shifted by a whole number of turns so that its mean over
    the utterance lies in [-180, 180) (utterances then agree on which turn they are on);
    sixd: the first two columns of each rotation matrix; quat: (w, x, y, z), signs continuous in time with
    w >= 0 on the first frame.
    """
    F, J, _ = euler_deg.shape
    if representation == "euler":
        unwrapped = rotations.unwrap_deg(euler_deg, axis=0)
        turns = np.floor((unwrapped.mean(axis=0) + 180.0) / 360.0)  # (J, 3)
        target = unwrapped - 360.0 * turns
    elif representation == "sixd":
        target = rotations.matrix_to_sixd(euler_to_matrices(euler_deg, orders))
    elif representation == "quat":
        q = rotations.matrix_to_quat(euler_to_matrices(euler_deg, orders))  # (F, J, 4)
        q = rotations.quat_continuity(q, axis=0)
        target = q * np.where(q[:1, :, :1] < 0, -1.0, 1.0)
    else:
        raise TrainError(f"unknown target representation {representation!r}")
    return np.ascontiguousarray(target.reshape(F, J * REPRESENTATION_WIDTH[representation]), dtype=np.float32)


def decode_matrices(y: np.ndarray, orders: Sequence[str], representation: str) -> np.ndarray:
    """De-normalised network output (F, J * width) -> rotation matrices (F, J, 3, 3)."""
    F = y.shape[0]
    r = np.asarray(y, dtype=np.float64).reshape(F, len(orders), REPRESENTATION_WIDTH[representation])
    if representation == "euler":
        return euler_to_matrices(r, orders)
    if representation == "sixd":
        return rotations.sixd_to_matrix(r)
    return rotations.quat_to_matrix(rotations.quat_normalize(r))


def decode_euler(y: np.ndarray, orders: Sequence[str], representation: str) -> np.ndarray:
    """De-normalised network output (F, J * width) -> Euler degrees (F, J, 3) in each joint's order.

    Euler output is passed through as predicted; 6-D and quaternion outputs go to a rotation matrix
    (Gram-Schmidt, or normalisation) and then to Euler angles in the joint's own order (the branch
    matrix_to_euler returns: middle angle within +-90 degrees), unwrapped in time.
    """
    if representation == "euler":
        return np.asarray(y, dtype=np.float64).reshape(y.shape[0], len(orders), 3)
    return matrices_to_euler(decode_matrices(y, orders, representation), orders)


def euler_sq_error_sum(pred_deg: np.ndarray, true_deg: np.ndarray) -> float:
    """Sum of squared angle differences in deg^2, each difference wrapped into [-180, 180).

    The paper's unit (Table 1: MSE of Euler angles) made insensitive to whole turns, so an unwrapped
    prediction is not charged 360^2 for being one turn away from the file's value.
    """
    d = np.mod(pred_deg - true_deg + 180.0, 360.0) - 180.0
    return float(np.sum(d * d))


# torch versions of the conversions, differentiable, for the forward-kinematics position loss


def _axis_matrix(angle_rad: torch.Tensor, axis: str) -> torch.Tensor:
    c, s = torch.cos(angle_rad), torch.sin(angle_rad)
    one, zero = torch.ones_like(c), torch.zeros_like(c)
    rows = {
        "X": ((one, zero, zero), (zero, c, -s), (zero, s, c)),
        "Y": ((c, zero, s), (zero, one, zero), (-s, zero, c)),
        "Z": ((c, -s, zero), (s, c, zero), (zero, zero, one)),
    }[axis]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)  # (..., 3, 3)


def torch_matrices(y: torch.Tensor, orders: Sequence[str], representation: str) -> torch.Tensor:
    """De-normalised output (B, T, J * width) -> (B, T, J, 3, 3); intrinsic Euler as in BVH."""
    B, T, _ = y.shape
    r = y.reshape(B, T, len(orders), REPRESENTATION_WIDTH[representation])
    if representation == "sixd":
        a = torch.nn.functional.normalize(r[..., :3], dim=-1)  # the two columns, as rotations.matrix_to_sixd
        b = r[..., 3:]
        b = torch.nn.functional.normalize(b - (a * b).sum(-1, keepdim=True) * a, dim=-1)
        return torch.stack([a, b, torch.linalg.cross(a, b)], dim=-1)
    if representation == "quat":
        w, x, yy, z = torch.nn.functional.normalize(r, dim=-1).unbind(-1)
        return torch.stack(
            [
                torch.stack([1 - 2 * (yy * yy + z * z), 2 * (x * yy - w * z), 2 * (x * z + w * yy)], -1),
                torch.stack([2 * (x * yy + w * z), 1 - 2 * (x * x + z * z), 2 * (yy * z - w * x)], -1),
                torch.stack([2 * (x * z - w * yy), 2 * (yy * z + w * x), 1 - 2 * (x * x + yy * yy)], -1),
            ],
            -2,
        )
    out = r.new_empty(B, T, len(orders), 3, 3)
    rad = torch.deg2rad(r)
    groups: dict[str, list[int]] = {}
    for j, order in enumerate(orders):
        groups.setdefault(order, []).append(j)
    for order, idx in groups.items():
        t = torch.as_tensor(idx, device=y.device)
        a = rad[:, :, t]
        out[:, :, t] = (
            _axis_matrix(a[..., 0], order[0])
            @ _axis_matrix(a[..., 1], order[1])
            @ _axis_matrix(a[..., 2], order[2])
        )
    return out


def torch_fk(local: torch.Tensor, translations: torch.Tensor, parents: Sequence[int]) -> torch.Tensor:
    """Local rotations (B, T, J, 3, 3) + per-joint translations (J, 3) -> positions (B, T, J, 3), root at 0.

    Joints are in file order, so every parent comes before its children; the loop is over joints only.
    """
    world_r: list[torch.Tensor] = []
    world_p: list[torch.Tensor] = []
    for j, p in enumerate(parents):
        if p < 0:
            world_r.append(local[:, :, j])
            world_p.append(local.new_zeros(local.shape[:2] + (3,)))
        else:
            world_r.append(world_r[p] @ local[:, :, j])
            world_p.append(world_p[p] + world_r[p] @ translations[j])
    return torch.stack(world_p, dim=2)


# --------------------------------------------------------------------------------------------------------
# data


@dataclass
class _Data:
    """Tensors of one split, normalised, plus what decoding needs. Lists hold one entry per utterance."""

    names: list[str]
    features: list[torch.Tensor]  # (T, n_mfcc) normalised
    targets: list[torch.Tensor]  # (T, n_out) normalised
    euler_true: list[np.ndarray]  # (T, Jp, 3) the motion's angles, for the deg^2 metric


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
    def fit(cls, features: list[np.ndarray], targets: list[np.ndarray]) -> Normaliser:
        x, y = np.concatenate(features).astype(np.float64), np.concatenate(targets).astype(np.float64)
        x_std, y_std = x.std(axis=0), y.std(axis=0)
        return cls(
            torch.as_tensor(x.mean(axis=0), dtype=torch.float32),
            torch.as_tensor(np.where(x_std > _STD_FLOOR, x_std, 1.0), dtype=torch.float32),
            torch.as_tensor(y.mean(axis=0), dtype=torch.float32),
            torch.as_tensor(np.where(y_std > _STD_FLOOR, y_std, 1.0), dtype=torch.float32),
        )


def skeleton_to_dict(skeleton: Skeleton) -> dict[str, Any]:
    return {
        "names": list(skeleton.names),
        "parents": [int(p) for p in skeleton.parents],
        "offsets": np.asarray(skeleton.offsets, dtype=np.float64).tolist(),
        "channels": [list(c) for c in skeleton.channels],
        "end_sites": [
            None if e is None else np.asarray(e, dtype=np.float64).tolist() for e in skeleton.end_sites
        ],
    }


def skeleton_from_dict(d: dict[str, Any]) -> Skeleton:
    return Skeleton(
        names=tuple(d["names"]),
        parents=np.asarray(d["parents"], dtype=np.int64),
        offsets=np.asarray(d["offsets"], dtype=np.float64).reshape(-1, 3),
        channels=tuple(tuple(c) for c in d["channels"]),
        end_sites=tuple(None if e is None else np.asarray(e, dtype=np.float64) for e in d["end_sites"]),
    )


def template_frame(motions: Sequence[Motion]) -> np.ndarray:
    """The training frame nearest the mean pose (wrap-aware over all rotation angles): (C,) channel values.

    It fills every channel the network does not predict (root and other position channels, excluded joints)
    with one real, coherent pose instead of an average of Euler angles.
    """
    rot = np.concatenate([m.rotations_deg() for m in motions])  # (F, J, 3)
    rad = np.deg2rad(rot)
    mean = np.arctan2(np.sin(rad).mean(axis=0), np.cos(rad).mean(axis=0))  # (J, 3) circular mean
    d = np.mod(rad - mean + np.pi, 2 * np.pi) - np.pi
    best = int(np.argmin((d * d).sum(axis=(1, 2))))
    values = np.concatenate([m.values for m in motions])
    return values[best].astype(np.float64)


# --------------------------------------------------------------------------------------------------------
# training


@dataclass
class TrainResult:
    out_dir: Path
    best_path: Path
    last_path: Path
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = 0
    best_val_loss: float = math.inf
    best_val_euler_deg2: float = math.inf
    mean_pose_val_euler_deg2: float = math.inf  # the constant training-mean pose, same unit, same frames
    interrupted: bool = False


def choose_device(device: str | torch.device | None) -> torch.device:
    if device is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise TrainError("--device cuda asked for, but torch sees no CUDA device")
    return device


def seed_everything(seed: int) -> torch.Generator:
    """The one place seeds are set: torch's global RNG (weights, dropout) and the batch-order generator."""
    torch.manual_seed(seed)
    shuffle = torch.Generator()
    shuffle.manual_seed(seed)
    return shuffle


@contextmanager
def cpu_threads(n: int | None, device: torch.device):
    """torch's intra-op threads for a block on CPU: one by default, restored afterwards.

    The recurrent layer runs step by step on small matrices (batch x 256); splitting those across threads
    costs a synchronisation per step that outweighs the work, and on a loaded machine (more runnable
    processes than cores) it made the same epoch 7-20x slower than one thread.
    """
    previous = torch.get_num_threads()
    if device.type == "cpu":
        torch.set_num_threads(1 if n is None else n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@contextmanager
def _deterministic(device: torch.device):
    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(previous)


class _Objective:
    """Masked MSE of normalised targets, plus the weighted FK position loss when asked for."""

    def __init__(self, preset: Preset, norm: Normaliser, orders: Sequence[str], fk: dict[str, Any] | None):
        self.rep, self.weight, self.norm, self.orders, self.fk = (
            preset.target.representation, preset.target.fk_loss_weight, norm, orders, fk
        )  # fmt: skip

    def positions(self, y_norm: torch.Tensor) -> torch.Tensor:
        assert self.fk is not None
        y = y_norm * self.norm.output_std + self.norm.output_mean
        local = self.fk["template"].expand(y.shape[0], y.shape[1], -1, -1, -1).clone()  # (B, T, J, 3, 3)
        local[:, :, self.fk["joints"]] = torch_matrices(y, self.orders, self.rep)
        return torch_fk(local, self.fk["translations"], self.fk["parents"])  # (B, T, J, 3)

    def __call__(
        self, pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, int]:
        """-> (sum of per-frame losses over real frames, number of real frames)."""
        m = mask[..., None].to(pred.dtype)
        per_frame = (((pred - target) ** 2) * m).mean(dim=-1)  # (B, T)
        if self.weight > 0:
            with torch.no_grad():
                true_pos = self.positions(target)
            d = (self.positions(pred) - true_pos) / self.norm.position_scale
            per_frame = per_frame + self.weight * (d * d).sum(-1).mean(-1) / 3.0
        return (per_frame * mask).sum(), int(mask.sum())


def _batches(n: int, batch_size: int, generator: torch.Generator | None) -> list[list[int]]:
    order = torch.randperm(n, generator=generator).tolist() if generator is not None else list(range(n))
    return [order[i : i + batch_size] for i in range(0, n, batch_size)]


def _collate(data: _Data, idx: list[int], device: torch.device):
    x = pad_sequence([data.features[i] for i in idx], batch_first=True).to(device)  # (B, T, n_mfcc)
    y = pad_sequence([data.targets[i] for i in idx], batch_first=True).to(device)  # (B, T, n_out)
    lengths = torch.tensor([len(data.features[i]) for i in idx], dtype=torch.long)
    return x, y, lengths.to(device)


def _evaluate(model, data: _Data, objective: _Objective, norm: Normaliser, batch_size: int, device) -> tuple:
    """-> (val loss, val Euler MSE in deg^2) over all real validation frames."""
    model.eval()
    loss_sum, frames, sq_sum, n_angles = 0.0, 0, 0.0, 0
    with torch.no_grad():
        for idx in _batches(len(data.names), batch_size, None):
            x, y, lengths = _collate(data, idx, device)
            pred = model(x, lengths)
            s, n = objective(pred, y, frame_mask(lengths, x.shape[1]))
            loss_sum, frames = loss_sum + float(s.detach()), frames + n
            denorm = (pred * norm.output_std + norm.output_mean).cpu().numpy()
            for k, i in enumerate(idx):
                T = int(lengths[k])
                euler = decode_euler(denorm[k, :T], objective.orders, objective.rep)
                sq_sum += euler_sq_error_sum(euler, data.euler_true[i])
                n_angles += data.euler_true[i].size
    return loss_sum / frames, sq_sum / n_angles


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)  # never leave a half-written checkpoint behind a Ctrl-C


def _write_history(out_dir: Path, history: list[dict[str, float]]) -> None:
    with (out_dir / "history.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=HISTORY_COLUMNS)
        writer.writeheader()
        writer.writerows(history)


def _plot_history(out_dir: Path, history: list[dict[str, float]], title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    path = out_dir / "loss.png"
    epochs = [h["epoch"] for h in history]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(epochs, [h["train_loss"] for h in history], label="train loss (normalised)")
    ax.plot(epochs, [h["val_loss"] for h in history], label="validation loss (normalised)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax2 = ax.twinx()
    ax2.plot(epochs, [h["val_euler_deg2"] for h in history], "k--", label="validation Euler MSE (deg²)")
    ax2.set_ylabel("deg²")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="upper right", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _prepare(dataset_dir: Path, preset: Preset, progress: bool):
    from generator.dataset import ensure_split, load_examples

    split = ensure_split(dataset_dir, preset.split)
    if not split.train or not split.val:
        raise TrainError(
            f"{dataset_dir}: the split has {len(split.train)} training and {len(split.val)} validation "
            "utterances; training needs at least one of each"
        )
    train_ex = load_examples(dataset_dir, preset.features, split.train, progress=progress)
    val_ex = load_examples(dataset_dir, preset.features, split.val, progress=progress)
    return split, train_ex, val_ex


def _split_data(examples, joints, orders, rep, norm: Normaliser | None):
    feats = [ex.features for ex in examples]
    euler = [ex.motion.rotations_deg()[:, list(joints)] for ex in examples]  # (T, Jp, 3)
    targets = [encode_targets(e, orders, rep) for e in euler]
    if norm is None:
        norm = Normaliser.fit(feats, targets)
    data = _Data(
        names=[ex.name for ex in examples],
        features=[(torch.as_tensor(f) - norm.input_mean) / norm.input_std for f in feats],
        targets=[(torch.as_tensor(t) - norm.output_mean) / norm.output_std for t in targets],
        euler_true=euler,
    )
    return data, norm


def _checkpoint_fields(
    preset: Preset,
    skeleton: Skeleton,
    joints: Sequence[int],
    *,
    norm: Normaliser,
    template: np.ndarray,
    seed: int,
    dataset: str | None,
    split: dict[str, list[str]],
    mean_pose_deg2: float,
) -> dict[str, Any]:
    """What every checkpoint holds besides the weights: the run's configuration, data and decoding."""
    return {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "preset": preset.to_dict(),
        "seed": seed,
        "dataset": dataset,
        "split": split,
        "normaliser": norm.to_dict(),
        "skeleton": skeleton_to_dict(skeleton),
        "predicted_joints": [skeleton.names[j] for j in joints],
        "excluded_joints": [n for n in skeleton.names if preset.target.excludes(n)],
        "template_values": torch.as_tensor(template),
        "frame_time_s": 1.0 / preset.features.fps,
        "n_out": len(joints) * preset.target.width,
        "mean_pose_val_euler_deg2": mean_pose_deg2,
    }


def train(
    dataset_dir: str | Path,
    preset: Preset,
    out_dir: str | Path,
    *,
    seed: int = 0,
    epochs: int | None = None,
    device: str | torch.device | None = None,
    progress: bool = True,
    resume: bool = False,
    threads: int | None = None,
) -> TrainResult:
    """Train `preset` on the dataset folder; write best.pt, last.pt, config.json, history.csv and loss.png.

    `epochs` overrides the preset's (and extends a resumed run). With `resume`, training continues from
    out_dir/last.pt with the preset stored there (the given preset must agree apart from epochs). Ctrl-C ends
    training after saving history and plot; last.pt then holds the last completed epoch. `threads`: torch
    threads on CPU (default 1, see cpu_threads).
    """
    dataset_dir, out_dir = Path(dataset_dir), Path(out_dir)
    last_path = out_dir / "last.pt"
    if epochs is not None:
        preset = preset.with_options(epochs=epochs)
    resumed: dict[str, Any] | None = None
    if resume:
        if not last_path.is_file():
            raise TrainError(f"--resume: {last_path} does not exist")
        resumed = torch.load(last_path, weights_only=True, map_location="cpu")
        stored = Preset.from_dict(resumed["preset"])
        if stored.with_options(epochs=preset.train.epochs).to_dict() != preset.to_dict():
            raise TrainError(
                f"--resume: {last_path} was trained with preset {stored.name!r}, not {preset.name!r}"
            )
        preset = stored.with_options(epochs=preset.train.epochs)
        seed = int(resumed["seed"])
    elif last_path.exists():
        raise TrainError(
            f"{out_dir} already holds a run ({last_path.name}); pass --resume or choose another --out"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    device = choose_device(device)
    if device.type == "cuda":  # read when cuBLAS starts, so before the first CUDA matrix product
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    with cpu_threads(threads, device):
        return _train(
            dataset_dir, preset, out_dir, seed=seed, device=device, progress=progress, resumed=resumed
        )


def _train(
    dataset_dir: Path,
    preset: Preset,
    out_dir: Path,
    *,
    seed: int,
    device: torch.device,
    progress: bool,
    resumed: dict[str, Any] | None,
) -> TrainResult:
    from tqdm import tqdm

    last_path, best_path = out_dir / "last.pt", out_dir / "best.pt"
    shuffle = seed_everything(seed)

    split, train_ex, val_ex = _prepare(dataset_dir, preset, progress)
    skeleton = train_ex[0].motion.skeleton
    joints = predicted_joints(skeleton, preset)
    orders = [skeleton.rotation_order(j) for j in joints]
    rep = preset.target.representation
    train_data, norm = _split_data(train_ex, joints, orders, rep, None)
    template = template_frame([ex.motion for ex in train_ex])
    template_motion = Motion(skeleton, train_ex[0].motion.frame_time_s, template[None, :])
    fk = None
    if preset.target.fk_loss_weight > 0:
        translations = template_motion.positions()[0]  # (J, 3): offsets or the joints' position channels
        local = euler_to_matrices(template_motion.rotations_deg(), list(skeleton.rotation_orders))
        fk = {
            "template": torch.as_tensor(local[0], dtype=torch.float32, device=device),  # (J, 3, 3)
            "translations": torch.as_tensor(translations, dtype=torch.float32, device=device),
            "parents": [int(p) for p in skeleton.parents],
            "joints": torch.as_tensor(joints, device=device),
        }
    if resumed is not None:
        norm = Normaliser.from_dict(resumed["normaliser"])
        train_data, _ = _split_data(train_ex, joints, orders, rep, norm)
    val_data, _ = _split_data(val_ex, joints, orders, rep, norm)
    norm = norm.to(device)
    objective = _Objective(preset, norm, orders, fk)
    if fk is not None and resumed is None:
        with torch.no_grad():  # positions' spread over the training set: one sample batch is enough
            x, y, lengths = _collate(train_data, list(range(min(len(train_data.names), 16))), device)
            pos = objective.positions(y.to(device))[frame_mask(lengths, x.shape[1])]  # (N, J, 3)
            norm.position_scale = float(pos.std(dim=0).pow(2).mean().sqrt().clamp(min=1e-6))

    n_out = len(joints) * preset.target.width
    model = GestureNet(
        preset.model, n_mfcc=preset.features.n_mfcc, context=preset.features.context, n_out=n_out
    ).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=preset.train.learning_rate)

    # the constant mean pose of the training set, in the paper's unit on the validation frames
    mean_euler = decode_euler(norm.output_mean.cpu().numpy()[None, :], orders, rep)  # (1, Jp, 3)
    mean_pose_deg2 = sum(euler_sq_error_sum(mean_euler, e) for e in val_data.euler_true) / sum(
        e.size for e in val_data.euler_true
    )
    history: list[dict[str, float]] = []
    start_epoch, best_val, best_epoch, best_deg2 = 1, math.inf, 0, math.inf
    if resumed is not None:
        model.load_state_dict(resumed["model_state"])
        optimizer.load_state_dict(resumed["optimizer_state"])
        history = [dict(zip(HISTORY_COLUMNS, row, strict=True)) for row in resumed["history"]]
        start_epoch = int(resumed["epoch"]) + 1
        best_val, best_epoch, best_deg2 = (
            resumed["best_val_loss"],
            resumed["best_epoch"],
            resumed["best_val_euler_deg2"],
        )
        torch.set_rng_state(resumed["rng"]["torch"])
        shuffle.set_state(resumed["rng"]["shuffle"])

    base = _checkpoint_fields(
        preset,
        skeleton,
        joints,
        norm=norm,
        template=template,
        seed=seed,
        dataset=str(dataset_dir.resolve()),
        split={"train": list(split.train), "val": list(split.val), "test": list(split.test)},
        mean_pose_deg2=mean_pose_deg2,
    )
    config = {k: v for k, v in base.items() if k not in {"normaliser", "template_values", "skeleton"}}
    config["device"] = str(device)
    (out_dir / "config.json").write_text(json.dumps(config, indent=2) + "\n")

    def state(epoch: int) -> dict[str, Any]:
        return base | {
            "model_state": model.state_dict(),
            "optimizer_state": optimizer.state_dict(),
            "epoch": epoch,
            "history": [[float(h[c]) for c in HISTORY_COLUMNS] for h in history],
            "best_epoch": best_epoch,
            "best_val_loss": best_val,
            "best_val_euler_deg2": best_deg2,
            "rng": {"torch": torch.get_rng_state(), "shuffle": shuffle.get_state()},
        }

    n_epochs = preset.train.epochs
    log.info(
        "%s: %d training / %d validation utterances (%d / %d frames at %g fps), %d joints x %s on %s; "
        "mean-pose validation Euler MSE %.1f deg^2",
        preset.name, len(train_data.names), len(val_data.names), sum(len(f) for f in train_data.features),
        sum(len(f) for f in val_data.features), preset.features.fps, len(joints), rep, device, mean_pose_deg2,
    )  # fmt: skip
    interrupted = False
    with _deterministic(device):
        try:
            for epoch in range(start_epoch, n_epochs + 1):
                t0 = time.perf_counter()
                model.train()
                loss_sum, frames = 0.0, 0
                batches = _batches(len(train_data.names), preset.train.batch_size, shuffle)
                for idx in tqdm(batches, desc=f"epoch {epoch}/{n_epochs}", leave=False, disable=not progress):
                    x, y, lengths = _collate(train_data, idx, device)
                    s, n = objective(model(x, lengths), y, frame_mask(lengths, x.shape[1]))
                    optimizer.zero_grad(set_to_none=True)
                    (s / n).backward()
                    if preset.train.grad_clip_norm is not None:
                        torch.nn.utils.clip_grad_norm_(model.parameters(), preset.train.grad_clip_norm)
                    optimizer.step()
                    loss_sum, frames = loss_sum + float(s.detach()), frames + n
                val_loss, val_deg2 = _evaluate(
                    model, val_data, objective, norm, preset.train.batch_size, device
                )
                row = {
                    "epoch": epoch,
                    "train_loss": loss_sum / frames,
                    "val_loss": val_loss,
                    "val_euler_deg2": val_deg2,
                    "seconds": time.perf_counter() - t0,
                }
                history.append(row)
                if val_loss < best_val:
                    best_val, best_epoch, best_deg2 = val_loss, epoch, val_deg2
                    _save_checkpoint(best_path, state(epoch))
                _save_checkpoint(last_path, state(epoch))
                _write_history(out_dir, history)
                log.info(
                    "epoch %d/%d  train %.4g  val %.4g  val_euler_deg2 %.1f  %.1f s",
                    epoch, n_epochs, row["train_loss"], val_loss, val_deg2, row["seconds"],
                )  # fmt: skip
        except KeyboardInterrupt:
            interrupted = True
            done = history[-1]["epoch"] if history else start_epoch - 1
            if not last_path.exists():
                _save_checkpoint(last_path, state(done))
            log.warning("interrupted: %s holds epoch %d; --resume continues from it", last_path, done)
    if history:
        _write_history(out_dir, history)
        _plot_history(out_dir, history, f"{preset.name} (seed {seed})")
    return TrainResult(
        out_dir=out_dir,
        best_path=best_path,
        last_path=last_path,
        history=history,
        best_epoch=best_epoch,
        best_val_loss=best_val,
        best_val_euler_deg2=best_deg2,
        mean_pose_val_euler_deg2=mean_pose_deg2,
        interrupted=interrupted,
    )


def untrained_checkpoint(
    preset: Preset, skeleton: Skeleton, *, seed: int = 0, template_values: np.ndarray | None = None
) -> dict[str, Any]:
    """A checkpoint dict with freshly initialised weights, for timing and plumbing without a dataset.

    The normaliser is the identity and the template pose `template_values` (C,) (zeros if not given);
    save it with torch.save and load it with infer.load_checkpoint like a trained one.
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
        raise TrainError(
            f"template_values has shape {template.shape}, the skeleton has {skeleton.n_channels} channels"
        )
    norm = Normaliser(torch.zeros(n_mfcc), torch.ones(n_mfcc), torch.zeros(n_out), torch.ones(n_out))
    fields = _checkpoint_fields(
        preset,
        skeleton,
        joints,
        norm=norm,
        template=template,
        seed=seed,
        dataset=None,
        split={"train": [], "val": [], "test": []},
        mean_pose_deg2=math.nan,
    )
    return fields | {"model_state": model.state_dict(), "epoch": 0, "history": []}


# --------------------------------------------------------------------------------------------------------
# command line


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder (speech/*.wav + motion/*.bvh)")
    parser.add_argument("--preset", default="paper", choices=sorted(PRESETS), help="default: paper")
    parser.add_argument("--out", type=Path, required=True, help="run folder, e.g. runs/NAME")
    parser.add_argument("--epochs", type=int, help="override the preset's number of epochs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--device", help="cpu or cuda (default: cuda when present)")
    parser.add_argument("--target", choices=sorted(REPRESENTATION_WIDTH), help="override the rotation target")
    parser.add_argument("--fk-loss", type=float, help="weight of the forward-kinematics position loss")
    parser.add_argument("--threads", type=int, help="torch threads on CPU (default 1: see train.cpu_threads)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run_train(args: argparse.Namespace) -> int:
    from tqdm.contrib.logging import logging_redirect_tqdm

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        preset = get_preset(args.preset).with_options(representation=args.target, fk_loss_weight=args.fk_loss)
        with logging_redirect_tqdm():
            result = train(
                args.dataset, preset, args.out, seed=args.seed, epochs=args.epochs, device=args.device,
                progress=not args.no_progress, resume=args.resume, threads=args.threads,
            )  # fmt: skip
    except ValueError as exc:  # every module's error type (TrainError, DatasetError, BVHError...) is one
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(
        f"best epoch {result.best_epoch}: val {result.best_val_loss:.4g}, val Euler MSE "
        f"{result.best_val_euler_deg2:.1f} deg^2 (mean pose {result.mean_pose_val_euler_deg2:.1f})\n"
        f"checkpoint {result.best_path}\nloss curve {result.out_dir / 'loss.png'}"
    )
    return 130 if result.interrupted else 0
