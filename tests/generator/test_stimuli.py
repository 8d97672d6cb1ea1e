"""The study's stimuli (generator/stimuli.py, donors.py, loudness.py, manifest.py): donor choice,
loudness, the manifest contract and check-stimuli, on the demo corpus."""

from __future__ import annotations

import json
import logging
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

import contracts
import generator
from generator import stimuli
from generator.bvh import Motion, Skeleton, read_bvh, write_bvh
from generator.checkpoint import CheckpointError, load_checkpoint
from generator.cli import main
from generator.donors import DonorError, choose_donors, select_utterances
from generator.files import sha256_file
from generator.loudness import LoudnessError, active_level_dbfs, normalise_loudness
from generator.manifest import check_stimuli
from generator.split import Split, load_split
from generator.stimuli import StimuliConfig, StimuliError
from generator.stimulus_files import fixed_channels
from study.testing import write_check_clips

# ------------------------------------------------------------------------------------------ donor choice


def _chain_case():
    need = {"a": 100, "b": 110, "c": 120, "d": 130}
    return need, [dict(need), {"long": 200, "longer": 300}]


def test_donors_are_the_next_longer_held_out_utterance_and_one_fallback():
    need, pools = _chain_case()
    donors = choose_donors(need, pools, fps=60.0, seed=0, jitter_s=0.0)
    # the smallest total gap: each takes the next longer one; only the longest needs the (shorter) fallback
    assert donors == {"a": "b", "b": "c", "c": "d", "d": "long"}


def test_donors_are_never_self_never_short_distinct_and_seeded():
    rng = np.random.default_rng(3)
    names = [f"u{i:02d}" for i in range(15)]
    need = {n: int(f) for n, f in zip(names, rng.integers(120, 480, size=15), strict=True)}
    pools = [dict(need), {f"v{i}": int(f) for i, f in enumerate(rng.integers(300, 500, size=5))}]
    available = pools[0] | pools[1]
    first = choose_donors(need, pools, fps=60.0, seed=7, jitter_s=0.5)
    assert set(first) == set(names)
    assert all(donor != name for name, donor in first.items())
    assert all(available[donor] >= need[name] for name, donor in first.items())
    assert len(set(first.values())) == len(first)
    assert choose_donors(need, pools, fps=60.0, seed=7, jitter_s=0.5) == first
    # the fallback pool is used no more often than needed: only for utterances no longer held-out one can take
    n_fallback = sum(d.startswith("v") for d in first.values())
    longest = max(need.values())
    assert n_fallback == sum(f == longest for f in need.values())


def test_no_donor_long_enough_names_the_utterance():
    need = {"a": 100, "b": 400}
    with pytest.raises(DonorError, match=r"no donor long enough for b: .* at least 400 frames"):
        choose_donors(need, [dict(need), {"v": 300}], fps=60.0, seed=0)


def test_two_utterances_competing_for_one_long_donor_is_an_error():
    # each motion is a frame shorter than its audio, so both need the one long fallback
    need = {"a": 400, "b": 400}
    with pytest.raises(
        DonorError,
        match=r"distinct donor .* 2 longest utterances, frames needed: a \(400\), b \(400\), "
        r"can only take the 1 motion\(s\) v \(450\)",
    ):
        choose_donors(need, [{"a": 399, "b": 399}, {"v": 450}], fps=60.0, seed=0)
    # equal lengths may donate to each other
    assert choose_donors({"a": 400, "b": 400}, [{"a": 400, "b": 400}], fps=60.0, seed=0) == {
        "a": "b",
        "b": "a",
    }


# ------------------------------------------------------------------------------------- utterance choice


def test_select_utterances():
    names = [f"t{i}" for i in range(20)]
    with pytest.raises(DonorError, match="holds 20 held-out .* fewer than the 25 asked for"):
        select_utterances(names, 25, seed=0)
    assert select_utterances(names[:15], 15, seed=0) == sorted(names[:15])
    picked = select_utterances(names, 15, seed=4)
    assert len(set(picked)) == 15 and set(picked) <= set(names)
    assert picked == select_utterances(list(reversed(names)), 15, seed=4)


# ------------------------------------------------------------------------------------------------ loudness

SR = 16000


