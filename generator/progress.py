"""Progress bars on long work (tqdm), drawn only on a terminal: a log file, CI or a piped `make demo` gets
none of their redraw lines, only the log lines the commands write (generator/cli.py sets logging up)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def progress_bar(iterable: Iterable[T], *, enabled: bool = True, **options) -> Iterable[T]:
    """`iterable` with a tqdm bar on stderr when `enabled` and stderr is a terminal (tqdm's disable=None)."""
    return tqdm(iterable, disable=None if enabled else True, **options)
