"""Rotation conversions (Euler in BVH semantics, matrices, quaternions, 6-D) and slerp resampling of a Motion.

Sits between bvh.py (Euler degrees per joint, each in its own order) and the model, FK and metrics, which need
continuous representations, geodesic distances and motion at the feature frame rate. All functions are
vectorised over leading axes; angles are in degrees, quaternions are (w, x, y, z).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal, get_args

import numpy as np

from generator.bvh import Motion
from generator.errors import InputError

_AXES = "XYZ"
# Below this cos(middle angle) an Euler decomposition is in gimbal lock: the first and third axes coincide.
_GIMBAL_EPS = 1e-9
# Beyond this |dot| two unit quaternions are so close that slerp's sin(theta) loses precision; nlerp is exact
# to well below 1e-12 degrees there.
_SLERP_DOT_LINEAR = 1.0 - 1e-10


class RotationError(InputError):
    """Bad input to a rotation conversion: unknown order, wrong shape, degenerate vectors."""


def _axes_of(order: str) -> tuple[int, int, int]:
    if not isinstance(order, str) or len(order) != 3 or sorted(order) != list(_AXES):
        raise RotationError(
            f"rotation order must be a permutation of 'XYZ', uppercase (intrinsic, as in BVH), got {order!r}"
        )
    i, j, k = (_AXES.index(a) for a in order)
    return i, j, k


def _last_axis(array: np.ndarray, size: int, name: str) -> np.ndarray:
    array = np.asarray(array, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != size:
        raise RotationError(f"{name} has shape {array.shape}, expected (..., {size})")
    return array


def _matrices(m: np.ndarray, name: str = "matrix") -> np.ndarray:
    m = np.asarray(m, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise RotationError(f"{name} has shape {m.shape}, expected (..., 3, 3)")
    return m


def euler_matrix_components(
    angles_rad: Sequence[np.ndarray], order: str, *, out: np.ndarray | None = None
) -> np.ndarray:
    """Rotation matrices components-first: (3, 3, *shape) from angle arrays (a, b, c) in RADIANS, in `order`.

    For callers that work on whole (J, F) blocks (forward kinematics): entry [r, c] is one contiguous array.
    The closed form of R_i(a) R_j(b) R_k(c); for an odd order (XZY, YXZ, ZYX) it is the even form mirrored,
    which flips the sign of every sine.
    """
    i, j, k = _axes_of(order)
    a, b, c = (np.asarray(x, dtype=np.float64) for x in angles_rad)
    ca, cb, cc = np.cos(a), np.cos(b), np.cos(c)
    sa, sb, sc = np.sin(a), np.sin(b), np.sin(c)
    if (j - i) % 3 != 1:
        sa, sb, sc = -sa, -sb, -sc
    m = np.empty((3, 3) + np.broadcast_shapes(a.shape, b.shape, c.shape)) if out is None else out
    sa_sb, ca_sb = sa * sb, ca * sb
    np.multiply(cb, cc, out=m[i, i, ...])
    np.multiply(-cb, sc, out=m[i, j, ...])
    m[i, k] = sb
    m[j, i] = ca * sc + sa_sb * cc
    m[j, j] = ca * cc - sa_sb * sc
    np.multiply(-sa, cb, out=m[j, k, ...])
    m[k, i] = sa * sc - ca_sb * cc
    m[k, j] = sa * cc + ca_sb * sc
    np.multiply(ca, cb, out=m[k, k, ...])
    return m


def euler_to_matrix(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) angles in degrees, in `order` ("ZXY": values [z, x, y]) -> (..., 3, 3).

    BVH semantics: intrinsic rotations, R = R_first @ R_second @ R_third, equal to scipy's
    Rotation.from_euler(order, angles, degrees=True) with an uppercase order.
    """
    rad = np.deg2rad(_last_axis(angles_deg, 3, "angles_deg"))
    comp = euler_matrix_components((rad[..., 0], rad[..., 1], rad[..., 2]), order)  # (3, 3, ...)
    return np.ascontiguousarray(np.moveaxis(comp, (0, 1), (-2, -1)))


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) degrees in `order`, the middle angle in [-90, 90].

    In gimbal lock (middle angle +-90) the third angle is set to 0 and the first carries the whole turn.
    """
    i, j, k = _axes_of(order)
    m = _matrices(m)
    # +1 for a cyclic order (XYZ, YZX, ZXY), -1 otherwise: the sign of e_i x e_j along e_k.
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    sin_b = np.clip(s * m[..., i, k], -1.0, 1.0)
    b = np.arcsin(sin_b)
    a = np.arctan2(-s * m[..., j, k], m[..., k, k])
    c = np.arctan2(-s * m[..., i, j], m[..., i, i])
    locked = np.sqrt(m[..., j, k] ** 2 + m[..., k, k] ** 2) < _GIMBAL_EPS
    if locked.any():
        # R = R_i(a) R_j(+-90): its column j is R_i(a) e_j = cos(a) e_j + s sin(a) e_k.
        a = np.where(locked, np.arctan2(s * m[..., k, j], m[..., j, j]), a)
        c = np.where(locked, 0.0, c)
    return np.rad2deg(np.stack([a, b, c], axis=-1))


# ------------------------------------------------------------------------------------------------ quaternions


def quat_multiply(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Hamilton product q0 * q1 of (..., 4) quaternions (w, x, y, z); broadcasts."""
    w0, x0, y0, z0 = np.moveaxis(_last_axis(q0, 4, "q0"), -1, 0)
    w1, x1, y1, z1 = np.moveaxis(_last_axis(q1, 4, "q1"), -1, 0)
    return np.stack(
        [
            w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
            w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
            w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
            w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
        ],
        axis=-1,
    )


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """(..., 4) -> unit quaternions; a zero quaternion is an error, not a silent NaN."""
    q = _last_axis(q, 4, "q")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if (norm < 1e-12).any():
        raise RotationError(f"{int((norm < 1e-12).sum())} quaternion(s) of zero length cannot be normalised")
    return q / norm


