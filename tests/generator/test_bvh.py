"""generator.bvh: real files read and round-trip, every variant of the field reads, bad files fail loudly."""

from __future__ import annotations

import functools
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from generator.bvh import BVHError, BVHWarning, Motion, Skeleton, read_bvh, write_bvh, writer
from generator.kinematics import forward_kinematics

_SHARED_BVH = Path(__file__).resolve().parents[3] / "shared" / "data" / "bvh"
REAL_FILES = sorted(p.name for p in _SHARED_BVH.glob("*.bvh"))

# Facts of the real files, read off their text: joints, frames, rotation orders, nominal fps.
REAL_FACTS = {
    "01_01.bvh": (31, 2752, {"ZYX"}, 120.0),
    "10_kieks_0_96_96_1.bvh": (75, 39, {"XYZ"}, 120.0),
    "AV_8Walk_Meredith_HVHA_Rep1.bvh": (23, 1064, {"XYZ"}, 120.0),
    "biovision_example.bvh": (18, 2, {"ZXY"}, 30.0),
    "bvh_test2.bvh": (23, 61, {"YXZ"}, 120.0),
    "cmu_12_01_walk.bvh": (31, 524, {"ZYX"}, 120.0),
    "dataset-1_bye_normal_001.bvh": (22, 111, {"ZXY"}, 30.0),
    "full_precision_frame_time.bvh": (2, 3, {"ZYX"}, 23.976),
    "rest.bvh": (31, 1, {"ZYX"}, 24.0),
    "rotation_first_root.bvh": (4, 4, {"ZXY", "ZYX", "XYZ"}, 25.0),
}

# A small file in the layout most exporters write; the variant tests rewrite pieces of it.
BASIC = """HIERARCHY
ROOT Hips
{
\tOFFSET 0.0 0.0 0.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0.0 10.0 0.0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0.0 5.0 0.0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.04
1.0 2.0 3.0 10.0 20.0 30.0 40.0 50.0 60.0
4.0 5.0 6.0 11.0 21.0 31.0 41.0 51.0 61.0
"""
BASIC_VALUES = np.array([[1, 2, 3, 10, 20, 30, 40, 50, 60], [4, 5, 6, 11, 21, 31, 41, 51, 61]], dtype=float)


