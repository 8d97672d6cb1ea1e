"""What the network regresses: per-joint rotations <-> its output columns (Euler degrees, 6-D, quaternion).

Training (generator/train.py) encodes each utterance's rotations here; inference (generator/infer.py) and the
validation metric decode the network's de-normalised output back to matrices or Euler angles.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from generator import rotations
from generator.bvh import Skeleton
from generator.errors import InputError
from generator.presets import REPRESENTATION_WIDTH, Preset


class TargetError(InputError):
    """A skeleton with nothing to predict, or an unknown target representation."""


def predicted_joints(skeleton: Skeleton, preset: Preset) -> tuple[int, ...]:
    """Joints whose rotation the network predicts: those with three rotation channels, minus the excluded."""
    joints = []
    for j, name in enumerate(skeleton.names):
        n_rot = sum(ch.lower().endswith("rotation") for ch in skeleton.channels[j])
        if n_rot == 3 and not preset.target.excludes(name):
            joints.append(j)
    if not joints:
        raise TargetError(
            f"no joint to predict: {skeleton.n_joints} joints, none with 3 rotation channels outside the "
            f"excluded pattern {preset.target.exclude_joints!r}"
        )
    return tuple(joints)


def euler_to_matrices(euler_deg: np.ndarray, orders: Sequence[str]) -> np.ndarray:
    """(F, J, 3) degrees, joint j in orders[j] -> (F, J, 3, 3)."""
    return rotations.euler_to_matrix_joints(euler_deg, orders)


def matrices_to_euler(m: np.ndarray, orders: Sequence[str]) -> np.ndarray:
    """(F, J, 3, 3) -> (F, J, 3) degrees, joint j in orders[j], continuous in time (unwrapped)."""
    return rotations.unwrap_deg(rotations.matrix_to_euler_joints(m, orders), axis=0)


def encode_targets(
    euler_deg: np.ndarray, orders: Sequence[str], representation: str, *, unwrap: bool = True
) -> np.ndarray:
    """One utterance's rotations (F, J, 3) degrees -> network targets (F, J * width) float32.

    euler: with `unwrap`, unwrapped in time, then each joint angle shifted by a whole number of turns so that
    its mean over the utterance lies in [-180, 180) (utterances then agree on which turn they are on); without
    it, the angles exactly as given, i.e. as the BVH holds them (the paper's target);
    sixd: the first two columns of each rotation matrix; quat: (w, x, y, z), signs continuous in time with
    w >= 0 on the first frame. `unwrap` concerns Euler targets only (the others have no turns).
    """
    F, J, _ = euler_deg.shape
    if representation == "euler":
        if unwrap:
            unwrapped = rotations.unwrap_deg(euler_deg, axis=0)
            turns = np.floor((unwrapped.mean(axis=0) + 180.0) / 360.0)  # (J, 3)
            target = unwrapped - 360.0 * turns
        else:
            target = euler_deg
    elif representation == "sixd":
        target = rotations.matrix_to_sixd(euler_to_matrices(euler_deg, orders))
    elif representation == "quat":
        q = rotations.matrix_to_quat(euler_to_matrices(euler_deg, orders))  # (F, J, 4)
        q = rotations.quat_continuity(q, axis=0)
        target = q * np.where(q[:1, :, :1] < 0, -1.0, 1.0)
    else:
        raise TargetError(f"unknown target representation {representation!r}")
    return np.ascontiguousarray(target.reshape(F, J * REPRESENTATION_WIDTH[representation]), dtype=np.float32)


def decode_matrices(y: np.ndarray, orders: Sequence[str], representation: str) -> np.ndarray:
    """De-normalised network output (F, J * width) -> rotation matrices (F, J, 3, 3)."""
    F = y.shape[0]
    r = np.asarray(y, dtype=np.float64).reshape(F, len(orders), REPRESENTATION_WIDTH[representation])
    if representation == "euler":
        return euler_to_matrices(r, orders)
    if representation == "sixd":
        return rotations.sixd_to_matrix(r)
    return rotations.quat_to_matrix(rotations.quat_normalize(r))


def decode_euler(y: np.ndarray, orders: Sequence[str], representation: str) -> np.ndarray:
    """De-normalised network output (F, J * width) -> Euler degrees (F, J, 3) in each joint's order.

    Euler output is passed through as predicted; 6-D and quaternion outputs go to a rotation matrix
    (Gram-Schmidt, or normalisation) and then to Euler angles in the joint's own order (the branch
    matrix_to_euler returns: middle angle within +-90 degrees), unwrapped in time.
    """
    if representation == "euler":
        return np.asarray(y, dtype=np.float64).reshape(y.shape[0], len(orders), 3)
    return matrices_to_euler(decode_matrices(y, orders, representation), orders)
