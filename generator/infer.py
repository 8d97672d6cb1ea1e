"""Inference: a trained checkpoint + speech audio -> a Motion (and BVH file) on the training skeleton.

Last step of the generator's data flow: loads what generator/train.py saved, runs generator/model.py's network
over the whole utterance, decodes the rotation target, fills the channels it does not predict from the
training template pose, and smooths ("paper": keyframes + slerp, "savgol": a filter on 6-D rotations).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from generator import audio as audio_mod
from generator import rotations
from generator.bvh import Motion, Skeleton, write_bvh
from generator.model import GestureNet, frame_mask
from generator.presets import Preset
from generator.train import (
    CHECKPOINT_FORMAT,
    Normaliser,
    choose_device,
    cpu_threads,
    decode_matrices,
    matrices_to_euler,
    skeleton_from_dict,
)

Postprocess = Literal["paper", "savgol", "none"]
POSTPROCESS: tuple[str, ...] = ("paper", "savgol", "none")

# The paper reduces the frame rate of the prediction and slerps back up, without saying to what rate; 10
# keyframes per second keeps a gesture stroke (~0.3-0.5 s) to 3-5 keyframes and removes frame-to-frame jitter.
DEFAULT_KEYFRAME_FPS = 10.0
# Savitzky-Golay window: about a quarter of a second, quadratic, so strokes keep their accelerations.
DEFAULT_SAVGOL_WINDOW_S = 0.25
DEFAULT_SAVGOL_POLYORDER = 2
# Frames per pass of the per-frame layers on long audio: the stacked input is (chunk, (2C+1) * n_mfcc).
FRAME_CHUNK = 8192


class InferError(ValueError):
    """A checkpoint, audio input or option that inference cannot use."""


@dataclass(frozen=True, eq=False)
class Generator:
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
    def config(self) -> dict[str, Any]:
        return self.preset.to_dict()

    @property
    def orders(self) -> list[str]:
        return [self.skeleton.rotation_order(j) for j in self.joints]


def load_checkpoint(path: str | Path, *, device: str | torch.device | None = None) -> Generator:
    """Read a best.pt / last.pt written by generator/train.py (with torch.load(weights_only=True))."""
    path = Path(path)
    if not path.is_file():
        raise InferError(f"{path}: no such checkpoint")
    try:
        ckpt = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises many types for a file that is not a checkpoint
        raise InferError(f"{path}: not a readable torch checkpoint: {exc}") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise InferError(f"{path}: not a generator checkpoint (format {CHECKPOINT_FORMAT!r} expected)")
    device = choose_device(device)
    preset = Preset.from_dict(ckpt["preset"])
    skeleton = skeleton_from_dict(ckpt["skeleton"])
    joints = tuple(skeleton.joint_index(n) for n in ckpt["predicted_joints"])
    model = GestureNet(
        preset.model, n_mfcc=preset.features.n_mfcc, context=preset.features.context, n_out=int(ckpt["n_out"])
    )
    model.load_state_dict(ckpt["model_state"])
    model.to(device).eval()
    norm = Normaliser.from_dict(ckpt["normaliser"]).to(device)
    template_values = ckpt["template_values"].numpy().astype(np.float64)[None, :]
    template = Motion(skeleton, float(ckpt["frame_time_s"]), template_values, source=str(path))
    skip = {"model_state", "optimizer_state", "normaliser", "template_values", "skeleton", "rng"}
    info = {k: v for k, v in ckpt.items() if k not in skip}
    return Generator(model, preset, norm, skeleton, joints, template, device, path, info)


def _mono(samples: np.ndarray) -> np.ndarray:
    a = np.asarray(samples, dtype=np.float32)
    if a.ndim == 2:  # (n_samples, n_channels), soundfile's layout
        a = a.mean(axis=1)
    if a.ndim != 1:
        raise InferError(f"audio must be (n_samples,) or (n_samples, n_channels), got shape {a.shape}")
    if a.size == 0:
        raise InferError("audio has 0 samples")
    if not np.isfinite(a).all():
        raise InferError(f"audio has {int((~np.isfinite(a)).sum())} non-finite samples")
    return a


def predict(gen: Generator, features: np.ndarray, *, threads: int | None = None) -> np.ndarray:
    """MFCC frames (T, n_mfcc) -> de-normalised network output (T, n_out), whole utterance in one pass.

    The per-frame layers run on overlapping stretches of FRAME_CHUNK frames (exact: each frame sees its own
    2C+1 inputs), the recurrent layer on the whole sequence, so memory grows with T only by (T, H) tensors.
    `threads`: torch threads on CPU (default 1, see train.cpu_threads).
    """
    model, norm, C = gen.model, gen.normaliser, gen.preset.features.context
    x = (torch.as_tensor(features, dtype=torch.float32, device=gen.device) - norm.input_mean) / norm.input_std
    x = x[None]  # (1, T, n_mfcc)
    T = x.shape[1]
    lengths = torch.tensor([T], device=gen.device)
    model.check_input(x, lengths)
    with torch.inference_mode(), cpu_threads(threads, gen.device):
        parts = []
        for start in range(0, T, FRAME_CHUNK):
            stop = min(T, start + FRAME_CHUNK)
            lo, hi = max(0, start - C), min(T, stop + C)
            piece = x[:, lo:hi]
            n = hi - lo
            h = model.frame_layers(
                piece, torch.tensor([n], device=gen.device), frame_mask(lengths.new_tensor([n]), n)
            )
            parts.append(h[:, start - lo : start - lo + stop - start])
        h = torch.cat(parts, dim=1)  # (1, T, H)
        y = model.sequence_layers(h, lengths, frame_mask(lengths, T))[0]  # (T, n_out)
        y = y * norm.output_std + norm.output_mean
    return y.cpu().numpy().astype(np.float64)


def keyframe_indices(n_frames: int, fps: float, keyframe_fps: float) -> np.ndarray:
    """The paper's reduced frame rate: frames nearest k / keyframe_fps seconds, and the last frame. (K,)"""
    if not keyframe_fps > 0:
        raise InferError(f"keyframe_fps must be > 0, got {keyframe_fps}")
    if keyframe_fps >= fps:
        return np.arange(n_frames)
    times = np.arange(0.0, (n_frames - 1) / fps + 1e-9, 1.0 / keyframe_fps)
    return np.unique(np.append(np.round(times * fps).astype(np.int64), n_frames - 1))


