"""`evaluate-systems`: each metric on motion with a known answer, files at other frame rates and rotation
orders compared correctly, folders that cannot be compared refused naming the file, and the command line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import soundfile as sf

from generator import evaluate, metrics
from generator.bvh import BVHError, Motion, Skeleton, read_bvh, write_bvh
from generator.cli import main
from generator.democorpus import DemoConfig, demo_skeleton, synthesize
from generator.eval_report import REPORT_FILES, write_report
from generator.fgd import FGDConfig
from generator.rotations import euler_to_matrix_joints, matrix_to_euler_joints, unwrap_deg
from generator.system_scores import COLUMNS, ScoreConfig, ScoreError, joint_groups, score_systems
from generator.systems import SystemsError, load_reference, load_system, parse_system

ARM = ("Hips", "LeftArm", "LeftForeArm", "LeftHand")


def _skeleton(
    order: str = "ZXY", offsets: tuple = ((0, 0, 0), (10, 0, 0), (10, 0, 0), (5, 0, 0))
) -> Skeleton:
    rot = tuple(f"{a}rotation" for a in order)
    return Skeleton(
        names=ARM,
        parents=np.array([-1, 0, 1, 2]),
        offsets=np.array(offsets, dtype=float),
        channels=(("Xposition", "Yposition", "Zposition", *rot), rot, rot, rot),
        end_sites=(None, None, None, np.array([3.0, 0.0, 0.0])),
    )


def _motion(root: np.ndarray, euler_deg: np.ndarray, fps: float, order: str = "ZXY") -> Motion:
    """root (F, 3) positions, euler (F, J, 3) in `order`'s axis order -> a Motion at fps."""
    sk = _skeleton(order)
    values = np.zeros((root.shape[0], sk.n_channels))
    values[:, sk.position_columns[0]] = root
    values[:, sk.rotation_columns.ravel()] = euler_deg.reshape(root.shape[0], -1)
    return Motion(sk, 1.0 / fps, values, source=f"<{order} at {fps:g} fps>")


def _turning_arm(fps: float, seconds: float = 2.0, deg_per_s: float = 45.0) -> Motion:
    """The arm's first joint turning about Z at a constant rate, the root still (slerp reproduces it)."""
    t = np.arange(round(seconds * fps) + 1) / fps
    euler = np.zeros((t.size, 4, 3))
    euler[:, 1, 0] = deg_per_s * t  # Z is the first axis of ZXY
    euler[:, 2, 0] = 20.0
    return _motion(np.zeros((t.size, 3)), euler, fps)


def _in_order(motion: Motion, order: str) -> Motion:
    """The same rotations written in another Euler order (through rotation matrices)."""
    sk = _skeleton(order)
    mats = euler_to_matrix_joints(motion.rotations_deg(), motion.skeleton.rotation_orders)
    euler = unwrap_deg(matrix_to_euler_joints(mats, sk.rotation_orders), axis=0)
    return _motion(motion.values[:, :3], euler, motion.fps, order)


