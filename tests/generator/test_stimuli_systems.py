"""Stimulus sets with more conditions than the paper's three (issue 13; generator/stimulus_conditions.py,
system_motion.py): another system's files (`--system NAME=DIR`) accepted or refused by each rule of
docs/manifest.md with the file named, our other checkpoints (`--extra`) and our untrained network
(`--untrained`), and every condition's file written so that none stands out by its bytes.
"""

from __future__ import annotations

import json
import logging
import re
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

from contracts import condition_roles
from generator import cli, stimuli
from generator.bvh import Motion, Skeleton, read_bvh, write_bvh
from generator.checkpoint import CheckpointError, load_checkpoint, read_checkpoint
from generator.donors import select_utterances
from generator.manifest import check_stimuli
from generator.rotations import euler_to_matrix_joints, geodesic_angle_deg
from generator.split import load_split
from generator.stimuli import ExtraCondition, StimuliConfig
from generator.stimulus_conditions import ConditionError, untrained_like
from generator.system_motion import SystemMotionError, fit_to_audio, on_skeleton

SIX = ("original", "predicted", "mismatched", "rnn", "untrained", "other")

# ------------------------------------------------------------------------------ one file, by each rule


def _skeleton(channels) -> Skeleton:
    offsets = np.array([[0.0, 90.0, 0.0], [10.0, 20.0, 0.0], [25.0, 0.0, 0.0]])
    return Skeleton(("Hips", "Arm", "Hand"), np.array([-1, 0, 1]), offsets, channels, (None, None, None))


ZXY = ("Zrotation", "Xrotation", "Yrotation")
XYZ = ("Xrotation", "Yrotation", "Zrotation")
POS = ("Xposition", "Yposition", "Zposition")
TRAINING = _skeleton((POS + ZXY, ZXY, ("Zrotation",)))


def _motion(skeleton: Skeleton, n_frames: int, fps: float, seed: int = 0) -> Motion:
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames)[:, None] / fps
    values = 30.0 * np.sin(2 * np.pi * rng.uniform(0.3, 1.0, skeleton.n_channels) * t + rng.uniform(0, 6, 10))
    return Motion(skeleton, 1.0 / fps, values)


def test_rotations_in_another_order_are_re_expressed_in_the_training_channels():
    # the file: rotations first and in XYZ, the root's position after them, the hand's one channel
    theirs = _skeleton((XYZ + POS, XYZ, ("Zrotation",)))
    motion = _motion(theirs, 40, 20.0)
    ours = on_skeleton(motion, TRAINING, source="x.bvh")
    assert ours.skeleton is TRAINING and ours.n_frames == 40
    orders = list(TRAINING.rotation_orders[:2])
    a = euler_to_matrix_joints(ours.rotations_deg()[:, :2], orders)
    b = euler_to_matrix_joints(motion.rotations_deg()[:, :2], list(theirs.rotation_orders[:2]))
    assert geodesic_angle_deg(a, b).max() < 1e-9
    np.testing.assert_allclose(ours.positions()[:, 0], motion.positions()[:, 0])
    np.testing.assert_array_equal(ours.values[:, -1], motion.values[:, -1])  # the hand's Zrotation
    same = on_skeleton(_motion(TRAINING, 5, 60.0), TRAINING, source="y.bvh")
    np.testing.assert_array_equal(same.values, _motion(TRAINING, 5, 60.0).values)


def test_a_joint_with_other_partial_rotation_channels_is_refused():
    theirs = _skeleton((POS + ZXY, ZXY, ("Xrotation",)))
    with pytest.raises(
        SystemMotionError,
        match=r"x\.bvh: joint 'Hand' has the rotation channels \['Xrotation'\], the training skeleton "
        r"\['Zrotation'\]",
    ):
        on_skeleton(_motion(theirs, 10, 20.0), TRAINING, source="x.bvh")


