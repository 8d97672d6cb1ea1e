"""How every condition's motion file of a stimulus set is written (issue 10): one header, one number format,
one treatment of the root translation and of constant channels, so that only the motion tells the original,
predicted and mismatched files apart. generator/stimuli.py passes each condition's motion through here before
generator/bvh/writer.py writes it; the study serves the files byte for byte.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from generator.bvh import Motion, Skeleton
from generator.checkpoint import GestureGenerator
from generator.rotations import euler_to_matrix_joints, matrix_to_euler_joints


def fixed_channels(gen: GestureGenerator) -> np.ndarray:
    """(C,) bool: the channels every condition holds at the checkpoint's template pose.

    Those the network does not predict (position channels, the root's translation among them, and excluded
    joints: the predicted motion can only hold them still) and those that never change over the training
    recordings (the network's output there is noise around the constant; checkpoints of format 1 do not
    list them).
    """
    sk = gen.skeleton
    fixed = np.ones(sk.n_channels, dtype=bool)
    for j in gen.joints:
        cols = sk.rotation_columns[j]
        fixed[cols[cols >= 0]] = False
    constant = set(gen.info.get("constant_channels", ()))
    fixed |= np.array([label in constant for label in sk.channel_labels])
    return fixed


def uniform_motion(
    motion: Motion,
    *,
    skeleton: Skeleton,
    fps: float,
    fixed: np.ndarray,
    template_values: np.ndarray,
    decimals: int,
) -> Motion:
    """`motion` as every condition's file holds it: on `skeleton` (one header for the set), frame time
    1 / fps, the `fixed` channels at `template_values`, each rotation in one form (a joint whose three
    rotation channels all move: the Euler triple whose middle angle is within +-90 degrees; every angle in
    [-180, 180)), and every value rounded to `decimals` with no negative zero (written "-0.0000").

    The skeleton must have the motion's channel layout (the stimuli check it against the recordings first).
    """
    values = np.array(motion.values, dtype=np.float64)
    values[:, fixed] = template_values[fixed]
    cols = skeleton.rotation_columns  # (J, 3), -1 where a joint lacks the axis
    # joints whose three rotation channels all move are rewritten in the one form; a joint with a fixed or
    # missing rotation channel keeps its triple (another form would change the fixed value), wrapped only
    moving = [j for j in range(skeleton.n_joints) if (cols[j] >= 0).all() and not fixed[cols[j]].any()]
    if moving:
        orders = [skeleton.rotation_order(j) for j in moving]
        rot = values[:, cols[moving]]  # (F, Jm, 3) in each joint's own order
        values[:, cols[moving]] = matrix_to_euler_joints(euler_to_matrix_joints(rot, orders), orders)
    rotation = cols[cols >= 0]
    values[:, rotation] = np.mod(values[:, rotation] + 180.0, 360.0) - 180.0
    values = np.round(values, decimals)
    turned = values[:, rotation]
    values[:, rotation] = np.where(turned >= 180.0, turned - 360.0, turned)  # 179.99996 rounds to 180
    values += 0.0  # turns -0.0 into 0.0
    return Motion(skeleton, 1.0 / fps, values, source=motion.source)


def value_width(motions: Sequence[Motion], decimals: int) -> int:
    """Characters of the widest value of all `motions` written with `decimals` decimals: with it as the
    column width every frame line of every file has the same length."""
    widest = 1
    for m in motions:
        for v in (m.values.min(), m.values.max()):  # the longest text is at one of the two extremes
            widest = max(widest, len(f"{v:.{decimals}f}"))
    return widest