def write_text(tmp_path: Path, text: str, name: str = "clip.bvh", *, newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


def line_of(text: str, fragment: str) -> int:
    """1-based number of the first line containing `fragment`."""
    return next(i for i, line in enumerate(text.split("\n"), 1) if fragment in line)


# ---------------------------------------------------------------------------------------------- real files


@pytest.mark.parametrize("name", REAL_FILES)
def test_real_file_reads_round_trips_and_poses(name, shared_bvh_dir, tmp_path):
    motion = read_bvh(shared_bvh_dir / name)
    sk = motion.skeleton
    assert motion.values.shape == (motion.n_frames, sk.n_channels)
    if name in REAL_FACTS:
        joints, frames, orders, fps = REAL_FACTS[name]
        assert (sk.n_joints, motion.n_frames, set(sk.rotation_orders)) == (joints, frames, orders)
        assert motion.fps == pytest.approx(fps, rel=1e-12)
    assert not any("frames" in note for note in motion.notes)  # header counts agree in all of them

    out = tmp_path / name
    write_bvh(motion, out)
    again = read_bvh(out)
    assert sk.difference(again.skeleton, offsets_atol=0.0) is None
    assert again.frame_time_s == motion.frame_time_s
    np.testing.assert_allclose(again.values, motion.values, rtol=0, atol=0.5e-6 + 1e-9)
    assert [e is None for e in again.skeleton.end_sites] == [e is None for e in sk.end_sites]

    positions = forward_kinematics(motion, end_sites=True)
    n_end = sum(e is not None for e in sk.end_sites)
    assert positions.shape == (motion.n_frames, sk.n_joints + n_end, 3)
    assert np.isfinite(positions).all()


def test_real_six_channel_joints_keep_their_position_channels(shared_bvh_dir):
    motion = read_bvh(shared_bvh_dir / "dataset-1_bye_normal_001.bvh")
    sk = motion.skeleton
    assert all((sk.position_columns[j] >= 0).any() for j in range(sk.n_joints))
    # the file's OFFSET 24.3286 1.87007e-05 0 is scientific notation
    assert np.isclose(sk.offsets, 1.87007e-05, rtol=1e-12, atol=0).any()


def test_real_rotation_first_root(shared_bvh_dir):
    motion = read_bvh(shared_bvh_dir / "rotation_first_root.bvh")
    # Hips: "Zrotation Xrotation Yrotation Xposition Yposition Zposition"; first row "5 -3 0 10 50 -20 ..."
    np.testing.assert_array_equal(motion.positions()[0, 0], [10.0, 50.0, -20.0])
    np.testing.assert_array_equal(motion.rotations_deg()[0, 0], [5.0, -3.0, 0.0])
    assert motion.skeleton.rotation_order(0) == "ZXY"
    # Head is "Zrotation Yrotation Xrotation": values 4 5 6 in that order
    assert motion.skeleton.rotation_order(2) == "ZYX"
    np.testing.assert_array_equal(motion.rotations_deg()[0, 2], [4.0, 5.0, 6.0])


# ------------------------------------------------------------------------------------------------ variants


def test_basic_file_values_and_accessors(tmp_path):
    motion = read_bvh(write_text(tmp_path, BASIC))
    sk = motion.skeleton
    assert sk.names == ("Hips", "Spine")
    np.testing.assert_array_equal(sk.parents, [-1, 0])
    assert sk.channel_start.tolist() == [0, 6]
    assert (sk.n_joints, sk.n_channels) == (2, 9)
    assert sk.rotation_orders == ("ZXY", "ZXY")
    assert (sk.position_columns[0] >= 0).all() and (sk.position_columns[1] < 0).all()
    assert sk.joint_index("Spine") == 1
    np.testing.assert_array_equal(sk.end_sites[1], [0, 5, 0])
    assert sk.end_sites[0] is None
    np.testing.assert_array_equal(motion.values, BASIC_VALUES)
    assert motion.frame_time_s == 0.04 and motion.fps == 25.0
    assert motion.duration_s == pytest.approx(0.04)
    np.testing.assert_array_equal(motion.rotations_deg()[:, 1], BASIC_VALUES[:, 6:9])
    np.testing.assert_array_equal(motion.positions()[:, 0], BASIC_VALUES[:, :3])
    np.testing.assert_array_equal(motion.positions()[:, 1], [[0, 10, 0]] * 2)
    assert motion.source == str(tmp_path / "clip.bvh")
    assert motion.notes == ()


@pytest.mark.parametrize("newline", ["\r\n", "\r"], ids=["crlf", "cr"])
def test_line_ends_do_not_change_the_result(tmp_path, newline):
    motion = read_bvh(write_text(tmp_path, BASIC, newline=newline))
    np.testing.assert_array_equal(motion.values, BASIC_VALUES)
    assert motion.skeleton.names == ("Hips", "Spine")


def test_mixed_line_ends_tabs_blank_lines_and_no_final_newline(tmp_path):
    lines = BASIC.rstrip("\n").split("\n")
    text = ""
    for i, line in enumerate(lines):
        text += line.replace(" ", "\t") + ("\r\n" if i % 2 else "\n")
        if i in (2, 8, 16):
            text += "   \t\n\n"
    text = text.rstrip("\r\n").replace("Frames:\t2", "Frames:\t 2")
    path = tmp_path / "messy.bvh"
    path.write_bytes(text.encode())
    motion = read_bvh(path)
    np.testing.assert_array_equal(motion.values, BASIC_VALUES)
    np.testing.assert_array_equal(motion.skeleton.end_sites[1], [0, 5, 0])


def test_all_six_rotation_orders_in_one_file(tmp_path):
    orders = ["ZXY", "ZYX", "XYZ", "YXZ", "XZY", "YZX"]
    body, closing = "", ""
    for depth, order in enumerate(orders[1:], start=1):
        pad = "\t" * depth
        channels = " ".join(f"{a}rotation" for a in order)
        body += f"{pad}JOINT J{depth}\n{pad}{{\n{pad}\tOFFSET 0 1 0\n{pad}\tCHANNELS 3 {channels}\n"
        closing = f"{pad}}}\n" + closing
    text = (
        "HIERARCHY\nROOT J0\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition "
        "Zrotation Xrotation Yrotation\n" + body + closing + "}\nMOTION\nFrames: 1\nFrame Time: 0.01\n"
        + " ".join(str(v) for v in range(1, 22)) + "\n"
    )  # fmt: skip
    motion = read_bvh(write_text(tmp_path, text))
    assert motion.skeleton.rotation_orders == tuple(orders)
    # each joint's angles come back in its own channel order: joint j's three values are 4+3j .. 6+3j
    np.testing.assert_array_equal(motion.rotations_deg()[0], np.arange(4, 22).reshape(6, 3))


def test_six_channel_non_root_joint_positions_replace_the_offset(tmp_path):
    text = (
        BASIC.replace(
            "CHANNELS 3 Zrotation Xrotation Yrotation",
            "CHANNELS 6 Zrotation Xrotation Yrotation Xposition Yposition Zposition",
        )
        .replace("40.0 50.0 60.0", "40.0 50.0 60.0 0.5 9.0 -0.5")
        .replace("41.0 51.0 61.0", "41.0 51.0 61.0 0.0 12.0 0.0")
    )
    motion = read_bvh(write_text(tmp_path, text))
    assert (motion.skeleton.position_columns[1] >= 0).any()
    np.testing.assert_array_equal(motion.positions()[:, 1], [[0.5, 9.0, -0.5], [0.0, 12.0, 0.0]])
    np.testing.assert_array_equal(motion.rotations_deg()[:, 1], BASIC_VALUES[:, 6:9])


def test_partial_channels(tmp_path):
    # a knee with one rotation channel and a joint with only a Y translation: missing axes are 0 / the offset
    text = (
        BASIC.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 2 Yposition Xrotation")
        .replace("40.0 50.0 60.0", "7.0 8.0")
        .replace("41.0 51.0 61.0", "9.0 -8.0")
    )
    motion = read_bvh(write_text(tmp_path, text))
    sk = motion.skeleton
    assert sk.rotation_order(1) == "XYZ"
    np.testing.assert_array_equal(motion.rotations_deg()[:, 1], [[8, 0, 0], [-8, 0, 0]])
    np.testing.assert_array_equal(motion.positions()[:, 1], [[0, 7, 0], [0, 9, 0]])


def test_names_with_colons_and_spaces(tmp_path):
    text = BASIC.replace("ROOT Hips", "ROOT mixamorig:Hips").replace("JOINT Spine", "JOINT Left Spine")
    motion = read_bvh(write_text(tmp_path, text))
    assert motion.skeleton.names == ("mixamorig:Hips", "Left Spine")
    write_bvh(motion, tmp_path / "out.bvh")
    assert read_bvh(tmp_path / "out.bvh").skeleton.names == ("mixamorig:Hips", "Left Spine")


def test_scientific_notation_negative_zero_and_lowercase_channels(tmp_path):
    text = (
        BASIC.replace("OFFSET 0.0 10.0 0.0", "OFFSET -0 1.0E+1 -0.000")
        .replace("4.0 5.0 6.0 11.0", "4e0 5.0E-0 +6 -0.0")
        .replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 ZROTATION xrotation Yrotation")
    )
    motion = read_bvh(write_text(tmp_path, text))
    np.testing.assert_array_equal(motion.skeleton.offsets[1], [0, 10, 0])
    np.testing.assert_array_equal(motion.values[1, :4], [4, 5, 6, 0])
    assert motion.skeleton.channels[1] == ("Zrotation", "Xrotation", "Yrotation")


@pytest.mark.parametrize(
    ("written", "frame_time_s", "snapped"),
    [
        (".0083333", 1 / 120, True),
        ("0.008333", 1 / 120, True),
        ("0.0333333", 1 / 30, True),
        ("0.0417083750417", 1 / 23.976, True),
        ("0.041708", 1001 / 24000, True),  # NTSC film rate 24000/1001 fps
        ("1.000000", 1.0, False),
        ("0.01", 0.01, False),
        ("0.03", 0.03, False),  # 33.3 fps: 1/33 is outside the written precision's relative bound
        ("8.3333e-3", 8.3333e-3, False),  # no decimals to reason about
    ],
)
def test_frame_time_spellings(tmp_path, written, frame_time_s, snapped):
    motion = read_bvh(write_text(tmp_path, BASIC.replace("Frame Time: 0.04", f"Frame Time: {written}")))
    assert motion.frame_time_s == pytest.approx(frame_time_s, rel=1e-15)
    assert any("Frame Time" in n and written in n for n in motion.notes) == snapped


def test_single_frame_file(tmp_path):
    text = BASIC.replace("Frames: 2", "Frames: 1").replace("4.0 5.0 6.0 11.0 21.0 31.0 41.0 51.0 61.0\n", "")
    motion = read_bvh(write_text(tmp_path, text))
    assert motion.n_frames == 1 and motion.duration_s == 0.0
    np.testing.assert_array_equal(motion.values, BASIC_VALUES[:1])


def test_frame_count_mismatch_warns_notes_and_uses_the_rows(tmp_path):
    path = write_text(tmp_path, BASIC.replace("Frames: 2", "Frames: 3"))
    with pytest.warns(BVHWarning, match=r"declares 3 frames, the file has 2 rows"):
        motion = read_bvh(path)
    assert motion.n_frames == 2
    assert any("3" in n and "2 rows" in n and str(path) in n for n in motion.notes)
    with pytest.raises(
        BVHError, match=re.escape(f"{path}:{line_of(BASIC, 'Frames:')}: header declares 3 frames")
    ):
        read_bvh(path, frame_count="error")


def test_frame_count_agreeing_emits_no_warning(tmp_path):
    path = write_text(tmp_path, BASIC)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning, a BVHWarning included, fails the test
        motion = read_bvh(path)  # frame_count="warn": the mode that warns when the count disagrees
    assert motion.n_frames == 2 and motion.notes == ()


def test_multiple_roots(tmp_path):
    second = "ROOT Prop\n{\n\tOFFSET 1 0 0\n\tCHANNELS 3 Xposition Yposition Zposition\n}\n"
    text = (
        BASIC.replace("MOTION", second + "MOTION")
        .replace("60.0\n", "60.0 7 8 9\n")
        .replace("61.0\n", "61.0 7 8 9\n")
    )
    motion = read_bvh(write_text(tmp_path, text))
    assert motion.skeleton.roots == (0, 2)
    np.testing.assert_array_equal(forward_kinematics(motion)[0, 2], [7, 8, 9])


# Large bodies are parsed by a fast tokenizer first; they must give the same numbers and the same errors.
@functools.cache
def big_values(rows: int) -> tuple[np.ndarray, list[list[str]]]:
    rng = np.random.default_rng(7)
    values = rng.normal(scale=90.0, size=(rows, 9))
    values[::7, 3] = -0.0
    return values, [[repr(v) for v in row] for row in values.tolist()]


def big_file(
    tmp_path: Path, *, rows: int = 9000, sep: str = " ", end: str = "\n", bad_row: int | None = None
) -> tuple[Path, np.ndarray]:
    values, tokens = big_values(rows)
    lines = [sep.join(row) for row in tokens]
    if bad_row is not None:
        lines[bad_row] = lines[bad_row].rsplit(sep, 1)[0]
    header = BASIC.split("Frames:")[0] + f"Frames: {rows}\nFrame Time: 0.04\n"
    path = tmp_path / "big.bvh"
    path.write_bytes((header.replace("\n", end) + "".join(line + end for line in lines)).encode())
    return path, values


@pytest.mark.parametrize("rows", [2500, 9000], ids=["under-1MiB", "over-1MiB"])
@pytest.mark.parametrize(
    ("sep", "end"),
    [(" ", "\n"), (" ", "\r\n"), (" ", "\r"), (" ", " \n"), ("\t", "\n"), ("  ", "\t\r\n")],
    ids=["plain", "crlf", "cr", "trailing-space", "tabs", "double-spaces"],
)
def test_large_files_parse_exactly(tmp_path, rows, sep, end):
    # above 256 KiB the fast tokenizer runs; above 1 MiB it reads the file after a header read on its own
    path, values = big_file(tmp_path, rows=rows, sep=sep, end=end)
    assert path.stat().st_size > (1 << 20 if rows == 9000 else 256 * 1024)
    motion = read_bvh(path)
    np.testing.assert_array_equal(motion.values, values)  # exact, signs of zero included
    assert motion.values.flags.c_contiguous  # frames are rows, whichever parser ran
    assert np.array_equal(np.signbit(motion.values), np.signbit(values))


@pytest.mark.parametrize("rows", [2500, 9000])
def test_large_file_error_names_the_line(tmp_path, rows):
    path, _ = big_file(tmp_path, rows=rows, bad_row=2000)
    header_lines = 18  # BASIC up to "Frame Time:" is 18 lines; row k is on line 19 + k
    with pytest.raises(
        BVHError, match=re.escape(f"{path}:{header_lines + 1 + 2000}: frame 2000 has 8 values")
    ):
        read_bvh(path)


# ----------------------------------------------------------------------------------------------- malformed


def sub(old: str, new: str) -> str:
    assert old in BASIC
    return BASIC.replace(old, new)


ROT3 = "3 Zrotation Xrotation Yrotation"
SPINE_OFFSET = "\t\tOFFSET 0.0 10.0 0.0\n"
MALFORMED = {
    # name: (text, the line the error names (a fragment of it, or its number), regex the message must match)
    "truncated_frame": (
        sub("4.0 5.0 6.0 11.0 21.0 31.0 41.0 51.0 61.0", "4.0 5.0 6.0 11.0 21.0"),
        "4.0 5.0 6.0 11.0 21.0",
        r"frame 1 has 5 values, the header declares 9 channels",
    ),
    "too_many_values": (
        sub("40.0 50.0 60.0", "40.0 50.0 60.0 70.0"),
        "40.0 50.0 60.0 70.0",
        r"frame 0 has 10 values, the header declares 9 channels",
    ),
    "non_numeric": (sub("41.0 51.0", "41.0 abc"), "41.0 abc", r"frame 1 value 8 is 'abc', not a number"),
    "nan_value": (sub("41.0 51.0", "41.0 nan"), "41.0 nan", r"frame 1 value 8 is nan"),
    "unknown_channel": (
        sub(ROT3, "3 Zrotation Wrotation Yrotation"),
        "Wrotation",
        r"channel 2 is 'Wrotation'",
    ),
    "channel_count_short": (
        sub(ROT3, "3 Zrotation Xrotation"),
        "End Site",
        r"declares 3 channels but channel 3 is 'End'",
    ),
    "channel_count_not_a_number": (sub("CHANNELS 3", "CHANNELS three"), "CHANNELS three", r"'three' is not"),
    "missing_close_brace": (
        sub("\t}\n}\nMOTION", "\t}\nMOTION"),
        "MOTION",
        r"closing joint 'Hips' \(opened at line 2\) was expected \(unbalanced braces",
    ),
    "extra_close_brace": (sub("}\nMOTION", "}\n}\nMOTION"), 16, r"expected ROOT or MOTION, found '}'"),
    "joint_without_channels": (
        sub("\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n", ""),
        "JOINT Spine",
        r"joint 'Spine' has no CHANNELS",
    ),
    "joint_without_offset": (sub(SPINE_OFFSET, ""), "JOINT Spine", r"joint 'Spine' has no OFFSET"),
    "bad_offset": (
        sub("OFFSET 0.0 10.0 0.0", "OFFSET 0.0 ten 0.0"),
        "OFFSET 0.0 ten",
        r"'ten' is not a number",
    ),
    "frame_time_zero": (sub("Frame Time: 0.04", "Frame Time: 0"), "Frame Time", r"found '0'"),
    "frame_time_negative": (sub("Frame Time: 0.04", "Frame Time: -0.04"), "Frame Time", r"found '-0.04'"),
    "frame_time_text": (sub("Frame Time: 0.04", "Frame Time: fast"), "Frame Time", r"'fast' is not a number"),
    "frame_time_nan": (sub("Frame Time: 0.04", "Frame Time: nan"), "Frame Time", r"found 'nan'"),
    "frames_not_integer": (
        sub("Frames: 2", "Frames: 2.5"),
        "Frames:",
        r"whole number of frames, found '2.5'",
    ),
    "frames_missing": (sub("Frames: 2\n", ""), "Frame Time", r"expected 'Frames:' after MOTION"),
    "no_hierarchy_keyword": (sub("HIERARCHY\n", ""), "ROOT Hips", r"starts with HIERARCHY, found 'ROOT'"),
    "duplicate_joint": (sub("JOINT Spine", "JOINT Hips"), "JOINT Hips", r"'Hips' was already used at line 2"),
    "second_offset": (
        sub(SPINE_OFFSET, SPINE_OFFSET + "\t\tOFFSET 1 1 1\n"),
        "OFFSET 1 1 1",
        r"second OFFSET",
    ),
    "unknown_keyword": (sub("\t\tEnd Site", "\t\tBone Site"), "Bone Site", r"unexpected 'Bone'"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_file_raises_with_file_and_line(tmp_path, case):
    text, fragment, message = MALFORMED[case]
    path = write_text(tmp_path, text, name=f"{case}.bvh")
    with pytest.raises(BVHError) as info:
        read_bvh(path)
    line = fragment if isinstance(fragment, int) else line_of(text, fragment)
    assert str(info.value).startswith(f"{path}:{line}: "), str(info.value)
    assert re.search(message, str(info.value)), str(info.value)


def test_missing_motion_section(tmp_path):
    path = write_text(tmp_path, BASIC.split("MOTION")[0])
    with pytest.raises(BVHError, match=re.escape(str(path)) + r":\d+: no MOTION line"):
        read_bvh(path)


def test_file_ending_inside_the_hierarchy(tmp_path):
    path = write_text(tmp_path, BASIC.split("\t\tEnd Site")[0] + "MOTION\nFrames: 0\nFrame Time: 0.1\n")
    with pytest.raises(BVHError, match=r"unbalanced braces"):
        read_bvh(path)


def test_no_rows_at_all(tmp_path):
    path = write_text(tmp_path, BASIC.split("1.0 2.0 3.0")[0])
    with pytest.raises(BVHError, match=r"declares 2 frames, the file has 0 rows"):
        read_bvh(path)


def test_unreadable_inputs(tmp_path):
    with pytest.raises(BVHError, match=r"missing\.bvh: cannot read"):
        read_bvh(tmp_path / "missing.bvh")
    binary = tmp_path / "binary.bvh"
    binary.write_bytes(BASIC.encode().replace(b"Spine", b"Sp\xffine"))
    with pytest.raises(BVHError, match=re.escape(f"{binary}:6: byte")):
        read_bvh(binary)
    empty = write_text(tmp_path, "", name="empty.bvh")
    with pytest.raises(BVHError, match=r"no MOTION line"):
        read_bvh(empty)
    with pytest.raises(BVHError, match=r"frame_count must be"):
        read_bvh(write_text(tmp_path, BASIC), frame_count="ignore")


# --------------------------------------------------------------------------------------- the data classes


def basic_motion(tmp_path: Path) -> Motion:
    return read_bvh(write_text(tmp_path, BASIC))


def test_arrays_are_read_only(tmp_path):
    motion = basic_motion(tmp_path)
    with pytest.raises(ValueError):
        motion.values[0, 0] = 1.0
    with pytest.raises(ValueError):
        motion.skeleton.offsets[0, 0] = 1.0


def test_motion_keeps_its_own_copy_of_a_callers_array(tmp_path):
    sk = basic_motion(tmp_path).skeleton
    values = BASIC_VALUES.copy()
    motion = Motion(sk, 0.04, values)
    values[0, 0] = 99.0
    assert motion.values[0, 0] == 1.0 and values.flags.writeable
    fortran = Motion(sk, 0.04, np.asfortranarray(BASIC_VALUES))
    assert fortran.values.flags.c_contiguous


def test_with_rotations_builds_new_frames(tmp_path):
    motion = basic_motion(tmp_path)
    euler = np.arange(4 * 2 * 3, dtype=float).reshape(4, 2, 3)
    root = np.array([[0, 90, 0], [1, 90, 0], [2, 90, 0], [3, 90, 0]], dtype=float)
    out = motion.with_rotations(euler, frame_time_s=0.01, root_positions=root)
    assert out.n_frames == 4 and out.frame_time_s == 0.01 and out.skeleton is motion.skeleton
    np.testing.assert_array_equal(out.rotations_deg(), euler)
    np.testing.assert_array_equal(out.positions()[:, 0], root)
    # without root positions: the first frame's, repeated; frame time kept
    out = motion.with_rotations(euler)
    np.testing.assert_array_equal(out.positions()[:, 0], [[1, 2, 3]] * 4)
    assert out.frame_time_s == motion.frame_time_s


def test_with_rotations_repeats_non_root_position_channels(tmp_path):
    text = BASIC.replace("CHANNELS 3 Zrotation", "CHANNELS 4 Yposition Zrotation")
    text = text.replace("40.0 50.0 60.0", "9.5 40.0 50.0 60.0").replace(
        "41.0 51.0 61.0", "8.5 41.0 51.0 61.0"
    )
    motion = read_bvh(write_text(tmp_path, text))
    out = motion.with_rotations(np.zeros((3, 2, 3)))
    np.testing.assert_array_equal(out.positions()[:, 1], [[0, 9.5, 0]] * 3)


def test_with_rotations_rejects_bad_input(tmp_path):
    motion = basic_motion(tmp_path)
    with pytest.raises(BVHError, match=r"euler_deg has shape \(4, 3, 3\), expected \(F, 2, 3\)"):
        motion.with_rotations(np.zeros((4, 3, 3)))
    with pytest.raises(BVHError, match=r"root_positions has shape \(3, 3\), expected \(4, 3\)"):
        motion.with_rotations(np.zeros((4, 2, 3)), root_positions=np.zeros((3, 3)))
    with pytest.raises(BVHError, match=r"non-finite"):
        motion.with_rotations(np.full((4, 2, 3), np.nan))


def test_with_rotations_refuses_angles_it_cannot_write(tmp_path):
    text = (
        BASIC.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 1 Xrotation")
        .replace(" 40.0 50.0 60.0", " 40.0")
        .replace(" 41.0 51.0 61.0", " 41.0")
    )
    motion = read_bvh(write_text(tmp_path, text))
    euler = np.zeros((1, 2, 3))
    euler[0, 1, 2] = 15.0
    with pytest.raises(BVHError, match=r"joint 'Spine' 15 degrees about Z, but the joint has no Zrotation"):
        motion.with_rotations(euler)


def test_slice_frames(tmp_path):
    motion = basic_motion(tmp_path)
    part = motion.slice_frames(1, 2)
    np.testing.assert_array_equal(part.values, BASIC_VALUES[1:])
    for start, stop in [(0, 3), (-1, 1), (1, 1), (2, 1)]:
        with pytest.raises(BVHError, match=rf"slice_frames\({start}, {stop}\) is outside .* 2 frames"):
            motion.slice_frames(start, stop)


def test_motion_validation(tmp_path):
    sk = basic_motion(tmp_path).skeleton
    with pytest.raises(BVHError, match=r"values has shape \(2, 8\), expected \(F, 9\)"):
        Motion(sk, 0.1, np.zeros((2, 8)))
    with pytest.raises(BVHError, match=r"at least one frame"):
        Motion(sk, 0.1, np.zeros((0, 9)))
    for bad in (0.0, -0.1, float("nan"), float("inf")):
        with pytest.raises(BVHError, match=r"frame_time_s must be a positive finite"):
            Motion(sk, bad, np.zeros((2, 9)))
    values = np.zeros((2, 9))
    values[1, 7] = np.inf
    with pytest.raises(BVHError, match=r"first at frame 1 channel 7 \(Spine Xrotation\)"):
        Motion(sk, 0.1, values)


def make_skeleton(**changes) -> Skeleton:
    fields = dict(
        names=("Hips", "Spine"),
        parents=[-1, 0],
        offsets=[[0, 0, 0], [0, 10, 0]],
        channels=(("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
                  ("Zrotation", "Xrotation", "Yrotation")),
        end_sites=(None, np.array([0, 5, 0])),
    )  # fmt: skip
    fields.update(changes)
    return Skeleton(**fields)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"parents": [-1, 1]}, r"joint 1 \('Spine'\) has parent 1: a parent must precede"),
        ({"parents": [0, -1]}, r"has parent 0"),
        ({"names": ("Hips", "Hips")}, r"'Hips' appears 2 times"),
        ({"offsets": [[0, 0, 0]]}, r"offsets of shape \(1, 3\), expected \(2, 3\)"),
        ({"channels": (("Xposition",), ("Xrot",))}, r"joint 'Spine' has unknown channel 'Xrot'"),
        ({"channels": (("Xposition",), ("Xrotation", "Xrotation"))}, r"lists a channel twice"),
        ({"end_sites": (None,)}, r"end-site entries for 1"),
        ({"end_sites": (None, [1, 2])}, r"End Site offset \[1.0, 2.0\], expected 3 finite numbers"),
        ({"names": ()}, r"no joints"),
        ({"names": ("Hips", "Left{Arm")}, r"'Left\{Arm' cannot be written"),
        ({"names": ("Hips", "Left  Arm")}, r"'Left  Arm' cannot be written"),
        ({"names": ("Hips", "")}, r"'' cannot be written"),
    ],
)
def test_skeleton_validation(changes, message):
    with pytest.raises(BVHError, match=message):
        make_skeleton(**changes)


