"""generator.dataset, split and dataset_info: finding pairs, the stored split, cached aligned examples,
dataset-info."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from generator.audio import AlignmentError, FeatureConfig, n_feature_frames
from generator.bvh import Motion, Skeleton, read_bvh, write_bvh
from generator.cli import main
from generator.dataset import DatasetError, find_recordings, load_examples
from generator.dataset_info import dataset_report
from generator.democorpus import DemoConfig, synthesize
from generator.rotations import resample_motion
from generator.split import SplitConfig, ensure_split, load_split, make_split

DURATIONS_S = (2.0, 2.5, 2.05, 3.0)


def _write_pair(folder_wav: Path, folder_bvh: Path, name: str, duration_s: float, seed: int) -> None:
    audio, motion = synthesize(duration_s, cfg=DemoConfig(), rng=np.random.default_rng(seed))
    sf.write(folder_wav / f"{name}.wav", audio, 16000, subtype="PCM_16")
    write_bvh(motion, folder_bvh / f"{name}.bvh", precision=4)


@pytest.fixture(scope="module")
def paper_layout(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four short utterances in speech/ + motion/ (read-only: tests that change files copy it)."""
    root = tmp_path_factory.mktemp("paper")
    (root / "speech").mkdir()
    (root / "motion").mkdir()
    for i, duration_s in enumerate(DURATIONS_S):
        _write_pair(root / "speech", root / "motion", f"utt_{i}", duration_s, seed=i)
    return root


@pytest.fixture
def dataset(paper_layout: Path, tmp_path: Path) -> Path:
    root = tmp_path / "data"
    shutil.copytree(paper_layout, root)
    return root


def test_finds_pairs_in_both_layouts(paper_layout: Path, tmp_path: Path) -> None:
    recordings = find_recordings(paper_layout)
    assert [r.name for r in recordings] == ["utt_0", "utt_1", "utt_2", "utt_3"]
    assert recordings[1].wav_path == paper_layout / "speech" / "utt_1.wav"
    assert recordings[1].bvh_path == paper_layout / "motion" / "utt_1.bvh"
    flat = tmp_path / "flat"
    flat.mkdir()
    for rec in recordings:
        shutil.copy(rec.wav_path, flat)
        shutil.copy(rec.bvh_path, flat)
    (flat / "README.txt").write_text("other files are ignored")
    assert [(r.name, r.wav_path.parent) for r in find_recordings(flat)] == [
        (f"utt_{i}", flat) for i in range(4)
    ]


def test_all_problems_in_one_error(dataset: Path) -> None:
    (dataset / "speech" / "lonely.wav").write_bytes((dataset / "speech" / "utt_0.wav").read_bytes())
    (dataset / "motion" / "orphan.bvh").write_bytes((dataset / "motion" / "utt_0.bvh").read_bytes())
    (dataset / "speech" / "utt_1.wav").write_bytes(b"ID3\x04\x00" + bytes(200))  # an MP3 named .wav
    (dataset / "motion" / "utt_2.bvh").write_text("MOTION\nFrames: 1\n")
    with pytest.raises(DatasetError, match="4 problem") as caught:
        find_recordings(dataset)
    message = str(caught.value)
    for expected in ("lonely.wav: no matching", "orphan.bvh: no matching", "utt_1.wav: not a RIFF/WAVE file",
                     "utt_2.bvh: does not start with HIERARCHY"):  # fmt: skip
        assert expected in message
    text, problems = dataset_report(dataset, progress=False)  # the same four, in the report
    assert len(problems) == 4 and "problems       4" in text


