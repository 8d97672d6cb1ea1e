"""File helpers every stage shares: the sha256 of a file, and writes that never leave a half-written file or
folder behind (a crash or Ctrl-C leaves the old version or none, never a mixture)."""

from __future__ import annotations

import hashlib
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def sha256_file(path: str | os.PathLike[str]) -> str:
    """The sha256 of a file's bytes, as 64 lowercase hex digits."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside `path` (same folder, same suffix) for the block to write; moved onto `path`
    when the block ends without an error, deleted when it raises (KeyboardInterrupt included)."""
    target = Path(path)
    # the suffix is kept because some writers append their own (np.savez adds .npz to other names)
    tmp = target.with_name(f".{target.stem}.tmp{os.getpid()}{target.suffix}")
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 text (LF line ends) to `path` through atomic_path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8", newline="\n")


def replace_folder(new: Path, folder: Path) -> None:
    """Put the complete folder `new` (on folder's file system) in `folder`'s place. A folder already there is
    moved aside first and deleted after, so a failure part-way never leaves a mixture of the two."""
    aside = None
    if folder.exists():
        aside = folder.with_name(f".{folder.name}.old-{os.getpid()}")
        os.replace(folder, aside)
    os.replace(new, folder)
    if aside is not None:
        shutil.rmtree(aside)
