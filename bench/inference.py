"""Inference cost of `generate`: seconds of compute per second of audio, paper preset, untrained weights.

    python -m bench.inference [--seconds 60] [--long-minutes 10] [--device cpu]
                              [--out bench/out/inference.json]

Each measurement runs in a fresh child process (interpreter start and imports excluded from the timing) on
synthetic demo-corpus speech: features + network + decoding/post-processing + BVH writing, timed separately
and in total; the child's peak resident memory (ru_maxrss) is reported beside it.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from generator import audio as audio_mod
from generator.bvh import write_bvh
from generator.checkpoint import load_checkpoint, untrained_checkpoint
from generator.democorpus import DemoConfig, demo_skeleton, synthesize
from generator.infer import POSTPROCESS, generate_motion, predict
from generator.presets import get_preset

TARGET_S_PER_S = 0.02  # issue 3: inference <= 0.02 s of compute per second of audio on the 2-core machine


def _measure(seconds: float, device: str, postprocess: str, repeats: int) -> dict[str, float]:
    preset = get_preset("paper")
    skeleton = demo_skeleton()
    cfg = DemoConfig()
    speech, _ = synthesize(seconds, cfg=cfg, rng=np.random.default_rng(0))  # (n,) at 16 kHz
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / "untrained.pt"
        state = untrained_checkpoint(preset, skeleton, seed=0)
        # z-score the input as a trained model would (raw MFCCs of ~-300 saturate the untrained gates)
        features = audio_mod.mfcc(speech, preset.features)
        state["normaliser"]["input_mean"] = torch.as_tensor(features.mean(axis=0))
        state["normaliser"]["input_std"] = torch.as_tensor(features.std(axis=0))
        torch.save(state, ckpt)
        gen = load_checkpoint(ckpt, device=device)
        generate_motion(
            gen, speech[: 16000 * 2], sr=cfg.sr, postprocess=postprocess
        )  # warm-up (librosa, MKL)
        stages: dict[str, list[float]] = {
            "features": [],
            "network": [],
            "generate_total": [],
            "write_bvh": [],
        }
        for _ in range(repeats):
            t0 = time.perf_counter()
            features = audio_mod.mfcc(speech, preset.features)
            t1 = time.perf_counter()
            predict(gen, features)
            t2 = time.perf_counter()
            motion = generate_motion(gen, speech, sr=cfg.sr, postprocess=postprocess)
            t3 = time.perf_counter()
            write_bvh(motion, Path(tmp) / "out.bvh")
            t4 = time.perf_counter()
            stages["features"].append(t1 - t0)
            stages["network"].append(t2 - t1)
            stages["generate_total"].append(t3 - t2)
            stages["write_bvh"].append(t4 - t3)
    best = {k: min(v) for k, v in stages.items()}
    total = best["generate_total"] + best["write_bvh"]
    return {
        "audio_s": seconds,
        "frames": motion.n_frames,
        "postprocess": postprocess,
        "device": device,
        "torch_threads": torch.get_num_threads(),
        **{f"{k}_s": v for k, v in best.items()},
        "total_s": total,
        "s_per_audio_s": total / seconds,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _child(seconds: float, device: str, postprocess: str, repeats: int) -> dict[str, float]:
    cmd = [sys.executable, "-m", "bench.inference", "--child", str(seconds), "--device", device]
    cmd += ["--postprocess", postprocess, "--repeats", str(repeats)]
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--long-minutes", type=float, default=10.0, help="0 skips the long-audio run")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--postprocess", default="paper", choices=POSTPROCESS)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("bench/out/inference.json"))
    parser.add_argument("--child", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        print(json.dumps(_measure(args.child, args.device, args.postprocess, args.repeats)))
        return 0
    rows = [_child(args.seconds, args.device, args.postprocess, args.repeats)]
    if args.long_minutes > 0:
        rows.append(_child(60 * args.long_minutes, args.device, args.postprocess, 1))
    print(
        f"{'audio':>8} {'features':>9} {'network':>8} {'generate':>9} {'bvh':>6} {'total':>7} {'s/s':>7}"
        f" {'peak MB':>8}"
    )
    for r in rows:
        print(
            f"{r['audio_s']:7.0f}s {r['features_s']:8.3f}s {r['network_s']:7.3f}s "
            f"{r['generate_total_s']:8.3f}s "
            f"{r['write_bvh_s']:5.2f}s {r['total_s']:6.2f}s {r['s_per_audio_s']:7.4f} {r['peak_rss_mb']:8.0f}"
        )
    verdict = "meets" if rows[0]["s_per_audio_s"] <= TARGET_S_PER_S else "misses"
    print(
        f"{args.seconds:g} s of audio: {rows[0]['s_per_audio_s']:.4f} s per second, {verdict} the target "
        f"{TARGET_S_PER_S} (generate = features + network + decoding + {args.postprocess} post-processing)"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
