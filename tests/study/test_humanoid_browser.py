"""Browser tests of the humanoid character (static/js/player/humanoid.js, torso.js, shapes.js, rig.js) in
Debian's chromium: the joint roles every rig's names give and the topology finds without names, one body in
one piece on every skeleton of ../shared/data/bvh and on the demo corpus's 51-joint skeleton (a screenshot of
each under test-artifacts/humanoid/), three figures that move on one stage, and the ball-and-stick option.
"""

from __future__ import annotations

import base64
import io
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from page_harness import ARTIFACTS, launched_chromium
from PIL import Image
from scipy import ndimage
from test_browser import HARNESS_ORIGIN, REAL_BVH, STAGE_BACKGROUND_RGB, _serve_checkout, motion_rows

from generator.bvh import write_bvh
from generator.democorpus import DemoConfig, synthesize

pytestmark = pytest.mark.browser

SHOTS = ARTIFACTS / "humanoid"
HUMAN_RIGS = {  # file -> the name map that should claim it (rig.js RIG_NAME_MAPS)
    "01_01.bvh": "motionbuilder",  # CMU
    "cmu_12_01_walk.bvh": "motionbuilder",
    "rest.bvh": "motionbuilder",
    "10_kieks_0_96_96_1.bvh": "motionbuilder",  # BEAT
    "AV_8Walk_Meredith_HVHA_Rep1.bvh": "motionbuilder",
    "dataset-1_bye_normal_001.bvh": "bandainamco",
    "biovision_example.bvh": "biovision",
    "bvh_test2.bvh": "location",
}
SIDE_ROLES = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")

ROLES_JS = """async ({text, source}) => {
  const THREE = await import('three');
  const { parseMotion } = await import('/static/js/player/bvh.js');
  const { Character } = await import('/static/js/player/stage.js');
  const { findRoles } = await import('/static/js/player/rig.js');
  const motion = parseMotion(text, source);
  const character = new Character(motion, { figure: 'sticks' });
  character.setTime(0);
  const at = (bone) => new THREE.Vector3().setFromMatrixPosition(bone.matrixWorld);
  const roles = findRoles(motion.bones, at);
  const joints = motion.bones.filter((bone) => bone.name !== '');
  const index = (bone) => (bone === null ? null : joints.indexOf(bone));
  const out = { rig: roles.rig, pelvis: index(roles.pelvis), chest: index(roles.chest) };
  out.head = index(roles.head);
  for (const side of ['left', 'right']) {
    for (const [role, bone] of Object.entries(roles[side])) out[`${side}.${role}`] = index(bone);
  }
  const inHead = (bone) => bone === roles.head || roles.head?.getObjectById(bone.id) !== undefined;
  out.headChain = joints.filter(inHead).map(index);
  return out;
}"""

# One stage on a fresh canvas of the given CSS size, drawn at each time; returns the PNGs and is torn down.
STAGE_JS = """async ({texts, width, height, figure, times}) => {
  const { parseMotion } = await import('/static/js/player/bvh.js');
  const { Stage } = await import('/static/js/player/stage.js');
  const canvas = document.createElement('canvas');
  canvas.style.width = `${width}px`;
  canvas.style.height = `${height}px`;
  document.body.replaceChildren(canvas);
  let stage;
  try {
    stage = new Stage(canvas, texts.map((text, k) => parseMotion(text, `motion ${k}`)), { figure });
  } catch (error) {
    return { error: `${error.name}: ${error.message}` };
  }
  stage.resize();
  const shots = times.map((t) => {
    stage.setTime(t);
    stage.render();
    return canvas.toDataURL('image/png');
  });
  stage.renderer.dispose();
  stage.renderer.forceContextLoss();
  return { shots };
}"""


@pytest.fixture(scope="module")
def page() -> Iterator[object]:
    with launched_chromium() as browser:
        tab = browser.new_context(viewport={"width": 1000, "height": 700}, device_scale_factor=1).new_page()
        tab.route(f"{HARNESS_ORIGIN}/**", _serve_checkout)
        tab.goto(f"{HARNESS_ORIGIN}/")
        yield tab


