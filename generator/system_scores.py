"""The field's numerical metrics (docs/motion.md's table) of several systems' motion against a reference, all
at one evaluation frame rate: the tables and histograms behind `evaluate-systems`' report (eval_report.py).

Works on Motions in memory (any fps and rotation orders per file; generator/systems.py reads the folders).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from generator import metrics
from generator.bvh import Motion
from generator.errors import InputError
from generator.fgd import FGDEncoder, frechet_distance
from generator.kinematics import forward_kinematics
from generator.rotations import resample_motion, resampled_frame_count
from generator.systems import evaluation_fps

# metrics.csv columns in order; positions in the skeleton's file units (u)
COLUMNS = (
    "system",  # a --system NAME, or `reference` (the natural motion's own values)
    "files",
    "frames",  # evaluated frames per joint, at the evaluation fps, all files together
    "ape",  # average position error to the reference, u
    "jerk",  # average jerk, u / s^3
    "jerk_ref",  # the reference's, on the same frames
    "acceleration",  # average acceleration, u / s^2
    "acceleration_ref",
    "speed_hellinger",  # Hellinger distance of the pooled joint-speed histograms (all joints)
    "speed_hellinger_joints",  # mean over joints of the per-joint Hellinger distances
    "beat_consistency",  # mean over audio onsets of exp(-d^2 / (2 sigma^2)); empty without audio
    "beat_consistency_ref",
    "fgd",  # Frechet gesture distance to the reference's clips; empty without an encoder
)

PER_JOINT_COLUMNS = ["system", "joint", "group", "top_speed", "speed_hellinger", "jerk", "jerk_ref"]

# joint groups by name (after any `namespace:`), first match wins; sides from Left/Right, L/R prefixes, _L/_R
_PARTS = (
    ("hand", re.compile(r"hand|thumb|index|middle|ring|pinky|finger|wrist|carpal", re.IGNORECASE)),
    ("arm", re.compile(r"shoulder|collar|clavicle|arm|elbow|humerus|radius", re.IGNORECASE)),
    ("leg", re.compile(r"leg|thigh|knee|shin|calf|ankle|foot|toe|femur|tibia|hip(?!s)", re.IGNORECASE)),
    ("head", re.compile(r"head|neck|jaw|eye|nose", re.IGNORECASE)),
)
_LEFT = re.compile(r"left|^L(?=[A-Z_])|^l_|_L$|_l$|\.L$", re.IGNORECASE)
_RIGHT = re.compile(r"right|^R(?=[A-Z_])|^r_|_R$|_r$|\.R$", re.IGNORECASE)
GROUP_ORDER = ("torso", "head", "left arm", "right arm", "left hand", "right hand", "left leg", "right leg")


class ScoreError(InputError):
    """Motion that cannot be scored as asked (lengths too far apart, a reference that never moves)."""


@dataclass(frozen=True)
class ScoreConfig:
    """How systems are compared. Speed histograms: `speed_bins` equal bins from 0 to the reference's
    `speed_top_quantile` joint speed (pooled over joints and frames for the overall one; each joint's own for
    the per-joint ones, the pooled edges where a joint never moves), faster speeds in the last bin."""

    fps: float | None = None  # the evaluation frame rate; None: the reference files' own (one rate)
    speed_bins: int = 50
    speed_top_quantile: float = 0.99
    beat_sigma_s: float = metrics.BEAT_SIGMA_S
    # a system's file may differ in length from the reference's by this much; both are cut to the shorter
    length_tolerance_s: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.speed_bins, int) or self.speed_bins < 2:
            raise ScoreError(f"speed_bins must be an integer >= 2, got {self.speed_bins!r}")
        if not 0 < self.speed_top_quantile <= 1:
            raise ScoreError(f"speed_top_quantile must be in (0, 1], got {self.speed_top_quantile}")
        if not self.beat_sigma_s > 0 or self.length_tolerance_s < 0:
            raise ScoreError(
                f"need beat_sigma_s > 0 and length_tolerance_s >= 0, got {self.beat_sigma_s}, "
                f"{self.length_tolerance_s}"
            )


@dataclass
class Scores:
    """What the report shows. per_joint: system, joint, group, top_speed, speed_hellinger, jerk, jerk_ref;
    per_group: system, group, joints, jerk, acceleration (the reference's own rows included)."""

    fps: float
    table: pd.DataFrame
    per_joint: pd.DataFrame
    per_group: pd.DataFrame
    speed_edges: np.ndarray  # (B + 1,) of the pooled histograms
    speed_hist: dict[str, np.ndarray] = field(default_factory=dict)  # system or `reference` -> (B,)


def joint_groups(names: Sequence[str]) -> dict[str, list[int]]:
    """Body part of each joint by its name: torso, head, left/right arm, hand, leg (GROUP_ORDER first, then
    parts whose side the name does not say); every joint is in exactly one group."""
    groups: dict[str, list[int]] = {}
    for j, name in enumerate(names):
        base = name.rsplit(":", 1)[-1]
        part = next((p for p, pattern in _PARTS if pattern.search(base)), "torso")
        if part in ("hand", "arm", "leg"):
            side = "left" if _LEFT.search(base) else "right" if _RIGHT.search(base) else ""
            part = f"{side} {part}".strip()
        groups.setdefault(part, []).append(j)
    order = [g for g in GROUP_ORDER if g in groups] + [g for g in groups if g not in GROUP_ORDER]
    return {g: groups[g] for g in order}


def _positions(motion: Motion, fps: float) -> np.ndarray:
    return forward_kinematics(resample_motion(motion, fps))  # (F, J, 3)


@dataclass
class _Pool:
    """Per-frame values of one system over all files, concatenated (frame-weighted pooling)."""

    dist: list[np.ndarray] = field(default_factory=list)  # (n, J) position errors
    jerk: list[np.ndarray] = field(default_factory=list)  # (n - 3, J)
    acc: list[np.ndarray] = field(default_factory=list)
    speed: list[np.ndarray] = field(default_factory=list)  # (n - 1, J)
    beats: list[np.ndarray] = field(default_factory=list)  # per onset
    frames: int = 0

    def add(self, pos: np.ndarray, fps: float, onsets: np.ndarray | None, sigma_s: float, where: str) -> None:
        if pos.shape[0] < 4:
            raise ScoreError(f"{where}: {pos.shape[0]} frame(s) at {fps:g} fps; jerk needs at least 4")
        self.jerk.append(metrics.jerk_norms(pos, fps=fps))
        self.acc.append(metrics.acceleration_norms(pos, fps=fps))
        self.speed.append(metrics.joint_speeds(pos, fps=fps))
        self.frames += pos.shape[0]
        if onsets is not None:
            beats = metrics.motion_beat_times_s(pos, fps=fps)
            inside = onsets[onsets <= (pos.shape[0] - 1) / fps]
            self.beats.append(metrics.beat_alignment_scores(inside, beats, sigma_s=sigma_s))

    def joined(self, name: str) -> np.ndarray:
        return np.concatenate(getattr(self, name))

    def beat_consistency(self) -> float:
        scores = np.concatenate(self.beats) if self.beats else np.empty(0)
        return float(scores.mean()) if scores.size else float("nan")


def _per_joint_edges(ref_speeds: np.ndarray, pooled: np.ndarray, cfg: ScoreConfig) -> np.ndarray:
    tops = np.quantile(ref_speeds, cfg.speed_top_quantile, axis=0)  # (J,)
    tops = np.where(tops > 0, tops, pooled[-1])
    return np.linspace(0.0, 1.0, cfg.speed_bins + 1)[None, :] * tops[:, None]  # (J, B + 1)


def score_systems(
    reference: Mapping[str, Motion],
    systems: Mapping[str, Mapping[str, Motion]],
    *,
    cfg: ScoreConfig | None = None,
    onsets_s: Mapping[str, np.ndarray] | None = None,
    encoder: FGDEncoder | None = None,
) -> Scores:
    """Score every system (NAME -> {file name -> Motion}, the reference's names) against the reference.

    Each file is resampled (slerp) to the evaluation fps and posed by forward kinematics with its own
    channels; a system's file and the reference's are cut to the shorter (at most cfg.length_tolerance_s
    apart). The first row is the reference's own values; then one row per system in the order given.
    """
    cfg = cfg or ScoreConfig()
    fps = evaluation_fps(reference, cfg.fps)
    names = list(reference)
    first = reference[names[0]]
    ref_pos = {n: _positions(reference[n], fps) for n in names}
    ref_speeds = np.concatenate([metrics.joint_speeds(p, fps=fps) for p in ref_pos.values()])  # (N, J)
    top = float(np.quantile(ref_speeds, cfg.speed_top_quantile))
    if not top > 0:
        raise ScoreError(f"{first.source}: the reference motion never moves; nothing to compare")
    edges = np.linspace(0.0, top, cfg.speed_bins + 1)
    joint_edges = _per_joint_edges(ref_speeds, edges, cfg)
    groups = joint_groups(first.skeleton.names)
    group_of = [next(g for g, idx in groups.items() if j in idx) for j in range(first.skeleton.n_joints)]
    ref_codes = None
    if encoder is not None:
        encoder.check_skeleton(first.skeleton.names, str(first.source))
        ref_codes = encoder.codes(encoder.clips([reference[n] for n in names]))

    own = _Pool()
    for n in names:
        onsets = None if onsets_s is None else onsets_s[n]
        own.add(ref_pos[n], fps, onsets, cfg.beat_sigma_s, str(reference[n].source))
    rows = [_row("reference", own, own, len(names), edges)]
    speed_hist = {"reference": metrics.speed_histogram(own.joined("speed"), edges)}
    per_joint, per_group = [], [_group_rows("reference", own, groups)]
    for system, motions in systems.items():
        pool, ref = _pool_system(motions, reference, ref_pos, fps, cfg, onsets_s)
        row = _row(system, pool, ref, len(names), edges)
        p = metrics.speed_histograms_per_joint(pool.joined("speed"), joint_edges)
        q = metrics.speed_histograms_per_joint(ref.joined("speed"), joint_edges)
        joint_h = metrics.hellinger_per_joint(p, q)
        row["speed_hellinger_joints"] = float(joint_h.mean())
        if encoder is not None and ref_codes is not None:
            # the system's motion cut to the frames scored above, at the encoder's rate
            keep = [resampled_frame_count(len(d), fps, encoder.cfg.fps) for d in pool.dist]
            codes = encoder.codes(encoder.clips([motions[n] for n in names], keep))
            if codes.shape[0] < 2:
                raise ScoreError(f"system {system!r}: fewer than 2 clips of {encoder.cfg.clip_frames} frames")
            row["fgd"] = frechet_distance(ref_codes, codes)
        rows.append(row)
        speed_hist[system] = metrics.speed_histogram(pool.joined("speed"), edges)
        jerk, jerk_ref = pool.joined("jerk").mean(axis=0), ref.joined("jerk").mean(axis=0)
        per_joint += [
            {"system": system, "joint": joint, "group": group_of[j], "top_speed": joint_edges[j, -1],
             "speed_hellinger": joint_h[j], "jerk": jerk[j], "jerk_ref": jerk_ref[j]}
            for j, joint in enumerate(first.skeleton.names)
        ]  # fmt: skip
        per_group.append(_group_rows(system, pool, groups))
    return Scores(
        fps=fps,
        table=pd.DataFrame(rows, columns=list(COLUMNS)),
        per_joint=pd.DataFrame(per_joint, columns=PER_JOINT_COLUMNS),
        per_group=pd.concat(per_group, ignore_index=True),
        speed_edges=edges,
        speed_hist=speed_hist,
    )


def _pool_system(
    motions: Mapping[str, Motion],
    reference: Mapping[str, Motion],
    ref_pos: Mapping[str, np.ndarray],
    fps: float,
    cfg: ScoreConfig,
    onsets_s: Mapping[str, np.ndarray] | None,
) -> tuple[_Pool, _Pool]:
    """One system's per-frame values and the reference's on the same frames, over all files."""
    pool, ref = _Pool(), _Pool()
    for n, true in ref_pos.items():
        pos = _positions(motions[n], fps)
        if abs(pos.shape[0] - true.shape[0]) / fps > cfg.length_tolerance_s + 1e-9:
            raise ScoreError(
                f"{motions[n].source}: {pos.shape[0]} frames at {fps:g} fps ({(pos.shape[0] - 1) / fps:.3f}"
                f" s) vs the reference's {true.shape[0]} ({(true.shape[0] - 1) / fps:.3f} s) in "
                f"{reference[n].source}: more than length_tolerance_s = {cfg.length_tolerance_s} s apart"
            )
        k = min(pos.shape[0], true.shape[0])
        pool.dist.append(np.linalg.norm(pos[:k] - true[:k], axis=-1))
        onsets = None if onsets_s is None else onsets_s[n]
        pool.add(pos[:k], fps, onsets, cfg.beat_sigma_s, str(motions[n].source))
        ref.add(true[:k], fps, onsets, cfg.beat_sigma_s, str(reference[n].source))
    return pool, ref


def _row(system: str, pool: _Pool, ref: _Pool, files: int, edges: np.ndarray) -> dict[str, object]:
    row: dict[str, object] = dict.fromkeys(COLUMNS, float("nan"))
    row |= {"system": system, "files": files, "frames": pool.frames}
    row["jerk"], row["jerk_ref"] = float(pool.joined("jerk").mean()), float(ref.joined("jerk").mean())
    row["acceleration"] = float(pool.joined("acc").mean())
    row["acceleration_ref"] = float(ref.joined("acc").mean())
    row["beat_consistency"], row["beat_consistency_ref"] = pool.beat_consistency(), ref.beat_consistency()
    if pool is not ref:
        row["ape"] = float(pool.joined("dist").mean())
        p = metrics.speed_histogram(pool.joined("speed"), edges)
        q = metrics.speed_histogram(ref.joined("speed"), edges)
        row["speed_hellinger"] = metrics.hellinger_distance(p, q)
    return row


def _group_rows(system: str, pool: _Pool, groups: Mapping[str, list[int]]) -> pd.DataFrame:
    jerk, acc = pool.joined("jerk"), pool.joined("acc")
    return pd.DataFrame(
        [
            {
                "system": system,
                "group": g,
                "joints": len(idx),
                "jerk": float(jerk[:, idx].mean()),
                "acceleration": float(acc[:, idx].mean()),
            }
            for g, idx in groups.items()
        ]  # fmt: skip
    )
