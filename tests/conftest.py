"""Fixtures shared by the whole suite: where the real data of ../shared lives, and the generator's demo
corpus, tiny checkpoints and stimulus sets."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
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


def _tiny_run(corpus: Path, root: Path, preset_name: str) -> Path:
    """A checkpoint of `preset_name` with 16 units trained for one epoch on 3 of the corpus's training
    utterances (a full epoch costs minutes on these CPUs; a stimulus condition only needs a working model).
    It records the corpus's own test set."""
    from generator.presets import get_preset
    from generator.split import Split, load_split
    from generator.train import train

    split = load_split(corpus)
    few = Split(config=split.config, test=split.test, train=split.train[:3], val=split.val[:1])
    small = _link_dataset(corpus, root / f"small-{preset_name}", few)
    base = get_preset(preset_name)
    name = f"tiny-{preset_name}".removesuffix("-demo")  # tiny-demo is "tiny"
    preset = replace(base, name=name, model=replace(base.model, hidden_units=16),
                     train=replace(base.train, epochs=1))  # fmt: skip
    return train(small, preset, root / f"run-{preset_name}", seed=0, progress=False).best_path


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory) -> tuple[Path, Path]:
    """The demo corpus and a valid checkpoint on its skeleton: the demo preset (a BiLSTM), made tiny."""
    from generator.democorpus import write_demo_corpus

    root = tmp_path_factory.mktemp("demo")
    corpus = root / "corpus"
    write_demo_corpus(corpus, progress=False)
    return corpus, _tiny_run(corpus, root, "demo")


@pytest.fixture(scope="session")
def stimulus_set(demo_run, tmp_path_factory) -> tuple[Path, dict]:
    """The 15 x 3 stimuli and manifest of the demo corpus with `demo_run`'s checkpoint (tests copy the folder
    before they change anything in it)."""
    from generator.stimuli import StimuliConfig, make_stimuli

    corpus, checkpoint = demo_run
    out = tmp_path_factory.mktemp("stimuli") / "set"
    manifest = make_stimuli(corpus, checkpoint, out, StimuliConfig(study_id="demo-test"), progress=False)
    return out, manifest


def write_other_system(corpus: Path, out: Path, names, *, fps: float = 20.0) -> Path:
    """Another system's output as such a system might write it: for each name, out/NAME.bvh holding the
    corpus's recording of it resampled to `fps`, on the same skeleton written with other channels (every
    rotation in XYZ order, the root's rotation channels before its position channels, 6 decimals)."""
    from generator.bvh import Motion, Skeleton, read_bvh, write_bvh
    from generator.rotations import euler_to_matrix_joints, matrix_to_euler_joints, resample_motion

    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        motion = resample_motion(read_bvh(corpus / "motion" / f"{name}.bvh"), fps)
        sk = motion.skeleton
        rotation, position = ("Xrotation", "Yrotation", "Zrotation"), ("Xposition", "Yposition", "Zposition")
        channels = tuple(rotation + (position if j == 0 else ()) for j in range(sk.n_joints))
        xyz = Skeleton(sk.names, sk.parents, sk.offsets, channels, sk.end_sites)
        matrices = euler_to_matrix_joints(motion.rotations_deg(), list(sk.rotation_orders))
        euler = matrix_to_euler_joints(matrices, ["XYZ"] * sk.n_joints)  # (F, J, 3)
        columns = [euler[:, 0], motion.positions()[:, 0], *(euler[:, j] for j in range(1, sk.n_joints))]
        write_bvh(Motion(xyz, motion.frame_time_s, np.concatenate(columns, axis=1)), out / f"{name}.bvh",
                  precision=6)  # fmt: skip
    return out


@pytest.fixture(scope="session")
def other_system_writer():
    """`write_other_system(corpus, out, names, fps=20.0)`: a folder of another system's BVH files."""
    return write_other_system


@pytest.fixture(scope="session")
def systems_stimulus_set(demo_run, tmp_path_factory) -> tuple[Path, dict]:
    """5 utterances x 6 conditions of the demo corpus: the paper's three, `rnn` (a tiny simple-RNN
    checkpoint, --extra), `untrained` (--untrained) and `other` (another system's files at 20 fps in other
    channels, --system; write_other_system)."""
    from generator.split import load_split
    from generator.stimuli import ExtraCondition, StimuliConfig, make_stimuli

    corpus, checkpoint = demo_run
    root = tmp_path_factory.mktemp("systems")
    rnn = _tiny_run(corpus, root, "demo-rnn")
    other = write_other_system(corpus, root / "other", load_split(corpus).test)
    extras = [
        ExtraCondition("rnn", "checkpoint", rnn),
        ExtraCondition("untrained", "untrained"),
        ExtraCondition("other", "files", other),
    ]
    cfg = StimuliConfig(study_id="demo-systems", n_utterances=5)
    manifest = make_stimuli(corpus, checkpoint, root / "set", cfg, extras=extras, progress=False)
    return root / "set", manifest


@pytest.fixture
def interrupted_evaluation(monkeypatch) -> SimpleNamespace:
    """Ctrl-C during `train`'s second evaluation (epoch 2's validation), the first running as usual;
    `.undo()` gives `train` its own evaluation back (for a resumed run)."""
    from generator import train as train_mod

    real = train_mod._evaluate
    calls = {"n": 0}

    def interrupt(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(train_mod, "_evaluate", interrupt)
    return SimpleNamespace(undo=lambda: monkeypatch.setattr(train_mod, "_evaluate", real))