def _tone(seconds: float, amplitude: float, hz: float = 220.0) -> np.ndarray:
    t = np.arange(int(seconds * SR)) / SR
    return (amplitude * np.sin(2 * np.pi * hz * t)).astype(np.float32)


def test_loudness_equalises_the_non_silent_part():
    cfg = StimuliConfig(study_id="t", target_dbfs=-20.0)
    quiet = _tone(2.0, 0.01)
    gappy = np.concatenate([_tone(1.0, 0.5), np.zeros(SR, np.float32), _tone(1.0, 0.5)])  # half silence
    out, level = normalise_loudness({"quiet": quiet, "gappy": gappy}, sr={"quiet": SR, "gappy": SR}, cfg=cfg)
    assert level == -20.0
    for x in out.values():
        assert active_level_dbfs(x, sr=SR, cfg=cfg) == pytest.approx(-20.0, abs=0.01)
    # the silence does not count: both tones end with the same amplitude (a sine at -20 dBFS RMS)
    expected_amplitude = np.sqrt(2) * 10 ** (-20 / 20)
    assert np.abs(out["quiet"]).max() == pytest.approx(expected_amplitude, rel=1e-3)
    assert np.abs(out["gappy"]).max() == pytest.approx(expected_amplitude, rel=1e-3)


def test_loudness_lowers_the_whole_set_rather_than_clip_a_peak():
    cfg = StimuliConfig(study_id="t", target_dbfs=-10.0, peak_ceiling_dbfs=-1.0)
    clicky = _tone(2.0, 0.01)
    clicky[SR] = 0.9  # crest factor far above 9 dB
    plain = _tone(2.0, 0.3)
    out, level = normalise_loudness({"c": clicky, "p": plain}, sr={"c": SR, "p": SR}, cfg=cfg)
    assert level < -10.0
    assert max(np.abs(x).max() for x in out.values()) == pytest.approx(10 ** (-1 / 20), rel=1e-4)
    levels = [active_level_dbfs(x, sr=SR, cfg=cfg) for x in out.values()]
    assert levels == pytest.approx([level, level], abs=0.01)


def test_silent_audio_cannot_be_normalised():
    cfg = StimuliConfig(study_id="t")
    with pytest.raises(LoudnessError, match=r"silent\.wav: no 50 ms frame is louder than -70"):
        active_level_dbfs(np.zeros(SR, np.float32), sr=SR, cfg=cfg, source="silent.wav")


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("study_id", "a/b", "study_id"),
        ("n_utterances", 0, "n_utterances"),
        ("postprocess", "blur", "postprocess"),
        ("target_dbfs", 0.0, "target_dbfs"),
        ("fps", -1.0, "fps"),
    ],
)
def test_config_validation(field, value, message):
    kwargs = {"study_id": "ok", field: value}
    with pytest.raises(StimuliError, match=message):
        StimuliConfig(**kwargs)


# ------------------------------------------------------------------------- a stimulus set of the demo corpus

EXPECTED_MANIFEST_KEYS = {
    "schema_version", "study_id", "created_utc", "generator", "fps", "conditions", "utterances", "stimuli",
}  # fmt: skip
EXPECTED_GENERATOR_KEYS = {"version", "checkpoint_sha256", "config", "postprocess", "seed", "stimuli"}
EXPECTED_UTTERANCE_KEYS = {"utterance", "duration_s", "audio"}
EXPECTED_AUDIO_KEYS = {"path", "sha256", "sr", "n_samples"}
EXPECTED_STIMULUS_KEYS = {
    "id",
    "utterance",
    "condition",
    "kind",
    "path",
    "sha256",
    "duration_s",
    "fps",
    "n_frames",
    "donor",
}


def _flip_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


def test_fifteen_held_out_utterances_with_three_conditions_and_audio(stimulus_set, demo_run):
    out, manifest = stimulus_set
    split = load_split(demo_run[0])
    names = [u["utterance"] for u in manifest["utterances"]]
    assert sorted(names) == sorted(split.test) and len(names) == 15
    assert len(manifest["stimuli"]) == 45
    assert {(s["utterance"], s["condition"]) for s in manifest["stimuli"]} == {
        (n, c) for n in names for c in ("original", "predicted", "mismatched")
    }
    for entry in [*(u["audio"] for u in manifest["utterances"]), *manifest["stimuli"]]:
        assert (out / entry["path"]).is_file()
        assert sha256_file(out / entry["path"]) == entry["sha256"]


