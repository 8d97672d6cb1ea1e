"""Where and how torch runs: the device, the seeds, CPU threads and deterministic kernels.

Shared by training (generator/train.py), inference (generator/infer.py) and the benchmarks in bench/.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

import torch

from generator.errors import InputError


class DeviceError(InputError):
    """A device that was asked for but is not there."""


def choose_device(device: str | torch.device | None) -> torch.device:
    """The torch device to run on: `device` as given, or CUDA when present and the CPU otherwise."""
    if device is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise DeviceError("--device cuda asked for, but torch sees no CUDA device")
    return device


def prepare_deterministic_cuda(device: torch.device) -> None:
    """Ask cuBLAS for its deterministic workspace; read when cuBLAS starts, so call before the first CUDA
    matrix product."""
    if device.type == "cuda":
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")


def seed_everything(seed: int) -> torch.Generator:
    """The one place seeds are set: torch's global RNG (weights, dropout) and the batch-order generator."""
    torch.manual_seed(seed)
    shuffle = torch.Generator()
    shuffle.manual_seed(seed)
    return shuffle


@contextmanager
def cpu_threads(n: int | None, device: torch.device) -> Iterator[None]:
    """torch's intra-op threads for a block on CPU: one by default, restored afterwards.

    The recurrent layer runs step by step on small matrices (batch x 256); splitting those across threads
    costs a synchronisation per step that outweighs the work, and on a loaded machine (more runnable
    processes than cores) it made the same epoch 7-20x slower than one thread.
    """
    previous = torch.get_num_threads()
    if device.type == "cpu":
        torch.set_num_threads(1 if n is None else n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@contextmanager
def deterministic_algorithms() -> Iterator[None]:
    """torch's deterministic kernels for a block (a warning, not an error, where an op has none)."""
    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(previous)