def test_layout_errors(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not a directory"):
        find_recordings(tmp_path / "absent")
    (tmp_path / "speech").mkdir()
    with pytest.raises(DatasetError, match="has speech/ but no motion/"):
        find_recordings(tmp_path)
    (tmp_path / "motion").mkdir()
    with pytest.raises(DatasetError, match="no WAV/BVH pairs"):
        find_recordings(tmp_path)


def test_make_split_is_seeded_disjoint_and_sized() -> None:
    names = [f"u{i:03d}" for i in range(64)]
    split = make_split(names, SplitConfig())
    assert (len(split.test), len(split.val), len(split.train)) == (15, 5, 44)  # val = round(0.1 * 49)
    assert set(split.test).isdisjoint(split.train) and set(split.val).isdisjoint(split.train + split.test)
    assert split.names == tuple(names)
    assert make_split(list(reversed(names)), SplitConfig()) == split  # input order does not matter
    assert make_split(names, SplitConfig(seed=1)).test != split.test
    with pytest.raises(DatasetError, match="too few"):
        make_split(names[:16], SplitConfig())
    with pytest.raises(DatasetError, match="duplicate"):
        make_split(names + names[:1], SplitConfig())


@pytest.mark.parametrize(
    ("kwargs", "message"), [({"n_test": -1}, "n_test"), ({"val_fraction": 1.0}, "val_fraction")]
)
def test_split_config_is_validated(kwargs: dict, message: str) -> None:
    with pytest.raises(DatasetError, match=message):
        SplitConfig(**kwargs)


def test_ensure_split_stores_reuses_and_guards_the_split(dataset: Path) -> None:
    cfg = SplitConfig(n_test=1, val_fraction=0.34)
    with pytest.raises(DatasetError, match="no stored split"):
        load_split(dataset)
    split = ensure_split(dataset, cfg)
    stored = json.loads((dataset / "split.json").read_text())
    assert stored["config"] == {"n_test": 1, "val_fraction": 0.34, "seed": 0}
    assert (len(split.test), len(split.val), len(split.train)) == (1, 1, 2)
    assert ensure_split(dataset, cfg) == split == load_split(dataset)
    with pytest.raises(DatasetError, match="stored split was made with"):
        ensure_split(dataset, SplitConfig(n_test=1, val_fraction=0.34, seed=5))
    _write_pair(dataset / "speech", dataset / "motion", "utt_new", 2.0, seed=9)
    with pytest.raises(DatasetError, match=r"1 utterance\(s\) not in the split \['utt_new'\]"):
        ensure_split(dataset, cfg)
    for suffix, folder in ((".wav", "speech"), (".bvh", "motion")):
        (dataset / folder / f"utt_new{suffix}").unlink()
        (dataset / folder / f"{split.train[0]}{suffix}").unlink()
    with pytest.raises(DatasetError, match=rf"1 stored utterance\(s\) missing \['{split.train[0]}'\]"):
        load_split(dataset)


def test_load_examples_aligns_features_and_resampled_motion(paper_layout: Path) -> None:
    cfg = FeatureConfig()
    examples = load_examples(paper_layout, cfg, ["utt_3", "utt_1"], cache=False, progress=False)
    assert [e.name for e in examples] == ["utt_3", "utt_1"]
    for ex, duration_s in zip(examples, (3.0, 2.5), strict=True):
        t = n_feature_frames(round(duration_s * 16000), cfg)
        assert ex.features.shape == (t, 26) and ex.features.dtype == np.float32
        assert ex.motion.n_frames == t and ex.motion.fps == pytest.approx(100.0)
        assert ex.motion.skeleton.n_joints == 51
    direct = resample_motion(read_bvh(paper_layout / "motion" / "utt_3.bvh"), 100.0)
    np.testing.assert_allclose(examples[0].motion.values, direct.values[: examples[0].motion.n_frames])


def test_cache_returns_the_same_arrays_and_follows_the_content(dataset: Path) -> None:
    cfg = FeatureConfig()
    first = load_examples(dataset, cfg, ["utt_0", "utt_2"], progress=False)
    cached = sorted((dataset / ".cache").glob("*.npz"))
    assert len(cached) == 2
    with np.load(cached[0], allow_pickle=False) as z:  # plain arrays, no pickled objects
        assert {"features", "values", "frame_time_s", "sk_names"} <= set(z.files)
    again = load_examples(dataset, cfg, ["utt_0", "utt_2"], progress=False)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.features, b.features)
        np.testing.assert_array_equal(a.motion.values, b.motion.values)
        assert a.motion.skeleton.difference(b.motion.skeleton, offsets_atol=0.0) is None
        assert a.motion.frame_time_s == b.motion.frame_time_s and a.motion.notes == b.motion.notes
    # new content under the same name is a new cache entry, not the stale one
    _write_pair(dataset / "speech", dataset / "motion", "utt_0", 2.5, seed=42)
    changed = load_examples(dataset, cfg, ["utt_0"], progress=False)[0]
    assert changed.features.shape[0] == 251 != first[0].features.shape[0]
    assert len(list((dataset / ".cache").glob("*.npz"))) == 3
    # another feature config is another cache entry too
    other = load_examples(dataset, FeatureConfig(hop_s=0.05), ["utt_2"], progress=False)[0]
    assert other.features.shape[0] == 42 and other.motion.fps == pytest.approx(20.0)  # 1 + 2.05 s * 20


