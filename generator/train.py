"""Training of the gesture network: dataset folder + Preset -> runs/NAME/{final.pt, best.pt, last.pt, ...}.

Reads utterances through generator/dataset.py (split by utterance, stored in the dataset folder), encodes
their rotations (generator/targets.py), fits the normaliser on training utterances only, trains
generator/model.py's network on generator/losses.py's objective, and writes the checkpoints
(generator/checkpoint.py) that generator/infer.py loads. The tensors of a split are generator/train_data.py's,
the history, loss curve and summary generator/train_report.py's.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from generator import metrics
from generator.bvh import Motion
from generator.checkpoint import (
    CHECKPOINT_VERSION,
    Normaliser,
    checkpoint_fields,
    read_checkpoint,
    save_checkpoint,
)
from generator.dataset import Example, load_examples
from generator.errors import InputError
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
from generator.targets import decode_euler, predicted_joints
from generator.train_data import (
    TrainData,
    batches,
    collate,
    constant_channels,
    split_data,
    template_frame,
    windows,
)
from generator.train_report import (
    HISTORY_COLUMNS,
    TrainResult,
    loss_unit,
    plot_history,
    summary,
    write_history,
)

log = logging.getLogger(__name__)


class TrainError(InputError):
    """A dataset or output folder that training cannot use."""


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
    """Train `preset` on the dataset folder; write final.pt, best.pt, last.pt, config.json, history.csv and
    loss.png.

    final.pt holds the last epoch's model once training has done every epoch, best.pt the epoch of lowest
    validation loss, last.pt the latest completed epoch (for --resume); the preset's
    TrainConfig.model_checkpoint says which of final.pt and best.pt is the run's model. `epochs` overrides
    the preset's (and extends a resumed run). With `resume`, training continues from out_dir/last.pt with the
    preset stored there (the given preset must agree apart from epochs). Ctrl-C ends training after saving
    history and plot; last.pt then holds the last completed epoch. `threads`: torch threads on CPU (default
    1, see runtime.cpu_threads).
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
        if resumed["format_version"] != CHECKPOINT_VERSION:
            raise TrainError(
                f"--resume: {last_path} has checkpoint format {resumed['format_version']}, this version "
                f"writes {CHECKPOINT_VERSION} (another history layout); start a new run"
            )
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
    last_path, best_path, final_path = out_dir / "last.pt", out_dir / "best.pt", out_dir / "final.pt"
    shuffle = seed_everything(seed)

    split, train_ex, val_ex = _prepare(dataset_dir, preset, progress)
    skeleton = train_ex[0].motion.skeleton
    joints = predicted_joints(skeleton, preset)
    orders = [skeleton.rotation_order(j) for j in joints]
    target = preset.target
    rep = target.representation
    train_data, norm = split_data(train_ex, joints, orders, target, None, keep_angles=False)
    template = template_frame([ex.motion for ex in train_ex])
    template_motion = Motion(skeleton, train_ex[0].motion.frame_time_s, template[None, :])
    fk = FKPose.of(template_motion, joints, device) if target.fk_loss_weight > 0 else None
    if resumed is not None:
        norm = Normaliser.from_dict(resumed["normaliser"])
        train_data, _ = split_data(train_ex, joints, orders, target, norm, keep_angles=False)
    val_data, _ = split_data(val_ex, joints, orders, target, norm, keep_angles=True)
    norm = norm.to(device)
    objective = Objective(preset, norm, orders, fk)
    if fk is not None and resumed is None:
        with torch.no_grad():  # positions' spread over the training set: one sample batch is enough
            x, y, lengths = collate(train_data, list(range(min(len(train_data.names), 16))), device)
            pos = objective.positions(y.to(device))[frame_mask(lengths, x.shape[1])]  # (N, J, 3)
            norm.position_scale = float(pos.std(dim=0).pow(2).mean().sqrt().clamp(min=1e-6))

    # what the optimiser steps on: whole utterances, or (TrainConfig.window_frames) windows cut from them
    window = preset.train.window_frames
    fit_data = train_data if window is None else windows(train_data, window, preset.features.context)
    n_out = len(joints) * target.width
    model = GestureNet(
        preset.model, n_mfcc=preset.features.n_mfcc, context=preset.features.context, n_out=n_out
    ).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=preset.train.learning_rate)

    # the constant training-mean predictor, in both Euler units on the validation frames
    mean_pose = _euler_errors(
        [np.broadcast_to(train_data.target_mean, (len(t), n_out)) for t in val_data.targets],
        val_data, rep, orders,
    )  # fmt: skip
    history: list[dict[str, float]] = []
    start_epoch, best_val, best_epoch = 1, math.inf, 0
    if resumed is not None:
        model.load_state_dict(resumed["model_state"])
        optimizer.load_state_dict(resumed["optimizer_state"])
        history = [dict(zip(HISTORY_COLUMNS, row, strict=True)) for row in resumed["history"]]
        start_epoch = int(resumed["epoch"]) + 1
        best_val, best_epoch = resumed["best_val_loss"], resumed["best_epoch"]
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
        mean_pose=mean_pose,
        constant_channels=constant_channels(train_ex),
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
            "rng": {"torch": torch.get_rng_state(), "shuffle": shuffle.get_state()},
        }

    n_epochs = preset.train.epochs
    unit = loss_unit(target)
    log.info(
        "%s: %d training / %d validation utterances (%d / %d frames at %g fps)%s, %d joints x %s on %s; "
        "loss in %s; mean-pose validation Euler MSE %.1f deg^2 (wrapped %.1f)",
        preset.name, len(train_data.names), len(val_data.names), sum(len(f) for f in train_data.features),
        sum(len(f) for f in val_data.features), preset.features.fps,
        "" if window is None else f", trained as {len(fit_data.names)} windows of <= {window} frames",
        len(joints), rep, device, unit, *mean_pose,
    )  # fmt: skip
    interrupted = False
    with deterministic_algorithms():
        try:
            for epoch in range(start_epoch, n_epochs + 1):
                t0 = time.perf_counter()
                model.train()
                loss_sum, frames = 0.0, 0
                order = batches(len(fit_data.names), preset.train.batch_size, shuffle)
                bar = progress_bar(order, enabled=progress, desc=f"epoch {epoch}/{n_epochs}", leave=False)
                for step, idx in enumerate(bar, start=1):
                    x, y, lengths = collate(fit_data, idx, device)
                    pred = model(x, lengths, with_context=fit_data.context > 0)
                    s, n = objective(pred, y, frame_mask(lengths, y.shape[1]))
                    optimizer.zero_grad(set_to_none=True)
                    (s / n).backward()
                    if preset.train.grad_clip_norm is not None:
                        clip_gradient_norm(model.parameters(), preset.train.grad_clip_norm)
                    optimizer.step()
                    batch_loss = float(s.detach())
                    loss_sum, frames = loss_sum + batch_loss, frames + n
                    if not math.isfinite(batch_loss) and not weights_finite(model):
                        _stop_diverged(out_dir, history, preset, seed, unit, (epoch, step, batch_loss / n))
                val_loss, val_mse, val_wrapped = _evaluate(
                    model, val_data, objective, norm, preset.train.batch_size, device
                )
                row = {
                    "epoch": epoch,
                    "train_loss": loss_sum / frames,
                    "val_loss": val_loss,
                    "val_euler_mse_deg2": val_mse,
                    "val_wrapped_euler_mse_deg2": val_wrapped,
                    "seconds": time.perf_counter() - t0,
                }
                history.append(row)
                if not math.isfinite(val_loss) and all(math.isfinite(h["val_loss"]) for h in history[:-1]):
                    log.warning(
                        "epoch %d: the validation loss is %s: the network has diverged (training goes on, as "
                        "the preset asks; best.pt keeps the last finite epoch)", epoch, val_loss,
                    )  # fmt: skip
                if val_loss < best_val:
                    best_val, best_epoch = val_loss, epoch
                    save_checkpoint(best_path, state(epoch))
                save_checkpoint(last_path, state(epoch))
                if epoch == n_epochs:
                    save_checkpoint(final_path, state(epoch))
                write_history(out_dir, history)
                log.info(
                    "epoch %d/%d  train_loss %.4g  val_loss %.4g (%s)  val_euler_mse_deg2 %.2f  "
                    "val_wrapped_euler_mse_deg2 %.2f  %.1f s",
                    epoch, n_epochs, row["train_loss"], val_loss, unit, val_mse, val_wrapped, row["seconds"],
                )  # fmt: skip
        except KeyboardInterrupt:
            interrupted = True
            done = history[-1]["epoch"] if history else start_epoch - 1
            if not last_path.exists():
                save_checkpoint(last_path, state(done))
            log.warning("interrupted: %s holds epoch %d; --resume continues from it", last_path, done)
    if history:
        write_history(out_dir, history)
        plot_history(out_dir, history, f"{preset.name} (seed {seed})", unit)
    finished = bool(history) and int(history[-1]["epoch"]) == n_epochs and final_path.is_file()
    final = final_path if finished else None
    return TrainResult(
        out_dir=out_dir,
        best_path=best_path,
        last_path=last_path,
        final_path=final,
        model_path=final if preset.train.model_checkpoint == "final" else (best_path if best_epoch else None),
        history=history,
        best_epoch=best_epoch,
        best_val_loss=best_val,
        mean_pose_val_euler_mse_deg2=mean_pose[0],
        mean_pose_val_wrapped_euler_mse_deg2=mean_pose[1],
        interrupted=interrupted,
    )


