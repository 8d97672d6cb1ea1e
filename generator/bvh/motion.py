"""A motion: frames of one Skeleton's channel values (degrees and file units), as read from or written to BVH.

Every stage passes motion around as this: dataset loading, training targets, inference output, stimuli;
generator/rotations.py resamples it and generator/kinematics.py poses it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from generator.bvh.skeleton import BVHError, Skeleton, readonly

# A non-finite or absurd rate is a broken file, not a slow camera.
MAX_FPS = 100_000.0


@dataclass(frozen=True, eq=False)
class Motion:
    """Frames of one skeleton: values (F, C) float64, columns in the skeleton's channel order, degrees and
    file units; frame k is at k * frame_time_s. `notes` records what was handled explicitly while reading.
    """

    skeleton: Skeleton
    frame_time_s: float
    values: np.ndarray
    source: str | None = None
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.skeleton, Skeleton):
            raise BVHError(f"skeleton must be a Skeleton, got {type(self.skeleton).__name__}")
        frame_time_s = float(self.frame_time_s)
        if not math.isfinite(frame_time_s) or not 1.0 / MAX_FPS <= frame_time_s:
            raise BVHError(
                f"frame_time_s must be a positive finite number of seconds, got {self.frame_time_s!r}"
            )
        values = self.values
        # An owned read-only float64 array cannot change under us; anything else is copied.
        owned = isinstance(values, np.ndarray) and values.base is None and not values.flags.writeable
        if not (owned and values.dtype == np.float64 and values.flags.c_contiguous):
            values = np.array(values, dtype=np.float64, order="C")
        c = self.skeleton.n_channels
        if values.ndim != 2 or values.shape[1] != c:
            raise BVHError(
                f"values has shape {values.shape}, expected (F, {c}) for this skeleton's {c} channels"
            )
        if values.shape[0] == 0:
            raise BVHError("a motion needs at least one frame, got 0")
        finite = np.isfinite(values)
        if not finite.all():
            f, k = (int(i[0]) for i in np.nonzero(~finite))
            raise BVHError(
                f"values has {int((~finite).sum())} non-finite entries, the first at frame {f} channel {k} "
                f"({self.skeleton.channel_labels[k]}): {values[f, k]}"
            )
        object.__setattr__(self, "frame_time_s", frame_time_s)
        object.__setattr__(self, "values", readonly(values))
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))
        if self.source is not None:
            object.__setattr__(self, "source", str(self.source))

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time_s

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame: (n_frames - 1) * frame_time_s."""
        return (self.n_frames - 1) * self.frame_time_s

    def rotations_deg(self) -> np.ndarray:
        """(F, J, 3): each joint's Euler angles in degrees, in its own `rotation_order`; 0 where absent."""
        cols = self.skeleton.rotation_columns
        padded = np.concatenate([self.values, np.zeros((self.n_frames, 1))], axis=1)  # column -1 reads 0
        return padded[:, cols]

    def positions(self) -> np.ndarray:
        """(F, J, 3): each joint's translation from its parent: position channels where the joint has them
        (missing axes from the offset), else the offset."""
        cols = self.skeleton.position_columns
        gathered = self.values[:, np.maximum(cols, 0)]  # (F, J, 3)
        return np.where(cols >= 0, gathered, self.skeleton.offsets)

    def with_values(
        self, values: np.ndarray, *, frame_time_s: float | None = None, note: str | None = None
    ) -> Motion:
        """A new Motion on the same skeleton with `values` (F', C); source is kept, a note may be appended."""
        notes = self.notes + ((note,) if note else ())
        ft = self.frame_time_s if frame_time_s is None else frame_time_s
        return Motion(self.skeleton, ft, values, source=self.source, notes=notes)

    def with_rotations(
        self,
        euler_deg: np.ndarray,
        *,
        frame_time_s: float | None = None,
        root_positions: np.ndarray | None = None,
    ) -> Motion:
        """A new Motion with F' frames of rotations `euler_deg` (F', J, 3), each joint in its own order.

        The first root's position channels come from `root_positions` (F', 3) if given, else from this
        motion's first frame; every other channel (non-root positions) repeats this motion's first frame.
        Angles for axes a joint has no channel for must be 0 (they cannot be written).
        """
        sk = self.skeleton
        euler = np.asarray(euler_deg, dtype=np.float64)
        if euler.ndim != 3 or euler.shape[1:] != (sk.n_joints, 3) or euler.shape[0] == 0:
            raise BVHError(f"euler_deg has shape {euler.shape}, expected (F, {sk.n_joints}, 3) with F >= 1")
        n = euler.shape[0]
        values = np.repeat(self.values[:1], n, axis=0)
        cols = sk.rotation_columns
        present = cols >= 0
        unwritable = np.abs(np.where(present, 0.0, euler)).max(axis=0)  # (J, 3)
        if (unwritable > 1e-6).any():
            j, a = (int(i[0]) for i in np.nonzero(unwritable > 1e-6))
            raise BVHError(
                f"euler_deg gives joint {sk.names[j]!r} {unwritable[j, a]:.3g} degrees about "
                f"{sk.rotation_orders[j][a]}, but the joint has no {sk.rotation_orders[j][a]}rotation channel"
            )
        values[:, cols[present]] = euler[:, present]
        if root_positions is not None:
            root = sk.roots[0]
            pos = np.asarray(root_positions, dtype=np.float64)
            if pos.shape != (n, 3):
                raise BVHError(f"root_positions has shape {pos.shape}, expected ({n}, 3) to match euler_deg")
            pcols = sk.position_columns[root]
            if not (pcols >= 0).any():
                raise BVHError(
                    f"root_positions given but the root {sk.names[root]!r} has no position channels"
                )
            values[:, pcols[pcols >= 0]] = pos[:, pcols >= 0]
        return self.with_values(values, frame_time_s=frame_time_s)

    def slice_frames(self, start: int, stop: int) -> Motion:
        """Frames start..stop-1 as a new Motion (0 <= start < stop <= n_frames; no clipping)."""
        if not (0 <= start < stop <= self.n_frames):
            raise BVHError(
                f"slice_frames({start}, {stop}) is outside 0 <= start < stop <= {self.n_frames} frames"
                + (f" of {self.source}" if self.source else "")
            )
        return self.with_values(self.values[start:stop])