# audio of 2.04 s: 123 display frames at 60 fps; at the system's 20 fps it needs floor(40.8) + 1 = 41 frames
AUDIO_S, FPS, NEED = 2.04, 60.0, 123


def _fit(n_frames: int, fps: float = 20.0, **kwargs):
    return fit_to_audio(_motion(TRAINING, n_frames, fps), fps=FPS, n_frames=NEED, audio_s=AUDIO_S,
                        max_cut_s=kwargs.get("max_cut_s", 0.1), source="sys/u1.bvh")  # fmt: skip


def test_a_file_exactly_as_long_as_its_audio_needs_is_resampled_and_holds_its_last_pose():
    fitted = _fit(41)
    assert fitted.motion.n_frames == NEED and fitted.motion.fps == FPS
    # 41 frames at 20 fps end at 2.0 s: 121 display frames, then its last pose for 2 more
    assert fitted.held_s == pytest.approx(2 / FPS) and fitted.cut_s == 0.0
    values = fitted.motion.values
    np.testing.assert_array_equal(values[-3], values[-1])
    # the frames at the system's own times are its own (slerp between them): 0, 3, 6, ... at 60 fps
    source = _motion(TRAINING, 41, 20.0)
    a = euler_to_matrix_joints(fitted.motion.rotations_deg()[:120:3, :2], list(TRAINING.rotation_orders[:2]))
    b = euler_to_matrix_joints(source.rotations_deg()[:40, :2], list(TRAINING.rotation_orders[:2]))
    assert geodesic_angle_deg(a, b).max() < 1e-6


def test_a_file_a_little_longer_is_cut_at_its_end():
    fitted = _fit(43)  # 0.1 s more than it needs, max_system_cut_s
    assert fitted.motion.n_frames == NEED and fitted.held_s == 0.0
    assert fitted.cut_s == pytest.approx((127 - NEED) / FPS)  # 43 frames at 20 fps: 127 display frames


def test_a_file_at_the_display_rate_is_only_cut():
    fitted = _fit(NEED + 3, fps=FPS)
    np.testing.assert_array_equal(fitted.motion.values, _motion(TRAINING, NEED + 3, FPS).values[:NEED])
    assert fitted.cut_s == pytest.approx(3 / FPS)


def test_a_file_shorter_than_its_audio_needs_is_refused():
    with pytest.raises(
        SystemMotionError,
        match=r"sys/u1\.bvh: 40 frames at 20 fps \(1\.950 s\) for audio of 2\.040 s: too short; at 20 fps "
        r"the motion needs at least 41 frames",
    ):
        _fit(40)


def test_a_file_much_longer_than_its_audio_is_refused():
    with pytest.raises(
        SystemMotionError,
        match=r"sys/u1\.bvh: 44 frames at 20 fps \(2\.150 s\) for audio of 2\.040 s: 0\.150 s longer than "
        r"the 41 frames it needs, more than max_system_cut_s = 0\.1 s",
    ):
        _fit(44)
    assert _fit(44, max_cut_s=0.2).motion.n_frames == NEED  # the tolerance is the caller's


# ---------------------------------------------------------------- a folder, through `make_stimuli`


@pytest.fixture(scope="module")
def other_system(demo_run, other_system_writer, tmp_path_factory) -> Path:
    corpus, _ = demo_run
    return other_system_writer(corpus, tmp_path_factory.mktemp("other") / "bvh", load_split(corpus).test)


def _make(demo_run, out: Path, extras, n: int = 2, **kwargs) -> dict:
    corpus, checkpoint = demo_run
    cfg = StimuliConfig(study_id="t", n_utterances=n, **kwargs)
    return stimuli.make_stimuli(corpus, checkpoint, out, cfg, extras=extras, progress=False)


