"""Benchmark: BVH parse time, forward-kinematics time and peak memory of generator.bvh vs pybvh and bvhio.

`python -m bench.bvh [--minutes 5] [--out bench/out/bvh.json]` writes a synthetic 51-joint humanoid BVH
(the demo corpus's skeleton, 60 fps, ZXY rotations, smooth random motion) to a temporary folder, then times
each library in its own subprocess: wall and CPU time of parse and of FK (all joints, all frames), best of
--repeats, imports excluded; peak memory is the subprocess's ru_maxrss. It checks that the libraries' joint
positions agree. bvhio takes minutes per minute of motion: it parses and poses a --bvhio-seconds prefix of
the same motion instead, and its times are scaled linearly to the full length (its memory is for the prefix
only).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from bench.report import write_report

# The generator is imported inside the functions that need it: a worker subprocess imports only the library
# it times, so that the peak memory it reports is that library's alone.


def synthetic_motion(*, minutes: float, fps: float, seed: int):
    """A Motion on the demo corpus's 51-joint humanoid (root 6 channels, ZXY everywhere): each angle a sum of
    4 random sinusoids (0.05-2 Hz); the root drifts."""
    from generator.bvh import Motion
    from generator.democorpus import demo_skeleton

    skeleton = demo_skeleton()
    rng = np.random.default_rng(seed)
    n_frames = round(minutes * 60 * fps)
    t = np.arange(n_frames) / fps  # (F,)
    n_rot = 3 * skeleton.n_joints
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


def _library(lib: str, path: str):
    """(parse(), fk(parsed) -> (positions (F, J, 3), joint names)) for one library, imported here."""
    if lib == "ours":
        from generator.bvh import read_bvh
        from generator.kinematics import forward_kinematics

        return (lambda: read_bvh(path)), (lambda m: (forward_kinematics(m), list(m.skeleton.names)))
    if lib == "pybvh":
        import pybvh

        def parse():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                # world_up given: skips its up-axis guess, which is not parsing
                return pybvh.read_bvh_file(path, world_up="+y")

        return parse, (lambda bvh: (bvh.joint_positions(), list(bvh.joint_names)))
    if lib == "bvhio":
        import bvhio

        def fk(root):
            layout = root.layout()
            n_frames = len(layout[0][0].Keyframes)
            out = np.empty((n_frames, len(layout), 3))
            for f in range(n_frames):
                root.loadPose(f)
                out[f] = [tuple(joint.PositionWorld) for joint, _, _ in layout]
            return out, [joint.Name for joint, _, _ in layout]

        return (lambda: bvhio.readAsHierarchy(path)), fk
    raise SystemExit(f"unknown library {lib!r}")


def _worker(lib: str, path: str, positions_out: str, repeats: int) -> dict:
    """In a fresh subprocess: parse and FK `repeats` times; best wall and CPU times, peak RSS."""
    parse, fk = _library(lib, path)
    times: dict[str, list[float]] = {"parse_wall_s": [], "parse_cpu_s": [], "fk_wall_s": [], "fk_cpu_s": []}
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        parsed = parse()
        times["parse_wall_s"].append(time.perf_counter() - w)
        times["parse_cpu_s"].append(time.process_time() - c)
        w, c = time.perf_counter(), time.process_time()
        positions, names = fk(parsed)
        times["fk_wall_s"].append(time.perf_counter() - w)
        times["fk_cpu_s"].append(time.process_time() - c)
        del parsed
    positions = np.asarray(positions, dtype=np.float64)
    np.save(positions_out, positions)
    result = {key: min(v) for key, v in times.items()}
    result.update(library=lib, frames=int(positions.shape[0]), joint_names=names, repeats=repeats)
    result["peak_rss_mb"] = _rss_mb()
    return result


def _run_worker(lib: str, path: Path, positions: Path, repeats: int) -> dict:
    cmd = [sys.executable, "-m", "bench.bvh", "--worker", lib, "--file", str(path), "--positions",
           str(positions), "--repeats", str(repeats)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        return {"library": lib, "error": (done.stderr.strip().splitlines() or ["failed"])[-1]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def _baseline_rss_mb() -> float:
    code = "import resource, numpy; print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)"
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=5.0, help="length of the synthetic file (default 5)")
    parser.add_argument("--fps", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="best of N for ours and pybvh (bvhio: 1)")
    parser.add_argument("--bvhio-seconds", type=float, default=10.0, help="prefix bvhio is timed on")
    parser.add_argument("--libraries", default="ours,pybvh,bvhio")
    parser.add_argument("--out", type=Path, default=Path("bench/out/bvh.json"))
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--file", help=argparse.SUPPRESS)
    parser.add_argument("--positions", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(_worker(args.worker, args.file, args.positions, args.repeats)))
        return 0

    from generator.bvh import write_bvh

    libraries = [lib.strip() for lib in args.libraries.split(",") if lib.strip()]
    motion = synthetic_motion(minutes=args.minutes, fps=args.fps, seed=args.seed)
    results: dict[str, dict] = {}
    positions: dict[str, np.ndarray] = {}
    with tempfile.TemporaryDirectory() as tmp:
        full = Path(tmp) / "synthetic.bvh"
        write_bvh(motion, full)
        size_mib = full.stat().st_size / 2**20
        sk = motion.skeleton
        print(f"synthetic BVH: {sk.n_joints} joints, {motion.n_frames} frames, {args.fps:g} fps, ", end="")
        print(f"{size_mib:.1f} MiB")
        for lib in libraries:
            path, repeats = full, args.repeats
            if lib == "bvhio":
                n_short = min(motion.n_frames, max(2, round(args.bvhio_seconds * args.fps)))
                path, repeats = Path(tmp) / "prefix.bvh", 1
                write_bvh(motion.slice_frames(0, n_short), path)
            print(f"  timing {lib} on {path.name} ...", flush=True)
            out = Path(tmp) / f"{lib}.npy"
            results[lib] = res = _run_worker(lib, path, out, repeats)
            if "error" in res:
                continue
            positions[lib] = np.load(out)
            scale = motion.n_frames / res["frames"]  # 1 except for a prefix: linear in frames
            for key in ("parse_wall_s", "parse_cpu_s", "fk_wall_s", "fk_cpu_s"):
                res[key + "_full"] = res[key] * scale
            res["timed_on_frames"] = res.pop("frames")

    agreement = {}
    if "ours" in positions:
        names = list(motion.skeleton.names)
        for lib, pos in positions.items():
            if lib != "ours":
                ref = positions["ours"][: pos.shape[0], [names.index(n) for n in results[lib]["joint_names"]]]
                gap = float(np.abs(ref - pos).max())
                agreement[lib] = {
                    "frames": int(pos.shape[0]),
                    "max_abs": gap,
                    "max_rel": gap / float(np.abs(ref).max()),
                }
    for res in results.values():
        res.pop("joint_names", None)
        ours = results.get("ours", {})
        if "error" not in res and "parse_cpu_s" in ours:
            for stage in ("parse", "fk"):
                for clock in ("wall", "cpu"):
                    key = f"{stage}_{clock}_s_full"
                    res[f"ours_faster_{stage}_{clock}_x"] = res[key] / ours[key]

    header = ["library", "parse wall s", "parse CPU s", "FK wall s", "FK CPU s", "RSS MB", "ours faster by"]
    rows = []
    for lib, res in results.items():
        if "error" in res:
            rows.append([lib, f"failed: {res['error']}"])
            continue
        speed = "parse {:.1f}x/{:.1f}x, FK {:.1f}x/{:.1f}x (wall/CPU)".format(
            *(res[f"ours_faster_{stage}_{clock}_x"] for stage in ("parse", "fk") for clock in ("wall", "cpu"))
        )
        if res["timed_on_frames"] < motion.n_frames:
            speed += f"; timed on {res['timed_on_frames']} frames, scaled"
        times = [f"{res[f'{k}_s_full']:.3f}" for k in ("parse_wall", "parse_cpu", "fk_wall", "fk_cpu")]
        rows.append([lib, *times, f"{res['peak_rss_mb']:.0f}", speed])
    widths = [max(len(r[i]) for r in [header, *rows] if i < len(r)) for i in range(len(header) - 1)]
    for row in [header, *rows]:
        print(
            "  ".join(
                cell.rjust(w) if i else cell.ljust(w)
                for i, (cell, w) in enumerate(zip(row, widths, strict=False))
            ),
            *row[6:],
        )
    baseline = _baseline_rss_mb()
    print(f"times for all {motion.n_frames} frames; RSS: subprocess peak (python + numpy: {baseline:.0f} MB)")
    for lib, agr in agreement.items():
        print(
            f"positions, ours vs {lib}: max |diff| {agr['max_abs']:.2e} "
            f"(relative {agr['max_rel']:.1e}) over {agr['frames']} frames"
        )
    machine = {"python": platform.python_version(), "platform": platform.platform(), "numpy": np.__version__}
    machine.update(cpus=len(os.sched_getaffinity(0)), load_average=os.getloadavg())
    report = {
        "what": "parse and FK (all joints, all frames) of a synthetic 51-joint BVH, best of --repeats, "
        "imports excluded; *_full: scaled to all frames where timed on a prefix",
        "memory": "peak RSS (ru_maxrss) of a fresh subprocess per library (import + repeated parse and FK)",
        "machine": machine,
        "file": {
            "joints": motion.skeleton.n_joints,
            "frames": motion.n_frames,
            "fps": args.fps,
            "mib": size_mib,
        },
        "baseline_rss_mb": baseline,
        "results": results,
        "agreement_with_ours": agreement,
    }
    write_report(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
