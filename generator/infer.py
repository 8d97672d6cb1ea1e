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
from generator.targets import decode_matrices

# the post-processing of predicted motion, by name (the stimuli and the evaluation offer the same choice)
Postprocess = Literal["paper", "savgol", "none"]
POSTPROCESS: tuple[str, ...] = get_args(Postprocess)

# The paper reduces the frame rate of the prediction and slerps back up, without saying to what rate. Our
# choice (--keyframe-fps, recorded in the stimulus manifest): 10 keyframes per second keeps a gesture stroke
# (~0.3-0.5 s) to 3-5 keyframes and removes frame-to-frame jitter.
DEFAULT_KEYFRAME_FPS = 10.0
# Savitzky-Golay window: about a quarter of a second, quadratic, so strokes keep their accelerations.
DEFAULT_SAVGOL_WINDOW_S = 0.25
DEFAULT_SAVGOL_POLYORDER = 2
# Frames per pass of the per-frame layers on long audio: the stacked input is (chunk, (2C+1) * n_mfcc), for
# the paper's features 2048 x 1326 float32, ~11 MB
FRAME_CHUNK = 2048
# Frames per stretch of the post-processing (slerp, matrices, Euler angles; 4096 x 51 joints: ~15 MB each)
POST_STRETCH_FRAMES = 4096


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


def predict(
    gen: GestureGenerator,
    features: np.ndarray,
    *,
    frames: np.ndarray | None = None,
    threads: int | None = None,
) -> np.ndarray:
    """MFCC frames (T, n_mfcc) -> de-normalised network output (T, n_out), whole utterance in one pass.

    The per-frame layers before and after the recurrent layer run on stretches of FRAME_CHUNK frames (exact:
    in eval mode a frame's output depends only on its own 2C+1 inputs), the recurrent layer on the whole
    sequence (in stretches too for generator/lstm.py's KerasLSTM), so memory grows with T only by two (T, H)
    float32 tensors and the result. `frames`: increasing frame indices (K,) whose output alone is wanted,
    e.g. the paper's keyframes; the result is then (K, n_out), the same rows as the whole output's (the
    output layer is per frame). `threads`: torch threads on CPU (default 1, see runtime.cpu_threads).
    A network whose output is not finite (a plain-ReLU LSTM can overflow on long audio) is an InferError.
    """
    model, norm, C = gen.model, gen.normaliser, gen.preset.features.context
    x = (torch.as_tensor(features, dtype=torch.float32, device=gen.device) - norm.input_mean) / norm.input_std
    x = x[None]  # (1, T, n_mfcc)
    T = x.shape[1]
    lengths = torch.tensor([T], device=gen.device)
    model.check_input(x, lengths)
    wanted = np.arange(T) if frames is None else np.asarray(frames, dtype=np.int64)
    if wanted.ndim != 1 or (
        wanted.size and (wanted[0] < 0 or wanted[-1] >= T or (np.diff(wanted) <= 0).any())
    ):
        raise InferError(f"frames must be increasing indices into the {T} frames, got {wanted!r}")
    y = np.empty((wanted.size, model.n_out), dtype=np.float64)
    with torch.inference_mode(), cpu_threads(threads, gen.device):
        h = x.new_empty(1, T, model.cfg.hidden_units)
        for start in range(0, T, FRAME_CHUNK):
            stop = min(T, start + FRAME_CHUNK)
            lo, hi = max(0, start - C), min(T, stop + C)
            n = hi - lo
            piece = model.frame_layers(
                x[:, lo:hi], torch.tensor([n], device=gen.device), frame_mask(lengths.new_tensor([n]), n)
            )
            h[:, start:stop] = piece[:, start - lo : stop - lo]
        del x, piece
        r = model.recurrent_layer(h, lengths)  # (1, T, H)
        del h
        for i in range(0, wanted.size, FRAME_CHUNK):
            rows = torch.as_tensor(wanted[i : i + FRAME_CHUNK], device=gen.device)
            real = torch.ones(1, rows.numel(), dtype=torch.bool, device=gen.device)  # one utterance
            out = model.output_layers(r[:, rows], real)
            y[i : i + rows.numel()] = (out[0] * norm.output_std + norm.output_mean).cpu().numpy()
    bad = ~np.isfinite(y).all(axis=1)
    if bad.any():
        first = int(wanted[int(np.argmax(bad))])
        raise InferError(
            f"the network's output is not finite from frame {first} ({first / gen.fps:.2f} s of "
            f"{T / gen.fps:.2f} s) on: its recurrent layer ({model.cfg.recurrent}, activation "
            f"{model.cfg.activation}) overflowed on this audio"
            + (
                ' (the plain ReLU LSTM of the paper\'s text, docs/model.md "Training the ReLU LSTM")'
                if model.cfg.activation == "relu"
                else ""
            )
        )
    return y


