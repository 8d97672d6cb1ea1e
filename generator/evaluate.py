"""Objective evaluation of checkpoints on a dataset's held-out (split.json test) utterances, beside three
reference systems: the mismatched-motion control, the training mean pose and the ground truth.
`python -m generator evaluate DATA --checkpoint CKPT [--checkpoint CKPT ...] -o DIR` writes metrics.csv,
metrics.md and evaluate.json.
"""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import librosa
import numpy as np
import pandas as pd

from generator import metrics
from generator.audio import check_wav, load_wav, n_frames_for_duration
from generator.bvh import OFFSET_ATOL, Motion, read_bvh
from generator.checkpoint import check_fits, load_checkpoint
from generator.dataset import find_recordings
from generator.donors import choose_donors
from generator.errors import InputError
from generator.infer import POSTPROCESS, predict_for_audio
from generator.kinematics import forward_kinematics
from generator.progress import progress_bar
from generator.rotations import euler_to_matrix_joints, resample_motion
from generator.split import load_split

log = logging.getLogger(__name__)

# metrics.csv columns, in order; positions are in the skeleton's file units (u: usually cm)
COLUMNS = (
    "system",  # run folder of a checkpoint, or mismatched / mean_pose / ground_truth
    "kind",  # checkpoint | control | baseline | reference
    "euler_mse_deg2",  # Euler angle MSE, degrees^2, wrap-aware (metrics.euler_mse_deg2)
    "geodesic_deg",  # mean rotation angle between predicted and true joint rotations, degrees
    "ape",  # average FK position error, u
    "jerk",  # average jerk of FK positions, u / s^3
    "jerk_true",  # the ground truth's, on the same frames
    "acceleration",  # average acceleration of FK positions, u / s^2
    "acceleration_true",
    "speed_hellinger",  # Hellinger distance of joint-speed histograms to the ground truth's
    "beat_consistency",  # mean over audio onsets of exp(-d^2 / (2 * 0.1^2)), d to the nearest motion beat
    "beat_consistency_true",
)
# the ground-truth row compares nothing with itself: these stay empty (NaN) there
_COMPARISONS = ("euler_mse_deg2", "geodesic_deg", "ape", "speed_hellinger")


class EvaluateError(InputError):
    """A dataset or checkpoint that cannot be evaluated as asked."""


@dataclass(frozen=True)
class EvalConfig:
    """How the systems are run and compared; saved beside the tables as evaluate.json.

    Speed histograms: `speed_bins` equal bins from 0 to the ground truth's `speed_top_quantile` joint speed
    (pooled over all held-out frames and joints), faster speeds counted in the last bin; one histogram per
    system over all its frames and joints.
    """

    postprocess: str = "paper"
    seed: int = 0  # of the mismatched control's donor choice
    fps: float | None = None  # evaluation frame rate; None: the held-out recordings' own
    speed_bins: int = 50
    speed_top_quantile: float = 0.99
    beat_sigma_s: float = metrics.BEAT_SIGMA_S
    onset_hop_s: float = 0.01
    onset_min_gap_s: float = 0.1
    # a prediction may differ in length from the recorded motion by this much (ends rounded differently)
    length_tolerance_s: float = 0.05

    def __post_init__(self) -> None:
        if self.postprocess not in POSTPROCESS:
            raise EvaluateError(f"postprocess must be paper, savgol or none, got {self.postprocess!r}")
        if self.fps is not None and not self.fps > 0:
            raise EvaluateError(f"fps must be positive, got {self.fps}")
        if not isinstance(self.speed_bins, int) or self.speed_bins < 2:
            raise EvaluateError(f"speed_bins must be an integer >= 2, got {self.speed_bins!r}")
        if not 0 < self.speed_top_quantile <= 1:
            raise EvaluateError(f"speed_top_quantile must be in (0, 1], got {self.speed_top_quantile}")
        if (
            not min(self.beat_sigma_s, self.onset_hop_s, self.onset_min_gap_s) > 0
            or self.length_tolerance_s < 0
        ):
            raise EvaluateError(
                f"need beat_sigma_s, onset_hop_s, onset_min_gap_s > 0 and length_tolerance_s >= 0, got "
                f"{self.beat_sigma_s}, {self.onset_hop_s}, {self.onset_min_gap_s}, {self.length_tolerance_s}"
            )


