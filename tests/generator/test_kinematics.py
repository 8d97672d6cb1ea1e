"""generator.kinematics: hand-computed poses, position channels on any joint, agreement with pybvh."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from generator.bvh import Motion, Skeleton, read_bvh
from generator.kinematics import forward_kinematics
from generator.rotations import euler_to_matrix

_SHARED_BVH = Path(__file__).resolve().parents[3] / "shared" / "data" / "bvh"
REAL_FILES = sorted(p.name for p in _SHARED_BVH.glob("*.bvh"))
ROOT6 = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")


def chain(*, arm_channels=("Zrotation", "Xrotation", "Yrotation")) -> Skeleton:
    """Hips -> Arm (offset 0 10 0) -> Hand (offset 0 5 0, End Site 0 0 2)."""
    return Skeleton(
        names=("Hips", "Arm", "Hand"),
        parents=[-1, 0, 1],
        offsets=[[0, 0, 0], [0, 10, 0], [0, 5, 0]],
        channels=(ROOT6, arm_channels, ("Zrotation", "Xrotation", "Yrotation")),
        end_sites=(None, None, np.array([0.0, 0.0, 2.0])),
    )


def test_three_joint_chain_with_right_angles():
    # root at (1, 2, 3) turned 90 degrees about Z; the arm turned 90 degrees about X; the hand straight
    motion = Motion(chain(), 0.1, np.array([[1, 2, 3, 90, 0, 0, 0, 90, 0, 0, 0, 0]], dtype=float))
    positions = forward_kinematics(motion, end_sites=True)
    # Rz(90) maps y to -x: the arm sits at (1, 2, 3) + (-10, 0, 0); Rx(90) maps y to z: the hand 5 above it;
    # the End Site's z (2) goes through Rx(90) to -y and through Rz(90) to +x.
    expected = [[1, 2, 3], [-9, 2, 3], [-9, 2, 8], [-7, 2, 8]]
    np.testing.assert_allclose(positions[0], expected, atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(motion)[0], expected[:3], atol=1e-12)


def test_world_rotations_are_the_products_down_the_chain():
    values = np.array([[0, 0, 0, 30, -20, 10, 45, 10, -5, 5, 60, 15]], dtype=float)
    motion = Motion(chain(), 0.1, values)
    positions = forward_kinematics(motion, end_sites=True)
    local = euler_to_matrix(values[0, 3:].reshape(3, 3), "ZXY")  # (3, 3, 3)
    np.testing.assert_allclose(positions[0, 2], local[0] @ ([0, 10, 0] + local[1] @ [0, 5, 0]), atol=1e-12)
    # the End Site is posed by the hand's world rotation: the product of all three
    hand_world = local[0] @ local[1] @ local[2]
    np.testing.assert_allclose(positions[0, 3], positions[0, 2] + hand_world @ [0, 0, 2], atol=1e-12)


def test_each_joint_uses_its_own_rotation_order():
    values = np.array([[0, 0, 0, 0, 0, 0, 40, 30, 20, 0, 0, 0]], dtype=float)
    zyx = Motion(chain(arm_channels=("Zrotation", "Yrotation", "Xrotation")), 0.1, values)
    zxy = Motion(chain(), 0.1, values)
    hand_zyx = euler_to_matrix(np.array([40.0, 30.0, 20.0]), "ZYX") @ [0, 5, 0] + [0, 10, 0]
    np.testing.assert_allclose(forward_kinematics(zyx)[0, 2], hand_zyx, atol=1e-12)
    assert not np.allclose(forward_kinematics(zxy)[0, 2], hand_zyx, atol=1e-3)


def test_non_root_position_channels_replace_the_offset():
    sk = chain(arm_channels=("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"))
    values = np.zeros((2, 15))
    values[:, 0:3] = [1, 2, 3]
    values[:, 3] = 90.0  # root about Z
    values[0, 6:9] = [0, 20, 0]  # frame 0: the arm 20 along the root's y, instead of its offset of 10
    values[1, 6:9] = [0, 10, 0]  # frame 1: the same as the offset
    positions = forward_kinematics(Motion(sk, 0.1, values))
    np.testing.assert_allclose(positions[:, 1], [[-19, 2, 3], [-9, 2, 3]], atol=1e-12)
    # the child of a moved joint moves with it: never offset + channel
    np.testing.assert_allclose(positions[:, 2], [[-24, 2, 3], [-14, 2, 3]], atol=1e-12)


def test_partial_position_channels_keep_the_other_offset_axes():
    sk = chain(arm_channels=("Yposition", "Zrotation", "Xrotation", "Yrotation"))
    values = np.zeros((1, 13))
    values[0, 6] = 12.5  # only Yposition: x and z stay the offset's (0, 0)
    np.testing.assert_allclose(forward_kinematics(Motion(sk, 0.1, values))[0, 1], [0, 12.5, 0], atol=1e-12)


def test_end_sites_come_after_the_joints_in_joint_order():
    sk = Skeleton(
        names=("Hips", "Left", "Right"),
        parents=[-1, 0, 0],
        offsets=[[0, 0, 0], [1, 0, 0], [-1, 0, 0]],
        channels=(ROOT6, ("Zrotation", "Xrotation", "Yrotation"), ("Zrotation", "Xrotation", "Yrotation")),
        end_sites=(None, np.array([0, -1.0, 0]), np.array([0, -2.0, 0])),
    )
    positions = forward_kinematics(Motion(sk, 0.1, np.zeros((3, 12))), end_sites=True)
    assert positions.shape == (3, 5, 3)
    np.testing.assert_allclose(positions[0, 3:], [[1, -1, 0], [-1, -2, 0]])


def test_mixed_orders_at_one_depth_and_several_roots():
    orders = ["ZXY", "XYZ", "YZX"]
    sk = Skeleton(
        names=("Hips", "A", "B", "C", "Prop"),
        parents=[-1, 0, 0, 0, -1],
        offsets=[[0, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1], [5, 0, 0]],
        channels=(ROOT6, *(tuple(f"{a}rotation" for a in o) for o in orders), ROOT6),
        end_sites=(None, np.array([0, 1.0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), None),
    )
    rng = np.random.default_rng(4)
    motion = Motion(sk, 0.1, rng.uniform(-120, 120, (5, 21)))
    positions = forward_kinematics(motion, end_sites=True)
    rot = motion.rotations_deg()
    root_rot = euler_to_matrix(rot[:, 0], "ZXY")  # (F, 3, 3)
    for k, order in enumerate(orders, start=1):
        world = root_rot @ euler_to_matrix(rot[:, k], order)
        tip = motion.positions()[:, 0] + root_rot @ sk.offsets[k] + world @ sk.end_sites[k]
        np.testing.assert_allclose(positions[:, 5 + k - 1], tip, atol=1e-10)
    np.testing.assert_allclose(positions[:, 4], motion.values[:, 15:18], atol=1e-12)  # the second root


@pytest.mark.parametrize("name", REAL_FILES)
def test_agrees_with_pybvh(name, shared_bvh_dir):
    pybvh = pytest.importorskip("pybvh")
    motion = read_bvh(shared_bvh_dir / name)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            theirs = pybvh.read_bvh_file(shared_bvh_dir / name, world_up="+y")
    except ValueError as exc:  # pybvh rejects position channels on non-root joints
        assert any(
            (motion.skeleton.position_columns[j] >= 0).any() for j in range(1, motion.skeleton.n_joints)
        ), exc
        pytest.skip(f"pybvh cannot read {name}: {exc}")
    order = [motion.skeleton.joint_index(n) for n in theirs.joint_names]
    ours = forward_kinematics(motion)[:, order]
    reference = theirs.joint_positions()
    np.testing.assert_allclose(ours, reference, rtol=0, atol=1e-6 * np.abs(reference).max())
