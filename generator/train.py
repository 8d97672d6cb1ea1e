"""Training of the gesture network: dataset folder + Preset -> runs/NAME/{best.pt, last.pt, config.json, ...}.

Reads utterances through generator/dataset.py (split by utterance, stored in the dataset folder), encodes
their rotations (generator/targets.py), fits the normaliser on training utterances only, trains
generator/model.py's network on generator/losses.py's objective, and writes the checkpoints
(generator/checkpoint.py) that generator/infer.py loads.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn.utils.rnn import pad_sequence

from generator.bvh import Motion
from generator.checkpoint import Normaliser, checkpoint_fields, read_checkpoint, save_checkpoint
from generator.dataset import Example, load_examples
from generator.errors import InputError
from generator.files import write_text_atomic
from generator.losses import FKPose, Objective
from generator.model import GestureNet, frame_mask
from generator.presets import PRESETS, REPRESENTATION_WIDTH, Preset, get_preset
from generator.progress import progress_bar
from generator.runtime import (
    choose_device,
    cpu_threads,
    deterministic_algorithms,
    prepare_deterministic_cuda,
    seed_everything,
)
from generator.split import Split, ensure_split
from generator.targets import decode_euler, encode_targets, euler_sq_error_sum, predicted_joints

log = logging.getLogger(__name__)

HISTORY_COLUMNS = ("epoch", "train_loss", "val_loss", "val_euler_deg2", "seconds")


class TrainError(InputError):
    """A dataset or output folder that training cannot use."""


@dataclass
class _Data:
    """Tensors of one split, normalised, plus what decoding needs. Lists hold one entry per utterance."""

    names: list[str]
    features: list[torch.Tensor]  # (T, n_mfcc) normalised
    targets: list[torch.Tensor]  # (T, n_out) normalised
    euler_true: list[np.ndarray]  # (T, Jp, 3) the motion's angles, for the deg^2 metric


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
    threads on CPU (default 1, see runtime.cpu_threads).
    """
    dataset_dir, out_dir = Path(dataset_dir), Path(out_dir)
    last_path = out_dir / "last.pt"
    if epochs is not None:
        preset = preset.with_options(epochs=epochs)
    resumed: dict[str, Any] | None = None
    if resume:
        if not last_path.is_file():
            raise TrainError(f"--resume: {last_path} does not exist")
        resumed = read_checkpoint(last_path)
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
    prepare_deterministic_cuda(device)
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
    fk = FKPose.of(template_motion, joints, device) if preset.target.fk_loss_weight > 0 else None
    if resumed is not None:
        norm = Normaliser.from_dict(resumed["normaliser"])
        train_data, _ = _split_data(train_ex, joints, orders, rep, norm)
    val_data, _ = _split_data(val_ex, joints, orders, rep, norm)
    norm = norm.to(device)
    objective = Objective(preset, norm, orders, fk)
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

    base = checkpoint_fields(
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
    with deterministic_algorithms():
        try:
            for epoch in range(start_epoch, n_epochs + 1):
                t0 = time.perf_counter()
                model.train()
                loss_sum, frames = 0.0, 0
                batches = _batches(len(train_data.names), preset.train.batch_size, shuffle)
                bar = progress_bar(batches, enabled=progress, desc=f"epoch {epoch}/{n_epochs}", leave=False)
                for idx in bar:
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
                    save_checkpoint(best_path, state(epoch))
                save_checkpoint(last_path, state(epoch))
                _write_history(out_dir, history)
                log.info(
                    "epoch %d/%d  train %.4g  val %.4g  val_euler_deg2 %.1f  %.1f s",
                    epoch, n_epochs, row["train_loss"], val_loss, val_deg2, row["seconds"],
                )  # fmt: skip
        except KeyboardInterrupt:
            interrupted = True
            done = history[-1]["epoch"] if history else start_epoch - 1
            if not last_path.exists():
                save_checkpoint(last_path, state(done))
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


def _batches(n: int, batch_size: int, generator: torch.Generator | None) -> list[list[int]]:
    order = torch.randperm(n, generator=generator).tolist() if generator is not None else list(range(n))
    return [order[i : i + batch_size] for i in range(0, n, batch_size)]


def _collate(data: _Data, idx: list[int], device: torch.device):
    x = pad_sequence([data.features[i] for i in idx], batch_first=True).to(device)  # (B, T, n_mfcc)
    y = pad_sequence([data.targets[i] for i in idx], batch_first=True).to(device)  # (B, T, n_out)
    lengths = torch.tensor([len(data.features[i]) for i in idx], dtype=torch.long)
    return x, y, lengths.to(device)


def _evaluate(model, data: _Data, objective: Objective, norm: Normaliser, batch_size: int, device) -> tuple:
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


def _write_history(out_dir: Path, history: list[dict[str, float]]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=HISTORY_COLUMNS)
    writer.writeheader()
    writer.writerows(history)
    write_text_atomic(out_dir / "history.csv", text.getvalue())  # rewritten every epoch: never half of it


def _plot_history(out_dir: Path, history: list[dict[str, float]], title: str) -> Path:
    # imported here: the file-only backend must be chosen before pyplot is first imported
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


def _prepare(dataset_dir: Path, preset: Preset, progress: bool) -> tuple[Split, list[Example], list[Example]]:
    split = ensure_split(dataset_dir, preset.split)
    if not split.train or not split.val:
        raise TrainError(
            f"{dataset_dir}: the split has {len(split.train)} training and {len(split.val)} validation "
            "utterances; training needs at least one of each"
        )
    train_ex = load_examples(dataset_dir, preset.features, split.train, progress=progress)
    val_ex = load_examples(dataset_dir, preset.features, split.val, progress=progress)
    return split, train_ex, val_ex


def _split_data(
    examples: Sequence[Example],
    joints: Sequence[int],
    orders: Sequence[str],
    rep: str,
    norm: Normaliser | None,
) -> tuple[_Data, Normaliser]:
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


# --------------------------------------------------------------------------------------------------------
# command line


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder (speech/*.wav + motion/*.bvh)")
    parser.add_argument("--preset", default="paper", choices=sorted(PRESETS), help="default: paper")
    parser.add_argument("-o", "--out", type=Path, required=True, help="run folder to write, e.g. runs/NAME")
    parser.add_argument("--epochs", type=int, help="override the preset's number of epochs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--device", help="cpu or cuda (default: cuda when present)")
    parser.add_argument("--target", choices=sorted(REPRESENTATION_WIDTH), help="override the rotation target")
    parser.add_argument("--fk-loss", type=float, help="weight of the forward-kinematics position loss")
    parser.add_argument(
        "--threads", type=int, help="torch threads on CPU (default 1: see runtime.cpu_threads)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run_train(args: argparse.Namespace) -> int:
    """Train; exit status 130 when Ctrl-C ended the run early (last.pt then holds the last whole epoch)."""
    preset = get_preset(args.preset).with_options(representation=args.target, fk_loss_weight=args.fk_loss)
    result = train(
        args.dataset, preset, args.out, seed=args.seed, epochs=args.epochs, device=args.device,
        progress=not args.no_progress, resume=args.resume, threads=args.threads,
    )  # fmt: skip
    print(
        f"best epoch {result.best_epoch}: val {result.best_val_loss:.4g}, val Euler MSE "
        f"{result.best_val_euler_deg2:.1f} deg^2 (mean pose {result.mean_pose_val_euler_deg2:.1f})\n"
        f"checkpoint {result.best_path}\nloss curve {result.out_dir / 'loss.png'}"
    )
    return 130 if result.interrupted else 0
