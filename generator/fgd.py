"""The Frechet gesture distance (FGD): a small 1-D convolutional motion autoencoder trained on natural motion,
and the Frechet distance between the Gaussians of its clip codes. Used by generator/system_scores.py.

Features: FK joint positions relative to the root joint, resampled (slerp) to `FGDConfig.fps`, centred per
feature and divided by one global scale, both from the training clips; clips of `clip_frames` frames.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from generator.bvh import Motion
from generator.errors import InputError
from generator.files import atomic_path
from generator.kinematics import forward_kinematics
from generator.rotations import resample_motion
from generator.runtime import cpu_threads, deterministic_algorithms, seed_everything

log = logging.getLogger(__name__)

FORMAT = "gesturelab.generator.fgd_encoder"
FORMAT_VERSION = 1


class FGDError(InputError):
    """An encoder file, or motion, the FGD cannot be computed with."""


@dataclass(frozen=True)
class FGDConfig:
    """The autoencoder and its training. Clips of clip_frames at fps (32 at 20 fps: 1.6 s), one every
    stride_frames; two stride-2 convolutions, so clip_frames must be a multiple of 4."""

    fps: float = 20.0
    clip_frames: int = 32
    stride_frames: int = 4
    channels: int = 64  # width of the first convolutions; the third has twice as many
    latent: int = 32  # size of the code the distance is taken on
    epochs: int = 150
    batch_size: int = 32
    learning_rate: float = 1e-3
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.fps > 0:
            raise FGDError(f"FGD fps must be positive, got {self.fps}")
        if self.clip_frames < 4 or self.clip_frames % 4:
            raise FGDError(f"FGD clip_frames must be a positive multiple of 4, got {self.clip_frames}")
        for name in ("stride_frames", "channels", "latent", "epochs", "batch_size"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise FGDError(f"FGD {name} must be a positive integer, got {getattr(self, name)!r}")
        if not self.learning_rate > 0:
            raise FGDError(f"FGD learning_rate must be positive, got {self.learning_rate}")


class MotionAutoencoder(nn.Module):
    """(N, D, T) normalised features -> (N, latent) code -> (N, D, T) reconstruction.

    Encoder: conv k5 (D -> c), conv k4 stride 2 (c -> c), conv k4 stride 2 (c -> 2c), each with LeakyReLU
    0.2, then a linear layer from the (2c, T/4) map to the code. The decoder mirrors it with transposed
    convolutions and ends in a k5 convolution back to D features.
    """

    def __init__(self, n_features: int, cfg: FGDConfig) -> None:
        super().__init__()
        c, t4 = cfg.channels, cfg.clip_frames // 4
        self.shape = (2 * c, t4)
        act = nn.LeakyReLU(0.2)
        self.encoder = nn.Sequential(
            nn.Conv1d(n_features, c, 5, padding=2), act,
            nn.Conv1d(c, c, 4, stride=2, padding=1), act,
            nn.Conv1d(c, 2 * c, 4, stride=2, padding=1), act,
            nn.Flatten(), nn.Linear(2 * c * t4, cfg.latent),
        )  # fmt: skip
        self.expand = nn.Linear(cfg.latent, 2 * c * t4)
        self.decoder = nn.Sequential(
            act, nn.ConvTranspose1d(2 * c, c, 4, stride=2, padding=1),
            act, nn.ConvTranspose1d(c, c, 4, stride=2, padding=1),
            act, nn.Conv1d(c, n_features, 5, padding=2),
        )  # fmt: skip

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.expand(self.encode(x))
        return self.decoder(z.view(x.shape[0], *self.shape))


def root_relative_positions(motion: Motion, fps: float) -> np.ndarray:
    """(F', (J - 1) * 3): the motion resampled to fps (slerp), FK positions minus the first joint's (the
    root), which is then dropped (always zero)."""
    pos = forward_kinematics(resample_motion(motion, fps))  # (F', J, 3)
    rel = pos[:, 1:] - pos[:, :1]
    return rel.reshape(rel.shape[0], -1)


def cut_clips(features: np.ndarray, clip_frames: int, stride_frames: int) -> np.ndarray:
    """(F, D) -> (N, D, clip_frames) clips starting every stride_frames; none when F < clip_frames."""
    n = (features.shape[0] - clip_frames) // stride_frames + 1
    if n <= 0:
        return np.empty((0, features.shape[1], clip_frames))
    starts = np.arange(n) * stride_frames
    idx = starts[:, None] + np.arange(clip_frames)[None, :]  # (N, T)
    return features[idx].transpose(0, 2, 1)


@dataclass
class FGDEncoder:
    """A trained autoencoder with what its features need: the joint names it was trained on and the feature
    normalisation. `training` records how it was trained (clips, epochs, final loss, source)."""

    cfg: FGDConfig
    joint_names: tuple[str, ...]
    feature_mean: np.ndarray  # (D,)
    feature_scale: float
    model: MotionAutoencoder
    training: dict[str, Any]

    def check_skeleton(self, joint_names: Sequence[str], where: str) -> None:
        if tuple(joint_names) != self.joint_names:
            raise FGDError(
                f"{where}: the FGD encoder was trained on {len(self.joint_names)} joints "
                f"({', '.join(self.joint_names[:4])}, ...) but this skeleton has {len(joint_names)} "
                f"({', '.join(list(joint_names)[:4])}, ...); train a new one (leave out --fgd-encoder)"
            )

    def clips(self, motions: Sequence[Motion], n_frames: Sequence[int] | None = None) -> np.ndarray:
        """(N, D, T) normalised clips of the motions, each cut to n_frames[i] frames at the encoder's fps."""
        out = []
        for i, motion in enumerate(motions):
            feats = root_relative_positions(motion, self.cfg.fps)
            if n_frames is not None:
                feats = feats[: n_frames[i]]
            out.append(cut_clips(feats, self.cfg.clip_frames, self.cfg.stride_frames))
        clips = np.concatenate(out) if out else np.empty((0, len(self.feature_mean), self.cfg.clip_frames))
        return (clips - self.feature_mean[None, :, None]) / self.feature_scale

    def codes(self, clips: np.ndarray) -> np.ndarray:
        """(N, D, T) normalised clips -> (N, latent) codes."""
        self.model.eval()
        with torch.no_grad(), cpu_threads(None, torch.device("cpu")):
            return self.model.encode(torch.as_tensor(clips, dtype=torch.float32)).double().numpy()


def train_encoder(motions: Sequence[Motion], cfg: FGDConfig | None = None, *, source: str = "") -> FGDEncoder:
    """Train the autoencoder on natural motion (one skeleton): MSE of normalised features, Adam, shuffled
    batches, seeded and deterministic on the CPU (one thread). Logs the loss every 25 epochs."""
    cfg = cfg or FGDConfig()
    if not motions:
        raise FGDError("no motion to train the FGD encoder on")
    names = motions[0].skeleton.names
    if len(names) < 2:
        raise FGDError(f"{source}: the FGD needs at least 2 joints (positions relative to the root)")
    raw = [
        cut_clips(root_relative_positions(m, cfg.fps), cfg.clip_frames, cfg.stride_frames) for m in motions
    ]
    clips = np.concatenate(raw)
    if clips.shape[0] < 2:
        raise FGDError(
            f"{source}: {clips.shape[0]} clip(s) of {cfg.clip_frames} frames at {cfg.fps:g} fps in "
            f"{len(motions)} motion(s); the FGD encoder needs at least 2 (longer motion or shorter clips)"
        )
    mean = clips.mean(axis=(0, 2))
    # one scale for every feature: a z-score per feature would blow up joints that barely move
    scale = float(np.sqrt(np.mean((clips - mean[None, :, None]) ** 2)))
    if not scale > 0:
        raise FGDError(f"{source}: the training motion never moves relative to its root; nothing to encode")
    data = torch.as_tensor((clips - mean[None, :, None]) / scale, dtype=torch.float32)
    device = torch.device("cpu")
    with cpu_threads(None, device), deterministic_algorithms():
        shuffle = seed_everything(cfg.seed)
        model = MotionAutoencoder(data.shape[1], cfg)
        optimiser = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
        model.train()
        loss_value = math.nan
        for epoch in range(cfg.epochs):
            order = torch.randperm(data.shape[0], generator=shuffle)
            total = 0.0
            for start in range(0, data.shape[0], cfg.batch_size):
                batch = data[order[start : start + cfg.batch_size]]
                loss = torch.mean((model(batch) - batch) ** 2)
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                total += float(loss.detach()) * batch.shape[0]
            loss_value = total / data.shape[0]
            if (epoch + 1) % 25 == 0 or epoch + 1 == cfg.epochs:
                log.info(
                    "FGD encoder epoch %d/%d: reconstruction MSE %.4f", epoch + 1, cfg.epochs, loss_value
                )
    training = {
        "source": source,
        "motions": len(motions),
        "clips": int(data.shape[0]),
        "final_mse": loss_value,  # of the normalised features: 1.0 is what predicting the mean pose gives
    }
    return FGDEncoder(cfg, tuple(names), mean, scale, model.eval(), training)


def save_encoder(encoder: FGDEncoder, path: str | Path) -> None:
    """Plain values and tensors (torch.load(weights_only=True) reads them back), written atomically."""
    state = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": asdict(encoder.cfg),
        "joint_names": list(encoder.joint_names),
        "feature_mean": torch.as_tensor(encoder.feature_mean),
        "feature_scale": encoder.feature_scale,
        "model_state": encoder.model.state_dict(),
        "training": encoder.training,
    }
    with atomic_path(path) as partial:
        torch.save(state, partial)


