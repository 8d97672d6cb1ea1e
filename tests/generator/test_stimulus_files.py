"""The study's motion files cannot tell their condition (issue 10): every condition's BVH is written one way
(generator/stimulus_files.py, generator/bvh/writer.py), so only the motion differs; on the demo corpus's
stimulus set, whose bytes the study serves unchanged to the participant's browser (study/media.py)."""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from generator.bvh import Motion, Skeleton, read_bvh, write_bvh
from generator.checkpoint import load_checkpoint
from generator.rotations import euler_to_matrix_joints, geodesic_angle_deg
from generator.stimulus_files import fixed_channels, uniform_motion, value_width

CONDITIONS = ("original", "predicted", "mismatched")
DECIMALS = 4  # StimuliConfig.motion_decimals' default
_NUMBER = re.compile(rb" *(-?)(\d+)\.(\d+)")


def _split(data: bytes) -> tuple[bytes, list[bytes]]:
    """A BVH file's bytes -> (everything up to the Frame Time line, inclusive; the frame lines)."""
    head, sep, rest = data.partition(b"\nFrame Time: ")
    frame_time, _, body = rest.partition(b"\n")
    assert body.endswith(b"\n") and not body.endswith(b"\n\n")
    return head + sep + frame_time, body[:-1].split(b"\n")


def _fingerprint(path: Path) -> dict:
    """Every formatting feature of a motion file a participant's browser could read, motion aside."""
    data = path.read_bytes()
    header, lines = _split(data)
    decimals, negative_zeros = Counter(), 0
    fields = []
    for line in lines:
        row = [m for m in re.finditer(rb" *-?\d+\.\d+", line)]
        assert b"".join(m.group(0) for m in row).replace(b" ", b"") == line.replace(b" ", b"")
        fields.append(tuple(len(m.group(0)) for m in row))
        for m in row:
            sign, whole, frac = _NUMBER.fullmatch(m.group(0)).groups()
            decimals[len(frac)] += 1
            negative_zeros += sign == b"-" and not whole.strip(b"0") and not frac.strip(b"0")
    values = np.array([[float(t) for t in line.split()] for line in lines])
    constant = np.flatnonzero(np.ptp(values, axis=0) == 0)
    return {
        "header": header,
        "line_lengths": Counter(len(line) for line in lines),
        "field_widths": Counter(fields),
        "decimals": set(decimals),
        "negative_zeros": negative_zeros,
        "constant_columns": tuple(constant.tolist()),
        "constant_values": tuple(values[0, constant].tolist()),
        "carriage_returns": data.count(b"\r"),
        "tabs_in_frames": sum(line.count(b"\t") for line in lines),
        "size": len(data),
    }


def _paths(out: Path, manifest: dict) -> dict[str, dict[str, Path]]:
    by_utt: dict[str, dict[str, Path]] = {}
    for stim in manifest["stimuli"]:
        by_utt.setdefault(stim["utterance"], {})[stim["condition"]] = out / stim["path"]
    return by_utt


def test_no_formatting_feature_differs_between_conditions(stimulus_set):
    out, manifest = stimulus_set
    by_utt = _paths(out, manifest)
    assert len(by_utt) == 15
    for utt, paths in by_utt.items():
        prints = {cond: _fingerprint(paths[cond]) for cond in CONDITIONS}
        for feature in prints["original"]:
            values = {cond: prints[cond][feature] for cond in CONDITIONS}
            assert values["predicted"] == values["original"] == values["mismatched"], (utt, feature, values)
        assert prints["original"]["decimals"] == {DECIMALS}
        assert prints["original"]["negative_zeros"] == 0
        # every frame line has the same length: the line lengths and the file size say nothing at all
        assert len(prints["original"]["line_lengths"]) == 1


def test_one_header_and_one_line_layout_for_the_whole_set(stimulus_set):
    out, manifest = stimulus_set
    headers, lengths = set(), set()
    for stim in manifest["stimuli"]:
        header, lines = _split((out / stim["path"]).read_bytes())
        headers.add(re.sub(rb"\nFrames: \d+\n", b"\nFrames: N\n", header))
        lengths |= {len(line) for line in lines}
    assert len(headers) == 1 and len(lengths) == 1


def test_the_motion_itself_is_kept(stimulus_set, demo_run):
    """Formatting changes no rotation beyond the written precision; the channels held fixed are the same in
    every condition and hold the checkpoint's template pose."""
    out, manifest = stimulus_set
    corpus, checkpoint = demo_run
    gen = load_checkpoint(checkpoint)
    fixed = fixed_channels(gen)
    sk = gen.skeleton
    assert fixed[sk.position_columns[sk.roots[0]]].all()  # the root's translation, which nothing predicts
    moving = [j for j in gen.joints if not fixed[sk.rotation_columns[j]].any()]
    assert len(moving) == len(gen.joints)  # the demo corpus moves every rotation channel
    template = gen.template.values[0]
    for stim in manifest["stimuli"]:
        written = read_bvh(out / stim["path"])
        np.testing.assert_allclose(
            written.values[:, fixed], np.broadcast_to(template[fixed], (written.n_frames, int(fixed.sum()))),
            atol=0.5 * 10**-DECIMALS + 1e-9,
        )  # fmt: skip
        if stim["condition"] == "predicted":
            continue
        source = stim["donor"] or stim["utterance"]
        recorded = read_bvh(corpus / "motion" / f"{source}.bvh").slice_frames(0, stim["n_frames"])
        orders = [sk.rotation_order(j) for j in moving]
        a = euler_to_matrix_joints(written.rotations_deg()[:, moving], orders)
        b = euler_to_matrix_joints(recorded.rotations_deg()[:, moving], orders)
        assert geodesic_angle_deg(a, b).max() < 1e-3, stim["id"]