def test_skeleton_lookup_and_difference():
    sk = make_skeleton()
    with pytest.raises(BVHError, match=r"no joint named 'Head' in this skeleton of 2 joints"):
        sk.joint_index("Head")
    assert sk.difference(make_skeleton()) is None
    assert "joint 1 is 'Spine' vs 'Chest'" in sk.difference(make_skeleton(names=("Hips", "Chest")))
    moved = sk.difference(make_skeleton(offsets=[[0, 0, 0], [0, 10.5, 0]]))
    assert "'Spine'" in moved and "0.5" in moved
    assert "channels" in sk.difference(make_skeleton(channels=(("Xposition",), ("Zrotation",))))


# ----------------------------------------------------------------------------------------------- writing


def test_write_precision_and_exact_header(tmp_path):
    motion = basic_motion(tmp_path).with_values(BASIC_VALUES + 0.123456789)
    write_bvh(motion, tmp_path / "p2.bvh", precision=2)
    again = read_bvh(tmp_path / "p2.bvh")
    np.testing.assert_allclose(again.values, np.round(BASIC_VALUES + 0.123456789, 2), atol=1e-12)
    text = (tmp_path / "p2.bvh").read_text()
    assert "Frames: 2\nFrame Time: 0.04\n" in text and "1.12 2.12" in text
    assert not list(tmp_path.glob("*.partial"))
    with pytest.raises(BVHError, match=r"precision must be an int from 0 to 17"):
        write_bvh(motion, tmp_path / "bad.bvh", precision=-1)