def euler_to_quat(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) degrees in `order` -> (..., 4) unit quaternions (w, x, y, z), as euler_to_matrix."""
    axes = _axes_of(order)
    half = np.deg2rad(_last_axis(angles_deg, 3, "angles_deg")) / 2.0
    q = None
    for n, axis in enumerate(axes):
        elementary = np.zeros(half.shape[:-1] + (4,))
        elementary[..., 0] = np.cos(half[..., n])
        elementary[..., 1 + axis] = np.sin(half[..., n])
        q = elementary if q is None else quat_multiply(q, elementary)
    return q


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (normalised here) -> (..., 3, 3)."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    m = np.empty(w.shape + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions, w >= 0 (Shepperd's method)."""
    m = _matrices(m)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # 4*w^2, 4*x^2, 4*y^2, 4*z^2 up to a common offset: take the largest component as the divisor.
    diag = np.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1)
    best = np.argmax(diag, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    sel = best == 0
    t = np.sqrt(np.maximum(1.0 + trace[sel], 1e-300)) * 2.0
    q[sel] = np.stack(
        [
            t / 4,
            (m[sel, 2, 1] - m[sel, 1, 2]) / t,
            (m[sel, 0, 2] - m[sel, 2, 0]) / t,
            (m[sel, 1, 0] - m[sel, 0, 1]) / t,
        ],
        axis=-1,
    )
    for axis in range(3):
        sel = best == axis + 1
        if not sel.any():
            continue
        j, k = (axis + 1) % 3, (axis + 2) % 3
        ms = m[sel]
        t = np.sqrt(np.maximum(1.0 + ms[:, axis, axis] - ms[:, j, j] - ms[:, k, k], 1e-300)) * 2.0
        comp = np.empty((ms.shape[0], 4))
        comp[:, 0] = (ms[:, k, j] - ms[:, j, k]) / t
        comp[:, 1 + axis] = t / 4
        comp[:, 1 + j] = (ms[:, j, axis] + ms[:, axis, j]) / t
        comp[:, 1 + k] = (ms[:, k, axis] + ms[:, axis, k]) / t
        q[sel] = comp
    q = np.where(q[..., :1] < 0, -q, q)
    return quat_normalize(q)


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical interpolation from q0 (t=0) to q1 (t=1) along the shorter arc; all arguments broadcast.

    q0, q1: (..., 4) (normalised here); t: (...) fractions, usually in [0, 1]. Returns (..., 4) unit
    quaternions.
    """
    q0, q1 = quat_normalize(q0), quat_normalize(q1)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    # q and -q are the same rotation: flip so the arc is the short one (<= 180 degrees of rotation).
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    near = dot > _SLERP_DOT_LINEAR
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.where(near, 1.0, np.sin(theta))
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / sin_theta)
    w1 = np.where(near, t, np.sin(t * theta) / sin_theta)
    return quat_normalize(w0 * q0 + w1 * q1)


def quat_continuity(q: np.ndarray, *, axis: int = 0) -> np.ndarray:
    """Flip signs along `axis` (time) so consecutive quaternions have dot >= 0; rotations are unchanged."""
    q = _last_axis(q, 4, "q")
    axis = axis % (q.ndim - 1) if q.ndim > 1 else 0
    if q.shape[axis] < 2:
        return q.copy()
    q_t = np.moveaxis(q, axis, 0)
    dots = np.sum(q_t[1:] * q_t[:-1], axis=-1)  # (T-1, ...)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    signs = np.concatenate([np.ones((1,) + flips.shape[1:]), flips], axis=0)[..., None]
    return np.moveaxis(q_t * signs, 0, axis)


# --------------------------------------------------------------------------------- 6-D, unwrapping, distances


def matrix_to_sixd(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): the first two COLUMNS, [m[:, 0], m[:, 1]] (Zhou et al., CVPR 2019)."""
    m = _matrices(m)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def sixd_to_matrix(x: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt on the two 3-vectors (the columns of matrix_to_sixd)."""
    x = _last_axis(x, 6, "sixd")
    a1, a2 = x[..., :3], x[..., 3:]
    n1 = np.linalg.norm(a1, axis=-1, keepdims=True)
    if (n1 < 1e-12).any():
        raise RotationError(f"{int((n1 < 1e-12).sum())} 6-D vector(s) have a zero first column")
    b1 = a1 / n1
    b2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    n2 = np.linalg.norm(b2, axis=-1, keepdims=True)
    if (n2 < 1e-12).any():
        raise RotationError(f"{int((n2 < 1e-12).sum())} 6-D vector(s) have parallel columns")
    b2 = b2 / n2
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def unwrap_deg(angles: np.ndarray, *, axis: int = 0) -> np.ndarray:
    """Remove 360-degree jumps along `axis` (time): each step becomes the equivalent one within +-180."""
    return np.unwrap(np.asarray(angles, dtype=np.float64), period=360.0, axis=axis)


def unwrap_deg_continued(
    angles: np.ndarray, previous: tuple[np.ndarray, np.ndarray] | None
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """unwrap_deg along axis 0 of one stretch of a longer sequence, continuing the stretch before it.

    `previous` is what the call for the stretch before returned (None for the first stretch): its last
    angles as given and the correction accumulated up to them. -> (this stretch unwrapped, the same pair for
    the next call). Stretch by stretch the result is exactly unwrap_deg of the whole sequence: numpy's
    arithmetic step for step, its running sum carried from stretch to stretch.
    """
    p = np.asarray(angles, dtype=np.float64)
    if previous is None:
        last_raw, total = p[:1], np.zeros((1,) + p.shape[1:])
        body = p[1:]
    else:
        last_raw, total = previous[0][None], previous[1][None]
        body = p
    dd = np.diff(np.concatenate([last_raw, body]), axis=0)
    # numpy.unwrap(period=360): each step taken within [-180, 180), +180 kept for a positive step of 180
    ddmod = np.mod(dd + 180.0, 360.0) - 180.0
    np.copyto(ddmod, 180.0, where=(ddmod == -180.0) & (dd > 0))
    correction = ddmod - dd
    np.copyto(correction, 0.0, where=np.abs(dd) < 180.0)
    running = np.cumsum(np.concatenate([total, correction]), axis=0)  # (1 + len(body), ...)
    out = np.empty_like(p)
    out[len(p) - len(body) :] = body + running[1:]
    if previous is None:
        out[:1] = p[:1]
    return out, (p[-1].copy(), running[-1].copy())


def geodesic_angle_deg(m_a: np.ndarray, m_b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) x2 -> (...) degrees in [0, 180]: the angle of m_a^T m_b (accurate near 0 and 180 too)."""
    r = np.swapaxes(_matrices(m_a, "m_a"), -1, -2) @ _matrices(m_b, "m_b")
    skew = np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1
    )
    sin_theta = np.linalg.norm(skew, axis=-1) / 2.0
    cos_theta = (r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2] - 1.0) / 2.0
    return np.rad2deg(np.arctan2(sin_theta, cos_theta))


