"""Objective motion metrics (docs/motion.md's table): plain numpy functions on Euler angles, rotation
matrices and forward-kinematics joint positions. `generator.evaluate` applies them to held-out utterances.
"""

from __future__ import annotations

import numpy as np

from generator.errors import InputError
from generator.rotations import geodesic_angle_deg

BEAT_SIGMA_S = 0.1  # docs/motion.md: beat consistency uses sigma = 0.1 s


class MetricsError(InputError):
    """Arrays a metric cannot be computed on: mismatched shapes, too few frames, empty onsets."""


def _same_shape(a: np.ndarray, b: np.ndarray, what: str) -> None:
    if a.shape != b.shape:
        raise MetricsError(f"{what}: predicted shape {a.shape} differs from the reference shape {b.shape}")


def _angle_pair(pred_deg: np.ndarray, true_deg: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred_deg, dtype=np.float64)
    true = np.asarray(true_deg, dtype=np.float64)
    _same_shape(pred, true, what)
    if pred.ndim == 0 or pred.shape[0] == 0:
        raise MetricsError(f"{what}: no frames (shape {pred.shape})")
    return pred, true


def euler_mse_deg2(pred_deg: np.ndarray, true_deg: np.ndarray) -> float:
    """The paper's loss (Table 1: BiLSTM 28.106, simple RNN 217.477): the mean squared error of Euler angles
    in degrees squared, taken as given: no wrapping, no unwrapping, no whole turns removed.

    pred_deg, true_deg: (F, ...) angles in degrees, time on axis 0 (e.g. (F, J, 3)); the mean is over every
    value, as Keras' mean_squared_error over frames and output columns. This is the one definition of the
    Table 1 number: the training log (`val_euler_mse_deg2`, and the `paper` preset's loss itself), `evaluate`
    and docs/model.md all use it. A 360-degree difference counts as 360 degrees, as it did for the paper's
    network, which regressed the angles as the BVH holds them.
    """
    pred, true = _angle_pair(pred_deg, true_deg, "euler_mse_deg2")
    return float(np.mean((pred - true) ** 2))


def wrapped_euler_mse_deg2(pred_deg: np.ndarray, true_deg: np.ndarray) -> float:
    """Mean squared Euler angle error in degrees squared with each difference wrapped into [-180, 180) first.

    Not the paper's loss: it forgives whole turns, so it compares systems whose angles may lie on another
    turn than the file's (unwrapped targets, 6-D or quaternion outputs decoded to Euler angles, post-processed
    or resampled motion). Never larger than euler_mse_deg2 of the same arrays.
    """
    pred, true = _angle_pair(pred_deg, true_deg, "wrapped_euler_mse_deg2")
    d = np.mod(pred - true + 180.0, 360.0) - 180.0
    return float(np.mean(d * d))


def geodesic_error_deg(pred_mats: np.ndarray, true_mats: np.ndarray) -> float:
    """Mean geodesic angle in degrees between predicted and reference rotations.

    pred_mats, true_mats: (F, J, 3, 3) rotation matrices; the mean is over frames x joints of the angle of
    pred^T true, which is wrap- and order-independent (0 to 180 degrees).
    """
    pred = np.asarray(pred_mats, dtype=np.float64)
    true = np.asarray(true_mats, dtype=np.float64)
    _same_shape(pred, true, "geodesic_error_deg")
    if pred.shape[-2:] != (3, 3):
        raise MetricsError(f"geodesic_error_deg: expected (..., 3, 3) matrices, got shape {pred.shape}")
    return float(np.mean(geodesic_angle_deg(pred, true)))


def average_position_error(pred_pos: np.ndarray, true_pos: np.ndarray) -> float:
    """Mean over frames and joints of the Euclidean distance between positions (F, J, 3), in their units."""
    pred = np.asarray(pred_pos, dtype=np.float64)
    true = np.asarray(true_pos, dtype=np.float64)
    _same_shape(pred, true, "average_position_error")
    return float(np.mean(np.linalg.norm(pred - true, axis=-1)))


def _difference_norms(positions: np.ndarray, order: int, fps: float, what: str) -> np.ndarray:
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[-1] != 3:
        raise MetricsError(f"{what}: expected positions of shape (F, J, 3), got {pos.shape}")
    if pos.shape[0] <= order:
        raise MetricsError(f"{what}: needs at least {order + 1} frames, got {pos.shape[0]}")
    if not fps > 0:
        raise MetricsError(f"{what}: fps must be positive, got {fps}")
    return np.linalg.norm(np.diff(pos, n=order, axis=0), axis=-1) * fps**order  # (F - order, J)


def joint_speeds(positions: np.ndarray, *, fps: float) -> np.ndarray:
    """Speed of every joint between consecutive frames: (F, J, 3) -> (F - 1, J), in units per second."""
    return _difference_norms(positions, 1, fps, "joint_speeds")


def average_acceleration(positions: np.ndarray, *, fps: float) -> float:
    """Mean norm of the second time difference of positions (F, J, 3) x fps^2, in units per second^2."""
    return float(np.mean(_difference_norms(positions, 2, fps, "average_acceleration")))


def average_jerk(positions: np.ndarray, *, fps: float) -> float:
    """Mean norm of the third time difference of positions (F, J, 3) x fps^3, in units per second^3."""
    return float(np.mean(_difference_norms(positions, 3, fps, "average_jerk")))