def test_motion_lasts_as_long_as_the_audio_on_one_skeleton(stimulus_set, demo_run):
    out, manifest = stimulus_set
    reference = read_bvh(demo_run[0] / "motion" / f"{manifest['utterances'][0]['utterance']}.bvh").skeleton
    audio_s = {}
    for utt in manifest["utterances"]:
        info = sf.info(str(out / utt["audio"]["path"]))
        assert (info.format, info.subtype, info.channels) == ("WAV", "PCM_16", 1)
        assert info.frames == utt["audio"]["n_samples"] and info.samplerate == utt["audio"]["sr"]
        audio_s[utt["utterance"]] = info.frames / info.samplerate
    for stim in manifest["stimuli"]:
        motion = read_bvh(out / stim["path"])
        assert motion.fps == pytest.approx(60.0) and stim["fps"] == 60.0
        assert motion.n_frames == stim["n_frames"]
        assert abs(motion.duration_s - audio_s[stim["utterance"]]) <= 1 / 60 + 1e-9
        assert reference.difference(motion.skeleton) is None


def test_mismatched_motion_is_a_recorded_donor_cut_at_its_end(stimulus_set, demo_run):
    out, manifest = stimulus_set
    corpus = demo_run[0]
    split = load_split(corpus)
    mismatched = [s for s in manifest["stimuli"] if s["condition"] == "mismatched"]
    donors = [s["donor"] for s in mismatched]
    assert all(s["donor"] != s["utterance"] for s in mismatched)
    assert set(donors) <= set(split.test) | set(split.val) and not set(donors) & set(split.train)
    assert len(set(donors)) == 15
    assert all(s["donor"] is None for s in manifest["stimuli"] if s["condition"] != "mismatched")
    # every channel the model predicts is the recording's (the others hold the template pose in every
    # condition: tests/generator/test_stimulus_files.py)
    moving = ~fixed_channels(load_checkpoint(demo_run[1]))
    for stim in mismatched:
        donor = read_bvh(corpus / "motion" / f"{stim['donor']}.bvh")  # recorded at 60 fps, the display rate
        assert donor.n_frames >= stim["n_frames"]
        written = read_bvh(out / stim["path"])
        np.testing.assert_allclose(
            written.values[:, moving], donor.values[: stim["n_frames"], moving], atol=2e-4
        )
    for stim in (s for s in manifest["stimuli"] if s["condition"] == "original"):
        recorded = read_bvh(corpus / "motion" / f"{stim['utterance']}.bvh")
        np.testing.assert_allclose(
            read_bvh(out / stim["path"]).values[:, moving], recorded.values[: stim["n_frames"], moving],
            atol=2e-4,
        )  # fmt: skip


def test_every_clip_has_one_loudness(stimulus_set):
    out, manifest = stimulus_set
    cfg = StimuliConfig(study_id="demo-test")
    level = manifest["generator"]["stimuli"]["audio_level_dbfs"]
    assert level <= cfg.target_dbfs
    for utt in manifest["utterances"]:
        x, sr = sf.read(str(out / utt["audio"]["path"]), dtype="float32")
        assert active_level_dbfs(x, sr=sr, cfg=cfg) == pytest.approx(level, abs=0.05)
        assert np.abs(x).max() <= 10 ** (cfg.peak_ceiling_dbfs / 20) + 1e-4