def _copy(folder: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "system"
    shutil.copytree(folder, copy)
    return copy


def _selected(demo_run, n: int = 2) -> list[str]:
    return select_utterances(load_split(demo_run[0]).test, n, seed=0)


def test_a_missing_file_is_named_and_nothing_is_written(demo_run, other_system, tmp_path):
    folder = _copy(other_system, tmp_path)
    gone = _selected(demo_run)[1]
    (folder / f"{gone}.bvh").unlink()
    with pytest.raises(
        SystemMotionError,
        match=rf"--system other={re.escape(str(folder))}: 1 of the set's 2 utterances have no file: "
        rf"{re.escape(str(folder / gone))}\.bvh",
    ):
        _make(demo_run, tmp_path / "out", [ExtraCondition("other", "files", folder)])
    assert not (tmp_path / "out").exists()


def test_a_file_on_another_skeleton_is_named(demo_run, other_system, tmp_path):
    folder = _copy(other_system, tmp_path)
    name = _selected(demo_run)[0]
    motion = read_bvh(folder / f"{name}.bvh")
    sk = motion.skeleton
    offsets = np.array(sk.offsets)
    offsets[3, 1] += 0.5  # one bone 0.5 units longer
    longer = Skeleton(sk.names, sk.parents, offsets, sk.channels, sk.end_sites)
    write_bvh(Motion(longer, motion.frame_time_s, motion.values), folder / f"{name}.bvh")
    with pytest.raises(
        SystemMotionError,
        match=rf"{re.escape(str(folder / name))}\.bvh: not on the training skeleton \(.*\): joint "
        rf"'{sk.names[3]}' has offset .* \(differs by 0\.5 > 0\.0001 units\)",
    ):
        _make(demo_run, tmp_path / "out", [ExtraCondition("other", "files", folder)])


def test_a_short_file_and_a_file_for_other_audio_are_named(demo_run, other_system, tmp_path):
    folder = _copy(other_system, tmp_path)
    first = _selected(demo_run)[0]
    motion = read_bvh(folder / f"{first}.bvh")
    write_bvh(motion.slice_frames(0, motion.n_frames - 4), folder / f"{first}.bvh")  # 0.2 s short at 20 fps
    with pytest.raises(
        SystemMotionError, match=rf"{first}\.bvh: {motion.n_frames - 4} frames at 20 fps .* too short"
    ):
        _make(demo_run, tmp_path / "out", [ExtraCondition("other", "files", folder)])
    split = load_split(demo_run[0])
    lengths = {n: read_bvh(demo_run[0] / "motion" / f"{n}.bvh").n_frames for n in split.test}
    longer = max((n for n in split.test if lengths[n] > lengths[first] + 30), key=lengths.get)
    shutil.copy(other_system / f"{longer}.bvh", folder / f"{first}.bvh")  # another utterance's motion
    with pytest.raises(
        SystemMotionError, match=rf"{first}\.bvh: .* longer than .* more than max_system_cut_s"
    ):
        _make(demo_run, tmp_path / "out", [ExtraCondition("other", "files", folder)])
    assert not (tmp_path / "out").exists()


def test_resampling_is_logged_and_extra_files_are_ignored(demo_run, other_system, tmp_path, caplog):
    folder = _copy(other_system, tmp_path)
    (folder / "notes.txt").write_text("not motion")
    with caplog.at_level(logging.INFO, logger="generator.system_motion"):
        manifest = _make(demo_run, tmp_path / "out", [ExtraCondition("other", "files", folder)])
    assert re.search(r"system 'other': 2 files from .*, resampled by slerp from 20 to 60 fps", caplog.text)
    assert "13 other .bvh file(s) there not used" in caplog.text
    origin = next(c["origin"] for c in manifest["conditions"] if c["name"] == "other")
    assert origin["type"] == "files" and origin["fps"] == 20.0 and origin["source"] == str(folder.resolve())
    assert 0 <= origin["max_held_s"] <= 3 / 60 and origin["max_cut_s"] <= 0.1


def test_condition_names_are_checked(demo_run, tmp_path):
    for extras, message in (
        ([ExtraCondition("predicted", "untrained")], "condition name 'predicted' is used twice"),
        ([ExtraCondition("u", "untrained"), ExtraCondition("u", "untrained")], "'u' is used twice"),
    ):
        with pytest.raises(ConditionError, match=message):
            _make(demo_run, tmp_path / "out", extras)
    with pytest.raises(ConditionError, match=r"condition name 'a/b': letters, digits"):
        ExtraCondition("a/b", "untrained")
    with pytest.raises(ConditionError, match="a files condition needs a path"):
        ExtraCondition("x", "files")


def test_an_extra_checkpoint_must_fit_the_dataset(demo_run, tmp_path):
    corpus, checkpoint = demo_run
    state = read_checkpoint(checkpoint)
    held_out = _selected(demo_run)[0]
    state["split"] = {**state["split"], "train": [*state["split"]["train"], held_out]}
    other = tmp_path / "other.pt"
    torch.save(state, other)
    with pytest.raises(
        CheckpointError, match=rf"other\.pt: was trained or validated on held-out .*{held_out}"
    ):
        _make(demo_run, tmp_path / "out", [ExtraCondition("seen", "checkpoint", other)])


def test_the_command_line_keeps_the_order_of_the_extra_conditions(demo_run, tmp_path, monkeypatch):
    corpus, checkpoint = demo_run
    seen = {}

    def make_stimuli(dataset, ckpt, out, cfg, *, extras, video, force, progress):
        seen.update(extras=extras, video=video, cfg=cfg)
        return {"utterances": [], "conditions": [], "stimuli": [], "fps": 60.0}

    monkeypatch.setattr(stimuli, "make_stimuli", make_stimuli)
    args = [
        "stimuli",
        str(corpus),
        "--checkpoint",
        str(checkpoint),
        "-o",
        str(tmp_path / "s"),
        "--no-progress",
    ]
    extra = ["--untrained", "u", "--system", f"s={tmp_path}", "--extra", f"e={checkpoint}"]
    assert cli.main([*args, *extra, "--max-system-cut-s", "0.25"]) == 0
    assert seen["extras"] == [
        ExtraCondition("u", "untrained"),
        ExtraCondition("s", "files", tmp_path),
        ExtraCondition("e", "checkpoint", checkpoint),
    ]
    assert seen["cfg"].max_system_cut_s == 0.25 and seen["video"] is None
    with pytest.raises(SystemExit) as info:
        cli.main([*args, "--system", "no-equals-sign"])
    assert info.value.code == 2


def test_the_untrained_network_is_seeded_and_leaves_torchs_random_state(demo_run):
    gen = load_checkpoint(demo_run[1])
    state = torch.random.get_rng_state()
    a, b, c = (untrained_like(gen, seed=s) for s in (0, 0, 1))
    assert torch.equal(torch.random.get_rng_state(), state)
    wa, wb, wc = (dict(g.model.named_parameters())["out.weight"] for g in (a, b, c))
    assert torch.equal(wa, wb) and not torch.equal(wa, wc)
    assert not torch.equal(wa, dict(gen.model.named_parameters())["out.weight"])
    assert a.normaliser is gen.normaliser and a.template is gen.template and a.info["epoch"] == 0


# --------------------------------------------------------------- six conditions, written one way

_NUMBER = re.compile(rb" *-?\d+\.\d+")


def _fingerprint(path: Path) -> dict:
    """Every formatting feature of a motion file a participant's browser could read, the motion aside."""
    data = path.read_bytes()
    head, _, rest = data.partition(b"\nFrame Time: ")
    frame_time, _, body = rest.partition(b"\n")
    lines = body.rstrip(b"\n").split(b"\n")
    fields, decimals = Counter(), Counter()
    for line in lines:
        numbers = _NUMBER.findall(line)
        assert b"".join(numbers) == line
        fields[tuple(len(n) for n in numbers)] += 1
        decimals.update(len(n.split(b".")[1]) for n in numbers)
    values = np.array([[float(t) for t in line.split()] for line in lines])
    constant = np.flatnonzero(np.ptp(values, axis=0) == 0)
    return {
        "header": head + frame_time,
        "line_lengths": Counter(len(line) for line in lines),
        "field_widths": fields,
        "decimals": set(decimals),
        "negative_zeros": len(re.findall(rb"-0\.0+(?![0-9])", body)),
        "constant_columns": tuple(constant.tolist()),
        "constant_values": tuple(values[0, constant].tolist()),
        "size": len(data),
        "ends": (data.count(b"\r"), body.count(b"\t"), data.endswith(b"\n") and not data.endswith(b"\n\n")),
    }


def test_the_set_lists_six_conditions_with_their_roles(systems_stimulus_set):
    out, manifest = systems_stimulus_set
    assert condition_roles(manifest) == dict(
        zip(SIX, ("natural", "system", "mismatched", "system", "system", "system"), strict=True)
    )
    origins = {c["name"]: c["origin"]["type"] for c in manifest["conditions"]}
    assert origins == {"original": "recording", "predicted": "checkpoint", "mismatched": "recording",
                       "rnn": "checkpoint", "untrained": "untrained", "other": "files"}  # fmt: skip
    assert len(manifest["stimuli"]) == 5 * 6 and check_stimuli(out) == []
    assert json.loads((out / "manifest.json").read_text()) == manifest


def test_no_formatting_feature_differs_between_any_conditions(systems_stimulus_set):
    out, manifest = systems_stimulus_set
    by_utt: dict[str, dict[str, Path]] = {}
    for stim in manifest["stimuli"]:
        by_utt.setdefault(stim["utterance"], {})[stim["condition"]] = out / stim["path"]
    assert len(by_utt) == 5
    for utt, paths in by_utt.items():
        prints = {cond: _fingerprint(paths[cond]) for cond in SIX}
        for feature, value in prints["original"].items():
            assert all(prints[cond][feature] == value for cond in SIX), (utt, feature)
        assert prints["original"]["decimals"] == {4} and prints["original"]["negative_zeros"] == 0
        assert len(prints["original"]["line_lengths"]) == 1


def test_each_system_keeps_its_own_motion(systems_stimulus_set, demo_run):
    out, manifest = systems_stimulus_set
    corpus, checkpoint = demo_run
    sk = load_checkpoint(checkpoint).skeleton
    three = [j for j in range(sk.n_joints) if (sk.rotation_columns[j] >= 0).all()]
    orders = [sk.rotation_order(j) for j in three]

    def rotations(path: Path, every: int = 1) -> np.ndarray:
        return euler_to_matrix_joints(read_bvh(path).rotations_deg()[::every, three], orders)

    for utt in {s["utterance"] for s in manifest["stimuli"]}:
        files = {c: out / "motion" / utt / f"{c}.bvh" for c in SIX}
        recorded = read_bvh(corpus / "motion" / f"{utt}.bvh")
        # the other system's file held the recording at 20 fps: every third display frame is the recording's
        other = rotations(files["other"], 3)
        truth = euler_to_matrix_joints(recorded.rotations_deg()[: 3 * len(other) : 3, three], orders)
        assert geodesic_angle_deg(other, truth[: len(other)]).max() < 1e-2
        moving = {
            c: float(geodesic_angle_deg(rotations(f)[1:], rotations(f)[:-1]).mean()) for c, f in files.items()
        }
        assert all(moving[c] > 0 for c in ("original", "predicted", "rnn", "other")), moving
        for a, b in (("predicted", "rnn"), ("predicted", "untrained"), ("rnn", "untrained")):
            assert geodesic_angle_deg(rotations(files[a]), rotations(files[b])).max() > 0.1, (a, b)
