"""generator.democorpus: the synthetic dataset's layout, sizes, skeleton, determinism and its motion rule."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from scipy.ndimage import gaussian_filter1d

from generator.bvh import read_bvh
from generator.cli import main
from generator.dataset import find_recordings
from generator.democorpus import (
    MOTION_RULE,
    DemoConfig,
    DemoCorpusError,
    demo_skeleton,
    synthesize,
    write_demo_corpus,
)
from generator.split import SplitConfig, load_split


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("demo")
    assert main(["demo-corpus", "-o", str(root), "--no-progress"]) == 0
    return root


def _digests(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_layout_counts_and_durations(corpus: Path) -> None:
    recordings = find_recordings(corpus)
    assert len(recordings) == 64
    assert [r.name for r in recordings] == [f"utt_{i:04d}" for i in range(64)]
    record = json.loads((corpus / "demo_corpus.json").read_text())
    assert record["config"] == DemoConfig().to_dict() and record["motion_rule"] == MOTION_RULE
    for rec in recordings:
        info = sf.info(str(rec.wav_path))
        assert (info.samplerate, info.channels, info.subtype) == (16000, 1, "PCM_16")
        duration_s = info.frames / info.samplerate
        assert 2.0 <= duration_s <= 8.0
        assert record["durations_s"][rec.name] == pytest.approx(duration_s)


def test_motion_reads_back_on_a_humanoid_with_fingers(corpus: Path) -> None:
    motion = read_bvh(corpus / "motion" / "utt_0005.bvh")
    sk = motion.skeleton
    assert sk.n_joints == 51 and motion.fps == 60.0
    audio_s = sf.info(str(corpus / "speech" / "utt_0005.wav")).duration
    assert motion.duration_s == pytest.approx(audio_s, abs=1e-9)  # (F - 1) / fps == n_samples / sr
    assert sk.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    assert all(chans == ("Zrotation", "Xrotation", "Yrotation") for chans in sk.channels[1:])
    for side in ("Left", "Right"):
        for finger in ("Thumb", "Index", "Middle", "Ring", "Pinky"):
            chain = [sk.joint_index(f"{side}Hand{finger}{k}") for k in (1, 2, 3)]
            assert sk.parents[chain[0]] == sk.joint_index(f"{side}Hand")
            assert list(sk.parents[chain[1:]]) == chain[:2]
    for name in ("Hips", "Spine", "Neck", "Head", "LeftForeArm", "RightUpLeg", "LeftToeBase"):
        sk.joint_index(name)
    assert sk.difference(demo_skeleton(), offsets_atol=1e-9) is None


def test_split_is_stored_and_every_held_out_utterance_has_a_donor(corpus: Path) -> None:
    split = load_split(corpus)
    assert split.config == SplitConfig() and len(split.test) == 15
    durations = json.loads((corpus / "demo_corpus.json").read_text())["durations_s"]
    not_trained = split.test + split.val
    for name in split.test:
        donors = [d for d in not_trained if d != name and durations[d] >= durations[name]]
        assert donors, f"{name} ({durations[name]} s) has no held-out or validation donor at least as long"


def _smoothed_energy(wav: Path) -> np.ndarray:
    """RMS of the WAV per 10 ms, Gaussian-smoothed over 0.15 s: (T,) at 100 fps."""
    audio, sr = sf.read(str(wav))
    hop = sr // 100
    n = audio.size // hop
    return gaussian_filter1d(np.sqrt((audio[: n * hop].reshape(n, hop) ** 2).mean(axis=1)), 15)


def _pooled_correlation(corpus: Path, pairs: list[tuple[str, str]], lag_s: float) -> float:
    """Correlation of right-elbow flexion (2nd name's motion) with energy (1st name's audio) lag_s later."""
    energies, flexions = [], []
    for audio_name, motion_name in pairs:
        energy = _smoothed_energy(corpus / "speech" / f"{audio_name}.wav")
        motion = read_bvh(corpus / "motion" / f"{motion_name}.bvh")
        flexion = motion.rotations_deg()[:, motion.skeleton.joint_index("RightForeArm"), 2]  # Y of ZXY
        t_s = np.arange(motion.n_frames) / motion.fps + lag_s
        ahead = np.interp(t_s, np.arange(energy.size) / 100.0, energy, right=np.nan)
        keep = ~np.isnan(ahead)
        energies.append(ahead[keep])
        flexions.append(flexion[keep])
    return float(np.corrcoef(np.concatenate(energies), np.concatenate(flexions))[0, 1])


def test_elbow_follows_energy_with_the_documented_lead(corpus: Path) -> None:
    names = [f"utt_{i:04d}" for i in range(0, 64, 8)]
    own = [(n, n) for n in names]
    lead = DemoConfig().lead_s
    by_lag = {lag: _pooled_correlation(corpus, own, lag) for lag in (0.0, 0.2, lead, 0.6, 0.8)}
    assert by_lag[lead] > 0.8
    assert by_lag[lead] == max(by_lag.values())  # the stroke leads: the best fit is with the later audio
    assert by_lag[0.0] < by_lag[lead] - 0.3
    swapped = [(a, b) for a, b in zip(names, names[1:] + names[:1], strict=True)]
    assert _pooled_correlation(corpus, swapped, lead) < 0.4  # another utterance's motion does not fit


SMALL = DemoConfig(n=20, min_s=2.0, max_s=3.0)  # short utterances keep these tests quick
SMALL_SPLIT = SplitConfig(n_test=5)


def test_same_seed_same_bytes_and_a_rewrite_replaces_the_older_corpus(tmp_path: Path) -> None:
    write_demo_corpus(tmp_path / "a", SMALL, split_cfg=SMALL_SPLIT)
    write_demo_corpus(tmp_path / "b", DemoConfig(n=21, min_s=2.0, max_s=3.0), split_cfg=SMALL_SPLIT)
    write_demo_corpus(tmp_path / "b", SMALL, split_cfg=SMALL_SPLIT)  # over an older, larger demo corpus
    a, b = _digests(tmp_path / "a"), _digests(tmp_path / "b")
    assert len(a) == 2 * 20 + 2 and a == b


def test_other_seed_other_signals() -> None:
    cfg = DemoConfig()
    audio_0, motion_0 = synthesize(3.0, cfg=cfg, rng=np.random.default_rng([0, 1, 0]))
    audio_1, motion_1 = synthesize(3.0, cfg=cfg, rng=np.random.default_rng([1, 1, 0]))
    assert audio_0.shape == audio_1.shape and not np.allclose(audio_0, audio_1)
    assert not np.allclose(motion_0.values, motion_1.values)


def test_refuses_a_folder_that_is_not_a_demo_corpus(tmp_path: Path) -> None:
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    with pytest.raises(DemoCorpusError, match="not empty and not a demo corpus"):
        write_demo_corpus(other, SMALL)
    assert (other / "notes.txt").read_text() == "keep"
    assert main(["demo-corpus", "-o", str(other), "--n", "20"]) == 1


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"n": 10}, "at least 20"), ({"min_s": 5.0, "max_s": 3.0}, "min_s"), ({"lead_s": 2.0}, "lead_s")],
)
def test_bad_config_is_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(DemoCorpusError, match=message):
        DemoConfig(**kwargs)


def test_synthesize_needs_whole_samples_and_frames() -> None:
    cfg = DemoConfig()
    assert cfg.duration_step_s == pytest.approx(0.05)  # 3 frames at 60 fps = 800 samples at 16 kHz
    audio, motion = synthesize(2.5, cfg=cfg, rng=np.random.default_rng(3))
    assert audio.shape == (40000,) and motion.n_frames == 151
    assert 0.3 < float(np.abs(audio).max()) <= 0.55
    with pytest.raises(DemoCorpusError, match="multiple of 0.05"):
        synthesize(2.51, cfg=cfg, rng=np.random.default_rng(3))