def weights_finite(model: torch.nn.Module) -> bool:
    """Whether every parameter and buffer is finite: once one is not, no later step can bring it back."""
    tensors = (*model.parameters(), *model.buffers())
    return all(bool(torch.isfinite(t).all()) for t in tensors if t.is_floating_point())


def _stop_diverged(
    out_dir: Path,
    history: list[dict[str, float]],
    preset: Preset,
    seed: int,
    unit: str,
    where: tuple[int, int, float],
) -> None:
    """The weights are NaN or inf after a step: write what the finished epochs logged, raise TrainError."""
    epoch, step, loss = where
    if history:
        write_history(out_dir, history)
        plot_history(out_dir, history, f"{preset.name} (seed {seed})", unit)
        kept = (
            f"{len(history)} finished epochs in {out_dir / 'history.csv'}; best.pt and last.pt hold the "
            "last finite epoch"
        )
    else:
        kept = "no epoch had finished, so no checkpoint was written"
    hint = ""
    if preset.model.activation == "relu" and preset.model.recurrent == "lstm":
        hint = (
            "; the plain ReLU LSTM of the paper's text can grow without bound over long sequences "
            '(docs/model.md, "Training the ReLU LSTM"): preset paper-clipped clips it at 20 and trains'
        )
    raise TrainError(
        f"{preset.name}: training diverged at epoch {epoch}, step {step}: the batch loss is {loss:g} {unit} "
        f"and the network's weights are no longer finite, so training stopped ({kept}){hint}"
    )


