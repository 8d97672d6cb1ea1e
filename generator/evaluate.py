"""Objective evaluation of checkpoints on a dataset's held-out (split.json test) utterances, beside three
reference systems: the mismatched-motion control, the training mean pose and the ground truth.
`python -m generator evaluate DATA --checkpoint CKPT [--checkpoint CKPT ...] -o DIR` writes metrics.csv,
metrics.md and evaluate.json.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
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
from generator.checkpoint import GestureGenerator, check_fits, load_checkpoint
from generator.dataset import find_recordings, load_examples
from generator.donors import choose_donors
from generator.errors import InputError
from generator.eval_report import definitions, markdown_table, write_report
from generator.fgd import FGDConfig, load_encoder, save_encoder, train_encoder
from generator.infer import (
    DEFAULT_KEYFRAME_FPS,
    POSTPROCESS,
    describe_postprocess,
    predict,
    predict_for_audio,
)
from generator.kinematics import forward_kinematics
from generator.progress import progress_bar
from generator.rotations import euler_to_matrix_joints, resample_motion
from generator.split import load_split
from generator.system_scores import ScoreConfig, score_systems
from generator.targets import encode_targets

log = logging.getLogger(__name__)

# metrics.csv columns, in order; positions are in the skeleton's file units (u: usually cm)
COLUMNS = (
    "system",  # run folder of a checkpoint, or mismatched / mean_pose / ground_truth
    "kind",  # checkpoint | control | baseline | reference
    "postprocess",  # what the row's motion is: describe_postprocess(), "recorded" or "held still"
    # the paper's loss (metrics.euler_mse_deg2, Table 1's unit), only on a checkpoint's network-output row:
    # its raw output at its own frame rate against the Euler target it was trained on; empty elsewhere
    "euler_mse_deg2",
    "wrapped_euler_mse_deg2",  # Euler MSE with each difference wrapped into [-180, 180), degrees^2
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
_COMPARISONS = ("euler_mse_deg2", "wrapped_euler_mse_deg2", "geodesic_deg", "ape", "speed_hellinger")
# the numeric columns every system's motion fills (euler_mse_deg2 is the network's, computed apart)
_MOTION_COLUMNS = COLUMNS[4:]


class EvaluateError(InputError):
    """A dataset or checkpoint that cannot be evaluated as asked."""


@dataclass(frozen=True)
class EvalConfig:
    """How the systems are run and compared; saved beside the tables as evaluate.json.

    Speed histograms: `speed_bins` equal bins from 0 to the ground truth's `speed_top_quantile` joint speed
    (pooled over all held-out frames and joints), faster speeds counted in the last bin; one histogram per
    system over all its frames and joints.
    """

    postprocess: str = "paper"  # a checkpoint's second row; its first is always "none", the network's output
    keyframe_fps: float = DEFAULT_KEYFRAME_FPS  # of the "paper" post-processing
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
        if not (math.isfinite(self.keyframe_fps) and self.keyframe_fps > 0):
            raise EvaluateError(f"keyframe_fps must be > 0, got {self.keyframe_fps}")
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
    postprocess: str,
    motions: dict[str, Motion],
    refs: Sequence[_Reference],
    cfg: EvalConfig,
    edges: np.ndarray,
) -> dict[str, Any]:
    fps = refs[0].motion.fps
    orders = refs[0].motion.skeleton.rotation_orders
    sums: dict[str, float] = dict.fromkeys(_MOTION_COLUMNS, 0.0)
    weights: dict[str, float] = dict.fromkeys(_MOTION_COLUMNS, 0.0)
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
        add("wrapped_euler_mse_deg2", metrics.wrapped_euler_mse_deg2(euler, ref.euler[:n]), frames)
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
    row: dict[str, Any] = {"system": name, "kind": kind, "postprocess": postprocess, "euler_mse_deg2": np.nan}
    row |= {key: sums[key] / weights[key] for key in _MOTION_COLUMNS if weights[key] > 0}
    p = metrics.speed_histogram(np.concatenate([s.ravel() for s in speeds]), edges)
    q = metrics.speed_histogram(np.concatenate([s.ravel() for s in true_speeds]), edges)
    row["speed_hellinger"] = metrics.hellinger_distance(p, q)
    all_scores, all_true = np.concatenate(scores), np.concatenate(true_scores)
    row["beat_consistency"] = float(all_scores.mean()) if all_scores.size else float("nan")
    row["beat_consistency_true"] = float(all_true.mean()) if all_true.size else float("nan")
    if kind == "reference":
        row |= dict.fromkeys(_COMPARISONS, float("nan"))
    return row


def network_euler_mse_deg2(gen: GestureGenerator, dataset_dir: Path, names: Sequence[str]) -> float:
    """The paper's loss on utterances `names`: the network's raw output (de-normalised, at its frame rate, no
    post-processing) against the Euler target it was trained on (the recording resampled to the feature rate
    and encoded as in training: as recorded for the paper's presets, unwrapped otherwise), through
    metrics.euler_mse_deg2. NaN for 6-D and quaternion networks, whose output is not Euler angles."""
    target = gen.preset.target
    if target.representation != "euler":
        return float("nan")
    joints, orders = list(gen.joints), gen.orders
    pred, true = [], []
    for ex in load_examples(dataset_dir, gen.preset.features, list(names), progress=False):
        pred.append(predict(gen, ex.features).reshape(len(ex.features), len(joints), 3))
        angles = ex.motion.rotations_deg()[:, joints]
        true.append(encode_targets(angles, orders, "euler", unwrap=target.unwrap).reshape(angles.shape))
    return metrics.euler_mse_deg2(np.concatenate(pred), np.concatenate(true))


def _system_names(checkpoints: Sequence[Path]) -> list[str]:
    names = [p.parent.name or p.stem for p in checkpoints]
    # two checkpoints of one run (best.pt, last.pt) or of same-named runs: say which file
    return [
        f"{p.parent.name}/{p.stem}" if names.count(n) > 1 else n
        for n, p in zip(names, checkpoints, strict=True)
    ]


@dataclass
class _Systems:
    """What `evaluate` compares, at one frame rate: the held-out references and every system's motion."""

    fps: float
    refs: list[_Reference]
    systems: list[tuple[str, str, str, dict[str, Motion]]]  # name, kind, postprocess, utterance -> Motion
    network_loss: dict[int, float]  # index into systems -> the paper's loss of that network-output row
    train_motions: list[Motion]  # the training utterances as recorded (the mean pose, the FGD encoder)


def _build_systems(
    checkpoints: Sequence[str | Path], dataset_dir: Path, cfg: EvalConfig, progress: bool
) -> _Systems:
    """The held-out references and the systems of `evaluate` (see there), checked and predicted."""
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
    systems: list[tuple[str, str, str, dict[str, Motion]]] = []
    network_loss: dict[int, float] = {}  # index into systems -> the paper's loss of that network-output row
    postprocessings = ["none"] + ([cfg.postprocess] if cfg.postprocess != "none" else [])
    for name, gen in zip(_system_names(checkpoints), gens, strict=True):
        check_fits(gen, skeleton=skeleton, test=split.test, held_out=split.test,
                   reference=recordings[split.test[0]].bvh_path)  # fmt: skip
        network_loss[len(systems)] = network_euler_mse_deg2(gen, dataset_dir, split.test)
        for pp in postprocessings:
            motions = {}
            for r in progress_bar(refs, enabled=progress, desc=f"{name} ({pp})", unit="utt"):
                n = min(r.motion.n_frames, n_frames_for_duration(r.audio.size / r.sr, fps))
                motions[r.name] = predict_for_audio(
                    gen, r.audio, sr=r.sr, fps=fps, n_frames=n, postprocess=pp, keyframe_fps=cfg.keyframe_fps
                )
            described = describe_postprocess(pp, keyframe_fps=cfg.keyframe_fps)
            systems.append((name, "checkpoint", described, motions))

    need = {r.name: r.motion.n_frames for r in refs}
    pools = [{n: display[n].n_frames for n in split.test}, {n: display[n].n_frames for n in split.val}]
    donors = choose_donors(need, pools, fps=fps, seed=cfg.seed)
    mismatched = {r.name: display[donors[r.name]].slice_frames(0, need[r.name]) for r in refs}
    systems.append(("mismatched", "control", "recorded", mismatched))

    train_motions = [read_bvh(recordings[n].bvh_path) for n in split.train]
    mean = _mean_pose(train_motions, refs[0].motion)  # one frame
    held = {r.name: mean.with_values(np.repeat(mean.values, need[r.name], axis=0)) for r in refs}
    systems.append(("mean_pose", "baseline", "held still", held))
    systems.append(("ground_truth", "reference", "recorded", {r.name: r.motion for r in refs}))

    return _Systems(fps, refs, systems, network_loss, train_motions)


def evaluate(
    checkpoints: Sequence[str | Path],
    dataset_dir: str | Path,
    *,
    cfg: EvalConfig | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Objective metrics of each checkpoint and the reference systems on the held-out utterances.

    Returns one row per system, columns COLUMNS (see there for units): the checkpoints in the order given
    (named by their run folder), each twice: its network's output (postprocess "none", with the paper's loss
    in euler_mse_deg2) and then, unless cfg.postprocess is "none", that post-processing; then `mismatched`
    (another held-out or validation utterance's recorded motion cut at its end, donors as for the study's
    stimuli), `mean_pose` (the training mean pose held still) and
    `ground_truth` (its own jerk, acceleration and beat consistency; comparisons empty). Metrics are pooled
    over all held-out frames (frame-weighted), at the recordings' frame rate unless cfg.fps says otherwise.
    """
    cfg = cfg or EvalConfig()
    dataset_dir = Path(dataset_dir)
    built = _build_systems(checkpoints, dataset_dir, cfg, progress)
    refs, systems, fps = built.refs, built.systems, built.fps
    true_speeds = np.concatenate([metrics.joint_speeds(r.pos, fps=fps).ravel() for r in refs])
    top = float(np.quantile(true_speeds, cfg.speed_top_quantile))
    if not top > 0:
        raise EvaluateError(
            f"{dataset_dir}: the held-out motion never moves (top speed {top}); nothing to compare"
        )
    edges = np.linspace(0.0, top, cfg.speed_bins + 1)

    rows = [_system_rows(name, kind, pp, motions, refs, cfg, edges) for name, kind, pp, motions in systems]
    for i, loss in built.network_loss.items():
        rows[i]["euler_mse_deg2"] = loss
    log.info("evaluated %d systems on %d held-out utterances at %g fps", len(rows), len(refs), fps)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def write_checkpoint_report(
    checkpoints: Sequence[str | Path],
    dataset_dir: str | Path,
    out: str | Path,
    *,
    cfg: EvalConfig | None = None,
    fgd_encoder: str | Path | None = None,
    fgd_cfg: FGDConfig | None = None,
    progress: bool = True,
) -> Path:
    """evaluate-systems' report (generator/eval_report.py) on the systems of `evaluate`: each checkpoint's
    rows, the mismatched control and the mean pose against the held-out recordings, at evaluate's fps with
    its speed bins, onsets and beat sigma. The FGD encoder is loaded from `fgd_encoder`, or trained on the
    training utterances' recorded motion (fgd_cfg) and saved as out/fgd_encoder.pt. Returns report.html."""
    cfg = cfg or EvalConfig()
    out = Path(out)
    built = _build_systems(checkpoints, Path(dataset_dir), cfg, progress)
    reference = {r.name: r.motion for r in built.refs}
    # a checkpoint's rows are named by their post-processing's key, the first word of its description
    systems = {
        f"{name} ({pp.split()[0]})" if kind == "checkpoint" else name: motions
        for name, kind, pp, motions in built.systems
        if kind != "reference"
    }
    if fgd_encoder is not None:
        encoder = load_encoder(fgd_encoder)
    else:
        source = f"{dataset_dir} training utterances"
        encoder = train_encoder(built.train_motions, fgd_cfg or FGDConfig(seed=cfg.seed), source=source)
        out.mkdir(parents=True, exist_ok=True)
        save_encoder(encoder, out / "fgd_encoder.pt")
    score_cfg = ScoreConfig(fps=built.fps, speed_bins=cfg.speed_bins,
                            speed_top_quantile=cfg.speed_top_quantile, beat_sigma_s=cfg.beat_sigma_s,
                            length_tolerance_s=cfg.length_tolerance_s)  # fmt: skip
    onsets = {r.name: r.onsets_s for r in built.refs}
    scores = score_systems(reference, systems, cfg=score_cfg, onsets_s=onsets, encoder=encoder)
    notes = definitions(scores, score_cfg, reference=f"{dataset_dir}: held-out (split.json test) recordings",
                        audio=f"{dataset_dir} (the held-out utterances)", encoder=encoder,
                        onset_hop_s=cfg.onset_hop_s, onset_min_gap_s=cfg.onset_min_gap_s)  # fmt: skip
    described = {pp.split()[0]: pp for _, kind, pp, _ in built.systems if kind == "checkpoint"}
    notes.insert(1, "systems: each checkpoint's network output and post-processed motion, "
                    + "; ".join(f"({k}): {v}" for k, v in described.items())
                    + "; the mismatched control; the training mean pose held still")  # fmt: skip
    write_report(out, scores, title="Numerical evaluation of checkpoints", notes=notes)
    return out / "report.html"


def to_markdown(table: pd.DataFrame, *, title: str, notes: Sequence[str]) -> str:
    """The metrics table as GitHub Markdown with a title and explanatory notes below it."""
    return "\n".join([f"# {title}", "", markdown_table(table), "", *[f"- {n}" for n in notes], ""])


# ------------------------------------------------------------------------------------------------------ CLI


def add_evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder with its split.json")
    parser.add_argument("--checkpoint", dest="checkpoints", type=Path, action="append", required=True,
                        metavar="CHECKPOINT",
                        help="runs/NAME/final.pt or best.pt; repeat for more systems")  # fmt: skip
    parser.add_argument("-o", "--out", type=Path, required=True, help="folder for metrics.csv, metrics.md")
    parser.add_argument("--postprocess", choices=POSTPROCESS, default="paper",
                        help="each checkpoint's second row (its first is the network's output)")  # fmt: skip
    parser.add_argument("--keyframe-fps", type=float, default=DEFAULT_KEYFRAME_FPS,
                        help="keyframes per second of --postprocess paper (default %(default)s, our choice: "
                        "the paper gives none)")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="seed of the mismatched control's donors")
    parser.add_argument("--fps", type=float, default=None, help="evaluation fps (default: the recorded one)")
    parser.add_argument("--report", action="store_true",
                        help="also write evaluate-systems' report into OUT/report")  # fmt: skip
    parser.add_argument("--fgd-encoder", type=Path, default=None, metavar="PATH",
                        help="with --report: a saved FGD encoder (default: train one)")  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run_evaluate(args: argparse.Namespace) -> int:
    cfg = EvalConfig(
        postprocess=args.postprocess, keyframe_fps=args.keyframe_fps, seed=args.seed, fps=args.fps
    )
    if args.fgd_encoder is not None and not args.report:
        raise EvaluateError("--fgd-encoder is for --report's FGD; add --report")
    table = evaluate(args.checkpoints, args.dataset, cfg=cfg, progress=not args.no_progress)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "metrics.csv", index=False)
    notes = [
        f"dataset {args.dataset}, held-out (split.json test) utterances; postprocess: what each row's motion "
        "is (a checkpoint's first row is its network's output, the second its post-processed motion)",
        "euler_mse_deg2: the paper's loss (Table 1: BiLSTM 28.106, simple RNN 217.477 deg^2), the network's "
        "raw output against its Euler training target at its own frame rate, network-output rows only",
        "wrapped_euler_mse_deg2: degrees^2 with each difference wrapped into [-180, 180); geodesic_deg: "
        "degrees; ape: skeleton units (u)",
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
    if args.report:
        html = write_checkpoint_report(args.checkpoints, args.dataset, args.out / "report", cfg=cfg,
                                       fgd_encoder=args.fgd_encoder,
                                       progress=not args.no_progress)  # fmt: skip
        print(f"report: {html}")
    return 0
