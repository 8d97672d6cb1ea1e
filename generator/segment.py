"""Cut long recordings (NAME.wav + NAME.bvh of the same length) into utterances at pauses, before the dataset
layer: `python -m generator segment SRC -o DST` writes DST/speech + DST/motion (the paper's layout) and
DST/segments.json (where each utterance came from, what was left out). `find_cuts` states the rule.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from generator.audio import check_wav
from generator.bvh import read_bvh, write_bvh
from generator.dataset import DatasetError, find_recordings
from generator.errors import InputError
from generator.progress import progress_bar

log = logging.getLogger(__name__)

SEGMENTS_FILE = "segments.json"
_LEVEL_FLOOR_DB = -120.0


class SegmentError(InputError):
    """A segmentation config, source recording or destination folder that cannot be used."""


@dataclass(frozen=True)
class SegmentConfig:
    """Utterance lengths and the silence detector; saved in segments.json."""

    min_s: float = 2.0
    max_s: float = 10.0
    threshold_db: float = -35.0  # silent below this, relative to the 95th-percentile frame level
    min_pause_s: float = 0.2
    max_silence_s: float = 1.0
    margin_s: float = 0.25
    frame_s: float = 0.025
    hop_s: float = 0.010
    tolerance_s: float = 0.1  # the source WAV and BVH may differ in length by this much

    def __post_init__(self) -> None:
        if not (0 < self.min_s and 2 * self.min_s <= self.max_s):
            raise SegmentError(
                f"SegmentConfig: need 0 < min_s and 2 * min_s <= max_s (min_s = {self.min_s}, "
                f"max_s = {self.max_s}), so that any stretch longer than max_s can be cut into pieces"
            )
        if self.threshold_db >= 0:
            raise SegmentError(f"SegmentConfig.threshold_db = {self.threshold_db}: must be below 0 dB")
        if not 0 < self.hop_s <= self.frame_s:
            raise SegmentError(f"SegmentConfig: need 0 < hop_s ({self.hop_s}) <= frame_s ({self.frame_s})")
        if not 0 < self.min_pause_s <= self.max_silence_s:
            raise SegmentError(
                f"SegmentConfig: need 0 < min_pause_s ({self.min_pause_s}) <= max_silence_s "
                f"({self.max_silence_s})"
            )
        if not 0 <= 2 * self.margin_s <= self.max_silence_s:
            raise SegmentError(
                f"SegmentConfig: need 0 <= 2 * margin_s ({self.margin_s}) <= max_silence_s "
                f"({self.max_silence_s})"
            )
        if self.tolerance_s < 0:
            raise SegmentError(f"SegmentConfig.tolerance_s = {self.tolerance_s}: must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Cut:
    """One utterance: seconds from the start of the source recording."""

    start_s: float
    end_s: float

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


def frame_levels_db(audio: np.ndarray, sr: int, cfg: SegmentConfig) -> np.ndarray:
    """(T,) RMS level in dB of frames of cfg.frame_s every cfg.hop_s; frame t starts at t * hop_s."""
    frame, hop = max(1, round(cfg.frame_s * sr)), max(1, round(cfg.hop_s * sr))
    if audio.size < frame:
        audio = np.pad(audio, (0, frame - audio.size))
    windows = np.lib.stride_tricks.sliding_window_view(audio, frame)[::hop]  # (T, frame)
    power = np.mean(np.square(windows, dtype=np.float64), axis=1)
    return np.maximum(10 * np.log10(np.maximum(power, 1e-30)), _LEVEL_FLOOR_DB)


def _runs(mask: np.ndarray) -> np.ndarray:
    """(R, 2) start, stop indices of the runs of True in a 1-D boolean mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.stack([np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)], axis=1)