def clip_gradient_norm(parameters: Iterable[torch.nn.Parameter], max_norm: float) -> float:
    """Scale the gradients down so that their global L2 norm is at most `max_norm`; -> the norm before.

    torch.nn.utils.clip_grad_norm_ sums float32 squares, which overflow for gradients above ~1.8e19; its
    scale max_norm / inf then zeroes the whole gradient (or makes it NaN). Here torch's own computation runs
    while its norm is finite (so runs that clipped before, such as `demo`'s, are unchanged), and otherwise the
    norm is taken in float64 of the gradients divided by their largest magnitude, which cannot overflow. A
    gradient that holds inf or NaN itself cannot be clipped: it is left as it is and the norm returned is inf
    or NaN.
    """
    params = [p for p in parameters if p.grad is not None]
    if not params:
        return 0.0
    grads = [p.grad for p in params]
    total = torch.nn.utils.get_total_norm(grads)
    if torch.isfinite(total):
        torch.nn.utils.clip_grads_with_norm_(params, max_norm, total)
        return float(total)
    peak = max(float(g.detach().abs().max()) for g in grads)
    if not math.isfinite(peak):
        return peak
    norm = peak * math.sqrt(sum(float((g.detach().double() / peak).square().sum()) for g in grads))
    for g in grads:  # in two factors, each far from float32's limits: g / peak is in [-1, 1]
        g.div_(peak).mul_(max_norm * (peak / norm))
    return norm


def _euler_errors(
    outputs: Sequence[np.ndarray], data: TrainData, rep: str, orders: Sequence[str]
) -> tuple[float, float]:
    """De-normalised outputs (T, n_out), one per validation utterance -> (metrics.euler_mse_deg2 of their
    Euler angles against the Euler target, NaN for other targets; metrics.wrapped_euler_mse_deg2 against
    the recorded angles). Pooled over all frames."""
    if data.euler_true is None:
        raise TrainError("the Euler errors need the validation data's angles (keep_angles=True)")
    pred = np.concatenate([decode_euler(y, orders, rep) for y in outputs])  # (N, Jp, 3)
    mse = math.nan
    if data.euler_target is not None:
        mse = metrics.euler_mse_deg2(pred, np.concatenate(data.euler_target))
    return mse, metrics.wrapped_euler_mse_deg2(pred, np.concatenate(data.euler_true))


def _evaluate(
    model, data: TrainData, objective: Objective, norm: Normaliser, batch_size: int, device
) -> tuple:
    """-> (val loss, val euler_mse_deg2, val wrapped_euler_mse_deg2) over all real validation frames."""
    model.eval()
    loss_sum, frames = 0.0, 0
    outputs: list[np.ndarray] = [np.empty(0)] * len(data.names)
    with torch.no_grad():
        for idx in batches(len(data.names), batch_size, None):
            x, y, lengths = collate(data, idx, device)
            pred = model(x, lengths)
            s, n = objective(pred, y, frame_mask(lengths, x.shape[1]))
            loss_sum, frames = loss_sum + float(s.detach()), frames + n
            denorm = (pred * norm.output_std + norm.output_mean).cpu().numpy()
            for k, i in enumerate(idx):
                outputs[i] = denorm[k, : int(lengths[k])]
    return (loss_sum / frames, *_euler_errors(outputs, data, objective.rep, objective.orders))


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
    print(summary(result, preset))
    return 130 if result.interrupted else 0
