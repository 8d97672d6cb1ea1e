"""Inference: a trained checkpoint + speech audio -> a Motion (and BVH file) on the training skeleton.

Last step of the generator's data flow: loads what generator/train.py saved, runs generator/model.py's network
over the whole utterance, decodes the rotation target, fills the channels it does not predict from the
training template pose, and smooths ("paper": keyframes + slerp, "savgol": a filter on 6-D rotations).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Literal, get_args

import numpy as np
import torch
from scipy.signal import savgol_filter

from generator import audio as audio_mod
from generator import rotations
from generator.bvh import Motion, write_bvh
from generator.checkpoint import GestureGenerator, load_checkpoint
from generator.errors import InputError
from generator.model import frame_mask
from generator.runtime import cpu_threads
from generator.targets import decode_euler, decode_matrices, matrices_to_euler

# the post-processing of predicted motion, by name (the stimuli and the evaluation offer the same choice)
Postprocess = Literal["paper", "savgol", "none"]
POSTPROCESS: tuple[str, ...] = get_args(Postprocess)

# The paper reduces the frame rate of the prediction and slerps back up, without saying to what rate; 10
# keyframes per second keeps a gesture stroke (~0.3-0.5 s) to 3-5 keyframes and removes frame-to-frame jitter.
DEFAULT_KEYFRAME_FPS = 10.0
# Savitzky-Golay window: about a quarter of a second, quadratic, so strokes keep their accelerations.
DEFAULT_SAVGOL_WINDOW_S = 0.25
DEFAULT_SAVGOL_POLYORDER = 2
# Frames per pass of the per-frame layers on long audio: the stacked input is (chunk, (2C+1) * n_mfcc).
FRAME_CHUNK = 8192


class InferError(InputError):
    """An audio input or option that inference cannot use."""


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


def predict(gen: GestureGenerator, features: np.ndarray, *, threads: int | None = None) -> np.ndarray:
    """MFCC frames (T, n_mfcc) -> de-normalised network output (T, n_out), whole utterance in one pass.

    The per-frame layers run on overlapping stretches of FRAME_CHUNK frames (exact: each frame sees its own
    2C+1 inputs), the recurrent layer on the whole sequence, so memory grows with T only by (T, H) tensors.
    `threads`: torch threads on CPU (default 1, see runtime.cpu_threads).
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
    F = m.shape[0]
    window = min(2 * int(round(window_s * fps / 2)) + 1, F if F % 2 else F - 1)
    if window <= polyorder:
        return m
    six = savgol_filter(rotations.matrix_to_sixd(m), window, polyorder, axis=0, mode="interp")
    return rotations.sixd_to_matrix(six)


def generate_motion(
    gen: GestureGenerator,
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
        samples = audio_mod.resample(samples, orig_sr=sr, sr=cfg.sr)
    features = audio_mod.mfcc(samples, cfg)  # (T, n_mfcc)
    y = predict(gen, features)  # (T, n_out)
    orders = gen.orders
    rep = gen.preset.target.representation
    T = y.shape[0]
    euler = np.repeat(gen.template.rotations_deg(), T, axis=0)  # (T, J, 3)
    if postprocess == "none":
        euler[:, list(gen.joints)] = decode_euler(y, orders, rep)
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


def predict_for_audio(
    gen: GestureGenerator, audio: np.ndarray, *, sr: int, fps: float, n_frames: int, postprocess: Postprocess
) -> Motion:
    """The model's motion for `audio`, exactly n_frames long at fps (a stimulus, a system under evaluation).

    The network's last frame is the last whole feature hop, up to one hop before the audio ends, and
    resampling to fps floors once more; so the audio is given a tail of silence of one hop plus two display
    frames, and the prediction is cut at the audio's frame count.
    """
    tail = np.zeros(int(np.ceil((gen.preset.features.hop_s + 2.0 / fps) * sr)), dtype=np.float32)
    motion = generate_motion(gen, np.concatenate([audio, tail]), sr=sr, fps=fps, postprocess=postprocess)
    if motion.n_frames < n_frames:
        raise InferError(f"the model gave {motion.n_frames} frames at {fps:g} fps for audio of {n_frames}")
    return motion.slice_frames(0, n_frames)


# --------------------------------------------------------------------------------------------------------
# command line


def add_generate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("speech", type=Path, help="speech WAV (any sample rate; stereo is mixed down)")
    parser.add_argument("--checkpoint", type=Path, required=True, help="best.pt or last.pt of a training run")
    parser.add_argument("-o", "--out", type=Path, required=True, help="BVH file to write")
    parser.add_argument("--fps", type=float, help="output frame rate (default: the model's feature rate)")
    parser.add_argument("--postprocess", choices=POSTPROCESS, default="paper", help="default: paper")
    parser.add_argument(
        "--keyframe-fps", type=float, default=DEFAULT_KEYFRAME_FPS, help="for --postprocess paper"
    )
    parser.add_argument("--device", help="cpu or cuda (default: cuda when present)")


def run_generate(args: argparse.Namespace) -> int:
    gen = load_checkpoint(args.checkpoint, device=args.device)
    samples = audio_mod.load_wav(args.speech, sr=gen.preset.features.sr)
    motion = generate_motion(
        gen, samples, sr=gen.preset.features.sr, fps=args.fps, postprocess=args.postprocess,
        keyframe_fps=args.keyframe_fps,
    )  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_bvh(motion, args.out)
    print(f"{args.out}: {motion.n_frames} frames at {motion.fps:g} fps ({motion.duration_s:.2f} s)")
    return 0