def test_manifest_schema_is_pinned(stimulus_set, demo_run):
    out, manifest = stimulus_set
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert set(manifest) == EXPECTED_MANIFEST_KEYS
    assert set(manifest["generator"]) == EXPECTED_GENERATOR_KEYS
    assert all(set(u) == EXPECTED_UTTERANCE_KEYS for u in manifest["utterances"])
    assert all(set(u["audio"]) == EXPECTED_AUDIO_KEYS for u in manifest["utterances"])
    assert all(set(s) == EXPECTED_STIMULUS_KEYS for s in manifest["stimuli"])
    assert manifest["schema_version"] == 2 and manifest["study_id"] == "demo-test"
    assert manifest["conditions"] == [
        {"name": "original", "role": "natural", "origin": {"type": "recording"}},
        {"name": "predicted", "role": "system", "origin": {"type": "checkpoint",
         "checkpoint_sha256": sha256_file(demo_run[1]), "preset": "tiny", "postprocess": "paper"}},
        {"name": "mismatched", "role": "mismatched", "origin": {"type": "recording"}},
    ]  # fmt: skip
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", manifest["created_utc"])
    gen = manifest["generator"]
    assert gen["version"] == generator.__version__
    assert gen["checkpoint_sha256"] == sha256_file(demo_run[1])
    assert gen["postprocess"] == "paper" and gen["seed"] == 0
    assert gen["stimuli"]["keyframe_fps"] == 10.0 and gen["stimuli"]["motion_decimals"] == 4
    assert gen["config"]["preset"]["name"] == "tiny"
    for stim in manifest["stimuli"]:
        assert stim["id"] == f"{stim['utterance']}/{stim['condition']}" and stim["kind"] == "motion"
        assert stim["path"] == f"motion/{stim['utterance']}/{stim['condition']}.bvh"
        assert stim["duration_s"] == pytest.approx((stim["n_frames"] - 1) / stim["fps"])


def test_check_stimuli_passes_on_a_fresh_set(stimulus_set, capsys):
    out, _ = stimulus_set
    assert check_stimuli(out) == []
    assert main(["check-stimuli", str(out)]) == 0
    assert "all 60 files match" in capsys.readouterr().out


def test_a_flipped_byte_in_any_file_is_named(stimulus_set, tmp_path):
    out, manifest = stimulus_set
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    files = [u["audio"]["path"] for u in manifest["utterances"]] + [s["path"] for s in manifest["stimuli"]]
    for rel in files:
        _flip_byte(copy / rel)
    problems = check_stimuli(copy)
    for rel in files:
        assert any(p.startswith(f"{copy / rel}: sha256") for p in problems), rel


@pytest.mark.parametrize("which", ["audio", "predicted"])
def test_check_stimuli_names_the_one_changed_file(stimulus_set, tmp_path, capsys, which):
    out, manifest = stimulus_set
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    if which == "audio":
        rel = manifest["utterances"][3]["audio"]["path"]
    else:
        rel = next(s["path"] for s in manifest["stimuli"] if s["condition"] == "predicted")
    _flip_byte(copy / rel)
    assert main(["check-stimuli", str(copy)]) == 1
    err = capsys.readouterr().err
    *problems, summary = err.strip().splitlines()
    assert f"{copy / rel}: sha256 is" in problems[0]
    # only that file is named (a flip inside a number may also make it unreadable as BVH)
    assert all(p.startswith(f"{copy / rel}: ") for p in problems)
    assert summary == f"{copy}: {len(problems)} problem(s)"


def test_check_stimuli_reports_missing_files_and_wrong_lengths(stimulus_set, tmp_path):
    out, manifest = stimulus_set
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    gone = manifest["stimuli"][0]["path"]
    (copy / gone).unlink()
    # a motion file 5 frames shorter than listed, with its hash updated: only its length is wrong
    edited = json.loads((copy / "manifest.json").read_text())
    stim = edited["stimuli"][1]
    short = copy / stim["path"]
    write_bvh(read_bvh(short).slice_frames(0, stim["n_frames"] - 5), short)
    stim["sha256"] = sha256_file(short)
    (copy / "manifest.json").write_text(json.dumps(edited))
    problems = check_stimuli(copy)
    assert f"{copy / gone}: missing (listed in manifest.json)" in problems
    assert f"{short}: {stim['n_frames'] - 5} frames, the manifest says {stim['n_frames']}" in problems
    assert any(p.startswith(f"{short}: lasts ") and "more than one frame apart" in p for p in problems)
    assert len(problems) == 3