@pytest.fixture(scope="module")
def demo_bvh(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A 2 s clip on the demo corpus's skeleton (51 joints with fingers, 60 fps), as BVH text."""
    _, motion = synthesize(2.0, cfg=DemoConfig(), rng=np.random.default_rng(3))
    path = tmp_path_factory.mktemp("demo") / "demo.bvh"
    write_bvh(motion, path)
    return path.read_text()


def excerpt(text: str, n_frames: int) -> str:
    """The BVH text cut to at most `n_frames` frames from its middle (a walk then stays in the picture)."""
    lines = text.splitlines()
    rows = motion_rows(lines)
    start = max(0, (len(rows) - n_frames) // 2)
    kept = rows[start : start + n_frames]
    at = next(i for i, line in enumerate(lines) if line.strip().upper().startswith("MOTION"))
    frame_time = next(line for line in lines[at:] if line.strip().startswith("Frame Time"))
    body = "\n".join(" ".join(row) for row in kept)
    return "\n".join(lines[: at + 1]) + f"\nFrames: {len(kept)}\n{frame_time.strip()}\n{body}\n"


def unnamed(text: str) -> str:
    """The BVH text with every joint renamed J0, J1 ... in file order: no name map can claim it."""
    counter = iter(range(10_000))
    return re.sub(r"^(\s*(?:ROOT|JOINT)\s+)\S+", lambda m: f"{m[1]}J{next(counter)}", text, flags=re.M)


def decode(data_url: str) -> np.ndarray:
    png = base64.b64decode(data_url.split(",", 1)[1])
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def figure_mask(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the figure (the slate body on the light grey stage; the floor grid stays below this)."""
    return np.abs(rgb - STAGE_BACKGROUND_RGB).max(axis=2) > 80


@pytest.mark.parametrize("name", sorted(HUMAN_RIGS))
def test_each_rigs_names_give_every_role_and_the_topology_finds_the_same(page, shared_bvh_dir, name) -> None:
    text = (shared_bvh_dir / name).read_text()
    named = page.evaluate(ROLES_JS, {"text": text, "source": name})
    assert named["rig"] == HUMAN_RIGS[name]
    keys = [
        "pelvis",
        "chest",
        "head",
        *(f"{side}.{role}" for side in ("left", "right") for role in SIDE_ROLES),
    ]
    assert all(named[k] is not None for k in keys), {k: named[k] for k in keys}
    found = page.evaluate(ROLES_JS, {"text": unnamed(text), "source": name})
    assert found["rig"] == "topology"
    differ = {k: (named[k], found[k]) for k in keys if k != "head" and named[k] != found[k]}
    assert not differ, f"{name}: without names the topology finds other joints (named, found): {differ}"
    # BEAT's HeadEnd joint sits inside the head: the topology may take it for the head, never anything lower.
    assert found["head"] in named["headChain"]


def _renamed_demo(demo_bvh: str, names: dict[str, str]) -> str:
    return re.sub(
        r"^(\s*(?:ROOT|JOINT)\s+)(\S+)", lambda m: m[1] + names.get(m[2], m[2]), demo_bvh, flags=re.M
    )


MIXAMO = {n: f"mixamorig:{n}" for n in ("Hips", "Spine", "Spine1", "Neck", "Head")} | {
    f"{s}{p}": f"mixamorig:{s}{p}"
    for s in ("Left", "Right")
    for p in ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase")
}
GENEA_2022 = {
    "Hips": "b_root",
    "Spine": "b_spine0",
    "Spine1": "b_spine1",
    "Neck": "b_neck0",
    "Head": "b_head",
} | {
    f"{side}{part}": f"b_{side[0].lower()}_{genea}"
    for side in ("Left", "Right")
    for part, genea in (
        ("Shoulder", "shoulder"),
        ("Arm", "arm"),
        ("ForeArm", "forearm"),
        ("Hand", "wrist"),
        ("UpLeg", "upleg"),
        ("Leg", "leg"),
        ("Foot", "foot"),
        ("ToeBase", "ball"),
    )  # fmt: skip
}


@pytest.mark.parametrize(("rig", "names"), [("motionbuilder", MIXAMO), ("genea2022", GENEA_2022)])
def test_mixamo_and_genea_names_are_mapped(page, demo_bvh: str, rig: str, names: dict[str, str]) -> None:
    reference = page.evaluate(ROLES_JS, {"text": demo_bvh, "source": "demo.bvh"})
    shown = page.evaluate(ROLES_JS, {"text": _renamed_demo(demo_bvh, names), "source": f"{rig}.bvh"})
    assert shown["rig"] == rig
    assert {k: v for k, v in shown.items() if k != "rig"} == {
        k: v for k, v in reference.items() if k != "rig"
    }


SKELETONS = [*sorted(REAL_BVH), "demo"]


@pytest.mark.parametrize("name", SKELETONS)
def test_the_body_is_one_piece_on_every_skeleton_and_a_screenshot_is_kept(
    page, shared_bvh_dir: Path, demo_bvh: str, name: str
) -> None:
    text = demo_bvh if name == "demo" else (shared_bvh_dir / name).read_text()
    clip = excerpt(text, 61)
    n_frames = len(motion_rows(clip.splitlines()))
    frame_time_s = float(re.search(r"Frame Time:\s*(\S+)", clip)[1])
    shown = page.evaluate(
        STAGE_JS,
        {
            "texts": [clip],
            "width": 360,
            "height": 480,
            "figure": "humanoid",
            "times": [(n_frames // 2) * frame_time_s],
        },
    )
    assert "error" not in shown, shown.get("error")
    SHOTS.mkdir(parents=True, exist_ok=True)
    rgb = decode(shown["shots"][0])
    Image.fromarray(rgb.astype(np.uint8)).save(SHOTS / f"{Path(name).stem}.png")
    mask = figure_mask(rgb)
    assert mask.sum() > 2000, f"{name}: only {mask.sum()} figure pixels"
    # One piece: limbs, hands and head all touch the body (8-connected figure pixels).
    labels, n = ndimage.label(mask, structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel())[1:]
    assert sizes.max() >= 0.99 * mask.sum(), (
        f"{name}: the figure falls apart into {n} pieces of {sorted(sizes)[::-1]}"
    )


def test_three_humanoids_move_on_one_stage(page, shared_bvh_dir: Path, demo_bvh: str) -> None:
    """Three skeletons in centimetres (the stage gives all three one scale): left a Bandai-Namco wave, centre
    the demo clip, right pybvh's walk; each figure's pixels change between two times."""
    texts = [
        excerpt((shared_bvh_dir / "dataset-1_bye_normal_001.bvh").read_text(), 31),
        excerpt(demo_bvh, 61),
        excerpt((shared_bvh_dir / "bvh_test2.bvh").read_text(), 61),
    ]
    shown = page.evaluate(
        STAGE_JS, {"texts": texts, "width": 960, "height": 420, "figure": "humanoid", "times": [0.05, 0.45]}
    )
    assert "error" not in shown, shown.get("error")
    first, second = (decode(shot) for shot in shown["shots"])
    SHOTS.mkdir(parents=True, exist_ok=True)
    Image.fromarray(second.astype(np.uint8)).save(SHOTS / "stage-three-figures.png")
    thirds = np.array_split(np.arange(first.shape[1]), 3)
    changed = np.abs(first - second).max(axis=2) > 40
    for k, columns in enumerate(thirds):
        assert figure_mask(first)[:, columns].sum() > 1500, f"viewport {k} holds no figure"
        assert changed[:, columns].sum() > 200, (
            f"the figure in viewport {k} did not move between 0.05 and 0.45 s"
        )


def test_the_ball_and_stick_view_stays_an_option_and_an_unknown_figure_is_refused(
    page, demo_bvh: str
) -> None:
    clip = excerpt(demo_bvh, 61)
    args = {"texts": [clip], "width": 300, "height": 400, "times": [0.5]}
    humanoid = figure_mask(decode(page.evaluate(STAGE_JS, {**args, "figure": "humanoid"})["shots"][0])).sum()
    sticks = figure_mask(decode(page.evaluate(STAGE_JS, {**args, "figure": "sticks"})["shots"][0])).sum()
    assert 500 < sticks < 0.6 * humanoid, f"sticks {sticks} pixels, humanoid {humanoid}"
    refused = page.evaluate(STAGE_JS, {**args, "figure": "robot"})
    assert refused == {"error": 'RangeError: figure "robot": the player draws humanoid or sticks'}
