"""BVH motion files in and out: the skeleton (hierarchy) and the motion (frames x channels) as plain arrays.

First stage of the data flow: dataset loading, training targets, inference output and stimuli all pass through
`read_bvh` / `write_bvh`; rotations.py and kinematics.py work on the `Motion` read here. The parts:
skeleton.py (Skeleton, its stored forms, OFFSET_ATOL), motion.py (Motion), hierarchy.py and reader.py
(reading), writer.py (writing). Import from here: `from generator.bvh import Motion, read_bvh`.
"""

from generator.bvh.motion import Motion
from generator.bvh.reader import BVHWarning, read_bvh
from generator.bvh.skeleton import (
    CHANNEL_NAMES,
    OFFSET_ATOL,
    POSITION_CHANNELS,
    ROTATION_CHANNELS,
    BVHError,
    Skeleton,
)
from generator.bvh.writer import write_bvh

__all__ = [
    "CHANNEL_NAMES",
    "OFFSET_ATOL",
    "POSITION_CHANNELS",
    "ROTATION_CHANNELS",
    "BVHError",
    "BVHWarning",
    "Motion",
    "Skeleton",
    "read_bvh",
    "write_bvh",
]