def test_frames_written_in_stretches_give_one_line_per_frame(tmp_path, monkeypatch):
    """The MOTION section is formatted a stretch of frames at a time (memory): the text is one line per
    frame, in order, whatever the stretch, and reads back."""
    rng = np.random.default_rng(0)
    motion = basic_motion(tmp_path).with_values(rng.uniform(-180, 180, (11, BASIC_VALUES.shape[1])))
    texts = []
    for stretch in (1, 4, 11, 2048):
        monkeypatch.setattr(writer, "WRITE_STRETCH_FRAMES", stretch)
        write_bvh(motion, tmp_path / f"s{stretch}.bvh", precision=3)
        texts.append((tmp_path / f"s{stretch}.bvh").read_text())
    assert all(t == texts[0] for t in texts)
    rows = texts[0].split("Frame Time: 0.04\n")[1].split("\n")
    assert len(rows) == 12 and rows[-1] == ""  # 11 frame lines, the file ends with a line break
    assert rows[4] == " ".join(f"{v:.3f}" for v in motion.values[4])
    np.testing.assert_allclose(read_bvh(tmp_path / "s4.bvh").values, motion.values, atol=5e-4)


def test_write_into_missing_folder_fails_clearly(tmp_path):
    with pytest.raises(BVHError, match=r"nowhere.*cannot write"):
        write_bvh(basic_motion(tmp_path), tmp_path / "nowhere" / "out.bvh")