def slerp_keyframes(key_quats: np.ndarray, keys: np.ndarray, n_frames: int) -> np.ndarray:
    """Fill every frame by slerp between the keyframes around it: (K, J, 4) at frames `keys` -> (F, J, 4)."""
    if len(keys) == 1:
        return np.repeat(key_quats, n_frames, axis=0)
    frames = np.arange(n_frames)
    seg = np.clip(np.searchsorted(keys, frames, side="right") - 1, 0, len(keys) - 2)  # (F,)
    k0, k1 = keys[seg], keys[seg + 1]
    u = (frames - k0) / (k1 - k0)  # (F,) in [0, 1]
    return rotations.quat_slerp(key_quats[seg], key_quats[seg + 1], u[:, None])


def _savgol(m: np.ndarray, fps: float, window_s: float, polyorder: int) -> np.ndarray:
    """Savitzky-Golay on 6-D rotations along time: matrices (F, J, 3, 3) -> (F, J, 3, 3).

    The window is the odd frame count nearest window_s * fps, shortened to the sequence; too short a
    sequence for the polynomial (<= polyorder frames) is returned unchanged.
    """
    from scipy.signal import savgol_filter

    F = m.shape[0]
    window = min(2 * int(round(window_s * fps / 2)) + 1, F if F % 2 else F - 1)
    if window <= polyorder:
        return m
    six = savgol_filter(rotations.matrix_to_sixd(m), window, polyorder, axis=0, mode="interp")
    return rotations.sixd_to_matrix(six)