def test_angles_are_written_in_one_range_in_every_condition(stimulus_set, demo_run):
    out, manifest = stimulus_set
    sk = load_checkpoint(demo_run[1]).skeleton
    three = [j for j in range(sk.n_joints) if (sk.rotation_columns[j] >= 0).all()]
    for stim in manifest["stimuli"]:
        euler = read_bvh(out / stim["path"]).rotations_deg()[:, three]
        assert euler.min() >= -180.0 and euler.max() < 180.0, stim["id"]
        assert np.abs(euler[..., 1]).max() <= 90.0, stim["id"]  # the middle angle of each joint's order


def test_channels_constant_in_training_are_held_fixed_too(demo_run):
    gen = load_checkpoint(demo_run[1])
    assert gen.info["constant_channels"] == ["Hips Zposition"]  # the demo corpus never moves its root in Z
    sk = gen.skeleton
    label = sk.channel_labels[sk.rotation_columns[gen.joints[-1]][0]]
    moving = fixed_channels(gen)
    held = fixed_channels(dataclasses.replace(gen, info=gen.info | {"constant_channels": [label]}))
    assert np.flatnonzero(held & ~moving).tolist() == [sk.channel_labels.index(label)]
    older = fixed_channels(dataclasses.replace(gen, info={}))  # a format-1 checkpoint lists none
    np.testing.assert_array_equal(older, moving)


# ------------------------------------------------------------------------------------------ the pieces


def _skeleton() -> Skeleton:
    channels = (
        ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
        ("Zrotation", "Xrotation", "Yrotation"),
        ("Zrotation",),  # a joint with one rotation channel
    )
    return Skeleton(("Hips", "Arm", "Hand"), np.array([-1, 0, 1]), np.zeros((3, 3)), channels, (None,) * 3)


def test_uniform_motion_fixes_channels_wraps_angles_and_never_writes_minus_zero():
    sk = _skeleton()
    values = np.array(
        [
            [1.0, 95.0, -3.0, 190.0, 10.0, -200.0, 0.00001, 100.0, 5.0, 270.0],
            [2.0, 96.0, -4.0, -170.0, -0.00004, 540.0, -0.00002, 100.0, 5.0, -90.0],
        ]
    )
    template = np.array([0.5, 94.0, 0.0, 0, 0, 0, 0, 0, 0, 0], dtype=float)
    fixed = np.zeros(sk.n_channels, bool)
    fixed[:3] = True
    m = uniform_motion(
        Motion(sk, 1 / 30, values), skeleton=sk, fps=60.0, fixed=fixed, template_values=template, decimals=4
    )
    assert m.fps == 60.0 and m.skeleton is sk
    np.testing.assert_array_equal(m.values[:, :3], [[0.5, 94.0, 0.0]] * 2)
    assert m.values.min() >= -180 and m.values[:, 3:].max() < 180
    # the same rotations as before, each joint with 3 channels in the form with its middle angle in +-90
    orders = sk.rotation_orders[:2]
    before = euler_to_matrix_joints(Motion(sk, 1, values).rotations_deg()[:, :2], orders)
    after = euler_to_matrix_joints(m.rotations_deg()[:, :2], orders)
    assert geodesic_angle_deg(before, after).max() < 1e-3
    assert np.abs(m.rotations_deg()[:, :2, 1]).max() <= 90
    np.testing.assert_array_equal(m.values[:, 9], [-90.0, -90.0])  # one channel: wrapped only
    assert not np.signbit(m.values[m.values == 0]).any()  # -0.0 would be written "-0.0000"
    np.testing.assert_array_equal(m.values, np.round(m.values, 4))


def test_value_width_fits_the_widest_value_of_all_motions():
    sk = _skeleton()
    a = Motion(sk, 0.1, np.full((2, sk.n_channels), 5.0))
    b = Motion(sk, 0.1, np.full((2, sk.n_channels), -123.25))
    assert value_width([a], 4) == len("5.0000")
    assert value_width([a, b], 4) == len("-123.2500")


def test_write_bvh_with_a_width_right_aligns_every_value(tmp_path):
    sk = _skeleton()
    values = np.array([[1.5, -95.25, 0, 3, 4, 5, 6, 7, 8, 9]] * 3, dtype=float)
    path = tmp_path / "w.bvh"
    write_bvh(Motion(sk, 1 / 60, values), path, precision=4, width=9)
    _, lines = _split(path.read_bytes())
    assert lines[0].startswith(b"   1.5000  -95.2500    0.0000")
    assert {len(line) for line in lines} == {10 * 9 + 9}
    np.testing.assert_array_equal(read_bvh(path).values, values)
    with pytest.raises(ValueError, match="width"):
        write_bvh(Motion(sk, 1 / 60, values), path, precision=4, width=0)
