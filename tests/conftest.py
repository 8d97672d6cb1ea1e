"""Fixtures shared by the whole suite: where the real data of ../shared lives."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SHARED_DATA = SHARED / "data"


def _shared_dir(sub: str) -> Path:
    path = SHARED_DATA / sub
    if not path.is_dir():
        pytest.skip(
            f"{path} is absent: the real BVH and speech files live in ../shared/data beside the checkout"
        )
    return path


@pytest.fixture(scope="session")
def shared_bvh_dir() -> Path:
    """../shared/data/bvh: real BVH files from public datasets (see its SOURCES.md)."""
    return _shared_dir("bvh")


@pytest.fixture(scope="session")
def shared_audio_dir() -> Path:
    """../shared/data/audio: real speech recordings (CMU ARCTIC, ALSA test words)."""
    return _shared_dir("audio")


# ----------------------------------- the demo corpus, a tiny checkpoint and its stimuli (generator tests)


# The generator is imported inside these fixtures, not at the top: the study and analysis tests, which share
# this file, then run without loading torch and librosa.


def _link_dataset(src: Path, dst: Path, split) -> Path:
    """A dataset folder of symlinks to src's files, with its own split.json (only names in the split)."""
    from generator.split import save_split

    for sub, ext in (("speech", "wav"), ("motion", "bvh")):
        (dst / sub).mkdir(parents=True)
        for name in (*split.test, *split.train, *split.val):
            (dst / sub / f"{name}.{ext}").symlink_to(src / sub / f"{name}.{ext}")
    save_split(dst, split)
    return dst


@pytest.fixture(scope="session")
def link_dataset():
    """`link_dataset(src, dst, split)`: a dataset folder of symlinks to src's files with its own split."""
    return _link_dataset


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory) -> tuple[Path, Path]:
    """The demo corpus and a valid checkpoint on its skeleton: the demo preset with 16 units trained for one
    epoch on 3 of the corpus's training utterances (a full epoch costs minutes on these CPUs; the predicted
    condition only needs a working model). The checkpoint records the corpus's own test set."""
    from generator.democorpus import write_demo_corpus
    from generator.presets import get_preset
    from generator.split import Split, load_split
    from generator.train import train

    root = tmp_path_factory.mktemp("demo")
    corpus = root / "corpus"
    write_demo_corpus(corpus, progress=False)
    split = load_split(corpus)
    few = Split(config=split.config, test=split.test, train=split.train[:3], val=split.val[:1])
    small = _link_dataset(corpus, root / "small", few)
    base = get_preset("demo")
    preset = replace(base, name="tiny", model=replace(base.model, hidden_units=16),
                     train=replace(base.train, epochs=1))  # fmt: skip
    result = train(small, preset, root / "run", seed=0, progress=False)
    return corpus, result.best_path


@pytest.fixture(scope="session")
def stimulus_set(demo_run, tmp_path_factory) -> tuple[Path, dict]:
    """The 15 x 3 stimuli and manifest of the demo corpus with `demo_run`'s checkpoint (tests copy the folder
    before they change anything in it)."""
    from generator.stimuli import StimuliConfig, make_stimuli

    corpus, checkpoint = demo_run
    out = tmp_path_factory.mktemp("stimuli") / "set"
    manifest = make_stimuli(corpus, checkpoint, out, StimuliConfig(study_id="demo-test"), progress=False)
    return out, manifest
