"""Forward kinematics: a Motion's joint (and End Site) positions and rotations in world space.

Used after bvh.py/rotations.py by the metrics (position error, jerk, acceleration, beat consistency) and the
stimulus checks. Vectorised over frames; the only loop is over joints, parents before children.
"""

from __future__ import annotations

import numpy as np

from generator.bvh import Motion, Skeleton
from generator.rotations import euler_to_matrix_joints


class KinematicsError(ValueError):
    """Arrays that do not fit the skeleton they are posed on."""


def forward_kinematics_arrays(
    skeleton: Skeleton, local_rotations: np.ndarray, translations: np.ndarray, *, end_sites: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations from per-joint local rotations and translations.

    local_rotations: (F, J, 3, 3), joint j relative to its parent; translations: (F, J, 3), joint j's origin
    in its parent's frame (the offset, or the position channels that replace it), for a root: in world space.
    Returns positions (F, J, 3) and rotations (F, J, 3, 3); with end_sites, positions is (F, J + E, 3) with
    the End Sites appended in joint order (skeleton.end_site_parents).
    """
    j_count = skeleton.n_joints
    local_rotations = np.asarray(local_rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    if local_rotations.ndim != 4 or local_rotations.shape[1:] != (j_count, 3, 3):
        raise KinematicsError(
            f"local_rotations has shape {local_rotations.shape}, expected (F, {j_count}, 3, 3)"
        )
    n = local_rotations.shape[0]
    if translations.shape != (n, j_count, 3):
        raise KinematicsError(f"translations has shape {translations.shape}, expected ({n}, {j_count}, 3)")
    world_rot = np.empty_like(local_rotations)
    world_pos = np.empty_like(translations)
    for j, p in enumerate(skeleton.parents.tolist()):
        if p < 0:
            world_rot[:, j] = local_rotations[:, j]
            world_pos[:, j] = translations[:, j]
        else:
            world_rot[:, j] = world_rot[:, p] @ local_rotations[:, j]
            world_pos[:, j] = world_pos[:, p] + np.einsum("fab,fb->fa", world_rot[:, p], translations[:, j])
    if end_sites and skeleton.end_site_parents.size:
        parents = skeleton.end_site_parents
        ends = np.stack([skeleton.end_sites[j] for j in parents.tolist()])  # (E, 3)
        end_pos = world_pos[:, parents] + np.einsum("feab,eb->fea", world_rot[:, parents], ends)
        world_pos = np.concatenate([world_pos, end_pos], axis=1)
    return world_pos, world_rot


def forward_kinematics_matrices(motion: Motion, *, end_sites: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """World positions (F, J, 3) (or (F, J + E, 3) with end_sites) and world rotations (F, J, 3, 3).

    Each joint's Euler angles in its own order; a position channel (root or not) replaces the joint's offset
    on that axis for that frame.
    """
    sk = motion.skeleton
    local = euler_to_matrix_joints(motion.rotations_deg(), sk.rotation_orders)  # (F, J, 3, 3)
    return forward_kinematics_arrays(sk, local, motion.positions(), end_sites=end_sites)


def forward_kinematics(motion: Motion, *, end_sites: bool = False) -> np.ndarray:
    """World joint positions (F, J, 3) in file units; (F, J + E, 3) with End Sites appended in joint order."""
    return forward_kinematics_matrices(motion, end_sites=end_sites)[0]
