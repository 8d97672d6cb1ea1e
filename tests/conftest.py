"""Fixtures shared by the whole suite: where the real data of ../shared lives."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SHARED_DATA = SHARED / "data"


def _shared_dir(sub: str) -> Path:
    path = SHARED_DATA / sub
    if not path.is_dir():
        pytest.skip(f"{path} is absent: the real BVH and speech files live in ../shared/data beside the checkout")
    return path


@pytest.fixture(scope="session")
def shared_bvh_dir() -> Path:
    """../shared/data/bvh: real BVH files from public datasets (see its SOURCES.md)."""
    return _shared_dir("bvh")


@pytest.fixture(scope="session")
def shared_audio_dir() -> Path:
    """../shared/data/audio: real speech recordings (CMU ARCTIC, ALSA test words)."""
    return _shared_dir("audio")
