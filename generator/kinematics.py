"""Forward kinematics: a Motion's joint (and End Site) positions in world space.

Used after bvh.py/rotations.py by the metrics (position error, jerk, acceleration, beat consistency) and the
stimulus checks. Vectorised over frames and over the joints of one tree depth; the only loop is over depths.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from generator.bvh import Motion, Skeleton
from generator.rotations import euler_matrix_components


class _Plan:
    """The order FK visits joints in: by tree depth; within a depth, joints whose world rotation is needed
    (those with children, or an End Site when End Sites are asked for), grouped by rotation order, then the
    rest. Every level,
    and every rotation-order group in it, is then one contiguous block of the work arrays."""

    def __init__(self, skeleton: Skeleton, *, end_sites: bool) -> None:
        parents = skeleton.parents
        n = skeleton.n_joints
        depth = np.zeros(n, dtype=np.int64)
        for j, p in enumerate(parents.tolist()):
            if p >= 0:
                depth[j] = depth[p] + 1
        has_child = np.zeros(n, dtype=bool)
        has_child[parents[parents >= 0]] = True
        self.has_end = np.array([e is not None for e in skeleton.end_sites], dtype=bool)
        self.turns = has_child | (self.has_end & end_sites)
        orders = skeleton.rotation_orders
        pos_order: list[int] = []
        rot_order: list[int] = []
        # per level: (pos start, pos stop, rot start, rot stop, [(rot start, rot stop, order), ...])
        self.levels: list[tuple[int, int, int, int, list[tuple[int, int, str]]]] = []
        for d in range(int(depth.max()) + 1):
            level = [j for j in range(n) if depth[j] == d]
            turning = sorted((j for j in level if self.turns[j]), key=lambda j: orders[j])
            ps, rs = len(pos_order), len(rot_order)
            pos_order += turning + [j for j in level if not self.turns[j]]
            rot_order += turning
            groups = []
            start = rs
            for order, members in itertools.groupby(turning, key=lambda j: orders[j]):
                count = len(list(members))
                groups.append((start, start + count, order))
                start += count
            self.levels.append((ps, len(pos_order), rs, len(rot_order), groups))
        self.pos_order = np.array(pos_order, dtype=np.int64)
        self.rot_order = np.array(rot_order, dtype=np.int64)
        self.pos_rank = np.empty(n, dtype=np.int64)
        self.pos_rank[self.pos_order] = np.arange(n)
        self.rot_rank = np.full(n, -1, dtype=np.int64)
        self.rot_rank[self.rot_order] = np.arange(self.rot_order.size)
        self.parents = parents


def _pose(
    skeleton: Skeleton,
    plan: _Plan,
    local: Callable[[int, int, str], np.ndarray],
    translations: np.ndarray,
    *,
    end_sites: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """FK core on component-first blocks in `plan` order.

    local(r0, r1, order) -> (3, 3, r1 - r0, F) local rotations of rot rows r0..r1 (one rotation order);
    translations: (3, J, F) in plan.pos_order. Returns positions (3, J [+ E], F) in JOINT order (End Sites
    appended in joint order) and world rotations (3, 3, R, F) in plan.rot_order.
    """
    n_frames = translations.shape[2]
    pos = np.empty_like(translations)  # (3, J, F)
    rot = np.empty((3, 3, plan.rot_order.size, n_frames))
    for ps, pe, rs, _, groups in plan.levels:
        par = plan.parents[plan.pos_order[ps:pe]]
        if par[0] < 0:  # roots form depth 0 and only depth 0
            pos[:, ps:pe] = translations[:, ps:pe]
            for g0, g1, order in groups:
                rot[:, :, g0:g1] = local(g0, g1, order)
            continue
        p_rot = rot[:, :, plan.rot_rank[par]]  # (3, 3, n, F)
        # world position = parent's + parent's world rotation @ translation (einsum beats 3x3 products here)
        np.einsum("abnf,bnf->anf", p_rot, translations[:, ps:pe], out=pos[:, ps:pe])
        pos[:, ps:pe] += pos[:, plan.pos_rank[par]]
        for g0, g1, order in groups:
            k0, k1 = g0 - rs, g1 - rs  # the same joints' rows in this level's p_rot
            np.einsum("abnf,bcnf->acnf", p_rot[:, :, k0:k1], local(g0, g1, order), out=rot[:, :, g0:g1])
    positions = pos[:, plan.pos_rank]  # (3, J, F) in joint order
    if end_sites and plan.has_end.any():
        owners = np.flatnonzero(plan.has_end)
        ends = np.stack([skeleton.end_sites[j] for j in owners.tolist()])  # (E, 3)
        o_rot = rot[:, :, plan.rot_rank[owners]]  # (3, 3, E, F)
        end_pos = positions[:, owners] + np.einsum("abef,eb->aef", o_rot, ends)
        positions = np.concatenate([positions, end_pos], axis=1)
    return positions, rot


def _motion_inputs(motion: Motion, plan: _Plan) -> tuple[Callable[[int, int, str], np.ndarray], np.ndarray]:
    """Local rotations and (3, J, F) translations in plan order, straight from the channel columns."""
    sk = motion.skeleton
    padded = np.empty((sk.n_channels + 1, motion.n_frames))  # (C + 1, F); row -1 reads 0
    padded[:-1] = motion.values.T
    padded[-1] = 0.0
    angles = np.deg2rad(padded[sk.rotation_columns[plan.rot_order].T])  # (3, R, F), each joint in its order
    pcols = sk.position_columns[plan.pos_order].T  # (3, J)
    translations = np.where((pcols >= 0)[..., None], padded[pcols], sk.offsets[plan.pos_order].T[..., None])

    def local(r0: int, r1: int, order: str) -> np.ndarray:
        return euler_matrix_components((angles[0, r0:r1], angles[1, r0:r1], angles[2, r0:r1]), order)

    return local, translations


def forward_kinematics(motion: Motion, *, end_sites: bool = False) -> np.ndarray:
    """World joint positions (F, J, 3) in file units; (F, J + E, 3) with End Sites appended in joint order."""
    plan = _Plan(motion.skeleton, end_sites=end_sites)
    local, translations = _motion_inputs(motion, plan)
    pos, _ = _pose(motion.skeleton, plan, local, translations, end_sites=end_sites)
    return pos.transpose(2, 1, 0).copy()