# -------------------------------------------------------------------------- per joint, each in its own order


def _by_order(orders: Sequence[str], n_joints: int) -> dict[str, np.ndarray]:
    if len(orders) != n_joints:
        raise RotationError(f"{len(orders)} rotation orders for {n_joints} joints")
    groups: dict[str, list[int]] = {}
    for j, order in enumerate(orders):
        groups.setdefault(order, []).append(j)
    return {order: np.array(idx) for order, idx in groups.items()}


def euler_to_matrix_joints(euler_deg: np.ndarray, orders: Sequence[str]) -> np.ndarray:
    """(..., J, 3) degrees, joint j in orders[j] -> (..., J, 3, 3); one vectorised call per distinct order."""
    euler = _last_axis(euler_deg, 3, "euler_deg")
    out = np.empty(euler.shape + (3,))
    for order, idx in _by_order(orders, euler.shape[-2]).items():
        out[..., idx, :, :] = euler_to_matrix(euler[..., idx, :], order)
    return out


def matrix_to_euler_joints(m: np.ndarray, orders: Sequence[str]) -> np.ndarray:
    """(..., J, 3, 3) -> (..., J, 3) degrees, joint j in orders[j]."""
    m = _matrices(m)
    out = np.empty(m.shape[:-1])
    for order, idx in _by_order(orders, m.shape[-3]).items():
        out[..., idx, :] = matrix_to_euler(m[..., idx, :, :], order)
    return out


