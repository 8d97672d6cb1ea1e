"""Benchmark: BVH parse time, forward-kinematics time and peak memory of generator.bvh vs pybvh and bvhio.

`python bench/bvh.py [--minutes 5] [--out bench/out/bvh.json]` writes a synthetic 51-joint humanoid BVH (60 fps,
ZXY rotations, smooth random motion) to a temporary folder, then times each library in its own subprocess
(imports excluded from the timings; peak memory is that subprocess's ru_maxrss) and checks that the libraries'
joint positions agree. bvhio's forward kinematics is timed on the first --bvhio-fk-frames frames only and
extrapolated linearly to the whole file (it poses one frame at a time in Python).
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# name, parent, offset (cm), End Site offset or None: a 51-joint humanoid with three-segment fingers.
_SPINE = [
    ("Hips", None, (0.0, 95.0, 0.0), None),
    ("Spine", "Hips", (0.0, 9.0, -0.5), None),
    ("Spine1", "Spine", (0.0, 11.0, 0.0), None),
    ("Spine2", "Spine1", (0.0, 12.0, 0.5), None),
    ("Neck", "Spine2", (0.0, 15.0, 1.0), None),
    ("Head", "Neck", (0.0, 9.0, 1.5), (0.0, 17.0, 0.0)),
]
_FINGERS = {"Thumb": (2.0, -1.5, 2.0), "Index": (8.5, 0.0, 2.0), "Middle": (9.0, 0.0, 0.5),
            "Ring": (8.5, 0.0, -1.0), "Pinky": (7.5, 0.0, -2.5)}  # fmt: skip


def humanoid() -> list[tuple[str, str | None, tuple[float, float, float], tuple[float, float, float] | None]]:
    """The 51 joints in depth-first order (every parent before its children)."""
    joints = list(_SPINE)
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        joints += [
            (f"{side}Shoulder", "Spine2", (s * 3.0, 12.0, 0.0), None),
            (f"{side}Arm", f"{side}Shoulder", (s * 14.0, 0.0, 0.0), None),
            (f"{side}ForeArm", f"{side}Arm", (s * 28.0, 0.0, 0.0), None),
            (f"{side}Hand", f"{side}ForeArm", (s * 25.0, 0.0, 0.0), None),
        ]
        for finger, (x, y, z) in _FINGERS.items():
            base = f"{side}Hand{finger}"
            joints += [
                (f"{base}1", f"{side}Hand", (s * x, y, z), None),
                (f"{base}2", f"{base}1", (s * 3.5, 0.0, 0.0), None),
                (f"{base}3", f"{base}2", (s * 2.5, 0.0, 0.0), (s * 2.0, 0.0, 0.0)),
            ]
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        joints += [
            (f"{side}UpLeg", "Hips", (s * 9.0, -5.0, 0.0), None),
            (f"{side}Leg", f"{side}UpLeg", (0.0, -42.0, 0.0), None),
            (f"{side}Foot", f"{side}Leg", (0.0, -41.0, -1.0), None),
            (f"{side}ToeBase", f"{side}Foot", (0.0, -7.0, 12.0), (0.0, 0.0, 5.0)),
        ]
    return joints


def synthetic_motion(*, minutes: float, fps: float, seed: int):
    """A Motion on the humanoid: each angle a sum of 4 random sinusoids (0.05-2 Hz), the root walking slowly."""
    from generator.bvh import Motion, Skeleton

    joints = humanoid()
    names = [j[0] for j in joints]
    rot = ("Zrotation", "Xrotation", "Yrotation")
    skeleton = Skeleton(
        names=tuple(names),
        parents=np.array([-1 if p is None else names.index(p) for _, p, _, _ in joints]),
        offsets=np.array([o for _, _, o, _ in joints]),
        channels=tuple(
            (("Xposition", "Yposition", "Zposition") + rot) if p is None else rot for _, p, _, _ in joints
        ),
        end_sites=tuple(None if e is None else np.array(e) for *_, e in joints),
    )
    rng = np.random.default_rng(seed)
    n_frames = round(minutes * 60 * fps)
    t = np.arange(n_frames) / fps  # (F,)
    n_rot = 3 * len(joints)
    freq_hz = rng.uniform(0.05, 2.0, (4, n_rot))
    amp_deg = rng.uniform(2.0, 25.0, (4, n_rot))
    phase = rng.uniform(0, 2 * np.pi, (4, n_rot))
    angles = (
        amp_deg[:, None] * np.sin(2 * np.pi * freq_hz[:, None] * t[None, :, None] + phase[:, None])
    ).sum(0)
    root = np.stack([20 * np.sin(0.05 * t), 95 + 2 * np.sin(1.3 * t), 30 * t / 60], axis=1)  # (F, 3) cm
    values = np.concatenate([root, angles], axis=1)  # root's position channels come first in the file
    return Motion(skeleton, 1.0 / fps, values)


def _rss_mb() -> float:
    # Linux reports ru_maxrss in KiB.
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _worker(lib: str, path: str, positions_out: str, repeats: int, fk_frames: int) -> dict:
    """Run in a fresh subprocess: import, parse, FK; report best-of-`repeats` times and the peak RSS."""
    result: dict = {"library": lib}
    if lib == "baseline":
        import numpy  # noqa: F401

        result["peak_rss_mb"] = _rss_mb()
        return result
    if lib == "ours":
        from generator.bvh import read_bvh
        from generator.kinematics import forward_kinematics

        def parse():
            return read_bvh(path)

        def fk(motion):
            return forward_kinematics(motion), list(motion.skeleton.names)
    elif lib == "pybvh":
        import warnings

        import pybvh

        def parse():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return pybvh.read_bvh_file(path, world_up="+y")

        def fk(bvh):
            return bvh.joint_positions(), list(bvh.joint_names)
    elif lib == "bvhio":
        import bvhio

        def parse():
            return bvhio.readAsHierarchy(path)

        def fk(root):
            layout = root.layout()
            out = np.empty((fk_frames, len(layout), 3))
            for f in range(fk_frames):
                root.loadPose(f)
                out[f] = [tuple(joint.PositionWorld) for joint, _, _ in layout]
            return out, [joint.Name for joint, _, _ in layout]
    else:
        raise SystemExit(f"unknown library {lib!r}")

    parse_s, fk_s = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        parsed = parse()
        parse_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        positions, names = fk(parsed)
        fk_s.append(time.perf_counter() - t0)
    np.save(positions_out, np.asarray(positions, dtype=np.float64))
    result.update(
        parse_s=min(parse_s), fk_s=min(fk_s), fk_frames=int(np.asarray(positions).shape[0]), joint_names=names,
        repeats=repeats, peak_rss_mb=_rss_mb(),
    )  # fmt: skip
    return result


def _run_worker(lib: str, path: Path, positions: Path, repeats: int, fk_frames: int) -> dict:
    cmd = [sys.executable, __file__, "--worker", lib, "--file", str(path), "--positions", str(positions),
           "--repeats", str(repeats), "--bvhio-fk-frames", str(fk_frames)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        return {"library": lib, "error": done.stderr.strip().splitlines()[-1] if done.stderr else "failed"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=5.0, help="length of the synthetic file (default 5)")
    parser.add_argument("--fps", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="best of N for ours and pybvh (bvhio: 1)")
    parser.add_argument("--bvhio-fk-frames", type=int, default=300, help="frames bvhio's FK is timed on")
    parser.add_argument("--libraries", default="ours,pybvh,bvhio")
    parser.add_argument("--out", type=Path, default=Path("bench/out/bvh.json"))
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--file", help=argparse.SUPPRESS)
    parser.add_argument("--positions", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(_worker(args.worker, args.file, args.positions, args.repeats, args.bvhio_fk_frames)))
        return 0

    from generator.bvh import write_bvh

    libraries = [lib.strip() for lib in args.libraries.split(",") if lib.strip()]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "synthetic.bvh"
        motion = synthetic_motion(minutes=args.minutes, fps=args.fps, seed=args.seed)
        write_bvh(motion, path)
        size_mb = path.stat().st_size / 2**20
        print(f"synthetic BVH: {motion.skeleton.n_joints} joints, {motion.n_frames} frames at {args.fps:g} fps, "
              f"{size_mb:.1f} MiB")  # fmt: skip
        baseline = _run_worker("baseline", path, Path(tmp) / "none.npy", 1, 1)
        results, positions = {}, {}
        for lib in libraries:
            repeats = 1 if lib == "bvhio" else args.repeats
            out = Path(tmp) / f"{lib}.npy"
            print(f"  timing {lib} ...", flush=True)
            results[lib] = _run_worker(lib, path, out, repeats, min(args.bvhio_fk_frames, motion.n_frames))
            if "error" not in results[lib]:
                positions[lib] = np.load(out)

    # Every library's FK per frame, scaled to all frames where it was timed on a subset (bvhio).
    for res in results.values():
        if "fk_s" in res:
            res["fk_s_all_frames"] = res["fk_s"] * motion.n_frames / res["fk_frames"]
    agreement = {}
    if "ours" in positions:
        ours_names = list(motion.skeleton.names)
        for lib, pos in positions.items():
            if lib == "ours":
                continue
            order = [ours_names.index(n) for n in results[lib]["joint_names"]]
            ref = positions["ours"][: pos.shape[0], order]
            gap = float(np.abs(ref - pos).max())
            agreement[lib] = {"frames_compared": int(pos.shape[0]), "max_abs_cm": gap,
                              "max_rel": gap / float(np.abs(ref).max())}  # fmt: skip
    for res in results.values():
        res.pop("joint_names", None)

    report = {
        "what": "parse and FK (all joints) of a synthetic 51-joint BVH; best of --repeats runs, imports excluded",
        "memory": "peak RSS (ru_maxrss) of a fresh subprocess per library: import + parse + FK, repeated",
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "numpy": np.__version__,
        },
        "file": {
            "joints": motion.skeleton.n_joints,
            "frames": motion.n_frames,
            "fps": args.fps,
            "size_mib": size_mb,
        },
        "baseline_rss_mb": baseline.get("peak_rss_mb"),
        "results": results,
        "agreement_with_ours": agreement,
    }
    ours = results.get("ours", {})
    print(f"\n{'library':<8} {'parse s':>9} {'FK s (all frames)':>18} {'peak RSS MB':>12} {'parse: ours x':>14} "
          f"{'FK: ours x':>11}")  # fmt: skip
    for lib, res in results.items():
        if "error" in res:
            print(f"{lib:<8} failed: {res['error']}")
            continue
        note = f" (timed on {res['fk_frames']} frames)" if res["fk_frames"] < motion.n_frames else ""
        speed_parse = res["parse_s"] / ours["parse_s"] if "parse_s" in ours else float("nan")
        speed_fk = res["fk_s_all_frames"] / ours["fk_s_all_frames"] if "fk_s" in ours else float("nan")
        res["ours_faster_parse_x"], res["ours_faster_fk_x"] = speed_parse, speed_fk
        print(f"{lib:<8} {res['parse_s']:>9.3f} {res['fk_s_all_frames']:>18.3f} {res['peak_rss_mb']:>12.0f} "
              f"{speed_parse:>14.1f} {speed_fk:>11.1f}{note}")  # fmt: skip
    print(f"(baseline RSS of python + numpy: {report['baseline_rss_mb']:.0f} MB)")
    for lib, agr in agreement.items():
        print(f"positions ours vs {lib}: max |diff| {agr['max_abs_cm']:.2e} cm over {agr['frames_compared']} "
              f"frames (relative {agr['max_rel']:.1e})")  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
