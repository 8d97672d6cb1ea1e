"""What the optimiser steps on and how far (generator/train.py, train_data.py, presets.py): training on
windows cut from the utterances with their audio context (TrainConfig.window_frames), gradient clipping that
cannot overflow (TrainConfig.grad_clip_norm), and GestureNet's with_context input."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from generator import train as train_mod
from generator.audio import FeatureConfig
from generator.democorpus import DemoConfig, write_demo_corpus
from generator.model import GestureNet, ModelConfig, ModelError, frame_mask
from generator.presets import Preset, PresetError, TargetConfig, TrainConfig
from generator.split import SplitConfig
from generator.train import clip_gradient_norm, train
from generator.train_data import TrainData, collate, windows

# a small demo corpus on the 51-joint skeleton: 20 utterances of 1.5-2 s, 15 held out, 4 to train on, 1 to
# validate
SPLIT = SplitConfig(n_test=15, val_fraction=0.2)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("windows") / "data"
    write_demo_corpus(root, DemoConfig(n=20, min_s=1.5, max_s=2.0), split_cfg=SPLIT, progress=False)
    return root


def _data(lengths: tuple[int, ...], n_mfcc: int = 3, n_out: int = 2) -> TrainData:
    g = torch.Generator().manual_seed(0)
    return TrainData(
        names=[f"u{i}" for i in range(len(lengths))],
        features=[torch.randn(n, n_mfcc, generator=g) for n in lengths],
        targets=[torch.randn(n, n_out, generator=g) for n in lengths],
        target_mean=np.zeros(n_out),
        euler_true=None,
        euler_target=None,
    )


def test_windows_cover_every_frame_once_with_the_utterances_context() -> None:
    data = _data((7, 12, 5))
    cut = windows(data, 5, context=2)
    assert cut.names == ["u0@0", "u0@5", "u1@0", "u1@5", "u1@10", "u2@0"]
    assert [len(t) for t in cut.targets] == [5, 2, 5, 5, 2, 5]  # each utterance's last window shorter
    for i, name in enumerate(data.names):
        mine = [k for k, n in enumerate(cut.names) if n.startswith(f"{name}@")]
        torch.testing.assert_close(torch.cat([cut.targets[k] for k in mine]), data.targets[i])
    # a window's features: 2 frames of the utterance's audio either side, its edge frames repeated
    u1 = data.features[1]
    torch.testing.assert_close(cut.features[3], u1[3:12])  # frames 5..9 with 3, 4 and 10, 11 around them
    torch.testing.assert_close(cut.features[2], torch.cat([u1[:1], u1[:1], u1[:7]]))
    torch.testing.assert_close(cut.features[4], torch.cat([u1[8:], u1[-1:], u1[-1:]]))
    assert cut.context == 2 and data.context == 0
    with pytest.raises(ValueError, match="window_frames must be >= 1"):
        windows(data, 0, context=2)


def test_a_window_sees_the_input_of_its_frames_in_the_whole_utterance() -> None:
    """GestureNet(with_context=True) on windows: its per-frame layers give each frame what they give it in
    the whole utterance (eval mode), across the windows' edges and at the utterance's ends."""
    torch.manual_seed(0)
    net = GestureNet(ModelConfig(hidden_units=8), n_mfcc=3, context=2, n_out=2).eval()
    data = _data((13, 6))
    cut = windows(data, 4, context=2)
    x, _, lengths = collate(cut, list(range(len(cut.names))), torch.device("cpu"))
    with torch.no_grad():
        per_window = net.frame_layers(x, lengths, frame_mask(lengths, 4), with_context=True)  # (W, 4, H)
        whole = [net.frame_layers(f[None], torch.tensor([len(f)]), torch.ones(1, len(f), dtype=torch.bool))[0]
                 for f in data.features]  # fmt: skip
        out = net(x, lengths, with_context=True)
    assert out.shape == (len(cut.names), 4, 2)
    for k, name in enumerate(cut.names):
        utt, start = name.split("@")
        n = int(lengths[k])
        torch.testing.assert_close(per_window[k, :n], whole[int(utt[1:])][int(start) : int(start) + n])
    with pytest.raises(ModelError, match=r"in \[1, 4\] \(input frames less 2 x 2 of context\)"):
        net(x, lengths + 1, with_context=True)


def _tiny(window: int | None, **train_kw) -> Preset:
    return Preset(
        "tiny-windows",
        features=FeatureConfig(hop_s=0.02, window_s=0.025, context=2),
        model=ModelConfig(hidden_units=12, activation="relu", init="keras"),
        train=TrainConfig(
            **({"epochs": 2, "batch_size": 2} | train_kw), window_frames=window, model_checkpoint="final"
        ),
        target=TargetConfig(normalise=False, unwrap=False),
        split=SPLIT,
    )


def test_training_on_windows(corpus: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """The optimiser steps on windows (more, shorter sequences: other losses than on whole utterances); the
    run records the field; validation, on whole utterances, is finite."""
    with caplog.at_level(logging.INFO, logger="generator.train"):
        run = train(corpus, _tiny(30), tmp_path / "win", progress=False)
    n_train_frames = int(caplog.text.split("utterances (")[1].split(" / ")[0])
    n_windows = int(caplog.text.split("trained as ")[1].split(" windows of <= 30 frames")[0])
    assert n_windows >= n_train_frames / 30
    whole = train(corpus, _tiny(None), tmp_path / "whole", progress=False)
    assert all(math.isfinite(h["val_loss"]) for h in run.history)
    assert [h["train_loss"] for h in run.history] != [h["train_loss"] for h in whole.history]
    ckpt = torch.load(run.final_path, weights_only=True)
    assert Preset.from_dict(ckpt["preset"]).train.window_frames == 30
    assert TrainConfig().window_frames is None  # whole utterances unless a preset says otherwise


@pytest.mark.parametrize("bad", [0, -3, True, 2.5, "100"])
def test_bad_window_frames_are_refused(bad: object) -> None:
    with pytest.raises(PresetError, match="window_frames must be a whole number >= 1 or None"):
        TrainConfig(window_frames=bad)  # type: ignore[arg-type]


def _params(*grads: torch.Tensor) -> list[torch.nn.Parameter]:
    params = []
    for g in grads:
        p = torch.nn.Parameter(torch.zeros_like(g))
        p.grad = g.clone()
        params.append(p)
    return params


def test_gradient_clipping_cannot_overflow() -> None:
    """Gradients whose squares overflow float32 are scaled to the norm asked for, in their own direction
    (torch.nn.utils.clip_grad_norm_ computes an infinite norm for them and zeroes them)."""
    huge = torch.tensor([3e30, -4e30], dtype=torch.float32)
    params = _params(huge, torch.tensor([[0.0, 1e25]]))
    norm = clip_gradient_norm(params, 1.0)
    assert norm == pytest.approx(5e30, rel=1e-6)
    torch.testing.assert_close(params[0].grad, torch.tensor([0.6, -0.8]), rtol=1e-6, atol=0)
    assert params[1].grad[0, 1].item() == pytest.approx(2e-6, rel=1e-5)
    assert torch.linalg.vector_norm(torch.cat([p.grad.ravel() for p in params])).item() == pytest.approx(1.0)
    # a finite norm: torch's clipping, as before
    moderate = _params(torch.tensor([3.0, 4.0]))
    assert clip_gradient_norm(moderate, 1.0) == pytest.approx(5.0)
    assert moderate[0].grad.tolist() == pytest.approx([0.6, 0.8], rel=1e-5)
    # within the norm: untouched
    small = _params(torch.tensor([0.3, 0.4]))
    assert clip_gradient_norm(small, 1.0) == pytest.approx(0.5)
    assert small[0].grad.tolist() == pytest.approx([0.3, 0.4])
    # a gradient that is itself infinite cannot be clipped: it is left as it is and its norm reported
    broken = _params(torch.tensor([1.0, math.inf]))
    assert clip_gradient_norm(broken, 1.0) == math.inf and broken[0].grad[1].item() == math.inf


def test_training_with_clipping_uses_the_safe_clip(corpus: Path, tmp_path: Path, monkeypatch) -> None:
    seen: list[float] = []
    real = train_mod.clip_gradient_norm

    def spy(params, max_norm: float) -> float:
        seen.append(max_norm)
        return real(params, max_norm)

    monkeypatch.setattr(train_mod, "clip_gradient_norm", spy)
    train(corpus, _tiny(None, grad_clip_norm=0.5, epochs=1), tmp_path / "run", progress=False)
    assert seen and set(seen) == {0.5}