def _wavy_arm(fps: float = 60.0, seconds: float = 3.0, seed: int = 0) -> Motion:
    """Smooth turns about all three axes of every joint and a swaying root."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(seconds * fps) + 1) / fps
    freq, phase = rng.uniform(0.3, 1.5, (4, 3)), rng.uniform(0, 2 * np.pi, (4, 3))
    euler = 40.0 * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])
    root = np.stack([3 * np.sin(t), 90 + np.cos(2 * t), np.zeros_like(t)], axis=1)
    return _motion(root, euler, fps)


def _score(reference: dict[str, Motion], systems: dict[str, dict[str, Motion]], **kw) -> pd.DataFrame:
    return score_systems(reference, systems, **kw).table.set_index("system")


# ------------------------------------------------------------------------------------ known answers


def test_constant_velocity_has_zero_jerk_and_acceleration():
    t = np.arange(61) / 60.0
    still = np.zeros((t.size, 4, 3))
    moving = _motion(np.stack([30 * t, 90 + 0 * t, -12 * t], axis=1), still, 60.0)  # every joint 32.3 u/s
    row = _score({"a": moving}, {"copy": {"a": moving}}).loc["copy"]
    assert row["jerk"] == pytest.approx(0, abs=1e-6) and row["acceleration"] == pytest.approx(0, abs=1e-6)
    assert row["jerk_ref"] == pytest.approx(0, abs=1e-6)


def test_acceleration_of_a_sinusoid():
    # x = A sin(w t): the second difference is exactly -4 sin^2(w h / 2) / h^2 x, |x''| averages A w^2 2/pi
    fps, amplitude, w = 60.0, 5.0, 2 * np.pi * 1.5
    t = np.arange(241) / fps  # 4 s: 6 whole periods
    pos = np.zeros((t.size, 2, 3))
    pos[:, :, 1] = amplitude * np.sin(w * t)[:, None]
    exact = amplitude * 4 * np.sin(w / fps / 2) ** 2 * fps**2 * np.abs(np.sin(w * t[1:-1]))
    np.testing.assert_allclose(
        metrics.acceleration_norms(pos, fps=fps), np.stack([exact] * 2, axis=1), atol=1e-9
    )
    assert metrics.average_acceleration(pos, fps=fps) == pytest.approx(amplitude * w**2 * 2 / np.pi, rel=0.01)


def test_hellinger_per_joint_identical_is_zero_and_disjoint_is_one():
    p = np.array([[0.5, 0.5, 0.0], [0.0, 0.25, 0.75]])
    np.testing.assert_allclose(metrics.hellinger_per_joint(p, p), [0, 0], atol=1e-7)
    disjoint = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(metrics.hellinger_per_joint(p, disjoint), [1, 1])
    speeds = np.array([[0.5, 5.0], [1.5, 5.0], [9.0, 5.0]])  # (N, J)
    edges = np.array([[0, 1, 2], [0, 10, 20]], dtype=float)
    np.testing.assert_allclose(metrics.speed_histograms_per_joint(speeds, edges), [[1 / 3, 2 / 3], [1, 0]])


def test_speed_hellinger_of_a_copy_is_zero_and_of_a_held_pose_one():
    t = np.arange(61) / 60.0
    still = np.zeros((t.size, 4, 3))
    moving = _motion(np.stack([30 * t, 90 + 0 * t, 0 * t], axis=1), still, 60.0)  # every speed is 30 u/s
    held = moving.with_values(np.repeat(moving.values[:1], t.size, axis=0))  # every speed 0: disjoint bins
    scores = score_systems({"a": moving}, {"copy": {"a": moving}, "held": {"a": held}})
    rows = scores.table.set_index("system")
    assert rows.loc["copy", "speed_hellinger"] == pytest.approx(0, abs=1e-7)
    assert rows.loc["held", "speed_hellinger"] == pytest.approx(1.0)
    assert rows.loc["held", "speed_hellinger_joints"] == pytest.approx(1.0)
    held_joints = scores.per_joint[scores.per_joint["system"] == "held"]
    np.testing.assert_allclose(held_joints["speed_hellinger"], 1.0)
    np.testing.assert_allclose(held_joints["top_speed"], 30.0)  # each joint's own edges: 0 to its speed


def test_position_error_of_a_shifted_copy_is_the_shift():
    ref = _wavy_arm()
    shifted = ref.with_values(ref.values + np.r_[3.0, 0.0, 4.0, np.zeros(ref.values.shape[1] - 3)])
    row = _score({"a": ref}, {"shifted": {"a": shifted}}).loc["shifted"]
    assert row["ape"] == pytest.approx(5.0)
    assert row["jerk"] == pytest.approx(row["jerk_ref"])  # a shift changes no derivative
    assert row["speed_hellinger"] == pytest.approx(0, abs=1e-7)


def test_beat_consistency_of_onsets_on_the_beats_and_one_sigma_late():
    # speed 1 - cos(2 pi t / 0.5) + 0.1: a beat (speed minimum) every 0.5 s; a copy 6 frames (0.1 s) late
    fps = 60.0
    t = np.arange(-6, 241) / fps
    x = 10 * (t - np.sin(2 * np.pi * t / 0.5) * 0.5 / (2 * np.pi)) + t
    still = np.zeros((241, 4, 3))
    ref = _motion(np.stack([x[6:], 0 * x[6:], 0 * x[6:]], axis=1), still, fps)
    late = _motion(np.stack([x[:-6], 0 * x[6:], 0 * x[6:]], axis=1), still, fps)
    beats = metrics.motion_beat_times_s(ref.values[:, None, :3], fps=fps)
    onsets = beats[(beats > 0.3) & (beats < 3.5)]
    rows = _score({"a": ref}, {"late": {"a": late}}, onsets_s={"a": onsets})
    assert rows.loc["reference", "beat_consistency"] == pytest.approx(1.0)
    assert rows.loc["late", "beat_consistency"] == pytest.approx(math.exp(-0.5))
    assert rows.loc["late", "beat_consistency_ref"] == pytest.approx(1.0)


# ------------------------------------------------------------------ frame rates and rotation orders


@pytest.mark.parametrize(("ref_fps", "sys_fps"), [(60.0, 20.0), (20.0, 60.0)])
def test_the_same_motion_at_20_and_60_fps_compares_as_equal(ref_fps, sys_fps):
    ref, system = _turning_arm(ref_fps), _turning_arm(sys_fps)
    rows = _score({"a": ref}, {"other_rate": {"a": system}})
    row = rows.loc["other_rate"]
    assert rows.loc["reference", "frames"] == row["frames"] == 2 * ref_fps + 1  # at the reference's rate
    assert row["ape"] == pytest.approx(0, abs=1e-9)
    assert row["jerk"] == pytest.approx(row["jerk_ref"], rel=1e-6)
    assert row["acceleration"] == pytest.approx(row["acceleration_ref"], rel=1e-9)
    # two of the four joints on circles about the turning one: r w^2 (as a second difference
    # r 4 sin^2(w h / 2) / h^2), r = 10 (forearm) and |(10, 0, 0) + R_z(20) (5, 0, 0)| (hand)
    radii = 10.0 + np.hypot(10 + 5 * np.cos(np.deg2rad(20)), 5 * np.sin(np.deg2rad(20)))
    w = np.deg2rad(45.0)
    assert row["acceleration"] == pytest.approx(radii / 4 * 4 * np.sin(w / ref_fps / 2) ** 2 * ref_fps**2)


def test_a_stated_evaluation_rate_is_used():
    rows = _score({"a": _turning_arm(60.0)}, {"b": {"a": _turning_arm(20.0)}}, cfg=ScoreConfig(fps=30.0))
    assert rows.loc["b", "frames"] == 61 and rows.loc["b", "ape"] == pytest.approx(0, abs=1e-9)


def test_the_same_motion_in_two_rotation_orders_compares_as_equal(tmp_path):
    zxy = _wavy_arm()
    for folder, motion in (("ref", zxy), ("xyz", _in_order(zxy, "XYZ")), ("yzx", _in_order(zxy, "YZX"))):
        (tmp_path / folder).mkdir()
        write_bvh(motion, tmp_path / folder / "a.bvh")
    assert "Xrotation Yrotation Zrotation" in (tmp_path / "xyz" / "a.bvh").read_text()
    reference = load_reference(tmp_path / "ref")
    systems = {n: load_system(n, tmp_path / n, reference) for n in ("xyz", "yzx")}
    rows = _score(reference, systems)
    for name in ("xyz", "yzx"):
        assert rows.loc[name, "ape"] < 1e-4  # the files carry 6 decimals
        assert rows.loc[name, "jerk"] == pytest.approx(rows.loc[name, "jerk_ref"], rel=1e-3)
        assert rows.loc[name, "speed_hellinger"] < 0.01


def test_reference_files_at_several_rates_need_an_evaluation_rate():
    reference = {"a": _turning_arm(60.0), "b": _turning_arm(20.0)}
    with pytest.raises(SystemsError, match="several frame rates.*--fps"):
        score_systems(reference, {})
    assert score_systems(reference, {}, cfg=ScoreConfig(fps=60.0)).table["frames"].tolist() == [242]


# ---------------------------------------------------------------------------- folders that do not fit


def _folders(tmp_path: Path, names=("a", "b")) -> tuple[Path, Path]:
    ref, system = tmp_path / "reference", tmp_path / "system"
    for folder in (ref, system):
        folder.mkdir()
        for i, name in enumerate(names):
            write_bvh(_wavy_arm(seed=i), folder / f"{name}.bvh")
    return ref, system


def test_a_missing_file_is_named(tmp_path):
    ref, system = _folders(tmp_path)
    (system / "b.bvh").unlink()
    with pytest.raises(SystemsError, match=f"1 of the reference's 2 files missing: {system / 'b.bvh'}"):
        load_system("mine", system, load_reference(ref))


def test_an_extra_file_is_named(tmp_path):
    ref, system = _folders(tmp_path)
    write_bvh(_wavy_arm(), system / "c.bvh")
    (system / "notes.txt").write_text("other files are ignored")
    with pytest.raises(SystemsError, match=f"no reference file of the same name: {system / 'c.bvh'}"):
        load_system("mine", system, load_reference(ref))


def test_another_skeleton_is_named(tmp_path):
    ref, system = _folders(tmp_path)
    reference = load_reference(ref)
    other = read_bvh(system / "b.bvh")
    renamed = Skeleton(("Hips", "LeftArm", "LeftElbow", "LeftHand"), other.skeleton.parents,
                       other.skeleton.offsets, other.skeleton.channels, other.skeleton.end_sites)  # fmt: skip
    write_bvh(Motion(renamed, other.frame_time_s, other.values), system / "b.bvh")
    with pytest.raises(SystemsError, match=f"{system / 'b.bvh'}: another skeleton.*'LeftElbow'"):
        load_system("mine", system, reference)
    longer = _skeleton(offsets=((0, 0, 0), (10, 0, 0), (12, 0, 0), (5, 0, 0)))
    write_bvh(Motion(longer, other.frame_time_s, other.values), system / "b.bvh")
    with pytest.raises(
        SystemsError, match=r"b.bvh: another skeleton.*'LeftForeArm' has offset.*differs by 2"
    ):
        load_system("mine", system, reference)
    # within the tolerance (1e-4 units) it is the same skeleton; so are other rotation orders
    close = _skeleton(offsets=((0, 0, 0), (10, 0, 0), (10.00005, 0, 0), (5, 0, 0)))
    write_bvh(Motion(close, other.frame_time_s, other.values), system / "b.bvh")
    write_bvh(_in_order(other, "XYZ"), system / "a.bvh")
    assert set(load_system("mine", system, reference)) == {"a", "b"}


def test_a_reference_file_on_another_skeleton_is_named(tmp_path):
    ref, _ = _folders(tmp_path)
    short = Skeleton(ARM[:3], np.array([-1, 0, 1]), np.zeros((3, 3)), (("Xrotation",),) * 3, (None,) * 3)
    write_bvh(Motion(short, 1 / 60, np.zeros((5, 3))), ref / "c.bvh")
    with pytest.raises(
        SystemsError, match=f"{ref / 'c.bvh'}: another skeleton.*3 joints vs the reference's 4"
    ):
        load_reference(ref)


def test_nan_in_a_file_is_named(tmp_path):
    ref, system = _folders(tmp_path)
    lines = (system / "a.bvh").read_text().splitlines()
    lines[-3] = " ".join(["nan", *lines[-3].split()[1:]])
    (system / "a.bvh").write_text("\n".join(lines) + "\n")
    with pytest.raises(BVHError, match=f"{system / 'a.bvh'}:{len(lines) - 2}: .*nan"):
        load_system("mine", system, load_reference(ref))


def test_files_of_very_different_lengths_are_refused(tmp_path):
    ref = {"a": _wavy_arm(seconds=3.0)}
    with pytest.raises(ScoreError, match=r"<ZXY at 60 fps>: 151 frames .* vs the reference's 181"):
        score_systems(ref, {"short": {"a": _wavy_arm(seconds=2.5)}})
    # within length_tolerance_s both are cut to the shorter
    rows = _score(ref, {"close": {"a": ref["a"].slice_frames(0, 176)}})
    assert rows.loc["close", "frames"] == 176 and rows.loc["close", "ape"] == pytest.approx(0, abs=1e-12)


def test_system_names_are_checked():
    assert parse_system("bilstm=runs/a") == ("bilstm", Path("runs/a"))
    for bad in ("runs/a", "=runs/a", "reference=x", "two words=x", "a="):
        with pytest.raises(SystemsError, match="--system"):
            parse_system(bad)


# ---------------------------------------------------------------------------------------- joint groups


def test_joint_groups_of_common_naming_schemes():
    groups = joint_groups(demo_skeleton().names)
    assert list(groups) == ["torso", "head", "left arm", "right arm", "left hand", "right hand", "left leg",
                            "right leg"]  # fmt: skip
    assert len(groups["left hand"]) == 16 and len(groups["torso"]) == 3  # Hips, Spine, Spine1
    cmu = joint_groups(
        ["Hips", "LHipJoint", "LeftUpLeg", "LowerBack", "Neck1", "LThumb", "RFingers", "RightArm"]
    )
    assert cmu == {"torso": [0, 3], "head": [4], "right arm": [7], "left hand": [5], "right hand": [6],
                   "left leg": [1, 2]}  # fmt: skip
    unity = joint_groups(["joint_Root", "Shoulder_L", "Hand_R", "UpperLeg_L", "mixamorig:RightForeArm"])
    assert unity == {"torso": [0], "left arm": [1], "right arm": [4], "right hand": [2], "left leg": [3]}


# ---------------------------------------------------------------------------------------- command line


def _corpus(tmp_path: Path) -> tuple[Path, Path, Path, Path]:
    """Three demo-corpus utterances: reference BVH, their speech, a copy and a noisy copy (2 degrees)."""
    folders = [tmp_path / n for n in ("reference", "speech", "copy", "noisy")]
    for folder in folders:
        folder.mkdir()
    rng = np.random.default_rng(0)
    cfg = DemoConfig()
    for i in range(3):
        audio, motion = synthesize(3.0, cfg=cfg, rng=rng)
        sf.write(folders[1] / f"u{i}.wav", audio, cfg.sr)
        write_bvh(motion, folders[0] / f"u{i}.bvh")
        write_bvh(motion, folders[2] / f"u{i}.bvh")
        cols = motion.skeleton.rotation_columns[1:].ravel()
        noisy = np.array(motion.values)
        noisy[:, cols] += rng.normal(0.0, 2.0, (motion.n_frames, cols.size))
        write_bvh(motion.with_values(noisy), folders[3] / f"u{i}.bvh")
    return tuple(folders)  # type: ignore[return-value]


def test_the_report_holds_the_tables_and_its_figures_inline(tmp_path):
    ref = {"a": _wavy_arm(seed=0), "b": _wavy_arm(seed=1)}
    jitter = np.random.default_rng(0).normal(0.0, 1.0, ref["a"].values.shape)
    systems = {"copy": ref, "noisy": {n: m.with_values(m.values + jitter) for n, m in ref.items()}}
    scores = score_systems(ref, systems)
    written = write_report(tmp_path / "r", scores, title="Test <report>", notes=["bins & more"])
    assert [p.name for p in written] == list(REPORT_FILES) and all(p.is_file() for p in written)
    html = (tmp_path / "r" / "report.html").read_text()
    assert html.count("src='data:image/png;base64,") == 2 and "src='http" not in html
    assert "<h1>Test &lt;report&gt;</h1>" in html and "<li>bins &amp; more</li>" in html
    for name in ("speed_histograms.png", "jerk_groups.png"):
        assert (tmp_path / "r" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    markdown = (tmp_path / "r" / "metrics.md").read_text().splitlines()
    assert markdown[2] == "| " + " | ".join(COLUMNS) + " |" and markdown[5].startswith(
        "| copy | 2 | 362 | 0 |"
    )
    groups = pd.read_csv(tmp_path / "r" / "per_group.csv")
    assert list(groups["system"].unique()) == ["reference", "copy", "noisy"]
    assert list(groups["group"].unique()) == ["torso", "left arm", "left hand"]
    noisy = groups[groups["system"] == "noisy"].set_index("group")["jerk"]
    clean = groups[groups["system"] == "reference"].set_index("group")["jerk"]
    assert (noisy > 10 * clean).all()
    joints = pd.read_csv(tmp_path / "r" / "per_joint.csv")
    assert len(joints) == 2 * 4 and joints[joints["system"] == "copy"]["speed_hellinger"].max() < 1e-7


@pytest.mark.slow  # trains the FGD encoder (20 epochs) and runs the command twice
def test_the_command_scores_demo_motion_with_audio_and_reuses_its_encoder(tmp_path, capsys):
    ref, speech, copy, noisy = _corpus(tmp_path)
    out = tmp_path / "eval"
    argv = ["evaluate-systems", "--reference", str(ref), "--system", f"copy={copy}",
            "--system", f"noisy={noisy}", "--audio", str(speech), "--fgd-epochs", "20",
            "-o", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    table = pd.read_csv(out / "metrics.csv")
    assert list(table["system"]) == ["reference", "copy", "noisy"]
    rows = table.set_index("system")
    assert rows.loc["copy", "ape"] == pytest.approx(0, abs=1e-4) and rows.loc["copy", "fgd"] < 1e-6
    assert rows.loc["copy", "beat_consistency"] == pytest.approx(rows.loc["reference", "beat_consistency"])
    assert 0 < rows.loc["reference", "beat_consistency"] <= 1
    noisy_row = rows.loc["noisy"]
    assert noisy_row["jerk"] > 10 * noisy_row["jerk_ref"] and noisy_row["speed_hellinger"] > 0.3
    assert noisy_row["fgd"] > 100 * rows.loc["copy", "fgd"] and noisy_row["ape"] > 0.5
    html = (out / "report.html").read_text()
    assert "50 equal bins from 0 to" in html and "resampled by slerp to 60 fps" in html
    assert "fgd: Frechet distance" in html and f"beat_consistency: onsets of the speech in {speech}" in html
    assert len(pd.read_csv(out / "per_joint.csv")) == 2 * 51
    assert "| noisy |" in capsys.readouterr().out

    # the saved encoder is reused: the same distances without training again
    again = tmp_path / "again"
    argv = [*argv[: argv.index("-o")], "--fgd-encoder", str(out / "fgd_encoder.pt"), "-o", str(again)]
    assert main(argv) == 0
    assert not (again / "fgd_encoder.pt").exists()
    np.testing.assert_allclose(pd.read_csv(again / "metrics.csv")["fgd"], table["fgd"], equal_nan=True)


def test_help_lists_the_options(capsys):
    with pytest.raises(SystemExit) as done:
        main(["evaluate-systems", "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    for option in ("--reference", "--system", "NAME=DIR", "--audio", "--fps", "--fgd-encoder", "--fgd-train",
                   "--no-fgd", "-o", "--no-progress"):  # fmt: skip
        assert option in text


def test_a_failing_call_exits_1_with_one_line_naming_the_path(tmp_path, capsys):
    absent = tmp_path / "absent"
    argv = [
        "evaluate-systems",
        "--reference",
        str(absent),
        "--system",
        f"a={tmp_path}",
        "-o",
        str(tmp_path / "o"),
    ]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and str(absent) in err
    ref, system = _folders(tmp_path)
    (system / "a.bvh").unlink()
    assert main(["evaluate-systems", "--reference", str(ref), "--system", f"mine={system}", "--no-fgd",
                 "-o", str(tmp_path / "o")]) == 1  # fmt: skip
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(system / "a.bvh") in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # nothing written before every input was checked


# ------------------------------------------------------------------- the same report for `evaluate`


@pytest.mark.slow  # the demo corpus, a trained checkpoint (shared fixture) and an FGD encoder
def test_evaluate_writes_the_same_report_for_checkpoints(demo_run, tmp_path):
    corpus, checkpoint = demo_run
    run = checkpoint.parent.name
    table = evaluate.evaluate([checkpoint], corpus, progress=False).set_index(["system", "postprocess"])
    tiny = FGDConfig(channels=8, latent=6, epochs=3)
    html = evaluate.write_checkpoint_report([checkpoint], corpus, tmp_path / "report", fgd_cfg=tiny,
                                            progress=False)  # fmt: skip
    assert html == tmp_path / "report" / "report.html" and "src='data:image/png;base64," in html.read_text()
    assert (tmp_path / "report" / "fgd_encoder.pt").is_file()  # trained on the training utterances
    rows = pd.read_csv(tmp_path / "report" / "metrics.csv").set_index("system")
    assert list(rows.index) == ["reference", f"{run} (none)", f"{run} (paper)", "mismatched", "mean_pose"]
    # the two tables agree where they compute the same thing on the same frames
    described = {p.split()[0]: p for p in table.loc[run].index}  # "none" -> "none (the network's output)"
    pairs = {f"{run} (none)": (run, described["none"]), "mismatched": ("mismatched", "recorded")}
    same = {"ape": "ape", "jerk": "jerk", "jerk_ref": "jerk_true", "acceleration": "acceleration",
            "speed_hellinger": "speed_hellinger", "beat_consistency": "beat_consistency"}  # fmt: skip
    for system, key in pairs.items():
        for ours, theirs in same.items():
            assert rows.loc[system, ours] == pytest.approx(table.loc[key, theirs], rel=1e-9), (system, ours)
    assert rows.loc["mean_pose", "jerk"] == 0 and rows.loc["mean_pose", "fgd"] > 0


def test_evaluate_takes_an_fgd_encoder_only_with_its_report(tmp_path, capsys):
    argv = ["evaluate", str(tmp_path), "--checkpoint", str(tmp_path / "best.pt"), "-o", str(tmp_path / "o"),
            "--fgd-encoder", str(tmp_path / "enc.pt")]  # fmt: skip
    assert main(argv) == 1
    assert "error: --fgd-encoder is for --report's FGD; add --report" in capsys.readouterr().err
