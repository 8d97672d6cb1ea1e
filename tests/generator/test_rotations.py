"""generator.rotations: conversions against scipy for all six BVH orders, slerp, 6-D, motion resampling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from generator.bvh import Motion, Skeleton, read_bvh
from generator.rotations import (
    RotationError,
    euler_to_matrix,
    euler_to_matrix_joints,
    euler_to_quat,
    euler_to_quat_joints,
    geodesic_angle_deg,
    matrix_to_euler,
    matrix_to_euler_joints,
    matrix_to_quat,
    matrix_to_sixd,
    quat_continuity,
    quat_multiply,
    quat_normalize,
    quat_slerp,
    quat_to_euler_joints,
    quat_to_matrix,
    resample_motion,
    resampled_frame_count,
    sixd_to_matrix,
    unwrap_deg,
)

ORDERS = ["ZXY", "ZYX", "XYZ", "YXZ", "XZY", "YZX"]
RNG = np.random.default_rng(2019)


def random_angles(n: int) -> np.ndarray:
    """(n, 3) degrees in every range a file may hold, middle angle included beyond +-90."""
    return RNG.uniform(-400.0, 400.0, (n, 3))


def same_quat(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """|<q0, q1>| close to 1: the same rotation (q and -q)."""
    return np.abs(np.sum(q0 * q1, axis=-1))


@pytest.mark.parametrize("order", ORDERS)
def test_euler_to_matrix_is_scipy_intrinsic(order):
    angles = random_angles(500)
    expected = Rotation.from_euler(order, angles, degrees=True).as_matrix()
    np.testing.assert_allclose(euler_to_matrix(angles, order), expected, atol=1e-12)
    # any leading shape
    np.testing.assert_allclose(
        euler_to_matrix(angles.reshape(5, 100, 3), order), expected.reshape(5, 100, 3, 3), atol=1e-12
    )


def test_bvh_channel_semantics_example():
    # "Zrotation Xrotation Yrotation" with values [z, x, y] is from_euler("ZXY", [z, x, y]), not "zxy"
    zxy = [30.0, -40.0, 75.0]
    ours = euler_to_matrix(np.array(zxy), "ZXY")
    np.testing.assert_allclose(ours, Rotation.from_euler("ZXY", zxy, degrees=True).as_matrix(), atol=1e-12)
    assert not np.allclose(ours, Rotation.from_euler("zxy", zxy, degrees=True).as_matrix(), atol=1e-3)


@pytest.mark.parametrize("order", ORDERS)
def test_matrix_to_euler_round_trip(order):
    angles = random_angles(500)
    m = euler_to_matrix(angles, order)
    back = matrix_to_euler(m, order)
    np.testing.assert_allclose(euler_to_matrix(back, order), m, atol=1e-12)
    assert np.all(np.abs(back[:, 1]) <= 90.0 + 1e-9) and np.all(np.abs(back) <= 180.0 + 1e-9)
    # inside the principal ranges the angles themselves come back
    principal = RNG.uniform(-179.0, 179.0, (200, 3))
    principal[:, 1] /= 2.0
    np.testing.assert_allclose(
        matrix_to_euler(euler_to_matrix(principal, order), order), principal, atol=1e-9
    )


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("middle", [90.0, -90.0])
def test_gimbal_lock_round_trip(order, middle):
    angles = RNG.uniform(-170.0, 170.0, (50, 3))
    angles[:, 1] = middle
    m = euler_to_matrix(angles, order)
    back = matrix_to_euler(m, order)
    np.testing.assert_allclose(euler_to_matrix(back, order), m, atol=1e-9)
    np.testing.assert_allclose(back[:, 2], 0.0, atol=1e-9)


@pytest.mark.parametrize("order", ORDERS)
def test_quaternions_against_scipy(order):
    angles = random_angles(300)
    q = euler_to_quat(angles, order)
    expected = Rotation.from_euler(order, angles, degrees=True).as_quat(scalar_first=True)
    np.testing.assert_allclose(same_quat(q, expected), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(q), euler_to_matrix(angles, order), atol=1e-12)
    np.testing.assert_allclose(
        euler_to_matrix(matrix_to_euler(quat_to_matrix(q), order), order),
        euler_to_matrix(angles, order),
        atol=1e-12,
    )


def test_matrix_to_quat_every_branch():
    # rotations near 180 degrees about each axis exercise the x, y and z branches of Shepperd's method
    near_pi = Rotation.from_rotvec(np.eye(3) * np.deg2rad(179.0)).as_matrix()
    mats = np.concatenate([near_pi, Rotation.random(300, random_state=1).as_matrix()])
    q = matrix_to_quat(mats)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(q), mats, atol=1e-12)


def test_quat_multiply_composes_like_matrices():
    a, b = Rotation.random(100, random_state=2), Rotation.random(100, random_state=3)
    qa, qb = a.as_quat(scalar_first=True), b.as_quat(scalar_first=True)
    np.testing.assert_allclose(quat_to_matrix(quat_multiply(qa, qb)), (a * b).as_matrix(), atol=1e-12)


def test_quat_normalize_refuses_zero():
    np.testing.assert_allclose(quat_normalize(np.array([2.0, 0, 0, 0])), [1, 0, 0, 0])
    with pytest.raises(RotationError, match=r"1 quaternion\(s\) of zero length"):
        quat_normalize(np.zeros((3, 4)) + np.array([[1, 0, 0, 0], [0, 0, 0, 0], [0, 1, 0, 0]]))


def test_slerp_endpoints_midpoint_and_shortest_path():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = euler_to_quat(np.array([90.0, 0, 0]), "ZXY")  # 90 degrees about Z
    np.testing.assert_allclose(same_quat(quat_slerp(q0, q1, 0.0), q0), 1.0, atol=1e-12)
    np.testing.assert_allclose(same_quat(quat_slerp(q0, q1, 1.0), q1), 1.0, atol=1e-12)
    mid = quat_slerp(q0, q1, 0.5)
    np.testing.assert_allclose(
        quat_to_matrix(mid), euler_to_matrix(np.array([45.0, 0, 0]), "ZXY"), atol=1e-12
    )
    # -q1 is the same rotation: slerp must still take the 90-degree arc, not the 270-degree one
    np.testing.assert_allclose(quat_to_matrix(quat_slerp(q0, -q1, 0.5)), quat_to_matrix(mid), atol=1e-12)
    # t broadcasts against (J, 4) pairs: (T, 1) x (J, 4) -> (T, J, 4)
    out = quat_slerp(np.stack([q0, q1]), np.stack([q1, q0]), np.linspace(0, 1, 5)[:, None])
    assert out.shape == (5, 2, 4)


def test_slerp_matches_scipy_and_handles_identical_inputs():
    a, b = Rotation.random(200, random_state=4), Rotation.random(200, random_state=5)
    t = RNG.uniform(0, 1, 200)
    ours = quat_slerp(a.as_quat(scalar_first=True), b.as_quat(scalar_first=True), t)
    expected = [Slerp([0, 1], Rotation.concatenate([a[i], b[i]]))([t[i]]).as_matrix()[0] for i in range(200)]
    np.testing.assert_allclose(quat_to_matrix(ours), np.array(expected), atol=1e-10)
    q = a.as_quat(scalar_first=True)
    np.testing.assert_allclose(same_quat(quat_slerp(q, q, 0.3), q), 1.0, atol=1e-12)


def test_quat_continuity_removes_sign_flips():
    q = euler_to_quat(
        np.stack([np.linspace(0, 300, 40), np.zeros(40), np.zeros(40)], axis=-1), "ZXY"
    )  # (40, 4)
    flipped = q * np.where(RNG.uniform(size=(40, 1)) < 0.5, -1.0, 1.0)
    fixed = quat_continuity(flipped[:, None, :], axis=0)[:, 0]  # with a joint axis
    assert np.all(np.sum(fixed[1:] * fixed[:-1], axis=-1) > 0)
    np.testing.assert_allclose(same_quat(fixed, q), 1.0, atol=1e-12)
    np.testing.assert_allclose(fixed[0], flipped[0])  # the first frame keeps its sign


def test_sixd_round_trip_and_gram_schmidt():
    mats = Rotation.random(100, random_state=6).as_matrix()
    six = matrix_to_sixd(mats)
    assert six.shape == (100, 6)
    np.testing.assert_allclose(six[:, :3], mats[:, :, 0])  # first two COLUMNS
    np.testing.assert_allclose(sixd_to_matrix(six), mats, atol=1e-12)
    noisy = sixd_to_matrix(six * 3.0 + RNG.normal(scale=0.05, size=six.shape))
    np.testing.assert_allclose(
        noisy @ np.swapaxes(noisy, -1, -2), np.broadcast_to(np.eye(3), noisy.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(noisy), 1.0, atol=1e-12)
    first = six[:, :3] * 3.0
    with pytest.raises(RotationError, match=r"parallel columns"):
        sixd_to_matrix(np.concatenate([first, first * 2], axis=-1))
    with pytest.raises(RotationError, match=r"zero first column"):
        sixd_to_matrix(np.zeros(6))


def test_unwrap_deg():
    angles = np.array([170.0, 179.0, -179.0, -170.0, 175.0])
    np.testing.assert_allclose(unwrap_deg(angles), [170, 179, 181, 190, 175])  # the last step is -15
    per_joint = np.stack([angles, -angles], axis=1)[:, :, None]  # (F, J, 1)
    np.testing.assert_allclose(unwrap_deg(per_joint, axis=0)[:, 1, 0], [-170, -179, -181, -190, -175])


def test_geodesic_angle_small_large_and_batched():
    def rz(deg):
        return euler_to_matrix(np.array([deg, 0.0, 0.0]), "ZXY")

    assert geodesic_angle_deg(rz(10.0), rz(50.0)) == pytest.approx(40.0, abs=1e-12)
    assert geodesic_angle_deg(rz(0.0), rz(1e-7)) == pytest.approx(
        1e-7, rel=1e-6
    )  # arccos(trace) cannot do this
    assert geodesic_angle_deg(rz(0.0), rz(179.9999)) == pytest.approx(179.9999, abs=1e-9)
    a, b = Rotation.random(50, random_state=7), Rotation.random(50, random_state=8)
    np.testing.assert_allclose(
        geodesic_angle_deg(a.as_matrix(), b.as_matrix()), np.rad2deg((a.inv() * b).magnitude()), atol=1e-9
    )


def test_per_joint_helpers_follow_each_joints_order():
    euler = random_angles(20 * 6).reshape(20, 6, 3)  # (F, J, 3)
    orders = tuple(ORDERS)
    m = euler_to_matrix_joints(euler, orders)
    for j, order in enumerate(orders):
        np.testing.assert_allclose(m[:, j], euler_to_matrix(euler[:, j], order), atol=1e-12)
    np.testing.assert_allclose(
        euler_to_matrix_joints(matrix_to_euler_joints(m, orders), orders), m, atol=1e-12
    )
    q = euler_to_quat_joints(euler, orders)
    np.testing.assert_allclose(quat_to_matrix(q), m, atol=1e-12)
    np.testing.assert_allclose(euler_to_matrix_joints(quat_to_euler_joints(q, orders), orders), m, atol=1e-12)
    with pytest.raises(RotationError, match=r"5 rotation orders for 6 joints"):
        euler_to_matrix_joints(euler, orders[:5])


@pytest.mark.parametrize("order", ["XYX", "xyz", "XY", "ABC", 3])
def test_bad_orders(order):
    with pytest.raises(RotationError, match=r"permutation of 'XYZ'"):
        euler_to_matrix(np.zeros(3), order)


def test_bad_shapes():
    with pytest.raises(RotationError, match=r"angles_deg has shape \(4,\), expected \(\.\.\., 3\)"):
        euler_to_matrix(np.zeros(4), "XYZ")
    with pytest.raises(RotationError, match=r"matrix has shape \(3, 2\)"):
        matrix_to_euler(np.zeros((3, 2)), "XYZ")
    with pytest.raises(RotationError, match=r"sixd has shape \(5,\)"):
        sixd_to_matrix(np.zeros(5))


# ----------------------------------------------------------------------------------------------- resampling


def spinning_motion(
    n_frames: int, fps: float, z_deg: np.ndarray, *, root_x: np.ndarray | None = None
) -> Motion:
    """A root (6 channels, ZXY) and a child with a 6-channel ZXY joint: Z rotation of the child from z_deg."""
    sk = Skeleton(
        names=("Hips", "Arm"),
        parents=[-1, 0],
        offsets=[[0, 0, 0], [0, 10, 0]],
        channels=(("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
                  ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")),
        end_sites=(None, np.array([0, 5, 0])),
    )  # fmt: skip
    values = np.zeros((n_frames, 12))
    values[:, 0] = np.arange(n_frames) if root_x is None else root_x
    values[:, 7] = 10.0 + np.arange(n_frames) * 0.5  # the Arm's Yposition channel, moving
    values[:, 9] = z_deg
    values[:, 10] = 20.0
    return Motion(sk, 1.0 / fps, values)


@pytest.mark.parametrize(
    ("n_frames", "fps_in", "fps_out", "expected"),
    [
        (121, 120, 20, 21),
        (524, 120, 20, 88),
        (4, 30, 20, 3),
        (1, 60, 20, 1),
        (3, 20, 60, 7),
        (10, 23.976, 100, 38),
    ],
)
def test_resampled_frame_count(n_frames, fps_in, fps_out, expected):
    assert resampled_frame_count(n_frames, fps_in, fps_out) == expected


def test_resampled_frame_count_rejects_bad_rates():
    with pytest.raises(RotationError, match=r"positive and finite"):
        resampled_frame_count(10, 60, 0)
    with pytest.raises(RotationError, match=r"cannot resample 0 frames"):
        resampled_frame_count(0, 60, 20)


def test_same_fps_returns_an_equal_copy():
    motion = spinning_motion(30, 60.0, np.linspace(0, 90, 30))
    same = resample_motion(motion, 60.0)
    assert same is not motion and same.skeleton is motion.skeleton
    np.testing.assert_array_equal(same.values, motion.values)
    assert same.frame_time_s == motion.frame_time_s


def test_resample_down_and_up_exact_on_constant_speed():
    # a constant-speed turn about one axis is a great circle: slerp reproduces it exactly at any instant
    motion = spinning_motion(61, 60.0, np.linspace(-60, 60, 61))
    down = resample_motion(motion, 20.0)
    assert down.n_frames == 21 and down.fps == pytest.approx(20.0)
    np.testing.assert_allclose(
        down.rotations_deg()[:, 1], np.stack([np.linspace(-60, 60, 21), [20] * 21, [0] * 21], 1), atol=1e-9
    )
    np.testing.assert_allclose(down.positions()[:, 0, 0], np.arange(21) * 3.0, atol=1e-12)  # linear
    np.testing.assert_allclose(down.positions()[:, 1, 1], 10.0 + np.arange(21) * 1.5, atol=1e-12)  # non-root
    assert "resampled from 60 fps (61 frames) to 20 fps (21 frames)" in down.notes[-1]
    up = resample_motion(down, 60.0)
    np.testing.assert_allclose(up.values, motion.values, atol=1e-9)


def test_resample_at_a_180_degree_wrap_60_20_60():
    # the Arm turns steadily from 150 to 210 degrees, written wrapped into (-180, 180] as BVH exporters do
    t = np.arange(121) / 60.0
    true_z = 150.0 + 30.0 * t + 8.0 * np.sin(2 * np.pi * 1.5 * t)
    motion = spinning_motion(121, 60.0, (true_z + 180.0) % 360.0 - 180.0)
    back = resample_motion(resample_motion(motion, 20.0), 60.0)
    assert back.n_frames == motion.n_frames
    orders = motion.skeleton.rotation_orders
    err = geodesic_angle_deg(
        euler_to_matrix_joints(motion.rotations_deg(), orders),
        euler_to_matrix_joints(back.rotations_deg(), orders),
    )
    assert err.max() < 2.0
    # what linear interpolation of the raw Euler angles does at the wrap, for contrast
    raw = motion.values[::3, 9]
    naive = np.interp(np.arange(121) / 3.0, np.arange(raw.size), raw)
    naive_err = np.abs((naive - motion.values[:, 9] + 180.0) % 360.0 - 180.0)
    assert naive_err.max() > 90.0
    # the output is continuous in time (unwrapped), on the branch of the input's first frame
    z = back.rotations_deg()[:, 1, 0]
    assert np.abs(np.diff(z)).max() < 10.0
    assert z[0] == pytest.approx(motion.values[0, 9], abs=1e-9) and z[-1] > 180.0


def test_resample_keeps_the_input_branch():
    motion = spinning_motion(31, 30.0, np.linspace(350.0, 380.0, 31))
    out = resample_motion(motion, 10.0)
    np.testing.assert_allclose(out.rotations_deg()[:, 1, 0], np.linspace(350.0, 380.0, 11), atol=1e-9)


def test_resample_single_frame():
    motion = spinning_motion(1, 60.0, np.array([30.0]))
    out = resample_motion(motion, 20.0)
    assert out.n_frames == 1 and out.fps == pytest.approx(20.0)
    np.testing.assert_array_equal(out.values, motion.values)


def test_resample_real_file_round_trip(shared_bvh_dir):
    motion = read_bvh(shared_bvh_dir / "cmu_12_01_walk.bvh")
    down = resample_motion(motion, 30.0)
    assert down.n_frames == resampled_frame_count(motion.n_frames, motion.fps, 30.0) == 131
    back = resample_motion(down, motion.fps)
    orders = motion.skeleton.rotation_orders
    n = back.n_frames
    err = geodesic_angle_deg(
        euler_to_matrix_joints(motion.rotations_deg()[:n], orders),
        euler_to_matrix_joints(back.rotations_deg(), orders),
    )
    assert np.median(err) < 0.5
    assert np.isfinite(back.values).all()