def generate_motion(
    gen: Generator,
    audio: np.ndarray,
    *,
    sr: int,
    fps: float | None = None,
    postprocess: Postprocess = "paper",
    keyframe_fps: float = DEFAULT_KEYFRAME_FPS,
    savgol_window_s: float = DEFAULT_SAVGOL_WINDOW_S,
    savgol_polyorder: int = DEFAULT_SAVGOL_POLYORDER,
) -> Motion:
    """Speech samples (n_samples,) or (n_samples, n_channels) at `sr` Hz -> Motion on the training skeleton.

    The network runs at the feature rate (gen.fps: 100 fps for the paper); `fps` resamples the result (slerp)
    to another rate, e.g. the original motion's. `postprocess`: "paper" keeps keyframes at `keyframe_fps` and
    slerps between them; "savgol" filters the 6-D rotations (savgol_window_s, savgol_polyorder); "none" writes
    the network's output. Channels the network does not predict (root and other position channels, excluded
    joints) hold the training template pose. The result's Euler angles are continuous in time.
    """
    if postprocess not in POSTPROCESS:
        raise InferError(f"postprocess must be one of {POSTPROCESS}, got {postprocess!r}")
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise InferError(f"fps must be a positive number, got {fps}")
    cfg = gen.preset.features
    samples = _mono(audio)
    if sr != cfg.sr:
        import librosa

        samples = librosa.resample(samples, orig_sr=sr, target_sr=cfg.sr, res_type="soxr_hq")
    features = audio_mod.mfcc(samples, cfg)  # (T, n_mfcc)
    y = predict(gen, features)  # (T, n_out)
    orders = gen.orders
    rep = gen.preset.target.representation
    T = y.shape[0]
    euler = np.repeat(gen.template.rotations_deg(), T, axis=0)  # (T, J, 3)
    if postprocess == "none":
        if rep == "euler":
            euler[:, list(gen.joints)] = y.reshape(T, len(orders), 3)
        else:
            euler[:, list(gen.joints)] = matrices_to_euler(decode_matrices(y, orders, rep), orders)
    else:
        if postprocess == "paper":  # only the keyframes need decoding
            keys = keyframe_indices(T, cfg.fps, keyframe_fps)
            q = rotations.matrix_to_quat(decode_matrices(y[keys], orders, rep))  # (K, Jp, 4)
            m = rotations.quat_to_matrix(slerp_keyframes(rotations.quat_continuity(q, axis=0), keys, T))
        else:
            m = _savgol(decode_matrices(y, orders, rep), cfg.fps, savgol_window_s, savgol_polyorder)
        euler[:, list(gen.joints)] = matrices_to_euler(m, orders)
    motion = gen.template.with_rotations(euler, frame_time_s=1.0 / cfg.fps)
    if fps is not None and not math.isclose(fps, cfg.fps, rel_tol=1e-9):
        motion = rotations.resample_motion(motion, fps)
    return motion


# --------------------------------------------------------------------------------------------------------
# command line


def add_generate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", type=Path, help="best.pt or last.pt of a training run")
    parser.add_argument("speech", type=Path, help="speech WAV (any sample rate; stereo is mixed down)")
    parser.add_argument("-o", "--out", type=Path, required=True, help="BVH file to write")
    parser.add_argument("--fps", type=float, help="output frame rate (default: the model's feature rate)")
    parser.add_argument("--postprocess", choices=POSTPROCESS, default="paper", help="default: paper")
    parser.add_argument(
        "--keyframe-fps", type=float, default=DEFAULT_KEYFRAME_FPS, help="for --postprocess paper"
    )
    parser.add_argument("--device", help="cpu or cuda (default: cuda when present)")


def run_generate(args: argparse.Namespace) -> int:
    try:
        gen = load_checkpoint(args.checkpoint, device=args.device)
        samples = audio_mod.load_wav(args.speech, sr=gen.preset.features.sr)
        motion = generate_motion(
            gen, samples, sr=gen.preset.features.sr, fps=args.fps, postprocess=args.postprocess,
            keyframe_fps=args.keyframe_fps,
        )  # fmt: skip
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_bvh(motion, args.out)
    except ValueError as exc:  # every module's error type (InferError, AudioError, BVHError...) is one
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.out}: {motion.n_frames} frames at {motion.fps:g} fps ({motion.duration_s:.2f} s)")
    return 0