def load_encoder(path: str | Path) -> FGDEncoder:
    """An encoder saved by save_encoder; anything else is an FGDError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FGDError(f"{path}: no such FGD encoder file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for a file that is not its format
        raise FGDError(f"{path}: not an FGD encoder saved by gesturelab ({type(exc).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise FGDError(f"{path}: not an FGD encoder saved by gesturelab (no format {FORMAT!r})")
    if state.get("format_version") != FORMAT_VERSION:
        raise FGDError(f"{path}: FGD encoder format version {state.get('format_version')}, expected 1")
    cfg = FGDConfig(**state["config"])
    mean = state["feature_mean"].double().numpy()
    model = MotionAutoencoder(mean.shape[0], cfg)
    try:
        model.load_state_dict(state["model_state"])
    except RuntimeError as exc:
        raise FGDError(f"{path}: the encoder's weights do not fit its configuration: {exc}") from None
    training = dict(state["training"]) | {"loaded_from": str(path)}
    return FGDEncoder(
        cfg, tuple(state["joint_names"]), mean, float(state["feature_scale"]), model.eval(), training
    )


def frechet_distance(codes_a: np.ndarray, codes_b: np.ndarray) -> float:
    """|mu_a - mu_b|^2 + tr(S_a + S_b - 2 (S_a S_b)^(1/2)) between Gaussians fitted to two (N, K) code sets.

    tr((S_a S_b)^(1/2)) is taken as the sum of the square roots of the eigenvalues of the symmetric
    S_a^(1/2) S_b S_a^(1/2), which stays real and stable where S_a or S_b is singular (fewer clips than K).
    """
    a = np.asarray(codes_a, dtype=np.float64)
    b = np.asarray(codes_b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise FGDError(
            f"frechet_distance: expected two (N, K) arrays with the same K, got {a.shape}, {b.shape}"
        )
    if min(a.shape[0], b.shape[0]) < 2:
        raise FGDError(
            f"frechet_distance: needs at least 2 codes in each set, got {a.shape[0]} and {b.shape[0]}"
        )
    mu_a, mu_b = a.mean(axis=0), b.mean(axis=0)
    s_a, s_b = np.atleast_2d(np.cov(a, rowvar=False)), np.atleast_2d(np.cov(b, rowvar=False))
    w, v = np.linalg.eigh(s_a)
    root_a = (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T
    cross = np.linalg.eigvalsh(root_a @ s_b @ root_a)
    trace_root = float(np.sum(np.sqrt(np.clip(cross, 0.0, None))))
    value = float(np.sum((mu_a - mu_b) ** 2) + np.trace(s_a) + np.trace(s_b) - 2.0 * trace_root)
    return max(0.0, value)  # rounding can leave identical sets a hair below 0