def keyframe_indices(n_frames: int, fps: float, keyframe_fps: float) -> np.ndarray:
    """The paper's reduced frame rate: frames nearest k / keyframe_fps seconds, and the last frame. (K,)"""
    if not keyframe_fps > 0:
        raise InferError(f"keyframe_fps must be > 0, got {keyframe_fps}")
    if keyframe_fps >= fps:
        return np.arange(n_frames)
    times = np.arange(0.0, (n_frames - 1) / fps + 1e-9, 1.0 / keyframe_fps)
    return np.unique(np.append(np.round(times * fps).astype(np.int64), n_frames - 1))


def slerp_keyframes(
    key_quats: np.ndarray, keys: np.ndarray, n_frames: int, *, start: int = 0, stop: int | None = None
) -> np.ndarray:
    """Fill every frame by slerp between the keyframes around it: (K, J, 4) at frames `keys` -> frames
    start..stop-1 (default all n_frames) (stop - start, J, 4)."""
    stop = n_frames if stop is None else stop
    if len(keys) == 1:
        return np.repeat(key_quats, stop - start, axis=0)
    frames = np.arange(start, stop)
    seg = np.clip(np.searchsorted(keys, frames, side="right") - 1, 0, len(keys) - 2)  # (F,)
    k0, k1 = keys[seg], keys[seg + 1]
    u = (frames - k0) / (k1 - k0)  # (F,) in [0, 1]
    return rotations.quat_slerp(key_quats[seg], key_quats[seg + 1], u[:, None])


def _savgol_window(n_frames: int, fps: float, window_s: float) -> int:
    """The odd frame count nearest window_s * fps, shortened to the sequence."""
    return min(2 * int(round(window_s * fps / 2)) + 1, n_frames if n_frames % 2 else n_frames - 1)


def _savgol(m: np.ndarray, window: int, polyorder: int) -> np.ndarray:
    """Savitzky-Golay on 6-D rotations along time: matrices (F, J, 3, 3) -> (F, J, 3, 3); a window of no more
    than polyorder frames (too short a sequence for the polynomial) returns them unchanged."""
    if window <= polyorder:
        return m
    six = savgol_filter(rotations.matrix_to_sixd(m), window, polyorder, axis=0, mode="interp")
    return rotations.sixd_to_matrix(six)


