"""Each objective metric of generator.metrics on a case whose answer is known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from generator import metrics
from generator.metrics import MetricsError


def _rot_z(theta_deg: np.ndarray) -> np.ndarray:
    """(N,) angles -> (N, 3, 3) rotations about Z, written out by hand."""
    t = np.deg2rad(theta_deg)
    c, s = np.cos(t), np.sin(t)
    m = np.zeros(t.shape + (3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1], m[..., 2, 2] = c, -s, s, c, 1.0
    return m


def test_euler_mse_of_a_constant_offset_is_its_square():
    rng = np.random.default_rng(0)
    true = rng.uniform(-90, 90, size=(20, 4, 3))
    assert metrics.euler_mse_deg2(true + 2.0, true) == pytest.approx(4.0)


def test_euler_mse_is_the_papers_plain_mse_of_the_angles_as_given():
    """Table 1's loss: a prediction one turn away from the file's angle is charged the whole turn, as the
    paper's network, which regressed the BVH's numbers, was."""
    true = np.array([[170.0], [179.0], [-172.0], [-163.0]])  # written wrapped, as a BVH file holds them
    pred = np.array([[171.0], [180.0], [-171.0], [-162.0]])
    assert metrics.euler_mse_deg2(pred, true) == pytest.approx(1.0)
    pred[2:] += 360.0  # the same rotations, on the next turn
    assert metrics.euler_mse_deg2(pred, true) == pytest.approx((1 + 1 + 361**2 + 361**2) / 4)


def test_wrapped_euler_mse_forgives_whole_turns_and_is_never_larger():
    true_unwrapped = np.array([170.0, 179.0, 188.0, 197.0])
    true = (true_unwrapped + 180.0) % 360.0 - 180.0  # 170, 179, -172, -163
    pred = true_unwrapped + 1.0 + 360.0  # 1 degree ahead, unwrapped and a full turn higher
    assert metrics.wrapped_euler_mse_deg2(pred[:, None], true[:, None]) == pytest.approx(1.0)
    rng = np.random.default_rng(1)
    a, b = rng.uniform(-400, 400, (50, 3)), rng.uniform(-180, 180, (50, 3))
    assert metrics.wrapped_euler_mse_deg2(a, b) <= metrics.euler_mse_deg2(a, b)
    assert metrics.wrapped_euler_mse_deg2(np.array([[179.0]]), np.array([[-179.0]])) == pytest.approx(4.0)


@pytest.mark.parametrize("metric", [metrics.euler_mse_deg2, metrics.wrapped_euler_mse_deg2])
def test_euler_mse_rejects_mismatched_shapes_and_no_frames(metric):
    with pytest.raises(MetricsError, match=r"\(10, 3\).*\(9, 3\)"):
        metric(np.zeros((10, 3)), np.zeros((9, 3)))
    with pytest.raises(MetricsError, match="no frames"):
        metric(np.zeros((0, 3)), np.zeros((0, 3)))


def test_geodesic_error_is_the_mean_rotation_angle():
    # frames x joints: half the pairs differ by 30 degrees about Z, half by 90: mean 60
    pred = _rot_z(np.array([30.0, 90.0, 30.0, 90.0])).reshape(2, 2, 3, 3)
    true = _rot_z(np.zeros(4)).reshape(2, 2, 3, 3)
    assert metrics.geodesic_error_deg(pred, true) == pytest.approx(60.0)
    # 350 and -10 degrees are the same rotation, and 170 vs -170 is 20 degrees apart, not 340
    assert metrics.geodesic_error_deg(_rot_z(np.array([350.0])), _rot_z(np.array([-10.0]))) == pytest.approx(
        0.0, abs=1e-5
    )
    assert metrics.geodesic_error_deg(_rot_z(np.array([170.0])), _rot_z(np.array([-170.0]))) == pytest.approx(
        20.0
    )


def test_average_position_error_is_the_mean_distance():
    true = np.random.default_rng(1).normal(size=(7, 5, 3))
    assert metrics.average_position_error(true + np.array([3.0, 4.0, 0.0]), true) == pytest.approx(5.0)


@pytest.mark.parametrize("fps", [20.0, 60.0, 120.0])
def test_jerk_and_acceleration_of_polynomial_motion(fps):
    # x = c t^3 has third derivative 6 c, and the third finite difference of a cubic is exact; x = c t^2 has
    # second derivative 2 c
    t = np.arange(30) / fps
    direction = np.array([1.0, 2.0, 2.0]) / 3.0  # unit vector
    cubic = (2.5 * t**3)[:, None, None] * direction * np.ones((1, 4, 1))  # (F, 4, 3)
    square = (1.5 * t**2)[:, None, None] * direction * np.ones((1, 4, 1))
    assert metrics.average_jerk(cubic, fps=fps) == pytest.approx(15.0, rel=1e-6)
    assert metrics.average_acceleration(square, fps=fps) == pytest.approx(3.0, rel=1e-6)
    assert metrics.average_jerk(square, fps=fps) == pytest.approx(0.0, abs=1e-6)


def test_jerk_needs_four_frames():
    with pytest.raises(MetricsError, match="at least 4 frames, got 3"):
        metrics.average_jerk(np.zeros((3, 2, 3)), fps=60.0)


def test_joint_speeds_of_constant_velocity():
    fps = 50.0
    t = np.arange(11) / fps
    pos = t[:, None, None] * np.array([3.0, 4.0, 0.0]) * np.ones((1, 2, 1))  # 5 units per second
    np.testing.assert_allclose(metrics.joint_speeds(pos, fps=fps), np.full((10, 2), 5.0))


def test_speed_histogram_counts_out_of_range_speeds_in_the_end_bins():
    hist = metrics.speed_histogram(np.array([0.5, 1.5, 1.7, 9.0, 2.5]), np.array([0.0, 1.0, 2.0, 3.0]))
    np.testing.assert_allclose(hist, [0.2, 0.4, 0.4])
    with pytest.raises(MetricsError, match="increasing"):
        metrics.speed_histogram(np.ones(3), np.array([0.0, 2.0, 1.0]))


def test_hellinger_distance_known_values():
    p = np.array([0.25, 0.25, 0.5])
    assert metrics.hellinger_distance(p, p) == pytest.approx(0.0, abs=1e-7)
    assert metrics.hellinger_distance(np.array([1.0, 0.0]), np.array([0.0, 1.0])) == pytest.approx(1.0)
    expected = np.sqrt(1.0 - np.sqrt(0.5))
    assert metrics.hellinger_distance(np.array([1.0, 0.0]), np.array([0.5, 0.5])) == pytest.approx(expected)
    with pytest.raises(MetricsError, match="sum to 1"):
        metrics.hellinger_distance(np.array([1.0, 1.0]), np.array([0.5, 0.5]))


def _positions_with_speeds(speeds: np.ndarray, fps: float) -> np.ndarray:
    """Two joints moving along x whose speed between frames i and i + 1 is speeds[i]."""
    x = np.concatenate([[0.0], np.cumsum(speeds) / fps])
    pos = np.zeros((x.size, 2, 3))
    pos[:, :, 0] = x[:, None]
    return pos


def test_motion_beats_are_the_local_minima_of_speed():
    fps = 10.0
    speeds = np.array([3.0, 2.0, 1.0, 2.0, 3.0, 2.0, 1.0, 2.0])
    beats = metrics.motion_beat_times_s(_positions_with_speeds(speeds, fps), fps=fps)
    np.testing.assert_allclose(beats, [0.25, 0.65])
    # a held pose (constant speed 0) has no beats
    assert metrics.motion_beat_times_s(np.zeros((20, 3, 3)), fps=fps).size == 0


def test_beat_alignment_scores_known_values():
    beats = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(metrics.beat_alignment_scores(beats, beats), 1.0)
    # one onset on a beat, one 0.1 s (one sigma) from the nearest beat
    scores = metrics.beat_alignment_scores(np.array([2.0, 2.6]), np.array([2.7, 2.0, 5.0]), sigma_s=0.1)
    np.testing.assert_allclose(scores, [1.0, np.exp(-0.5)])
    np.testing.assert_array_equal(
        metrics.beat_alignment_scores(np.array([1.0, 2.0]), np.array([])), [0.0, 0.0]
    )
    with pytest.raises(MetricsError, match="sigma_s"):
        metrics.beat_alignment_scores(beats, beats, sigma_s=0.0)
