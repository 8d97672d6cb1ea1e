"""The skeleton of a BVH file (its HIERARCHY): joints, parents, offsets, channels and End Sites.

Read by generator/bvh/reader.py, posed by generator/bvh/motion.py and generator/kinematics.py; stored in
checkpoints and the dataset cache in the two plain forms of `Skeleton.to_dict` and `Skeleton.to_arrays`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from generator.errors import InputError

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
CHANNEL_NAMES = POSITION_CHANNELS + ROTATION_CHANNELS
CANONICAL_CHANNEL = {name.lower(): name for name in CHANNEL_NAMES}  # any spelling -> BVH's
_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}

# Two recordings share one skeleton when their offsets agree to this many file units (BVH files carry about
# 6 decimals): the dataset, the evaluation and the stimuli all compare skeletons with it.
OFFSET_ATOL = 1e-4


class BVHError(InputError):
    """A BVH file, skeleton or motion that cannot be used; the message names the file and line when known."""


def readonly(array: np.ndarray) -> np.ndarray:
    """`array`, made read-only in place (Skeleton and Motion arrays cannot change under their users)."""
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A BVH hierarchy: J joints in file (depth-first) order; End Sites are not joints.

    names: (J,) joint names; parents: (J,) int64, -1 for a root, always lower than the joint's own index;
    offsets: (J, 3) float64 in file units; channels: per joint, BVH spelling ("Xposition", "Zrotation", ...)
    in file order; end_sites: per joint, the End Site offset (3,) or None. Arrays are stored read-only.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[np.ndarray | None, ...]

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        n = len(names)
        if n == 0:
            raise BVHError("skeleton has no joints")
        parents = np.array(self.parents, dtype=np.int64).reshape(-1)
        offsets = np.array(self.offsets, dtype=np.float64)
        if parents.shape != (n,):
            raise BVHError(f"skeleton has {n} names but {parents.size} parents")
        if offsets.shape != (n, 3):
            raise BVHError(f"skeleton has {n} joints but offsets of shape {offsets.shape}, expected ({n}, 3)")
        if not np.isfinite(offsets).all():
            bad = int(np.flatnonzero(~np.isfinite(offsets).all(axis=1))[0])
            raise BVHError(f"joint {names[bad]!r} has a non-finite offset {offsets[bad].tolist()}")
        for name in names:
            # the name must survive a write -> read round trip: one line, no braces, single inner spaces
            if not name or "{" in name or "}" in name or name != " ".join(name.split()):
                raise BVHError(
                    f"joint name {name!r} cannot be written to a BVH file "
                    "(empty, braces, line breaks or stray whitespace)"
                )
        if len(set(names)) != n:
            dup = next(name for name in names if names.count(name) > 1)
            raise BVHError(f"joint name {dup!r} appears {names.count(dup)} times; joint names must be unique")
        bad_parent = np.flatnonzero((parents < -1) | (parents >= np.arange(n)))
        if bad_parent.size:
            j = int(bad_parent[0])
            raise BVHError(
                f"joint {j} ({names[j]!r}) has parent {int(parents[j])}: a parent must precede its child "
                "(depth-first order) or be -1 for a root"
            )
        if parents[0] != -1:
            raise BVHError(f"the first joint {names[0]!r} must be a root (parent -1), got {int(parents[0])}")
        channels = tuple(tuple(str(c) for c in chans) for chans in self.channels)
        if len(channels) != n:
            raise BVHError(f"skeleton has {n} joints but channel lists for {len(channels)}")
        for name, chans in zip(names, channels, strict=True):
            unknown = [c for c in chans if c not in CHANNEL_NAMES]
            if unknown:
                raise BVHError(
                    f"joint {name!r} has unknown channel {unknown[0]!r}; known: {', '.join(CHANNEL_NAMES)}"
                )
            if len(set(chans)) != len(chans):
                raise BVHError(f"joint {name!r} lists a channel twice: {' '.join(chans)}")
        end_sites = tuple(self.end_sites)
        if len(end_sites) != n:
            raise BVHError(f"skeleton has {n} joints but end-site entries for {len(end_sites)}")
        checked_ends: list[np.ndarray | None] = []
        for name, end in zip(names, end_sites, strict=True):
            if end is None:
                checked_ends.append(None)
                continue
            end = np.array(end, dtype=np.float64)
            if end.shape != (3,) or not np.isfinite(end).all():
                raise BVHError(
                    f"joint {name!r} has an End Site offset {end.tolist()}, expected 3 finite numbers"
                )
            checked_ends.append(readonly(end))
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", readonly(parents))
        object.__setattr__(self, "offsets", readonly(offsets))
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "end_sites", tuple(checked_ends))

    @property
    def n_joints(self) -> int:
        return len(self.names)

    @cached_property
    def n_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    @cached_property
    def channel_start(self) -> np.ndarray:
        """(J,) int64: the column of each joint's first channel in `Motion.values`."""
        counts = np.array([len(c) for c in self.channels], dtype=np.int64)
        return readonly(np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64))

    @cached_property
    def channel_labels(self) -> tuple[str, ...]:
        """(C,) "joint channel" labels, one per column of `Motion.values`, for messages and tables."""
        return tuple(
            f"{name} {c}" for name, chans in zip(self.names, self.channels, strict=True) for c in chans
        )

    @cached_property
    def rotation_orders(self) -> tuple[str, ...]:
        """Per joint, the rotation order as uppercase axes in the order its rotation channels appear ("ZXY").

        A joint with fewer than three rotation channels gets its missing axes appended in X, Y, Z order (they
        always hold 0 degrees, so the rotation is the same); a joint without rotation channels gets "XYZ".
        """
        orders = []
        for chans in self.channels:
            axes = "".join(c[0] for c in chans if c in ROTATION_CHANNELS)
            orders.append(axes + "".join(a for a in "XYZ" if a not in axes))
        return tuple(orders)

    def rotation_order(self, j: int) -> str:
        return self.rotation_orders[j]

    @cached_property
    def rotation_columns(self) -> np.ndarray:
        """(J, 3) int64: column of each joint's Euler angle in its own `rotation_order`, -1 if absent."""
        return readonly(self._columns(ROTATION_CHANNELS, by_order=True))

    @cached_property
    def position_columns(self) -> np.ndarray:
        """(J, 3) int64: column of each joint's X, Y, Z position channel, -1 if absent."""
        return readonly(self._columns(POSITION_CHANNELS, by_order=False))

    def _columns(self, kinds: tuple[str, ...], *, by_order: bool) -> np.ndarray:
        cols = np.full((self.n_joints, 3), -1, dtype=np.int64)
        for j, chans in enumerate(self.channels):
            start = int(self.channel_start[j])
            for k, c in enumerate(chans):
                if c in kinds:
                    slot = self.rotation_orders[j].index(c[0]) if by_order else _AXIS_INDEX[c[0]]
                    cols[j, slot] = start + k
        return cols

    @cached_property
    def roots(self) -> tuple[int, ...]:
        return tuple(int(j) for j in np.flatnonzero(self.parents == -1))

    @cached_property
    def _index(self) -> dict[str, int]:
        return {name: j for j, name in enumerate(self.names)}

    def joint_index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise BVHError(f"no joint named {name!r} in this skeleton of {self.n_joints} joints") from None

    def difference(
        self, other: Skeleton, *, offsets_atol: float = 1e-6, channels: bool = True, other_label: str = ""
    ) -> str | None:
        """The first way `other` differs from this skeleton (names, parents, channels unless `channels` is
        False, offsets beyond offsets_atol), or None; `other`'s values are prefixed with `other_label` (e.g.
        "the reference's ")."""
        theirs = other_label
        if self.names != other.names:
            if self.n_joints != other.n_joints:
                return f"{self.n_joints} joints vs {theirs}{other.n_joints}"
            j = next(j for j, (a, b) in enumerate(zip(self.names, other.names, strict=True)) if a != b)
            return f"joint {j} is {self.names[j]!r} vs {theirs}{other.names[j]!r}"
        if not np.array_equal(self.parents, other.parents):
            j = int(np.flatnonzero(self.parents != other.parents)[0])
            mine, their = int(self.parents[j]), int(other.parents[j])
            return f"joint {self.names[j]!r} has parent {mine} vs {theirs}{their}"
        for name, a, b in zip(self.names, self.channels, other.channels, strict=True):
            if channels and a != b:
                return f"joint {name!r} has channels {' '.join(a)} vs {theirs}{' '.join(b)}"
        gap = np.abs(self.offsets - other.offsets).max(axis=1)
        if (gap > offsets_atol).any():
            j = int(np.argmax(gap))
            return (
                f"joint {self.names[j]!r} has offset {self.offsets[j].tolist()} vs {theirs}"
                f"{other.offsets[j].tolist()} (differs by {gap[j]:.3g} > {offsets_atol:g} units)"
            )
        return None

    # ---- the two stored forms: plain lists (checkpoints, JSON) and flat arrays (the dataset cache, .npz)

    def to_dict(self) -> dict[str, Any]:
        """Plain lists and numbers: what a checkpoint stores (torch.load(weights_only=True) reads it back)."""
        return {
            "names": list(self.names),
            "parents": [int(p) for p in self.parents],
            "offsets": np.asarray(self.offsets, dtype=np.float64).tolist(),
            "channels": [list(c) for c in self.channels],
            "end_sites": [
                None if e is None else np.asarray(e, dtype=np.float64).tolist() for e in self.end_sites
            ],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Skeleton:
        return cls(
            names=tuple(d["names"]),
            parents=np.asarray(d["parents"], dtype=np.int64),
            offsets=np.asarray(d["offsets"], dtype=np.float64).reshape(-1, 3),
            channels=tuple(tuple(c) for c in d["channels"]),
            end_sites=tuple(None if e is None else np.asarray(e, dtype=np.float64) for e in d["end_sites"]),
        )

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays (np.savez without pickle): per-joint channel lists flattened with their counts, End
        Sites as NaN rows where absent. The keys start with `sk_`, beside the other arrays of a file."""
        end_sites = np.full((self.n_joints, 3), np.nan)
        for j, site in enumerate(self.end_sites):
            if site is not None:
                end_sites[j] = site
        return {
            "sk_names": np.array(self.names, dtype=str),
            "sk_parents": np.asarray(self.parents, dtype=np.int64),
            "sk_offsets": np.asarray(self.offsets, dtype=np.float64),
            "sk_channel_counts": np.array([len(c) for c in self.channels], dtype=np.int64),
            "sk_channels": np.array([c for chans in self.channels for c in chans], dtype=str),
            "sk_end_sites": end_sites,
        }

    @classmethod
    def from_arrays(cls, z: Mapping[str, np.ndarray]) -> Skeleton:
        bounds = np.concatenate([[0], np.cumsum(z["sk_channel_counts"])])
        flat = [str(c) for c in z["sk_channels"]]
        return cls(
            names=tuple(str(n) for n in z["sk_names"]),
            parents=np.asarray(z["sk_parents"], dtype=np.int64),
            offsets=np.asarray(z["sk_offsets"], dtype=np.float64),
            channels=tuple(tuple(flat[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)),
            end_sites=tuple(None if np.isnan(row).any() else row.copy() for row in z["sk_end_sites"]),
        )