def describe_postprocess(
    postprocess: str,
    *,
    keyframe_fps: float = DEFAULT_KEYFRAME_FPS,
    savgol_window_s: float = DEFAULT_SAVGOL_WINDOW_S,
    savgol_polyorder: int = DEFAULT_SAVGOL_POLYORDER,
) -> str:
    """A post-processing in words, with its parameters: what `evaluate` writes beside each row."""
    if postprocess == "paper":
        return f"paper (keyframes at {keyframe_fps:g} fps, slerp between them)"
    if postprocess == "savgol":
        return f"savgol ({savgol_window_s:g} s window, order {savgol_polyorder}, on 6-D rotations)"
    if postprocess == "none":
        return "none (the network's output)"
    raise InferError(f"postprocess must be one of {POSTPROCESS}, got {postprocess!r}")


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
    orders, rep, T = gen.orders, gen.preset.target.representation, len(features)
    if postprocess == "paper":  # only the keyframes need the output layer and decoding
        keys = keyframe_indices(T, cfg.fps, keyframe_fps)
        y = predict(gen, features, frames=keys)  # (K, n_out)
    else:
        y = predict(gen, features)  # (T, n_out)
    del features
    # the template pose in every frame, each predicted joint's three rotation channels written below, stretch
    # by stretch: memory does not grow with the audio beyond this result and the network's output
    values = np.repeat(gen.template.values[:1], T, axis=0)  # (T, C)
    cols = gen.template.skeleton.rotation_columns[list(gen.joints)].reshape(-1)  # (Jp * 3,)
    if postprocess == "paper":
        q = rotations.quat_continuity(rotations.matrix_to_quat(decode_matrices(y, orders, rep)), axis=0)
        del y

        def matrices(a: int, b: int) -> np.ndarray:
            return rotations.quat_to_matrix(slerp_keyframes(q, keys, T, start=a, stop=b))
    elif postprocess == "savgol":
        window = _savgol_window(T, cfg.fps, savgol_window_s)
        half = window // 2

        def matrices(a: int, b: int) -> np.ndarray:
            # the filter's output at a frame reads the `window` frames around it: a stretch is filtered
            # with half a window more on each side (exactly the whole sequence's values on the stretch)
            lo, hi = max(0, a - half), min(T, b + half)
            if hi - lo < window:  # a short stretch at an end: the filter needs a whole window
                lo = max(0, hi - window)
                hi = min(T, lo + window)
            m = _savgol(decode_matrices(y[lo:hi], orders, rep), window, savgol_polyorder)
            return m[a - lo : b - lo]
    else:

        def matrices(a: int, b: int) -> np.ndarray:
            return decode_matrices(y[a:b], orders, rep)

    unwrapped = None  # the last stretch's end, carried: the Euler angles are continuous in time
    for a in range(0, T, POST_STRETCH_FRAMES):
        b = min(T, a + POST_STRETCH_FRAMES)
        if postprocess == "none" and rep == "euler":  # the network's own angles, as predicted
            values[a:b, cols] = y[a:b]
            continue
        euler = rotations.matrix_to_euler_joints(matrices(a, b), orders)  # (n, Jp, 3)
        euler, unwrapped = rotations.unwrap_deg_continued(euler, unwrapped)
        values[a:b, cols] = euler.reshape(b - a, -1)
    values.flags.writeable = False  # Motion takes a read-only array as its own instead of copying it
    motion = gen.template.with_values(values, frame_time_s=1.0 / cfg.fps)
    if fps is not None and not math.isclose(fps, cfg.fps, rel_tol=1e-9):
        motion = rotations.resample_motion(motion, fps)
    return motion


def predict_for_audio(
    gen: GestureGenerator,
    audio: np.ndarray,
    *,
    sr: int,
    fps: float,
    n_frames: int,
    postprocess: Postprocess,
    keyframe_fps: float = DEFAULT_KEYFRAME_FPS,
) -> Motion:
    """The model's motion for `audio`, exactly n_frames long at fps (a stimulus, a system under evaluation).

    The network runs on the audio alone, so every frame it computes is its prediction for that audio and
    nothing else (appended silence would reach every frame through the backward recurrence and the context
    window). Its last frame is the last whole feature hop, up to one hop before the audio ends; the display
    frames after it (at most one hop plus one display frame) hold that frame's pose. Asking for more frames
    than that is an error.
    """
    motion = generate_motion(gen, audio, sr=sr, postprocess=postprocess, keyframe_fps=keyframe_fps)
    audio_s = _mono(audio).size / sr
    wanted_s = (n_frames - 1) / fps
    hop_s = 1.0 / gen.fps
    if wanted_s > audio_s + 1e-9 or wanted_s > motion.duration_s + hop_s + 1.0 / fps + 1e-9:
        raise InferError(
            f"asked for {n_frames} frames at {fps:g} fps ({wanted_s:.3f} s) for audio of {audio_s:.3f} s: "
            "a prediction covers its audio only"
        )
    # network frames after the last one, holding its pose, until the display frames are covered
    extra = max(0, math.ceil((wanted_s - motion.duration_s) * gen.fps - 1e-9))
    if extra:
        motion = motion.with_values(np.concatenate([motion.values, np.repeat(motion.values[-1:], extra, 0)]))
    if not math.isclose(fps, gen.fps, rel_tol=1e-9):
        motion = rotations.resample_motion(motion, fps)
    return motion.slice_frames(0, n_frames)


# --------------------------------------------------------------------------------------------------------
# command line


def add_generate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("speech", type=Path, help="speech WAV (any sample rate; stereo is mixed down)")
    parser.add_argument("--checkpoint", type=Path, required=True, help="final.pt or best.pt of a run")
    parser.add_argument("-o", "--out", type=Path, required=True, help="BVH file to write")
    parser.add_argument("--fps", type=float, help="output frame rate (default: the model's feature rate)")
    parser.add_argument("--postprocess", choices=POSTPROCESS, default="paper", help="default: paper")
    parser.add_argument(
        "--keyframe-fps", type=float, default=DEFAULT_KEYFRAME_FPS,
        help="keyframes per second of --postprocess paper (default %(default)s, our choice: the paper "
        "gives none)",
    )  # fmt: skip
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
