"""Writing BVH files: a Motion as HIERARCHY + MOTION text (LF, tabs), written beside the target and moved into
place when complete. Last stage for generated motion (generator/infer.py) and the stimuli.
"""

from __future__ import annotations

import os

import numpy as np

from generator.bvh.motion import Motion
from generator.bvh.skeleton import BVHError
from generator.files import atomic_path

# Frames formatted per pass when writing the MOTION section
WRITE_STRETCH_FRAMES = 2048


def _num(x: float) -> str:
    """Shortest exact decimal, no exponent (some readers reject '1e-05')."""
    return np.format_float_positional(float(x), trim="-")


def write_bvh(
    motion: Motion, path: str | os.PathLike[str], *, precision: int = 6, width: int | None = None
) -> None:
    """Write `motion` as a BVH file (LF line ends, tab indents); values with `precision` decimals, offsets and
    frame time exactly. With `width`, every value is right-aligned in that many characters (padded with
    spaces), so that every frame line has the same length; a value that does not fit is an error. The file
    is written beside its destination and moved into place when complete."""
    if not isinstance(precision, int) or not 0 <= precision <= 17:
        raise BVHError(f"precision must be an int from 0 to 17 decimals, got {precision!r}")
    if width is not None:
        if not isinstance(width, int) or width < 1:
            raise BVHError(f"width must be an int >= 1 characters, got {width!r}")
        widest = max(len(f"{v:.{precision}f}") for v in (motion.values.min(), motion.values.max()))
        if widest > width:
            raise BVHError(
                f"{path}: a value needs {widest} characters with {precision} decimals, more than "
                f"width {width}"
            )
    sk = motion.skeleton
    children: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for j, p in enumerate(sk.parents):
        if p >= 0:
            children[int(p)].append(j)
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        out.append(f"{pad}{'ROOT' if sk.parents[j] < 0 else 'JOINT'} {sk.names[j]}")
        out.append(pad + "{")
        out.append(f"{pad}\tOFFSET {' '.join(_num(v) for v in sk.offsets[j])}")
        out.append(f"{pad}\tCHANNELS {len(sk.channels[j])}{''.join(' ' + c for c in sk.channels[j])}")
        for child in children[j]:
            emit(child, depth + 1)
        end = sk.end_sites[j]
        if end is not None:
            out.extend(
                [
                    f"{pad}\tEnd Site",
                    pad + "\t{",
                    f"{pad}\t\tOFFSET {' '.join(_num(v) for v in end)}",
                    pad + "\t}",
                ]
            )
        out.append(pad + "}")

    for root in sk.roots:
        emit(root, 0)
    out += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {_num(motion.frame_time_s)}"]
    row_format = " ".join([f"%{width or ''}.{precision}f"] * sk.n_channels) + "\n"
    try:
        with atomic_path(path) as partial, open(partial, "w", encoding="utf-8", newline="\n") as f:
            f.write("\n".join(out))
            f.write("\n")
            # one C-level formatting pass per stretch of frames (far faster than a Python loop per row);
            # stretches, so that the Python floats and text of 10 minutes of motion (~0.5 GB) never exist
            # all at once
            for start in range(0, motion.n_frames, WRITE_STRETCH_FRAMES):
                rows = motion.values[start : start + WRITE_STRETCH_FRAMES]
                f.write((row_format * len(rows)) % tuple(rows.ravel().tolist()))
    except OSError as exc:
        raise BVHError(f"{path}: cannot write: {exc.strerror or exc}") from exc
