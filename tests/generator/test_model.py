"""The network of generator/model.py: shapes, the summed BiLSTM, context stacking, masking of padding."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from generator import audio
from generator.model import (
    GestureNet,
    MaskedBatchNorm,
    ModelConfig,
    ModelError,
    frame_mask,
    reverse_within_length,
    stack_context,
)


@pytest.fixture(autouse=True)
def _one_thread():
    """One torch thread, as training and inference use on CPU (train.cpu_threads)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def _net(seed: int = 0, **cfg) -> GestureNet:
    torch.manual_seed(seed)
    cfg = {"hidden_units": 16, "dropout": 0.0} | cfg
    return GestureNet(ModelConfig(**cfg), n_mfcc=5, context=3, n_out=9)


def _batch(seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(3, 40, 5, generator=g)
    lengths = torch.tensor([40, 23, 9])
    return x, lengths


@pytest.mark.parametrize(
    ("recurrent", "bidirectional", "activation"),
    [
        ("lstm", True, "tanh"),
        ("lstm", False, "tanh"),
        ("lstm", True, "relu"),  # the paper's cell: generator/lstm.py's KerasLSTM
        ("lstm", False, "relu"),
        ("rnn", False, "tanh"),
        ("rnn", True, "tanh"),
    ],
)
def test_output_shape_and_zero_padding(recurrent: str, bidirectional: bool, activation: str) -> None:
    net = _net(recurrent=recurrent, bidirectional=bidirectional, activation=activation)
    x, lengths = _batch()
    y = net(x, lengths)
    assert y.shape == (3, 40, 9)
    assert torch.all(y[1, 23:] == 0) and torch.all(y[2, 9:] == 0)
    assert net.out.in_features == 16  # the two directions are summed, not concatenated


def test_paper_sizes() -> None:
    net = GestureNet(ModelConfig(), n_mfcc=26, context=25, n_out=51 * 3)
    assert [layer.in_features for layer in net.dense] == [51 * 26, 256, 256]
    assert net.recurrent.hidden_size == 256 and net.recurrent_backward.hidden_size == 256
    assert isinstance(net.recurrent, torch.nn.LSTM) and isinstance(net.recurrent_backward, torch.nn.LSTM)
    rnn = GestureNet(ModelConfig(recurrent="rnn", bidirectional=False), n_mfcc=26, context=25, n_out=153)
    assert isinstance(rnn.recurrent, torch.nn.RNN) and rnn.recurrent.nonlinearity == "tanh"
    assert rnn.recurrent_backward is None
    assert net.dropout.p == pytest.approx(0.1)
    assert net.out.out_features == 153


def test_bilstm_outputs_are_summed() -> None:
    """h5 = W5 (h_forward + h_backward) + b5, the backward LSTM reading the utterance from its last frame."""
    net = _net().eval()
    x, lengths = _batch()
    x, lengths = x[:1], lengths[:1]
    mask = frame_mask(lengths, x.shape[1])
    with torch.no_grad():
        h = net.frame_layers(x, lengths, mask)
        forward, _ = net.recurrent(h)
        backward, _ = net.recurrent_backward(h.flip(1))
        expected = net.out(net.recurrent_bn(forward + backward.flip(1), mask))
        torch.testing.assert_close(net(x, lengths), expected)
        # the same weights as one torch bidirectional LSTM: its two output halves summed
        bi = torch.nn.LSTM(16, 16, batch_first=True, bidirectional=True)
        for name, value in net.recurrent.named_parameters():
            getattr(bi, name).copy_(value)
            getattr(bi, name + "_reverse").copy_(getattr(net.recurrent_backward, name))
        both, _ = bi(h)
        torch.testing.assert_close(forward + backward.flip(1), both[..., :16] + both[..., 16:])


def test_reverse_within_length() -> None:
    idx = reverse_within_length(torch.tensor([4, 2]), 5)
    assert idx.tolist() == [[3, 2, 1, 0, 4], [1, 0, 2, 3, 4]]


@pytest.mark.parametrize("context", [0, 1, 3, 25])
def test_stack_context_equals_audio_stack_context(context: int) -> None:
    x, lengths = _batch()
    stacked = stack_context(x, context, lengths)
    assert stacked.shape == (3, 40, (2 * context + 1) * 5)
    for b, n in enumerate(lengths.tolist()):
        ref = audio.stack_context(x[b, :n].numpy(), context)
        np.testing.assert_array_equal(stacked[b, :n].numpy(), ref)


def test_bidirectional_sees_the_future_forward_only_does_not() -> None:
    x, lengths = _batch()
    x, lengths = x[:1], lengths[:1]
    later = x.clone()
    later[0, 6:10] += 5.0  # frames beyond the +-3 frame context of frame 0
    for bidirectional, changes in ((True, True), (False, False)):
        net = _net(bidirectional=bidirectional).eval()
        with torch.no_grad():
            moved = (net(x, lengths)[0, 0] - net(later, lengths)[0, 0]).abs().max().item()
        assert (moved > 1e-4) is changes


def test_padding_does_not_change_real_frames_in_eval() -> None:
    net = _net().eval()
    x, lengths = _batch()
    with torch.no_grad():
        batched = net(x, lengths)
        for b, n in enumerate(lengths.tolist()):
            alone = net(x[b : b + 1, :n], lengths[b : b + 1])
            torch.testing.assert_close(batched[b, :n], alone[0], atol=1e-5, rtol=1e-5)


def test_padding_content_is_ignored_in_training_mode() -> None:
    """Batch-norm statistics, the recurrent layer and real frames' outputs ignore what the padding holds."""
    x, lengths = _batch()
    garbage = x.clone()
    mask = frame_mask(lengths, x.shape[1])
    garbage[~mask] = 1e3
    a, b = _net().train(), _net().train()
    ya, yb = a(x, lengths), b(garbage, lengths)
    torch.testing.assert_close(ya[mask], yb[mask])
    for bn_a, bn_b in zip(a.dense_bn, b.dense_bn, strict=True):
        torch.testing.assert_close(bn_a.running_mean, bn_b.running_mean)
        torch.testing.assert_close(bn_a.running_var, bn_b.running_var)


def test_masked_batch_norm_statistics_are_those_of_real_frames() -> None:
    bn = MaskedBatchNorm(4, momentum=1.0, eps=1e-5).train()
    x = torch.randn(2, 10, 4)
    lengths = torch.tensor([10, 4])
    mask = frame_mask(lengths, 10)
    y = bn(x, mask)
    real = x[mask]  # (14, 4)
    torch.testing.assert_close(bn.running_mean, real.mean(0))
    torch.testing.assert_close(bn.running_var, real.var(0, unbiased=True))
    torch.testing.assert_close(
        y[mask], (real - real.mean(0)) / torch.sqrt(real.var(0, unbiased=False) + 1e-5)
    )


def fitting_losses(net, x, lengths, target, *, steps: int = 30) -> list[float]:
    """The MSE after each of `steps` Adam steps (learning rate 1e-2) fitting `net` to `target`."""
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    losses = []
    for _ in range(steps):
        loss = ((net(x, lengths) - target) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


def test_training_step_reduces_loss() -> None:
    net = _net(dropout=0.1)
    x, lengths = _batch()
    target = torch.randn(3, 40, 9) * frame_mask(lengths, 40)[..., None]
    losses = fitting_losses(net, x, lengths, target)
    assert losses[-1] < 0.7 * losses[0]


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("hidden_units", 0, "hidden_units"),
        ("n_dense", 0, "n_dense"),
        ("dropout", 1.0, "dropout"),
        ("recurrent", "gru", "recurrent"),
        ("bn_momentum", 0.0, "bn_momentum"),
    ],
)
def test_bad_config_is_refused(field: str, value: object, message: str) -> None:
    with pytest.raises(ModelError, match=message):
        ModelConfig(**{field: value})


def test_config_round_trip_and_unknown_field() -> None:
    cfg = ModelConfig(recurrent="rnn", bidirectional=False)
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ModelError, match="units"):
        ModelConfig.from_dict(cfg.to_dict() | {"units": 3})


def test_bad_input_is_refused() -> None:
    net = _net()
    with pytest.raises(ModelError, match="6 features per frame.*built for 5"):
        net(torch.zeros(1, 10, 6))
    with pytest.raises(ModelError, match="lengths"):
        net(torch.zeros(2, 10, 5), torch.tensor([10, 11]))
    with pytest.raises(ModelError, match="at least 2 real frames"):
        net.train()(torch.zeros(1, 1, 5))
