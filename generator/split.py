"""The train / validation / held-out test split of a dataset folder, by utterance, stored in its split.json.

Made once (by the first training run, or the demo corpus) and read by every later step, so that training,
evaluation and the stimuli use the same held-out utterances. See docs/datasets.md.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from generator.dataset import DatasetError, find_recordings
from generator.files import write_text_atomic

log = logging.getLogger(__name__)

SPLIT_FILE = "split.json"


@dataclass(frozen=True)
class SplitConfig:
    """Held-out test utterances for the study first (the paper's 15), then train/val of the rest (90/10)."""

    n_test: int = 15
    val_fraction: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.n_test, int) or self.n_test < 0:
            raise DatasetError(f"SplitConfig.n_test = {self.n_test!r}: expected an integer >= 0")
        if not 0.0 <= self.val_fraction < 1.0:
            raise DatasetError(f"SplitConfig.val_fraction = {self.val_fraction!r}: expected 0 <= value < 1")
        if not isinstance(self.seed, int):
            raise DatasetError(f"SplitConfig.seed = {self.seed!r}: expected an integer")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SplitConfig:
        known = {f.name for f in fields(cls)}
        if set(data) != known:
            raise DatasetError(f"SplitConfig.from_dict: expected keys {sorted(known)}, got {sorted(data)}")
        return cls(**data)


@dataclass(frozen=True)
class Split:
    """Utterance names of each part, each tuple sorted; the three are disjoint."""

    config: SplitConfig
    test: tuple[str, ...]
    train: tuple[str, ...]
    val: tuple[str, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(sorted(self.test + self.train + self.val))

    def to_dict(self) -> dict[str, Any]:
        return {"config": self.config.to_dict(), "test": list(self.test), "train": list(self.train),
                "val": list(self.val)}  # fmt: skip


def make_split(names: list[str] | tuple[str, ...], cfg: SplitConfig) -> Split:
    """Split utterance names (never windows of them) with a seeded permutation of the sorted names.

    The first cfg.n_test of the permutation are the held-out test set; of the rest, round(val_fraction * n)
    (at least 1 when val_fraction > 0) are validation and the others train. Same names + config, same split.
    """
    counts = Counter(names)
    duplicates = sorted(n for n, c in counts.items() if c > 1)
    if duplicates:
        raise DatasetError(f"make_split: duplicate utterance names {duplicates[:5]}")
    ordered = sorted(counts)
    n_rest = len(ordered) - cfg.n_test
    n_val = 0 if cfg.val_fraction == 0 else max(1, round(cfg.val_fraction * n_rest))
    if n_rest - n_val < 1:
        raise DatasetError(
            f"make_split: {len(ordered)} utterances are too few for {cfg.n_test} test + {n_val} validation "
            f"+ at least 1 training utterance"
        )
    order = np.random.default_rng(cfg.seed).permutation(len(ordered))
    picked = [ordered[i] for i in order]
    return Split(
        config=cfg,
        test=tuple(sorted(picked[: cfg.n_test])),
        val=tuple(sorted(picked[cfg.n_test : cfg.n_test + n_val])),
        train=tuple(sorted(picked[cfg.n_test + n_val :])),
    )


def read_split_file(path: Path) -> Split:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        split = Split(
            config=SplitConfig.from_dict(data["config"]),
            test=tuple(data["test"]),
            train=tuple(data["train"]),
            val=tuple(data["val"]),
        )
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise DatasetError(f"{path}: not a readable split file: {exc}") from exc
    overlap = (
        (set(split.test) & set(split.train))
        | (set(split.test) & set(split.val))
        | (set(split.train) & set(split.val))
    )
    if overlap:
        raise DatasetError(f"{path}: utterances in more than one part: {sorted(overlap)[:5]}")
    return split


def check_split_matches(split: Split, names: list[str], path: Path) -> None:
    stored, present = set(split.names), set(names)
    if stored != present:
        gone, new = sorted(stored - present), sorted(present - stored)
        raise DatasetError(
            f"{path}: the stored split does not match the folder: {len(gone)} stored utterance(s) missing "
            f"{gone[:5]}, {len(new)} utterance(s) not in the split {new[:5]}; delete {path.name} to re-split "
            f"(the held-out test utterances may change)"
        )


def load_split(root: str | Path) -> Split:
    """The split stored in root/split.json, checked against the recordings in the folder."""
    root = Path(root)
    path = root / SPLIT_FILE
    if not path.is_file():
        raise DatasetError(f"{path}: no stored split (ensure_split creates one)")
    split = read_split_file(path)
    check_split_matches(split, [r.name for r in find_recordings(root)], path)
    return split


def ensure_split(root: str | Path, cfg: SplitConfig) -> Split:
    """The stored split of `root`, or a new one made with `cfg` and saved as root/split.json.

    A stored split made with a different config, or whose names do not match the folder, is an error: every
    step (training, evaluation, stimuli) must use the same held-out utterances.
    """
    root = Path(root)
    path = root / SPLIT_FILE
    names = [r.name for r in find_recordings(root)]
    if path.is_file():
        split = read_split_file(path)
        if split.config != cfg:
            raise DatasetError(
                f"{path}: stored split was made with {split.config}, this run asks for {cfg}; use the stored "
                f"config or delete {path.name}"
            )
        check_split_matches(split, names, path)
        return split
    split = make_split(names, cfg)
    save_split(root, split)
    log.info(
        "%s: new split, %d test / %d train / %d val", path, len(split.test), len(split.train), len(split.val)
    )
    return split


def save_split(root: str | Path, split: Split) -> Path:
    """Write `split` as root/split.json (config and names) and return the path."""
    path = Path(root) / SPLIT_FILE
    write_text_atomic(path, json.dumps(split.to_dict(), indent=2) + "\n")
    return path