def euler_to_quat_joints(euler_deg: np.ndarray, orders: Sequence[str]) -> np.ndarray:
    """(..., J, 3) degrees, joint j in orders[j] -> (..., J, 4) quaternions (w, x, y, z)."""
    euler = _last_axis(euler_deg, 3, "euler_deg")
    out = np.empty(euler.shape[:-1] + (4,))
    for order, idx in _by_order(orders, euler.shape[-2]).items():
        out[..., idx, :] = euler_to_quat(euler[..., idx, :], order)
    return out


def quat_to_euler_joints(q: np.ndarray, orders: Sequence[str]) -> np.ndarray:
    """(..., J, 4) quaternions -> (..., J, 3) degrees, joint j in orders[j]."""
    return matrix_to_euler_joints(quat_to_matrix(q), orders)


# ------------------------------------------------------------------------------------------------ resampling

# Which turn resampled Euler angles are written on (resample_motion)
Turns = Literal["continuous", "recorded"]
TURNS: tuple[str, ...] = get_args(Turns)


def resampled_frame_count(n_frames: int, fps_in: float, fps_out: float) -> int:
    """Frames of a motion of `n_frames` at fps_in resampled to fps_out: floor((F - 1) * out / in + 1e-9) + 1.

    Frame k of the output is at k / fps_out seconds; the last one is no later than the input's last frame.
    """
    if n_frames < 1:
        raise RotationError(f"cannot resample {n_frames} frames")
    if not (math.isfinite(fps_in) and math.isfinite(fps_out) and fps_in > 0 and fps_out > 0):
        raise RotationError(f"frame rates must be positive and finite, got {fps_in} -> {fps_out}")
    return math.floor((n_frames - 1) * fps_out / fps_in + 1e-9) + 1


def resample_motion(motion: Motion, fps: float, *, turns: Turns = "continuous") -> Motion:
    """The motion at `fps`: rotations by quaternion slerp, every other (position) channel linearly.

    Output frame count: resampled_frame_count(F, motion.fps, fps), frame k at k / fps. Output Euler angles are
    each joint's in its own order; with turns="continuous" they are unwrapped along time (no 360-degree
    jumps) on the turn of the input's first frame; with turns="recorded" each angle is moved by whole turns
    to lie within 180 degrees of the input's angle at the nearest input frame, so that the numbers stay where
    the file keeps them (wrapping where it wraps). The same fps (to 1e-9 relative) returns an equal copy.
    """
    if turns not in TURNS:
        raise RotationError(f"turns must be one of {TURNS}, got {turns!r}")
    fps = float(fps)
    fps_in = motion.fps
    n_out = resampled_frame_count(motion.n_frames, fps_in, fps)
    if abs(fps - fps_in) <= 1e-9 * fps_in:
        return motion.with_values(motion.values.copy())
    sk = motion.skeleton
    note = f"resampled from {fps_in:.6g} fps ({motion.n_frames} frames) to {fps:.6g} fps ({n_out} frames)"
    if motion.n_frames == 1:
        return motion.with_values(motion.values.copy(), frame_time_s=1.0 / fps, note=note)

    u = np.arange(n_out) * (fps_in / fps)  # (n_out,) position in input frames
    i0 = np.minimum(np.floor(u).astype(np.int64), motion.n_frames - 2)
    w = np.clip(u - i0, 0.0, 1.0)
    values = motion.values[i0] * (1.0 - w[:, None]) + motion.values[i0 + 1] * w[:, None]  # (n_out, C)

    orders = sk.rotation_orders
    euler_in = motion.rotations_deg()  # (F, J, 3)
    q = quat_continuity(euler_to_quat_joints(euler_in, orders), axis=0)  # (F, J, 4)
    q_out = quat_slerp(q[i0], q[i0 + 1], w[:, None])  # (n_out, J, 4)
    euler = unwrap_deg(quat_to_euler_joints(q_out, orders), axis=0)  # (n_out, J, 3)
    if turns == "continuous":
        euler += 360.0 * np.round((euler_in[0] - euler[0]) / 360.0)
    else:
        nearest = euler_in[np.clip(np.rint(u).astype(np.int64), 0, motion.n_frames - 1)]  # (n_out, J, 3)
        euler += 360.0 * np.round((nearest - euler) / 360.0)

    cols = sk.rotation_columns
    present = cols >= 0
    values[:, cols[present]] = euler[:, present]
    return motion.with_values(values, frame_time_s=1.0 / fps, note=note)