def test_a_version_1_folder_still_checks_and_is_replaced_as_version_2(stimulus_set, demo_run, tmp_path):
    out, manifest = stimulus_set
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    old = json.loads(json.dumps(manifest))
    old["schema_version"] = 1
    old["conditions"] = [c["name"] for c in old["conditions"]]
    for stim in old["stimuli"]:
        del stim["kind"]
    (copy / "manifest.json").write_text(json.dumps(old))
    assert check_stimuli(copy) == []
    assert contracts.check_manifest(old)["conditions"] == [
        {**c, "origin": {"type": "checkpoint", "checkpoint_sha256": c["origin"]["checkpoint_sha256"]}}
        if c["role"] == "system" else c
        for c in manifest["conditions"]
    ]  # fmt: skip
    # a folder of version 1 is replaced like any other (what `make demo` finds from before)
    cfg = StimuliConfig(study_id="demo-test", n_utterances=2)
    new = stimuli.make_stimuli(*demo_run, copy, cfg, force=True, progress=False)
    assert new["schema_version"] == 2 and check_stimuli(copy) == []


def test_check_stimuli_applies_the_manifest_contract(stimulus_set, tmp_path):
    out, manifest = stimulus_set
    assert contracts.manifest_problems(manifest) == []  # what the generator writes keeps the contract
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    mpath = copy / "manifest.json"
    edited = json.loads(mpath.read_text())
    edited["schema_version"] = 3
    mpath.write_text(json.dumps(edited))
    (problem,) = check_stimuli(copy)  # an unknown version is the one problem named
    assert problem.startswith(f"{mpath}: schema_version") and "got 3" in problem
    edited["schema_version"] = 2
    edited["stimuli"][0]["donor"] = "utt_9999"  # stimuli[0] is an original
    edited["utterances"][0]["audio"]["sr"] = True
    mpath.write_text(json.dumps(edited))
    problems = check_stimuli(copy)
    # the contract's problems and nothing else: no file is checked against a manifest that breaks it
    assert problems == contracts.manifest_problems(edited, source=str(mpath))
    assert any(p.startswith(f"{mpath}: stimuli[0].donor") for p in problems)
    assert any(p.startswith(f"{mpath}: utterances[0].audio.sr") for p in problems)


# --------------------------------------------------------------------------------------------- error cases


def test_fewer_held_out_utterances_than_asked(demo_run, tmp_path):
    corpus, checkpoint = demo_run
    with pytest.raises(
        DonorError, match=r"split\.json holds 15 held-out \(test\) utterances, fewer than the 16"
    ):
        stimuli.make_stimuli(
            corpus, checkpoint, tmp_path / "out", StimuliConfig(study_id="x", n_utterances=16)
        )
    assert not (tmp_path / "out").exists()


def test_no_donor_long_enough(demo_run, link_dataset, tmp_path):
    corpus, checkpoint = demo_run
    split = load_split(corpus)
    lengths = {n: (corpus / "motion" / f"{n}.bvh").stat().st_size for n in (*split.test, *split.val)}
    longest = max(split.test, key=lengths.__getitem__)
    # only the shortest validation utterance stays a non-training one; the others become training ones
    keep_val = min(split.val, key=lengths.__getitem__)
    moved = Split(
        split.config, split.test, tuple(sorted(set(split.train) | set(split.val) - {keep_val})), (keep_val,)
    )
    data = link_dataset(corpus, tmp_path / "data", moved)
    with pytest.raises(DonorError, match=f"no donor long enough for {longest}"):
        stimuli.make_stimuli(data, checkpoint, tmp_path / "out", StimuliConfig(study_id="x"), progress=False)
    assert not (tmp_path / "out").exists()


def test_checkpoint_on_another_skeleton(demo_run, tmp_path):
    corpus, checkpoint = demo_run
    split = load_split(corpus)
    data = tmp_path / "data"
    shutil.copytree(corpus / "speech", data / "speech", symlinks=True)
    (data / "motion").mkdir()
    for bvh in sorted((corpus / "motion").glob("*.bvh")):
        motion = read_bvh(bvh)
        sk = motion.skeleton
        offsets = np.array(sk.offsets)
        offsets[-1, 0] += 2.5  # the last joint's bone is longer
        moved = Skeleton(sk.names, sk.parents, offsets, sk.channels, sk.end_sites)
        write_bvh(Motion(moved, motion.frame_time_s, motion.values), data / "motion" / bvh.name)
    shutil.copy(corpus / "split.json", data / "split.json")
    assert load_split(data).test == split.test
    with pytest.raises(CheckpointError, match=r"its training skeleton differs from the dataset's .*offset"):
        stimuli.make_stimuli(data, checkpoint, tmp_path / "out", StimuliConfig(study_id="x"), progress=False)


