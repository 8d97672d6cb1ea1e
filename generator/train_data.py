"""The training data of one split as tensors: normalised features and targets, batches of whole utterances,
the template pose and the constant channels. Between generator/dataset.py's examples and the loop of
generator/train.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn.utils.rnn import pad_sequence

from generator.bvh import Motion
from generator.checkpoint import Normaliser
from generator.dataset import Example
from generator.presets import TargetConfig
from generator.targets import encode_targets

# a channel whose training values span no more than this never moves (the stimuli hold it fixed)
CONSTANT_CHANNEL_ATOL = 1e-6


@dataclass
class TrainData:
    """Tensors of one split, normalised, plus (validation only) the angles the metrics compare with. Lists
    hold one entry per utterance."""

    names: list[str]
    features: list[torch.Tensor]  # (T, n_mfcc) normalised
    targets: list[torch.Tensor]  # (T, n_out) normalised
    target_mean: np.ndarray  # (n_out,) the targets' mean before normalisation: the constant predictor
    euler_true: list[np.ndarray] | None  # (T, Jp, 3) the recorded angles at the feature rate
    euler_target: list[np.ndarray] | None  # (T, Jp, 3) the Euler target as regressed (Euler targets only)
    # features[i] holds `context` frames of audio either side of its targets' frames (`windows`), which
    # GestureNet reads with with_context=True; 0: features and targets frame for frame
    context: int = 0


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


def constant_channels(examples: Sequence[Example]) -> list[str]:
    """Labels of the channels whose training values never change (span <= CONSTANT_CHANNEL_ATOL)."""
    lo = np.min([ex.motion.values.min(axis=0) for ex in examples], axis=0)
    hi = np.max([ex.motion.values.max(axis=0) for ex in examples], axis=0)
    labels = examples[0].motion.skeleton.channel_labels
    return [labels[c] for c in np.flatnonzero(hi - lo <= CONSTANT_CHANNEL_ATOL)]


def batches(n: int, batch_size: int, generator: torch.Generator | None) -> list[list[int]]:
    """Utterance indices 0..n-1 in batches of batch_size: shuffled by `generator`, in order without one."""
    order = torch.randperm(n, generator=generator).tolist() if generator is not None else list(range(n))
    return [order[i : i + batch_size] for i in range(0, n, batch_size)]


def collate(
    data: TrainData, idx: list[int], device: torch.device
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The sequences `idx`, padded at the end: (features (B, T + 2 data.context, n_mfcc), targets (B, T,
    n_out), lengths (B,): the frames of each target)."""
    x = pad_sequence([data.features[i] for i in idx], batch_first=True).to(device)  # (B, T', n_mfcc)
    y = pad_sequence([data.targets[i] for i in idx], batch_first=True).to(device)  # (B, T, n_out)
    lengths = torch.tensor([len(data.targets[i]) for i in idx], dtype=torch.long)
    return x, y, lengths.to(device)


def windows(data: TrainData, window_frames: int, context: int) -> TrainData:
    """The utterances cut into consecutive windows of `window_frames` frames (each utterance's last window
    shorter, so no frame is dropped), each window's features with the `context` frames of audio either side
    of it (the utterance's edge frames repeated beyond its ends, as stack_context does), so a window's frames
    see the same input as in the whole utterance. Names are NAME@FIRST_FRAME. (Training data only: the
    angles kept for validation metrics are not cut.)"""
    if window_frames < 1:
        raise ValueError(f"window_frames must be >= 1, got {window_frames}")
    names, feats, targets = [], [], []
    for name, f, t in zip(data.names, data.features, data.targets, strict=True):
        padded = torch.cat([f[:1].expand(context, -1), f, f[-1:].expand(context, -1)])  # (T + 2C, n_mfcc)
        for start in range(0, len(t), window_frames):
            stop = min(len(t), start + window_frames)
            names.append(f"{name}@{start}")
            feats.append(padded[start : stop + 2 * context])
            targets.append(t[start:stop])
    return TrainData(
        names=names, features=feats, targets=targets, target_mean=data.target_mean, euler_true=None,
        euler_target=None, context=context,
    )  # fmt: skip


def split_data(
    examples: Sequence[Example],
    joints: Sequence[int],
    orders: Sequence[str],
    target: TargetConfig,
    norm: Normaliser | None,
    *,
    keep_angles: bool,
) -> tuple[TrainData, Normaliser]:
    """Normalised tensors of one split (the normaliser fitted here when `norm` is None); with keep_angles
    also the recorded angles and the Euler targets, which the validation metrics compare with."""
    rep = target.representation
    feats = [ex.features for ex in examples]
    euler = [ex.motion.rotations_deg()[:, list(joints)] for ex in examples]  # (T, Jp, 3)
    targets = [encode_targets(e, orders, rep, unwrap=target.unwrap) for e in euler]
    if norm is None:
        norm = Normaliser.fit(feats, targets, outputs=target.normalise)
    data = TrainData(
        names=[ex.name for ex in examples],
        features=[(torch.as_tensor(f) - norm.input_mean) / norm.input_std for f in feats],
        targets=[(torch.as_tensor(t) - norm.output_mean) / norm.output_std for t in targets],
        target_mean=np.concatenate(targets).astype(np.float64).mean(axis=0),
        euler_true=euler if keep_angles else None,
        euler_target=(
            [t.reshape(len(t), len(joints), 3).astype(np.float64) for t in targets]
            if keep_angles and rep == "euler" else None
        ),
    )  # fmt: skip
    return data, norm
