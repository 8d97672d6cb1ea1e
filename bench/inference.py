"""Inference cost of `generate`: compute seconds per second of audio, the paper's network, untrained weights.

    python -m bench.inference [--seconds 60] [--long-minutes 10] [--device cpu] [--preset paper-clipped]
                              [--counterpart] [--out bench/out/inference.json]

Each measurement runs in a fresh child process (interpreter start and imports excluded from the timing) on
synthetic demo-corpus speech: features + network + decoding/post-processing + BVH writing, timed separately
and in total. Beside it the child's resident memory: after imports, the speech and a warm-up
(`rss_before_mb`), the peak (ru_maxrss) that generate and write_bvh reach (`peak_rss_mb`, measured before the
stages are timed alone), and `added_peak_mb`, the peak less the memory held before: what inference adds to
the process it runs in. Beside the runs, what a fresh interpreter holds after each import the child needs
(`import_baseline`). The speech is synthesised in pieces of at most
SPEECH_PIECE_S (the synthesiser's own buffers for 10 minutes in one go would be the peak otherwise).
`--counterpart` adds a row for the same network with the other recurrent layer (torch's nn.LSTM for the
paper's ReLU LSTM; bench/train.py's `counterpart`) on the short audio.

Resident memory is given two ways. `peak_rss_mb` (ru_maxrss) counts every page the process touched,
including the libraries' code mapped from their files (torch, numba's LLVM), which the kernel shares between
processes and can drop and re-read; `peak_private_mb` is the largest RssAnon (/proc/self/status: the
process's own heap and arrays) seen by a thread sampling it every millisecond during the first repeat, and
`file_backed_mb` the RssFile at the end. The default preset is `paper-clipped`: the untrained `paper`
network (the plain ReLU LSTM) overflows to NaN after about 80 s of speech, which inference rejects, and the
two cells cost the same (one clamp per step).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import resource
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bench.train import counterpart, describe
from generator import audio as audio_mod
from generator.bvh import write_bvh
from generator.checkpoint import load_checkpoint, untrained_checkpoint
from generator.democorpus import DemoConfig, demo_skeleton, synthesize
from generator.infer import POSTPROCESS, generate_motion, predict
from generator.presets import PRESETS, get_preset

TARGET_S_PER_S = 0.02  # issue 3: inference <= 0.02 s of compute per second of audio on the 2-core machine
SPEECH_PIECE_S = 30.0


def _rss_mb() -> float:
    """This process's resident memory now (Linux /proc), MB."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _status_mb(field: str) -> float:
    """A memory line of /proc/self/status (RssAnon, RssFile), MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise RuntimeError(f"/proc/self/status has no {field} line")


@contextlib.contextmanager
def _private_peak(result: dict[str, float], interval_s: float = 0.001) -> Iterator[None]:
    """Sample RssAnon every `interval_s` while the block runs; its largest value lands in result["peak"]."""
    done = threading.Event()
    result["peak"] = _status_mb("RssAnon")

    def sample() -> None:
        while not done.wait(interval_s):
            result["peak"] = max(result["peak"], _status_mb("RssAnon"))

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
        result["peak"] = max(result["peak"], _status_mb("RssAnon"))


def _speech(seconds: float, cfg: DemoConfig) -> np.ndarray:
    """Demo-corpus speech of `seconds`, synthesised SPEECH_PIECE_S at a time and joined: (n,) at cfg.sr."""
    rng = np.random.default_rng(0)
    pieces, left = [], seconds
    while left > 1e-9:
        piece = min(SPEECH_PIECE_S, left)
        if left - piece < 2.0:  # the synthesiser's shortest utterance is 1.5 s: no tiny last piece
            piece = left
        pieces.append(synthesize(round(piece, 6), cfg=cfg, rng=rng)[0])
        left -= piece
    return np.concatenate(pieces)


def _measure(
    seconds: float, device: str, postprocess: str, repeats: int, preset_name: str, other_layer: bool
) -> dict[str, Any]:
    preset = get_preset(preset_name)
    if other_layer:
        preset = replace(preset, name=f"{preset.name} (counterpart)", model=counterpart(preset.model))
    skeleton = demo_skeleton()
    cfg = DemoConfig()
    speech = _speech(seconds, cfg)  # (n,) at 16 kHz
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / "untrained.pt"
        state = untrained_checkpoint(preset, skeleton, seed=0)
        # z-score the input as a trained model would (raw MFCCs of ~-300 saturate the untrained gates)
        features = audio_mod.mfcc(speech[: int(SPEECH_PIECE_S * cfg.sr)], preset.features)
        state["normaliser"]["input_mean"] = torch.as_tensor(features.mean(axis=0))
        state["normaliser"]["input_std"] = torch.as_tensor(features.std(axis=0))
        torch.save(state, ckpt)
        gen = load_checkpoint(ckpt, device=device)
        generate_motion(
            gen, speech[: 16000 * 2], sr=cfg.sr, postprocess=postprocess
        )  # warm-up (librosa, MKL, TorchScript's profiling runs)
        del features
        rss_before, private_before = _rss_mb(), _status_mb("RssAnon")
        private: dict[str, float] = {}
        stages: dict[str, list[float]] = {
            "features": [],
            "network": [],
            "generate_total": [],
            "write_bvh": [],
            "cpu_total": [],
        }
        peak_generate = 0.0
        for repeat in range(repeats):
            # generate + write_bvh first, so that their peaks are theirs; the sampler runs during the first
            # repeat only (its thread's CPU time then counts in cpu_total); timings: the best of all repeats
            with _private_peak(private) if repeat == 0 else contextlib.nullcontext():
                t2, cpu = time.perf_counter(), time.process_time()
                motion = generate_motion(gen, speech, sr=cfg.sr, postprocess=postprocess)
                t3 = time.perf_counter()
                write_bvh(motion, Path(tmp) / "out.bvh")
                t4 = time.perf_counter()
            stages["cpu_total"].append(time.process_time() - cpu)
            if repeat == 0:
                peak_generate = _peak_mb()
            n_frames = motion.n_frames
            del motion  # a repeat's arrays must not add to the next one's peak
            # the stages alone: the features, and the network over every frame
            t0 = time.perf_counter()
            features = audio_mod.mfcc(speech, preset.features)
            t1 = time.perf_counter()
            predict(gen, features)
            t5 = time.perf_counter()
            del features
            stages["features"].append(t1 - t0)
            stages["network"].append(t5 - t1)
            stages["generate_total"].append(t3 - t2)
            stages["write_bvh"].append(t4 - t3)
    best = {k: min(v) for k, v in stages.items()}
    total = best["generate_total"] + best["write_bvh"]
    return {
        "preset": preset.name,
        "recurrent_layer": describe(preset.model),
        "audio_s": seconds,
        "frames": n_frames,
        "postprocess": postprocess,
        "device": device,
        "torch_threads": torch.get_num_threads(),
        **{f"{k}_s": v for k, v in best.items()},
        "total_s": total,
        "s_per_audio_s": total / seconds,
        # this process's CPU time for the same work: steadier than wall time on a shared machine
        "cpu_s_per_audio_s": best["cpu_total"] / seconds,
        "rss_before_mb": rss_before,
        # ru_maxrss after the first generate + write_bvh (it only grows); what they add to the process
        "peak_rss_mb": peak_generate,
        "added_peak_mb": peak_generate - rss_before,
        # the process's own memory (RssAnon) before, at its sampled peak during generate + write_bvh, and
        # the library code and other file pages resident at the end (RssFile)
        "private_before_mb": private_before,
        "peak_private_mb": private["peak"],
        "added_private_mb": private["peak"] - private_before,
        "file_backed_mb": _status_mb("RssFile"),
    }


# What the process holds before any audio, import by import: (label, statement), each stage adding to the last
IMPORT_STAGES = (
    ("python", "pass"),
    ("numpy, scipy.signal", "import numpy, scipy.signal"),
    ("torch", "import torch"),
    ("librosa (its submodules load on first use)", "import librosa, librosa.feature"),
    ("generator (infer, checkpoint)", "import generator.infer, generator.checkpoint"),
    (
        "librosa's first MFCC (numba compiles its kernels)",
        "import numpy as np, generator.audio as a; a.mfcc(np.zeros(16000, np.float32), a.FeatureConfig())",
    ),
    (
        "the paper network, first prediction (TorchScript compiles the loops)",
        "from generator.model import GestureNet; from generator.presets import get_preset\n"
        "p = get_preset('paper'); torch.set_num_threads(1)\n"
        "net = GestureNet(p.model, n_mfcc=26, context=p.features.context, n_out=153).eval()\n"
        "with torch.inference_mode(): net(torch.zeros(1, 200, 26))",
    ),
)


def _import_baseline() -> list[dict[str, Any]]:
    """Resident memory of a fresh interpreter after each of IMPORT_STAGES, in one child process."""
    program = "\n".join(
        ["import json, resource", "def rss():", "    with open('/proc/self/statm') as f:",
         "        return int(f.read().split()[1]) * resource.getpagesize() / 2**20", "rows = []"]
        + [f"{stmt}\nrows.append([{label!r}, rss()])" for label, stmt in IMPORT_STAGES]
        + ["print(json.dumps(rows))"]
    )  # fmt: skip
    done = subprocess.run([sys.executable, "-c", program], check=True, capture_output=True, text=True)
    rows = json.loads(done.stdout.strip().splitlines()[-1])
    return [
        {"stage": label, "rss_mb": mb, "added_mb": mb - (rows[i - 1][1] if i else 0.0)}
        for i, (label, mb) in enumerate(rows)
    ]


def _child(
    seconds: float, device: str, postprocess: str, repeats: int, preset: str, other_layer: bool = False
) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "bench.inference", "--child", str(seconds), "--device", device]
    cmd += ["--postprocess", postprocess, "--repeats", str(repeats), "--preset", preset]
    cmd += ["--child-counterpart"] if other_layer else []
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--long-minutes", type=float, default=10.0, help="0 skips the long-audio run")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--postprocess", default="paper", choices=POSTPROCESS)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--preset", default="paper-clipped", choices=sorted(PRESETS))
    parser.add_argument("--out", type=Path, default=Path("bench/out/inference.json"))
    parser.add_argument("--counterpart", action="store_true", help="add the other recurrent layer's row")
    parser.add_argument("--child", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--child-counterpart", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        row = _measure(
            args.child, args.device, args.postprocess, args.repeats, args.preset, args.child_counterpart
        )
        print(json.dumps(row))
        return 0
    imports = _import_baseline()
    rows = [_child(args.seconds, args.device, args.postprocess, args.repeats, args.preset)]
    if args.long_minutes > 0:
        rows.append(_child(60 * args.long_minutes, args.device, args.postprocess, args.repeats, args.preset))
    if args.counterpart:
        rows.append(_child(args.seconds, args.device, args.postprocess, args.repeats, args.preset, True))
    print(f"preset {args.preset} on {args.device}")
    print(
        f"{'audio':>8} {'features':>9} {'network':>8} {'generate':>9} {'bvh':>6} {'total':>7} {'s/s':>7}"
        f" {'CPU s/s':>8} {'MB before':>10} {'peak MB':>8} {'added MB':>9} {'private':>8} {'files':>6}"
        "  recurrent layer"
    )
    for r in rows:
        print(
            f"{r['audio_s']:7.0f}s {r['features_s']:8.3f}s {r['network_s']:7.3f}s "
            f"{r['generate_total_s']:8.3f}s {r['write_bvh_s']:5.2f}s {r['total_s']:6.2f}s "
            f"{r['s_per_audio_s']:7.4f} {r['cpu_s_per_audio_s']:8.4f} {r['rss_before_mb']:10.0f} "
            f"{r['peak_rss_mb']:8.0f} {r['added_peak_mb']:9.0f} {r['peak_private_mb']:8.0f} "
            f"{r['file_backed_mb']:6.0f}  {r['recurrent_layer']}"
        )
    print(
        "MB before: after imports, checkpoint, speech and a warm-up; added MB: the run's peak less that; "
        "private: the peak of the process's own memory (RssAnon), files: library code and other file pages. "
        "A fresh interpreter holds, import by import: "
        + ", ".join(f"{i['stage']} +{i['added_mb']:.0f}" for i in imports)
        + f" = {imports[-1]['rss_mb']:.0f} MB"
    )
    verdict = "meets" if rows[0]["s_per_audio_s"] <= TARGET_S_PER_S else "misses"
    print(
        f"{args.seconds:g} s of audio: {rows[0]['s_per_audio_s']:.4f} s per second, {verdict} the target "
        f"{TARGET_S_PER_S} (generate = features + network + decoding + {args.postprocess} post-processing)"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"runs": rows, "import_baseline": imports}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
