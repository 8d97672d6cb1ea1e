"""`python -m generator dataset-info DIR`: what a dataset folder holds and what is wrong with it.

Reads every file in full (generator/dataset.py finds the pairs, generator/split.py checks the stored split)
and lists the problems that would stop training, evaluation or the stimuli. See docs/datasets.md.
"""

from __future__ import annotations

import argparse
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

from generator.audio import check_wav
from generator.bvh import OFFSET_ATOL, BVHWarning, Motion, Skeleton, read_bvh
from generator.dataset import DatasetError, scan
from generator.progress import progress_bar
from generator.split import SPLIT_FILE, check_split_matches, read_split_file


def _bvh_summary(path: Path) -> tuple[Motion | None, str | None]:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BVHWarning)  # the same text is in motion.notes, listed once
            return read_bvh(path), None
    except (ValueError, OSError) as exc:
        return None, str(exc)


def dataset_report(
    root: str | Path, *, tolerance_s: float = 0.05, progress: bool = True
) -> tuple[str, list[str]]:
    """(summary, problems) of a dataset folder: counts, minutes, rates, joints, channel orders, split.

    Reads every file in full, so the problems also list BVH files that do not parse, skeletons that differ
    from the first recording's, and pairs whose audio and motion durations differ by more than `tolerance_s`.
    """
    root = Path(root)
    recordings, problems = scan(root)
    srs: Counter[int] = Counter()
    channel_counts: Counter[int] = Counter()
    fps_seen: Counter[str] = Counter()
    orders: Counter[str] = Counter()
    joints: Counter[int] = Counter()
    total_audio_s = total_motion_s = 0.0
    reference: tuple[Path, Skeleton] | None = None
    notes: list[str] = []
    for rec in progress_bar(recordings, enabled=progress, desc=f"reading {root.name}", unit="utt"):
        info = check_wav(rec.wav_path)
        srs[info.sr] += 1
        channel_counts[info.channels] += 1
        audio_s = info.duration_s
        total_audio_s += audio_s
        motion, error = _bvh_summary(rec.bvh_path)
        if motion is None:
            problems.append(str(error))
            continue
        sk = motion.skeleton
        total_motion_s += motion.duration_s
        fps_seen[f"{motion.fps:.6g}"] += 1
        joints[sk.n_joints] += 1
        orders.update(set(sk.rotation_orders))
        notes += motion.notes
        if reference is None:
            reference = (rec.bvh_path, sk)
        elif (diff := reference[1].difference(sk, offsets_atol=OFFSET_ATOL)) is not None:
            problems.append(f"{rec.bvh_path}: skeleton differs from {reference[0].name}: {diff}")
        if abs(audio_s - motion.duration_s) > tolerance_s:
            problems.append(
                f"{rec.name}: audio lasts {audio_s:.3f} s, motion {motion.duration_s:.3f} s "
                f"(differ by more than {tolerance_s} s)"
            )

    def counted(counter: Counter[Any], unit: str = "") -> str:
        return ", ".join(f"{k}{unit} ({v})" for k, v in sorted(counter.items())) or "-"

    lines = [
        f"dataset        {root}",
        f"utterances     {len(recordings)}",
        f"speech         {total_audio_s / 60:.2f} min, sample rates {counted(srs, ' Hz')}, "
        f"channels {counted(channel_counts)}",
        f"motion         {total_motion_s / 60:.2f} min, fps {counted(fps_seen)}",
        f"joints         {counted(joints)}",
        f"channel orders {counted(orders)} (files using each rotation order)",
    ]
    split_path = root / SPLIT_FILE
    if split_path.is_file():
        try:
            split = read_split_file(split_path)
            check_split_matches(split, [r.name for r in recordings], split_path)
            lines.append(
                f"split          {len(split.test)} test / {len(split.train)} train / {len(split.val)} val "
                f"({split.config})"
            )
        except DatasetError as exc:
            lines.append("split          stored split is unusable (see problems)")
            problems.append(str(exc))
    else:
        lines.append(f"split          none stored ({SPLIT_FILE} is written by the first training run)")
    if notes:
        lines.append(f"notes          {len(notes)} (handled while reading)")
        lines += [f"  {n}" for n in notes]
    lines.append(f"problems       {len(problems)}")
    lines += [f"  {p}" for p in problems]
    return "\n".join(lines), problems


def add_dataset_info_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder (speech/ + motion/, or side by side)")
    parser.add_argument(
        "--tolerance-s",
        type=float,
        default=0.05,
        help="audio/motion duration difference reported as a problem",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_dataset_info(args: argparse.Namespace) -> int:
    """Print the summary; exit status 1 when it lists problems (or DATASET is not a dataset folder)."""
    text, problems = dataset_report(args.dataset, tolerance_s=args.tolerance_s, progress=not args.no_progress)
    print(text)
    return 1 if problems else 0