def test_motion_that_does_not_fit_its_audio_is_an_alignment_error(dataset: Path) -> None:
    motion = read_bvh(dataset / "motion" / "utt_1.bvh")
    write_bvh(motion.slice_frames(0, motion.n_frames - 12), dataset / "motion" / "utt_1.bvh")  # 0.2 s short
    with pytest.raises(AlignmentError, match=r"utt_1\.bvh: audio has 251 feature frames .* motion has 231"):
        load_examples(dataset, FeatureConfig(), ["utt_1"], progress=False)


def test_recordings_must_share_one_skeleton(dataset: Path) -> None:
    motion = read_bvh(dataset / "motion" / "utt_2.bvh")
    sk = motion.skeleton
    offsets = np.array(sk.offsets)
    offsets[sk.joint_index("LeftForeArm")] *= 1.2
    longer_arm = Skeleton(sk.names, sk.parents, offsets, sk.channels, sk.end_sites)
    write_bvh(Motion(longer_arm, motion.frame_time_s, motion.values), dataset / "motion" / "utt_2.bvh")
    with pytest.raises(
        DatasetError, match=r"utt_2\.bvh: skeleton differs from .*utt_0\.bvh: joint 'LeftForeArm'"
    ):
        load_examples(dataset, FeatureConfig(), ["utt_0", "utt_2"], cache=False, progress=False)
    with pytest.raises(DatasetError, match=r"no recording named \['utt_9'\]"):
        load_examples(dataset, FeatureConfig(), ["utt_9"], progress=False)


def test_dataset_info_summarises_and_lists_problems(
    dataset: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ensure_split(dataset, SplitConfig(n_test=1, val_fraction=0.34))
    text, _ = dataset_report(dataset, progress=False)
    assert "utterances     4" in text
    assert f"speech         {sum(DURATIONS_S) / 60:.2f} min, sample rates 16000 Hz (4)" in text
    assert "fps 60 (4)" in text and "joints         51 (4)" in text and "ZXY (4)" in text
    assert "split          1 test / 2 train / 1 val" in text and text.endswith("problems       0")
    assert main(["dataset-info", str(dataset)]) == 0
    assert "utterances     4" in capsys.readouterr().out

    motion = read_bvh(dataset / "motion" / "utt_3.bvh")
    write_bvh(motion.slice_frames(0, 100), dataset / "motion" / "utt_3.bvh")
    (dataset / "motion" / "utt_1.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    text, _ = dataset_report(dataset, progress=False)
    assert "problems       2" in text
    assert "utt_3: audio lasts 3.000 s, motion 1.650 s" in text
    assert "utt_1.bvh:" in text
    assert main(["dataset-info", str(dataset)]) == 1
    capsys.readouterr()
    assert main(["dataset-info", str(dataset / "nope")]) == 1
    assert capsys.readouterr().err == f"error: {dataset / 'nope'}: not a directory\n"


def test_real_speech_and_real_motion(shared_audio_dir: Path, shared_bvh_dir: Path, tmp_path: Path) -> None:
    """arctic_a0009.wav (3.095 s, 16 kHz) with the CMU walk (120 fps, 31 joints): cut to the speech's length
    it aligns exactly at 100 fps; whole (4.358 s) load_examples refuses it and dataset-info reports it."""
    walk = read_bvh(shared_bvh_dir / "cmu_12_01_walk.bvh")
    for name, frames in (("cut", 372), ("whole", walk.n_frames)):  # 371 / 120 s = 3.092 s -> 310 at 100 fps
        shutil.copy(shared_audio_dir / "arctic_a0009.wav", tmp_path / f"{name}.wav")
        write_bvh(walk.slice_frames(0, frames), tmp_path / f"{name}.bvh")
    (example,) = load_examples(tmp_path, FeatureConfig(), ["cut"], cache=False, progress=False)
    assert example.features.shape == (310, 26) and example.motion.n_frames == 310
    assert example.motion.skeleton.n_joints == 31
    with pytest.raises(
        AlignmentError, match=r"whole\.bvh: audio has 310 feature frames \(3\.090 s\), motion has 436"
    ):
        load_examples(tmp_path, FeatureConfig(), ["whole"], cache=False, progress=False)
    text, _ = dataset_report(tmp_path, progress=False)
    assert "utterances     2" in text and "fps 120 (2)" in text and "joints         31 (2)" in text
    assert "whole: audio lasts 3.095 s, motion 4.358 s" in text and "problems       1" in text