def test_checkpoint_trained_on_another_split(demo_run, link_dataset, tmp_path):
    corpus, checkpoint = demo_run
    split = load_split(corpus)
    # a split in which one of the checkpoint's training utterances is held out instead
    trained = json.loads((checkpoint.parent / "config.json").read_text())["split"]["train"][0]
    swapped = sorted(split.test)[0]
    other = Split(
        split.config,
        tuple(sorted(set(split.test) - {swapped} | {trained})),
        tuple(sorted(set(split.train) - {trained} | {swapped})),
        split.val,
    )
    data = link_dataset(corpus, tmp_path / "data", other)
    with pytest.raises(
        CheckpointError, match=rf"trained or validated on held-out utterance\(s\) \['{trained}'\]"
    ):
        stimuli.make_stimuli(data, checkpoint, tmp_path / "out", StimuliConfig(study_id="x"), progress=False)


def test_out_folder_of_another_study_is_never_overwritten(stimulus_set, demo_run, tmp_path):
    out, _ = stimulus_set
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    before = {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    for force in (False, True):
        with pytest.raises(
            StimuliError, match=r"holds study 'demo-test'; it is never overwritten by study 'other'"
        ):
            stimuli.make_stimuli(*demo_run, copy, StimuliConfig(study_id="other"), force=force)
    assert {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()} == before


def test_out_folder_with_foreign_files_is_refused(demo_run, tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("mine")
    with pytest.raises(
        StimuliError, match=r"not empty \(1 files, e\.g\. \['notes\.txt'\]\) and holds no manifest"
    ):
        stimuli.make_stimuli(*demo_run, tmp_path / "out", StimuliConfig(study_id="x"))


def test_same_study_is_replaced_only_with_force(stimulus_set, demo_run, tmp_path, caplog):
    out, manifest = stimulus_set
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    with pytest.raises(StimuliError, match=r"already holds study 'demo-test' \(61 files\); pass --force"):
        stimuli.make_stimuli(*demo_run, copy, StimuliConfig(study_id="demo-test"))
    (copy / "extra.txt").write_text("not the generator's")
    with pytest.raises(StimuliError, match=r"1 files not in its manifest \(e\.g\. \['extra\.txt'\]\)"):
        stimuli.make_stimuli(*demo_run, copy, StimuliConfig(study_id="demo-test"), force=True)
    (copy / "extra.txt").unlink()
    with caplog.at_level(logging.WARNING, logger="generator.stimuli"):
        new = stimuli.make_stimuli(
            *demo_run,
            copy,
            StimuliConfig(study_id="demo-test", n_utterances=5, seed=1),
            force=True,
            progress=False,
        )
    assert "replaced study 'demo-test'" in caplog.text and "deleted the 61 files" in caplog.text
    # a seeded sample of 5 of the 15 held-out utterances, nothing of the old set left
    assert new["generator"]["seed"] == 1 and len(new["utterances"]) == 5
    assert len([p for p in copy.rglob("*") if p.is_file()]) == 1 + 5 * 4
    assert check_stimuli(copy) == []
    assert json.loads((copy / "manifest.json").read_text()) == new


def test_the_spoken_checks_beside_a_set_are_replaced_with_it(stimulus_set, demo_run, tmp_path, caplog):
    out, _ = stimulus_set
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    write_check_clips(copy)  # checks.json and its clips count as the set's own files
    n_checks = len(json.loads((copy / contracts.CHECKS_NAME).read_text())["clips"]) + 1
    with caplog.at_level(logging.WARNING, logger="generator.stimuli"):
        stimuli.make_stimuli(*demo_run, copy, StimuliConfig(study_id="demo-test", n_utterances=2), force=True,
                             progress=False)  # fmt: skip
    assert f"deleted the {61 + n_checks} files" in caplog.text
    assert not (copy / contracts.CHECKS_NAME).exists() and not (copy / "checks").exists()
