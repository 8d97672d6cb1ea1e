"""What a training run records about itself: the per-epoch history (history.csv), the loss curve (loss.png),
the result generator/train.py returns and the summary the train command prints.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

from generator.files import write_text_atomic
from generator.presets import Preset, TargetConfig

# train_loss, val_loss: the objective (deg^2 where it is the plain MSE of Euler degrees: the paper's presets);
# val_euler_mse_deg2: metrics.euler_mse_deg2, the paper's Table 1 loss, of the network's Euler output against
# the Euler target it regresses (NaN for 6-D and quaternion targets); val_wrapped_euler_mse_deg2:
# metrics.wrapped_euler_mse_deg2 against the recorded angles, comparable across every target
HISTORY_COLUMNS = (
    "epoch", "train_loss", "val_loss", "val_euler_mse_deg2", "val_wrapped_euler_mse_deg2", "seconds",
)  # fmt: skip


@dataclass
class TrainResult:
    """What train() returns: the run's checkpoint files, its history and the mean pose's errors."""

    out_dir: Path
    best_path: Path
    last_path: Path
    final_path: Path | None  # final.pt, written once the last epoch is done; None when stopped before it
    model_path: Path | None  # the preset's model (TrainConfig.model_checkpoint); None: not written
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = 0
    best_val_loss: float = math.inf
    # the constant training-mean predictor on the validation frames, in the units of the two Euler metrics
    mean_pose_val_euler_mse_deg2: float = math.inf
    mean_pose_val_wrapped_euler_mse_deg2: float = math.inf
    interrupted: bool = False

    def row(self, epoch: int) -> dict[str, float]:
        """The history row of `epoch` (1-based)."""
        (found,) = [h for h in self.history if int(h["epoch"]) == epoch]
        return found


def loss_unit(target: TargetConfig) -> str:
    """What the objective's numbers are in: deg^2 when it is the plain MSE of Euler degrees (the paper's
    loss, Table 1), else normalised units."""
    if target.representation == "euler" and not target.normalise and target.fk_loss_weight == 0:
        return "deg^2"
    return "normalised units"


def write_history(out_dir: Path, history: list[dict[str, float]]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=HISTORY_COLUMNS)
    writer.writeheader()
    writer.writerows(history)
    write_text_atomic(out_dir / "history.csv", text.getvalue())  # rewritten every epoch: never half of it


def plot_history(out_dir: Path, history: list[dict[str, float]], title: str, unit: str) -> Path:
    # imported here: the file-only backend must be chosen before pyplot is first imported
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    path = out_dir / "loss.png"
    epochs = [h["epoch"] for h in history]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(epochs, [h["train_loss"] for h in history], label=f"train loss ({unit})")
    ax.plot(epochs, [h["val_loss"] for h in history], label=f"validation loss ({unit})")
    ax.set_xlabel("epoch")
    ax.set_ylabel(f"loss ({unit})")
    ax.set_yscale("log")
    ax2 = ax.twinx()
    if any(math.isfinite(h["val_euler_mse_deg2"]) for h in history):
        ax2.plot(epochs, [h["val_euler_mse_deg2"] for h in history], "k--",
                 label="validation Euler MSE (deg², the paper's loss)")  # fmt: skip
    ax2.plot(epochs, [h["val_wrapped_euler_mse_deg2"] for h in history], "k:",
             label="validation Euler MSE, wrapped (deg²)")  # fmt: skip
    ax2.set_ylabel("deg²")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="upper right", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def summary(result: TrainResult, preset: Preset) -> str:
    """What the train command prints: the run's model, its losses in their units, the mean pose's."""
    unit = loss_unit(preset.target)
    lines = []
    kind = preset.train.model_checkpoint
    if result.model_path is None and kind == "final":
        done = int(result.history[-1]["epoch"]) if result.history else 0
        lines.append(
            f"no final model: training stopped after epoch {done} of {preset.train.epochs} "
            f"({result.last_path} holds it; --resume continues)"
        )
    elif result.model_path is None:
        lines.append("no model: no epoch had a finite validation loss")
    else:
        epoch = int(result.history[-1]["epoch"]) if kind == "final" else result.best_epoch
        row = result.row(epoch)
        lines.append(
            f"model {result.model_path} ({kind} epoch {epoch}): train_loss {row['train_loss']:.4g}, "
            f"val_loss {row['val_loss']:.4g} ({unit})"
        )
        lines.append(
            f"val_euler_mse_deg2 {row['val_euler_mse_deg2']:.3f} deg^2 (the paper's loss; Table 1: BiLSTM "
            f"28.106, simple RNN 217.477), val_wrapped_euler_mse_deg2 {row['val_wrapped_euler_mse_deg2']:.3f}"
        )
    best = (
        f"best epoch {result.best_epoch} in {result.best_path}"
        if result.best_epoch
        else "no best.pt: no epoch had a finite validation loss"
    )
    lines.append(
        f"mean pose: {result.mean_pose_val_euler_mse_deg2:.3f} deg^2 (wrapped "
        f"{result.mean_pose_val_wrapped_euler_mse_deg2:.3f}); {best}"
    )
    lines.append(f"loss curve {result.out_dir / 'loss.png'}")
    return "\n".join(lines)