def find_cuts(levels_db: np.ndarray, duration_s: float, cfg: SegmentConfig) -> tuple[list[Cut], list[Cut]]:
    """(utterances, left out) from frame levels (T,) at cfg.hop_s of a recording lasting duration_s.

    1. Level (frame_levels_db): RMS of 25 ms frames every 10 ms, in dB relative to the 95th percentile frame
       of the recording; a frame is silent below `threshold_db`. Silent runs of at least `min_pause_s` are
       pauses; leading and trailing silence counts as a pause of any length.
    2. Pauses longer than `max_silence_s` are gaps: the utterances on either side keep `margin_s` of the
       silence and the rest is left out (listed in segments.json). Speech between gaps is a stretch.
    3. Within a stretch, cut in the middle of the first pause that leaves at least `min_s` behind and at least
       `min_s` ahead, as long as the utterance stays within `max_s`; where no pause qualifies within `max_s`,
       cut at the quietest 10 ms frame of the allowed window. Every utterance is then min_s..max_s long.
       Stretches shorter than `min_s` are left out and listed.
    4. (segment_recording) Audio is cut at the nearest sample and motion at the nearest frame of each cut's
       start; the motion gets round(audio duration * fps) + 1 frames, so its duration (n_frames - 1) / fps is
       within half a frame of the audio's.
    """
    hop = cfg.hop_s
    silent = levels_db < float(np.percentile(levels_db, 95)) + cfg.threshold_db
    n = levels_db.size
    # leading and trailing silence are pauses of any length, and the trailing one lasts to the very end
    pauses = [
        (a * hop, duration_s if b == n else min(b * hop, duration_s))
        for a, b in _runs(silent)
        if (b - a) * hop >= cfg.min_pause_s or a == 0 or b == n
    ]
    is_gap = [a == 0.0 or b == duration_s or b - a > cfg.max_silence_s for a, b in pauses]

    stretches: list[tuple[float, float]] = []
    left_out: list[Cut] = []
    start = 0.0
    for (a, b), gap in zip(pauses, is_gap, strict=True):
        if not gap:
            continue
        end = min(a + cfg.margin_s, duration_s) if a > 0 else 0.0  # a leading gap has no speech before it
        if end > start:
            stretches.append((start, end))
        resume = max(0.0, b - cfg.margin_s) if b != duration_s else duration_s
        if resume > end:
            left_out.append(Cut(end, resume))
        start = max(start, resume)
    if start < duration_s:
        stretches.append((start, duration_s))

    middles = np.array([(a + b) / 2 for (a, b), gap in zip(pauses, is_gap, strict=True) if not gap])
    cuts: list[Cut] = []
    for s0, s1 in stretches:
        if s1 - s0 < cfg.min_s:
            left_out.append(Cut(s0, s1))
            log.info("left out %.2f-%.2f s: %.2f s of speech is shorter than min_s", s0, s1, s1 - s0)
            continue
        bounds = [s0]
        while s1 - bounds[-1] >= 2 * cfg.min_s:  # else no cut leaves min_s on both sides
            at = bounds[-1]
            lo, hi = at + cfg.min_s, min(at + cfg.max_s, s1 - cfg.min_s)
            in_reach = middles[(middles >= lo) & (middles <= hi)]
            if in_reach.size:
                bounds.append(float(in_reach[0]))
            elif s1 - at > cfg.max_s:  # no pause in reach: the quietest frame of the window
                i0 = min(math.ceil(lo / hop), n - 1)
                i1 = min(max(i0, math.floor(hi / hop)), n - 1)
                bounds.append((i0 + int(np.argmin(levels_db[i0 : i1 + 1]))) * hop)
                log.info("no pause within %.2f-%.2f s: cut at the quietest frame, %.2f s", lo, hi, bounds[-1])
            else:
                break
        bounds.append(s1)
        cuts += [Cut(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    return cuts, sorted(left_out, key=lambda c: c.start_s)


def segment_recording(
    wav_path: Path, bvh_path: Path, dst: Path, name: str, cfg: SegmentConfig
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Cut one recording into DST/speech + DST/motion; return the utterance and left-out records."""
    info = check_wav(wav_path)
    try:
        audio, sr = sf.read(str(wav_path), dtype="float32", always_2d=True)  # (N, channels)
    except (RuntimeError, sf.LibsndfileError) as exc:
        raise SegmentError(f"{wav_path}: samples cannot be read: {exc}") from exc
    motion = read_bvh(bvh_path)
    audio_s, motion_s = audio.shape[0] / sr, motion.duration_s
    if abs(audio_s - motion_s) > cfg.tolerance_s:
        raise SegmentError(
            f"{name}: {wav_path.name} lasts {audio_s:.3f} s and {bvh_path.name} {motion_s:.3f} s; they "
            f"differ by {abs(audio_s - motion_s):.3f} s, more than tolerance_s = {cfg.tolerance_s} s"
        )
    duration_s = min(audio_s, motion_s)
    if audio_s != motion_s:
        log.info(
            "%s: audio %.3f s, motion %.3f s: segmenting the first %.3f s",
            name,
            audio_s,
            motion_s,
            duration_s,
        )
    levels = frame_levels_db(audio.mean(axis=1), sr, cfg)
    cuts, left_out = find_cuts(levels, duration_s, cfg)
    fps = motion.fps
    records = []
    for k, cut in enumerate(cuts):
        i0, i1 = round(cut.start_s * sr), round(cut.end_s * sr)
        f0 = round(cut.start_s * fps)
        # the nearest whole number of frame intervals to the audio's duration: within half a frame of it
        n_frames = round((i1 - i0) / sr * fps) + 1
        if f0 + n_frames > motion.n_frames:  # the last cut, at the end of a motion a little shorter
            n_frames = motion.n_frames - f0
            i1 = min(i1, i0 + round((n_frames - 1) / fps * sr))
        utt = f"{name}_{k:03d}"
        sf.write(dst / "speech" / f"{utt}.wav", audio[i0:i1], sr, subtype=info.subtype)
        write_bvh(motion.slice_frames(f0, f0 + n_frames), dst / "motion" / f"{utt}.bvh")
        records.append(
            {"utterance": utt, "source": name, "start_s": round(i0 / sr, 6),
             "duration_s": round((i1 - i0) / sr, 6), "first_frame": f0, "n_frames": n_frames}
        )  # fmt: skip
    skipped = [{"source": name, "start_s": round(c.start_s, 3), "end_s": round(c.end_s, 3)} for c in left_out]
    return records, skipped


def segment_dataset(
    src: str | Path, dst: str | Path, cfg: SegmentConfig, *, progress: bool = True
) -> dict[str, Any]:
    """Cut every recording of SRC (see dataset.find_recordings for the layouts) into DST; returns what
    segments.json records. DST must be absent or empty."""
    src, dst = Path(src), Path(dst)
    if dst.exists() and any(dst.iterdir()):
        raise SegmentError(f"{dst}: not empty; segment writes into a new or empty folder")
    try:
        recordings = find_recordings(src)
    except DatasetError as exc:
        raise SegmentError(str(exc)) from exc
    (dst / "speech").mkdir(parents=True, exist_ok=True)
    (dst / "motion").mkdir(parents=True, exist_ok=True)
    utterances: list[dict[str, Any]] = []
    left_out: list[dict[str, Any]] = []
    for rec in progress_bar(recordings, enabled=progress, desc="segment", unit="recording"):
        records, skipped = segment_recording(rec.wav_path, rec.bvh_path, dst, rec.name, cfg)
        utterances += records
        left_out += skipped
    summary = {
        "source": str(src.resolve()),
        "config": cfg.to_dict(),
        "utterances": utterances,
        "left_out": left_out,
    }
    (dst / SEGMENTS_FILE).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def add_segment_arguments(parser: argparse.ArgumentParser) -> None:
    d = SegmentConfig()
    parser.add_argument("src", metavar="SRC", type=Path, help="folder of long NAME.wav + NAME.bvh recordings")
    parser.add_argument(
        "-o",
        "--out",
        metavar="DST",
        type=Path,
        required=True,
        help="new or empty output folder (paper layout)",
    )
    parser.add_argument(
        "--min-s", type=float, default=d.min_s, help="shortest utterance (default %(default)s s)"
    )
    parser.add_argument(
        "--max-s", type=float, default=d.max_s, help="longest utterance (default %(default)s s)"
    )
    parser.add_argument(
        "--threshold-db", type=float, default=d.threshold_db, help="silence below this, dB re loud speech"
    )
    parser.add_argument("--min-pause-s", type=float, default=d.min_pause_s, help="shortest pause to cut in")
    parser.add_argument(
        "--max-silence-s", type=float, default=d.max_silence_s, help="longer silences are left out"
    )
    parser.add_argument(
        "--tolerance-s", type=float, default=d.tolerance_s, help="allowed WAV/BVH length difference"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_segment(args: argparse.Namespace) -> int:
    cfg = SegmentConfig(
        min_s=args.min_s,
        max_s=args.max_s,
        threshold_db=args.threshold_db,
        min_pause_s=args.min_pause_s,
        max_silence_s=args.max_silence_s,
        tolerance_s=args.tolerance_s,
    )
    summary = segment_dataset(args.src, args.out, cfg, progress=not args.no_progress)
    total = sum(u["duration_s"] for u in summary["utterances"])
    dropped = sum(c["end_s"] - c["start_s"] for c in summary["left_out"])
    print(
        f"wrote {len(summary['utterances'])} utterances ({total / 60:.2f} min) to {args.out}; "
        f"left out {dropped:.1f} s of silence or short speech (see {SEGMENTS_FILE})"
    )
    return 0