def audio_onset_times_s(
    audio: np.ndarray, *, sr: int, hop_s: float = 0.01, min_gap_s: float = 0.1
) -> np.ndarray:
    """Onset times (s) of mono speech (n_samples,) by librosa's spectral-flux onset detector.

    Analysed every hop_s (10 ms, the feature rate, rather than librosa's 512 samples), and no two onsets
    closer than min_gap_s: faster than syllables, librosa's default of 30 ms reports one attack twice.
    """
    hop_length = max(1, round(hop_s * sr))
    wait = max(1, round(min_gap_s * sr / hop_length))  # in analysis frames
    y = np.asarray(audio, dtype=np.float32)
    return librosa.onset.onset_detect(y=y, sr=sr, hop_length=hop_length, wait=wait, units="time")


@dataclass
class _Reference:
    """What every system of one held-out utterance is compared with."""

    name: str
    motion: Motion  # at the evaluation fps
    euler: np.ndarray  # (F, J, 3)
    mats: np.ndarray  # (F, J, 3, 3)
    pos: np.ndarray  # (F, J, 3) FK positions
    onsets_s: np.ndarray  # (n_onsets,)
    audio: np.ndarray  # (n_samples,) as recorded
    sr: int


def _mean_pose(train_motions: Sequence[Motion], template: Motion) -> Motion:
    """One frame: the per-channel mean of the training frames, rotations unwrapped in time first, which is the
    constant pose an MSE-on-Euler model converges to when it ignores its input."""
    rot_cols = template.skeleton.rotation_columns  # (J, 3), -1 where a joint lacks the axis
    cols = rot_cols[rot_cols >= 0]
    total, count = np.zeros(template.skeleton.n_channels), 0
    for m in train_motions:
        values = np.array(m.values)
        values[:, cols] = np.unwrap(values[:, cols], period=360.0, axis=0)
        total += values.sum(axis=0)
        count += m.n_frames
    return template.with_values((total / count)[None, :])


def _system_rows(
    name: str,
    kind: str,
    motions: dict[str, Motion],
    refs: Sequence[_Reference],
    cfg: EvalConfig,
    edges: np.ndarray,
) -> dict[str, Any]:
    fps = refs[0].motion.fps
    orders = refs[0].motion.skeleton.rotation_orders
    sums: dict[str, float] = dict.fromkeys(COLUMNS[2:], 0.0)
    weights: dict[str, float] = dict.fromkeys(COLUMNS[2:], 0.0)
    speeds, true_speeds, scores, true_scores = [], [], [], []

    def add(key: str, value: float, weight: float) -> None:
        sums[key] += value * weight
        weights[key] += weight

    for ref in refs:
        motion = motions[ref.name]
        n = min(motion.n_frames, ref.motion.n_frames)
        if abs(motion.n_frames - ref.motion.n_frames) / fps > cfg.length_tolerance_s + 1e-9:
            raise EvaluateError(
                f"{name} on {ref.name}: {motion.n_frames} frames vs the recorded {ref.motion.n_frames} at "
                f"{fps:g} fps, more than length_tolerance_s = {cfg.length_tolerance_s} s apart"
            )
        euler = motion.rotations_deg()[:n]  # (n, J, 3)
        pos = forward_kinematics(motion)[:n]  # (n, J, 3)
        true_pos = ref.pos[:n]
        frames = n * euler.shape[1]
        add("euler_mse_deg2", metrics.euler_mse_deg2(euler, ref.euler[:n]), frames)
        add(
            "geodesic_deg",
            metrics.geodesic_error_deg(euler_to_matrix_joints(euler, orders), ref.mats[:n]),
            frames,
        )
        add("ape", metrics.average_position_error(pos, true_pos), frames)
        add("jerk", metrics.average_jerk(pos, fps=fps), n - 3)
        add("jerk_true", metrics.average_jerk(true_pos, fps=fps), n - 3)
        add("acceleration", metrics.average_acceleration(pos, fps=fps), n - 2)
        add("acceleration_true", metrics.average_acceleration(true_pos, fps=fps), n - 2)
        speeds.append(metrics.joint_speeds(pos, fps=fps))
        true_speeds.append(metrics.joint_speeds(true_pos, fps=fps))
        onsets = ref.onsets_s[ref.onsets_s <= (n - 1) / fps]
        for out, p in ((scores, pos), (true_scores, true_pos)):
            beats = metrics.motion_beat_times_s(p, fps=fps)
            out.append(metrics.beat_alignment_scores(onsets, beats, sigma_s=cfg.beat_sigma_s))
    row: dict[str, Any] = {"system": name, "kind": kind}
    row |= {key: sums[key] / weights[key] for key in COLUMNS[2:] if weights[key] > 0}
    p = metrics.speed_histogram(np.concatenate([s.ravel() for s in speeds]), edges)
    q = metrics.speed_histogram(np.concatenate([s.ravel() for s in true_speeds]), edges)
    row["speed_hellinger"] = metrics.hellinger_distance(p, q)
    all_scores, all_true = np.concatenate(scores), np.concatenate(true_scores)
    row["beat_consistency"] = float(all_scores.mean()) if all_scores.size else float("nan")
    row["beat_consistency_true"] = float(all_true.mean()) if all_true.size else float("nan")
    if kind == "reference":
        row |= dict.fromkeys(_COMPARISONS, float("nan"))
    return row