def speed_histogram(speeds: np.ndarray, bin_edges: np.ndarray) -> np.ndarray:
    """Normalised histogram (sums to 1) of speeds over the given increasing bin edges (B + 1,) -> (B,).

    Speeds above the last edge are counted in the last bin and below the first edge in the first, so that
    every speed counts and two systems are compared over the same support.
    """
    edges = np.asarray(bin_edges, dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise MetricsError(f"speed_histogram: bin edges must be 2 or more increasing values, got {edges}")
    values = np.asarray(speeds, dtype=np.float64).ravel()
    if values.size == 0:
        raise MetricsError("speed_histogram: no speeds")
    counts, _ = np.histogram(np.clip(values, edges[0], edges[-1]), bins=edges)
    return counts / counts.sum()


def hellinger_distance(p: np.ndarray, q: np.ndarray) -> float:
    """sqrt(1 - sum_i sqrt(p_i q_i)) between two histograms over the same bins (each normalised to sum 1)."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    _same_shape(p, q, "hellinger_distance")
    for name, h in (("p", p), ("q", q)):
        if np.any(h < 0) or not np.isclose(h.sum(), 1.0):
            raise MetricsError(
                f"hellinger_distance: {name} must be non-negative and sum to 1, sums to {h.sum()}"
            )
    # rounding can push the sum of sqrt(p q) a hair above 1
    return float(np.sqrt(max(0.0, 1.0 - np.sum(np.sqrt(p * q)))))


def motion_beat_times_s(positions: np.ndarray, *, fps: float) -> np.ndarray:
    """Motion beats: times (s) of strict local minima of the mean joint speed. (F, J, 3) -> (n_beats,).

    Speed sample i lies between frames i and i + 1, at time (i + 0.5) / fps. A motion that never changes
    speed (a held pose) has no beats.
    """
    mean_speed = joint_speeds(positions, fps=fps).mean(axis=1)  # (F - 1,)
    mid = mean_speed[1:-1]
    minima = np.flatnonzero((mid < mean_speed[:-2]) & (mid < mean_speed[2:])) + 1
    return (minima + 0.5) / fps


def beat_alignment_scores(
    onset_times_s: np.ndarray, beat_times_s: np.ndarray, *, sigma_s: float = BEAT_SIGMA_S
) -> np.ndarray:
    """exp(-d^2 / (2 sigma^2)) per audio onset, d = distance (s) to the nearest motion beat. -> (n_onsets,)

    With no motion beats at all every onset scores 0 (d is infinite).
    """
    if not sigma_s > 0:
        raise MetricsError(f"beat_alignment_scores: sigma_s must be positive, got {sigma_s}")
    onsets = np.asarray(onset_times_s, dtype=np.float64).ravel()
    beats = np.sort(np.asarray(beat_times_s, dtype=np.float64).ravel())
    if beats.size == 0:
        return np.zeros_like(onsets)
    # nearest beat of each onset: the one just before or just after it in the sorted beats
    right = np.clip(np.searchsorted(beats, onsets), 0, beats.size - 1)
    left = np.clip(right - 1, 0, beats.size - 1)
    d = np.minimum(np.abs(onsets - beats[left]), np.abs(onsets - beats[right]))
    return np.exp(-(d**2) / (2.0 * sigma_s**2))


# ------------------------------------------------- per joint (generator/system_scores.py, evaluate-systems)


def acceleration_norms(positions: np.ndarray, *, fps: float) -> np.ndarray:
    """Norm of the second time difference x fps^2 per frame and joint: (F, J, 3) -> (F - 2, J), u / s^2.

    average_acceleration is its mean; pooled over files, concatenate these first (frame-weighted)."""
    return _difference_norms(positions, 2, fps, "acceleration_norms")


def jerk_norms(positions: np.ndarray, *, fps: float) -> np.ndarray:
    """Norm of the third time difference x fps^3 per frame and joint: (F, J, 3) -> (F - 3, J), u / s^3."""
    return _difference_norms(positions, 3, fps, "jerk_norms")


def speed_histograms_per_joint(speeds: np.ndarray, bin_edges: np.ndarray) -> np.ndarray:
    """One normalised histogram per joint: speeds (N, J) over per-joint edges (J, B + 1) -> (J, B).

    Each joint is binned as speed_histogram does (speeds outside the edges in the end bins)."""
    values = np.asarray(speeds, dtype=np.float64)
    edges = np.asarray(bin_edges, dtype=np.float64)
    if values.ndim != 2 or edges.ndim != 2 or edges.shape[0] != values.shape[1]:
        raise MetricsError(
            f"speed_histograms_per_joint: speeds (N, J) and edges (J, B + 1) expected, got {values.shape} "
            f"and {edges.shape}"
        )
    return np.stack([speed_histogram(values[:, j], edges[j]) for j in range(values.shape[1])])


def hellinger_per_joint(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """hellinger_distance row by row of two (J, B) stacks of histograms -> (J,)."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    _same_shape(p, q, "hellinger_per_joint")
    if p.ndim != 2:
        raise MetricsError(f"hellinger_per_joint: expected (J, B) histograms, got shape {p.shape}")
    return np.array([hellinger_distance(a, b) for a, b in zip(p, q, strict=True)])
