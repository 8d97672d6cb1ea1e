"""Training throughput of the gesture network in frames per second (forward, backward and Adam step): the
preset's recurrent layer against its counterpart, in one run.

    python -m bench.train [--preset paper] [--device cpu|cuda] [--batches 6] [--batch-size 8]
                          [--utterance-s 5] [--threads N] [--out bench/out/train-DEVICE.json]

Two networks of the preset's size: the preset's own, and the same network with the other recurrent layer:
torch's nn.LSTM (tanh, oneDNN on CPU, cuDNN on CUDA) for a preset using generator/lstm.py's KerasLSTM (the
paper's ReLU LSTM), or the ReLU KerasLSTM for a preset using nn.LSTM. Batches of synthetic normalised MFCC
frames and targets (51 joints, the paper's skeleton size) with utterance lengths spread over
0.6-1.0 x utterance_s, padded and masked as in generator/train.py. After one warm-up step each, the two
networks' steps alternate, so that load from other processes falls on both alike; frames/s is given by wall
time and by this process's CPU time (steadier on a shared machine), with the ratio of the two networks.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from generator.model import GestureNet, ModelConfig, frame_mask
from generator.presets import PRESETS, get_preset
from generator.runtime import choose_device, cpu_threads

N_JOINTS = 51


def counterpart(cfg: ModelConfig) -> ModelConfig:
    """The other recurrent layer at the same size: nn.LSTM for a KerasLSTM config, the ReLU one otherwise."""
    if cfg.recurrent != "lstm":
        raise SystemExit(
            f"bench.train compares LSTM layers; the preset's recurrent layer is {cfg.recurrent!r}"
        )
    if cfg.torch_lstm:
        return replace(cfg, activation="relu")
    return replace(cfg, activation="tanh", gate_activation="sigmoid", share_input_weights=False)


def describe(cfg: ModelConfig) -> str:
    if cfg.torch_lstm:
        return "torch nn.LSTM (tanh)"
    shared = ", shared input weights" if cfg.share_input_weights else ""
    return f"KerasLSTM ({cfg.activation}, {cfg.gate_activation} gates{shared})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    parser.add_argument("--device", help="cpu or cuda (default: cuda when present)")
    parser.add_argument("--batches", type=int, default=6, help="timed batches per network (default 6)")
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
    T = int(round(args.utterance_s * fps))
    lengths = torch.linspace(0.6 * T, T, batch_size).round().long().to(device)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(batch_size, T, preset.features.n_mfcc, generator=gen).to(device)
    y = torch.randn(batch_size, T, n_out, generator=gen).to(device)
    mask = frame_mask(lengths, T)
    frames = int(lengths.sum())

    configs = {"preset": preset.model, "counterpart": counterpart(preset.model)}
    models, optimizers = {}, {}
    for key, cfg in configs.items():
        torch.manual_seed(0)
        models[key] = GestureNet(
            cfg, n_mfcc=preset.features.n_mfcc, context=preset.features.context, n_out=n_out
        ).to(device)
        models[key].train()
        optimizers[key] = torch.optim.Adam(models[key].parameters(), lr=preset.train.learning_rate)

    def step(key: str) -> tuple[float, float]:
        """One training step: (wall seconds, CPU seconds of this process)."""
        wall, cpu = time.perf_counter(), time.process_time()
        pred = models[key](x, lengths)
        loss = (((pred - y) ** 2).mean(-1) * mask).sum() / mask.sum()
        optimizers[key].zero_grad(set_to_none=True)
        loss.backward()
        optimizers[key].step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        return time.perf_counter() - wall, time.process_time() - cpu

    times: dict[str, list[tuple[float, float]]] = {key: [] for key in configs}
    with cpu_threads(args.threads, device):
        for key in configs:
            step(key)  # warm-up: allocator, TorchScript's profiling runs, oneDNN / cuDNN plans
        for _ in range(args.batches):
            for key in configs:
                times[key].append(step(key))
        threads = torch.get_num_threads()

    rows: dict[str, dict[str, Any]] = {}
    for key, cfg in configs.items():
        wall = sum(t[0] for t in times[key])
        cpu = sum(t[1] for t in times[key])
        rows[key] = {
            "recurrent_layer": describe(cfg),
            "model": cfg.to_dict(),
            "seconds": wall,
            "cpu_seconds": cpu,
            "frames_per_s": frames * args.batches / wall,
            "cpu_frames_per_s": frames * args.batches / cpu,
            "audio_s_per_s": frames * args.batches / wall / fps,
        }
    relu, torch_row = (
        (rows["counterpart"], rows["preset"])
        if preset.model.torch_lstm
        else (rows["preset"], rows["counterpart"])
    )
    result = {
        "preset": preset.name,
        "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
        "torch_threads": threads,
        "batch_size": batch_size,
        "max_frames": T,
        "frames_per_batch": frames,
        "batches": args.batches,
        "preset_network": rows["preset"],
        "counterpart_network": rows["counterpart"],
        # the goal: the paper's ReLU LSTM trains at least half as fast as torch's nn.LSTM
        "keras_over_torch_wall": relu["frames_per_s"] / torch_row["frames_per_s"],
        "keras_over_torch_cpu": relu["cpu_frames_per_s"] / torch_row["cpu_frames_per_s"],
    }
    print(
        f"{preset.name} on {result['device_name']} ({threads} threads; batch {batch_size} x <= {T} frames, "
        f"{args.batches} alternating batches each)"
    )
    for row in (rows["preset"], rows["counterpart"]):
        print(
            f"  {row['recurrent_layer']:<40} {row['frames_per_s']:7.0f} frames/s wall "
            f"({row['audio_s_per_s']:.1f} s of audio per second), {row['cpu_frames_per_s']:7.0f} by CPU time"
        )
    print(
        f"  KerasLSTM / nn.LSTM: {result['keras_over_torch_wall']:.2f} by wall time, "
        f"{result['keras_over_torch_cpu']:.2f} by CPU time (goal >= 0.5)"
    )
    out = args.out or Path(f"bench/out/train-{device.type}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
