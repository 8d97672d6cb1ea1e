"""Training throughput of the gesture network in frames per second: forward, backward and Adam step.

    python -m bench.train [--preset paper] [--device cpu|cuda] [--batches 6] [--batch-size 8]
                          [--utterance-s 5] [--threads N] [--out bench/out/train-DEVICE.json]

Batches of synthetic normalised MFCC frames and targets (51 joints, the paper's skeleton size) with
utterance lengths spread over 0.6-1.0 x utterance_s, padded and masked as in generator/train.py; the first
batch is a warm-up and not timed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from generator.model import GestureNet, frame_mask
from generator.presets import PRESETS, get_preset
from generator.runtime import choose_device, cpu_threads

N_JOINTS = 51


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    parser.add_argument("--device", help="cpu or cuda (default: cuda when present)")
    parser.add_argument("--batches", type=int, default=6, help="timed batches (default 6)")
    parser.add_argument("--batch-size", type=int, help="utterances per batch (default: the preset's)")
    parser.add_argument("--utterance-s", type=float, default=5.0, help="longest utterance, seconds")
    parser.add_argument("--threads", type=int, help="torch threads on CPU (default 1, as training uses)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    preset = get_preset(args.preset)
    device = choose_device(args.device)
    batch_size = args.batch_size or preset.train.batch_size
    fps = preset.features.fps
    n_out = N_JOINTS * preset.target.width
    torch.manual_seed(0)
    model = GestureNet(
        preset.model, n_mfcc=preset.features.n_mfcc, context=preset.features.context, n_out=n_out
    )
    model.to(device).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=preset.train.learning_rate)
    T = int(round(args.utterance_s * fps))
    lengths = torch.linspace(0.6 * T, T, batch_size).round().long().to(device)
    x = torch.randn(batch_size, T, preset.features.n_mfcc, device=device)
    y = torch.randn(batch_size, T, n_out, device=device)
    mask = frame_mask(lengths, T)
    frames = int(lengths.sum())

    def step() -> None:
        pred = model(x, lengths)
        loss = (((pred - y) ** 2).mean(-1) * mask).sum() / mask.sum()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    with cpu_threads(args.threads, device):
        step()  # warm-up: allocator, cuDNN / MKL plans
        if device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        for _ in range(args.batches):
            step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        elapsed = time.perf_counter() - t0
        threads = torch.get_num_threads()
    result = {
        "preset": preset.name,
        "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
        "torch_threads": threads,
        "batch_size": batch_size,
        "max_frames": T,
        "frames_per_batch": frames,
        "batches": args.batches,
        "seconds": elapsed,
        "frames_per_s": frames * args.batches / elapsed,
        "audio_s_per_s": frames * args.batches / elapsed / fps,
    }
    print(
        f"{preset.name} on {result['device_name']} ({threads} threads): "
        f"{result['frames_per_s']:.0f} frames/s "
        f"({result['audio_s_per_s']:.1f} s of audio per second; batch {batch_size} x <= {T} frames, "
        f"{args.batches} batches in {elapsed:.2f} s)"
    )
    out = args.out or Path(f"bench/out/train-{device.type}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