def _system_names(checkpoints: Sequence[Path]) -> list[str]:
    names = [p.parent.name or p.stem for p in checkpoints]
    # two checkpoints of one run (best.pt, last.pt) or of same-named runs: say which file
    return [
        f"{p.parent.name}/{p.stem}" if names.count(n) > 1 else n
        for n, p in zip(names, checkpoints, strict=True)
    ]


def evaluate(
    checkpoints: Sequence[str | Path],
    dataset_dir: str | Path,
    *,
    cfg: EvalConfig | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Objective metrics of each checkpoint and the reference systems on the held-out utterances.

    Returns one row per system, columns COLUMNS (see there for units): the checkpoints in the order given
    (named by their run folder), then `mismatched` (another held-out or validation utterance's recorded motion
    cut at its end, donors as for the study's stimuli), `mean_pose` (the training mean pose held still) and
    `ground_truth` (its own jerk, acceleration and beat consistency; comparisons empty). Metrics are pooled
    over all held-out frames (frame-weighted), at the recordings' frame rate unless cfg.fps says otherwise.
    """
    cfg = cfg or EvalConfig()
    dataset_dir = Path(dataset_dir)
    checkpoints = [Path(c) for c in checkpoints]
    split = load_split(dataset_dir)
    if not split.test:
        raise EvaluateError(f"{dataset_dir / 'split.json'}: no held-out (test) utterances to evaluate on")
    if not split.train:
        raise EvaluateError(f"{dataset_dir / 'split.json'}: no training utterances for the mean pose")
    gens = [load_checkpoint(path) for path in checkpoints]  # fail on a bad path before any work
    recordings = {r.name: r for r in find_recordings(dataset_dir)}
    recorded = {n: read_bvh(recordings[n].bvh_path) for n in (*split.test, *split.val)}
    fps = float(cfg.fps or recorded[split.test[0]].fps)
    skeleton = recorded[split.test[0]].skeleton
    orders = skeleton.rotation_orders

    display = {n: resample_motion(m, fps) for n, m in recorded.items()}  # name -> Motion at fps
    refs = []
    for name in progress_bar(split.test, enabled=progress, desc="ground truth", unit="utt"):
        motion = display[name]
        if diff := skeleton.difference(motion.skeleton, offsets_atol=OFFSET_ATOL):
            raise EvaluateError(
                f"{recordings[name].bvh_path}: skeleton differs from {split.test[0]}'s: {diff}"
            )
        euler = motion.rotations_deg()
        sr = check_wav(recordings[name].wav_path).sr
        audio = load_wav(recordings[name].wav_path, sr=sr)
        mats, pos = euler_to_matrix_joints(euler, orders), forward_kinematics(motion)
        refs.append(
            _Reference(
                name,
                motion,
                euler,
                mats,
                pos,
                audio_onset_times_s(audio, sr=sr, hop_s=cfg.onset_hop_s, min_gap_s=cfg.onset_min_gap_s),
                audio,
                sr,
            )
        )
    true_speeds = np.concatenate([metrics.joint_speeds(r.pos, fps=fps).ravel() for r in refs])
    top = float(np.quantile(true_speeds, cfg.speed_top_quantile))
    if not top > 0:
        raise EvaluateError(
            f"{dataset_dir}: the held-out motion never moves (top speed {top}); nothing to compare"
        )
    edges = np.linspace(0.0, top, cfg.speed_bins + 1)

    systems: list[tuple[str, str, dict[str, Motion]]] = []
    for name, gen in zip(_system_names(checkpoints), gens, strict=True):
        check_fits(gen, skeleton=skeleton, test=split.test, held_out=split.test,
                   reference=recordings[split.test[0]].bvh_path)  # fmt: skip
        motions = {}
        for r in progress_bar(refs, enabled=progress, desc=name, unit="utt"):
            n = min(r.motion.n_frames, n_frames_for_duration(r.audio.size / r.sr, fps))
            motions[r.name] = predict_for_audio(
                gen, r.audio, sr=r.sr, fps=fps, n_frames=n, postprocess=cfg.postprocess
            )
        systems.append((name, "checkpoint", motions))

    need = {r.name: r.motion.n_frames for r in refs}
    pools = [{n: display[n].n_frames for n in split.test}, {n: display[n].n_frames for n in split.val}]
    donors = choose_donors(need, pools, fps=fps, seed=cfg.seed)
    mismatched = {r.name: display[donors[r.name]].slice_frames(0, need[r.name]) for r in refs}
    systems.append(("mismatched", "control", mismatched))

    mean = _mean_pose([read_bvh(recordings[n].bvh_path) for n in split.train], refs[0].motion)  # one frame
    held = {r.name: mean.with_values(np.repeat(mean.values, need[r.name], axis=0)) for r in refs}
    systems.append(("mean_pose", "baseline", held))
    systems.append(("ground_truth", "reference", {r.name: r.motion for r in refs}))

    rows = [_system_rows(name, kind, motions, refs, cfg, edges) for name, kind, motions in systems]
    log.info("evaluated %d systems on %d held-out utterances at %g fps", len(rows), len(refs), fps)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def to_markdown(table: pd.DataFrame, *, title: str, notes: Sequence[str]) -> str:
    """The metrics table as GitHub Markdown with a title and explanatory notes below it."""
    header = "| " + " | ".join(table.columns) + " |"
    rule = "|" + "|".join("---" if c in ("system", "kind") else "---:" for c in table.columns) + "|"

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "" if np.isnan(v) else f"{v:.4g}"
        return str(v)

    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join([f"# {title}", "", header, rule, *body, "", *[f"- {n}" for n in notes], ""])


# ------------------------------------------------------------------------------------------------------ CLI


def add_evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder with its split.json")
    parser.add_argument("--checkpoint", dest="checkpoints", type=Path, action="append", required=True,
                        metavar="CHECKPOINT", help="runs/NAME/best.pt; repeat for more systems")  # fmt: skip
    parser.add_argument("-o", "--out", type=Path, required=True, help="folder for metrics.csv, metrics.md")
    parser.add_argument("--postprocess", choices=POSTPROCESS, default="paper")
    parser.add_argument("--seed", type=int, default=0, help="seed of the mismatched control's donors")
    parser.add_argument("--fps", type=float, default=None, help="evaluation fps (default: the recorded one)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run_evaluate(args: argparse.Namespace) -> int:
    cfg = EvalConfig(postprocess=args.postprocess, seed=args.seed, fps=args.fps)
    table = evaluate(args.checkpoints, args.dataset, cfg=cfg, progress=not args.no_progress)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "metrics.csv", index=False)
    notes = [
        f"dataset {args.dataset}, held-out (split.json test) utterances, predicted motion post-processed "
        f"with {cfg.postprocess!r}",
        "euler_mse_deg2: degrees^2 on time-unwrapped angles; geodesic_deg: degrees; ape: skeleton units (u)",
        "jerk (u/s^3) and acceleration (u/s^2) of FK positions; *_true: the ground truth's, same frames",
        f"speed_hellinger: {cfg.speed_bins} equal bins of joint speed from 0 to the ground truth's "
        f"{cfg.speed_top_quantile:g} quantile, faster speeds in the last bin",
        f"beat_consistency: sigma {cfg.beat_sigma_s} s; librosa onsets ({cfg.onset_hop_s} s hop, at least "
        f"{cfg.onset_min_gap_s} s apart); motion beats = local minima of the mean joint speed",
    ]
    (args.out / "metrics.md").write_text(to_markdown(table, title="Objective metrics", notes=notes))
    (args.out / "evaluate.json").write_text(
        json.dumps(
            {
                "config": asdict(cfg),
                "checkpoints": [str(c) for c in args.checkpoints],
                "dataset": str(args.dataset),
            },
            indent=2,
        )
        + "\n"  # fmt: skip
    )
    print(to_markdown(table, title="Objective metrics", notes=notes))
    return 0
