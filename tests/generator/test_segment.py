"""generator.segment: where cuts fall; long recordings cut into aligned utterances in the paper's layout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from generator.audio import FeatureConfig
from generator.bvh import Motion, read_bvh, write_bvh
from generator.cli import main
from generator.dataset import find_recordings, load_examples
from generator.democorpus import DemoConfig, synthesize
from generator.segment import SegmentConfig, SegmentError, find_cuts, frame_levels_db, segment_dataset

SR, FPS = 16000, 60


def _levels(spec: list[tuple[float, float]], hop_s: float = 0.01) -> np.ndarray:
    """Frame levels (T,) from (seconds, dB) pieces."""
    return np.concatenate([np.full(round(seconds / hop_s), db) for seconds, db in spec])


def test_cuts_in_pauses_leave_out_long_silence_and_split_long_speech_at_the_quietest_point() -> None:
    levels = _levels(
        [(3.0, 0.0), (0.3, -60.0), (2.7, 0.0), (3.0, -60.0), (7.0, 0.0), (0.1, -20.0), (8.9, 0.0)]
    )
    cuts, left_out = find_cuts(levels, 25.0, SegmentConfig(min_s=2.0, max_s=8.0))
    ends = [(round(c.start_s, 6), round(c.end_s, 6)) for c in cuts]
    # the 0.3 s pause is cut in its middle; the 3 s silence keeps 0.25 s either side; the 16.25 s stretch
    # without pauses is cut at the -20 dB dip (16.0 s), then at the first frame that leaves 7 s (<= max_s)
    assert ends == [(0.0, 3.15), (3.15, 6.25), (8.75, 16.0), (16.0, 18.0), (18.0, 25.0)]
    assert [(round(c.start_s, 6), round(c.end_s, 6)) for c in left_out] == [(6.25, 8.75)]


def test_short_speech_between_silences_is_left_out_and_leading_silence_trimmed() -> None:
    levels = _levels([(2.0, -70.0), (1.0, 0.0), (2.0, -70.0), (4.0, 0.0), (1.5, -70.0)])
    cuts, left_out = find_cuts(levels, 10.5, SegmentConfig(min_s=2.0, max_s=8.0))
    assert [(round(c.start_s, 6), round(c.end_s, 6)) for c in cuts] == [(4.75, 9.25)]
    assert [(round(c.start_s, 6), round(c.end_s, 6)) for c in left_out] == [
        (0.0, 1.75),  # leading silence beyond the margin
        (1.75, 3.25),  # 1 s of speech (+ margins) is shorter than min_s
        (3.25, 4.75),
        (9.25, 10.5),
    ]


def test_frame_levels_follow_loudness() -> None:
    audio = np.concatenate([np.zeros(SR // 2), 0.5 * np.sin(np.arange(SR // 2) * 0.3)]).astype(np.float32)
    levels = frame_levels_db(audio, SR, SegmentConfig())
    assert levels.shape == (1 + (SR - 400) // 160,)
    assert levels[:40].max() == -120.0 and levels[-40:].min() == pytest.approx(-9.03, abs=0.1)  # 0.5 / sqrt 2


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"min_s": 5.0, "max_s": 8.0}, "2 \\* min_s <= max_s"), ({"threshold_db": 3.0}, "threshold_db"),
     ({"margin_s": 0.8}, "margin_s"), ({"min_pause_s": 2.0}, "min_pause_s")],
)  # fmt: skip
def test_bad_config_is_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(SegmentError, match=message):
        SegmentConfig(**kwargs)


def _long_recording(root: Path, name: str) -> tuple[np.ndarray, Motion]:
    """37.5 s: demo speech, a 3 s silence and 12 s of voice without a pause; WAV + BVH of the same length."""
    cfg = DemoConfig()
    pieces = [synthesize(d, cfg=cfg, rng=np.random.default_rng(i)) for i, d in enumerate((9.0, 7.5, 6.0))]
    rng = np.random.default_rng(7)
    t = np.arange(12 * SR) / SR
    hum = (0.3 + 0.2 * np.sin(2 * np.pi * 4.5 * t)) * np.sin(2 * np.pi * 150 * t)  # voiced, never silent
    silence = 1e-4 * rng.standard_normal(3 * SR)
    audio = np.concatenate([pieces[0][0], silence, pieces[1][0], hum, pieces[2][0]]).astype(np.float32)
    m0, m1, m2 = (p[1].values for p in pieces)
    frames = [m0[:-1], np.repeat(m0[-1:], 3 * FPS, axis=0), m1[:-1], np.repeat(m1[-1:], 12 * FPS, axis=0), m2]
    motion = Motion(pieces[0][1].skeleton, 1 / FPS, np.concatenate(frames))
    assert motion.duration_s == pytest.approx(audio.size / SR)
    sf.write(root / f"{name}.wav", audio, SR, subtype="PCM_16")
    write_bvh(motion, root / f"{name}.bvh", precision=4)
    return audio, read_bvh(root / f"{name}.bvh")


@pytest.fixture(scope="module")
def segmented(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray, Motion]:
    src = tmp_path_factory.mktemp("long")
    _long_recording(src, "take")
    audio, _ = sf.read(str(src / "take.wav"), dtype="float32")
    dst = tmp_path_factory.mktemp("cut") / "utterances"
    assert main(["segment", str(src), "-o", str(dst), "--min-s", "2", "--max-s", "8"]) == 0
    return dst, audio, read_bvh(src / "take.bvh")


def test_utterances_respect_min_max_and_align_with_their_motion(
    segmented: tuple[Path, np.ndarray, Motion],
) -> None:
    dst, _, _ = segmented
    recordings = find_recordings(dst)
    assert len(recordings) >= 5
    for rec in recordings:
        audio_s = sf.info(str(rec.wav_path)).frames / SR
        motion = read_bvh(rec.bvh_path)
        assert 2.0 <= audio_s <= 8.0
        assert abs(motion.duration_s - audio_s) <= 0.5 / FPS + 1 / SR
    examples = load_examples(dst, FeatureConfig(), [r.name for r in recordings], cache=False, progress=False)
    assert all(ex.features.shape[0] == ex.motion.n_frames for ex in examples)  # aligned within the tolerance


def test_pieces_are_the_source_at_the_same_instants(segmented: tuple[Path, np.ndarray, Motion]) -> None:
    dst, audio, motion = segmented
    summary = json.loads((dst / "segments.json").read_text())
    assert summary["config"]["min_s"] == 2.0 and summary["config"]["max_s"] == 8.0
    for record in summary["utterances"]:
        piece, _ = sf.read(str(dst / "speech" / f"{record['utterance']}.wav"), dtype="float32")
        i0 = round(record["start_s"] * SR)
        np.testing.assert_array_equal(piece, audio[i0 : i0 + piece.size])
        cut = read_bvh(dst / "motion" / f"{record['utterance']}.bvh")
        f0 = record["first_frame"]
        assert abs(f0 / FPS - record["start_s"]) <= 0.5 / FPS
        np.testing.assert_allclose(cut.values, motion.values[f0 : f0 + cut.n_frames], atol=1e-6)
    # the 3 s silence after the first 9 s piece is left out, apart from the margins
    assert any(c["start_s"] <= 9.5 and c["end_s"] >= 11.5 for c in summary["left_out"])
    starts = [r["start_s"] for r in summary["utterances"]]
    ends = [r["start_s"] + r["duration_s"] for r in summary["utterances"]]
    assert not any(s < 11.0 < e for s, e in zip(starts, ends, strict=True))
    # the 12 s of voice without a pause (19.5-31.5 s) is split inside, away from the pauses at its ends
    assert any(20.0 < s < 31.0 for s in starts)


def test_bad_sources_and_destinations(tmp_path: Path, segmented: tuple[Path, np.ndarray, Motion]) -> None:
    dst, _, _ = segmented
    with pytest.raises(SegmentError, match="not empty"):
        segment_dataset(tmp_path, dst, SegmentConfig())
    src = tmp_path / "src"
    src.mkdir()
    audio, motion = synthesize(6.0, cfg=DemoConfig(), rng=np.random.default_rng(0))
    sf.write(src / "take.wav", audio, SR, subtype="PCM_16")
    write_bvh(motion.slice_frames(0, 300), src / "take.bvh")  # 4.983 s of motion for 6 s of speech
    with pytest.raises(SegmentError, match=r"take\.wav lasts 6\.000 s and take\.bvh 4\.983 s"):
        segment_dataset(src, tmp_path / "out", SegmentConfig())
    (src / "take.bvh").unlink()
    with pytest.raises(SegmentError, match=r"take\.wav: no matching"):
        segment_dataset(src, tmp_path / "out2", SegmentConfig())
    assert main(["segment", str(src), "-o", str(tmp_path / "out3"), "--min-s", "5", "--max-s", "6"]) == 1
