"""The paper's recurrent layer (generator/lstm.py's KerasLSTM): values against a hand-written loop, gradients
against finite differences, torch's nn.LSTM for the tanh cell, Keras' initialisation, padding, and how
GestureNet picks it (generator/model.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from test_model import fitting_losses
from torch.func import functional_call

from generator.lstm import CHUNK_FRAMES, RELU_CLIP, KerasLSTM
from generator.model import GestureNet, ModelConfig, ModelError, frame_mask
from generator.presets import get_preset


@pytest.fixture(autouse=True)
def _one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def _lstm(seed: int = 0, *, n_in: int = 3, hidden: int = 4, **kwargs) -> KerasLSTM:
    torch.manual_seed(seed)
    layer = KerasLSTM(n_in, hidden, **kwargs).double()
    with torch.no_grad():  # biases away from 0 and weights large enough that every gate matters
        layer.bias.normal_(0.0, 0.5)
        layer.weight_ih.mul_(2.0)
    return layer


def _batch(n_in: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    return torch.randn(2, 6, n_in, generator=g, dtype=torch.float64), torch.tensor([6, 4])


# --------------------------------------------------------------------------------------------------------
# a hand-written reference: Keras' LSTM equations, one utterance, one direction, plain numpy


def _reference_direction(
    x: np.ndarray, w_ih: np.ndarray, b: np.ndarray, w_hh: np.ndarray, activation: str, gate: str
) -> np.ndarray:
    """x (T, in); w_ih (4H, in), b (4H,), w_hh (4H, H) in Keras' gate order i, f, g, o -> h (T, H)."""

    def act(z: np.ndarray) -> np.ndarray:
        if activation == "clipped_relu":
            return np.clip(z, 0.0, 20.0)
        return np.maximum(z, 0.0) if activation == "relu" else np.tanh(z)

    def sig(z: np.ndarray) -> np.ndarray:
        return np.clip(0.2 * z + 0.5, 0.0, 1.0) if gate == "hard_sigmoid" else 1.0 / (1.0 + np.exp(-z))

    H = w_hh.shape[1]
    h, c, out = np.zeros(H), np.zeros(H), []
    for x_t in x:
        z = w_ih @ x_t + b + w_hh @ h
        i, f, g, o = sig(z[:H]), sig(z[H : 2 * H]), act(z[2 * H : 3 * H]), sig(z[3 * H :])
        c = f * c + i * g
        h = o * act(c)
        out.append(h)
    return np.array(out)


def _reference(layer: KerasLSTM, x: torch.Tensor, lengths: torch.Tensor) -> list[list[np.ndarray]]:
    """[direction][utterance] -> (length, H): the backward direction runs over the utterance reversed."""
    p = {k: v.detach().numpy() for k, v in layer.named_parameters()}
    result = []
    for d in range(layer.n_directions):
        k = 0 if layer.share_input_weights else d
        args = (p["weight_ih"][k], p["bias"][k], p["weight_hh"][d], layer.activation, layer.gate_activation)
        per_utt = []
        for b, n in enumerate(lengths.tolist()):
            xb = x[b, :n].numpy()
            per_utt.append(
                _reference_direction(xb, *args) if d == 0 else _reference_direction(xb[::-1], *args)[::-1]
            )
        result.append(per_utt)
    return result


@pytest.mark.parametrize("activation", ["relu", "tanh", "clipped_relu"])
@pytest.mark.parametrize("gate", ["sigmoid", "hard_sigmoid"])
@pytest.mark.parametrize("shared", [False, True])
def test_both_directions_equal_the_hand_written_reference(activation: str, gate: str, shared: bool) -> None:
    layer = _lstm(activation=activation, gate_activation=gate, share_input_weights=shared)
    x, lengths = _batch()
    ref = _reference(layer, x, lengths)
    out = layer.per_direction(x, lengths)  # the training path (autograd)
    with torch.no_grad():
        summed = layer(x, lengths)  # the inference path, in stretches of CHUNK_FRAMES
    for d in range(2):
        for b, n in enumerate(lengths.tolist()):
            np.testing.assert_allclose(out[d, b, :n].detach().numpy(), ref[d][b], rtol=1e-10, atol=1e-12)
    for b, n in enumerate(lengths.tolist()):
        np.testing.assert_allclose(summed[b, :n].numpy(), ref[0][b] + ref[1][b], rtol=1e-10, atol=1e-12)


def test_clipped_relu_caps_the_cell_at_20() -> None:
    """DeepSpeech's clipped ReLU min(max(0, z), 20) (the paper preset's cell): equal to the hand-written
    reference where the ceiling is reached, each direction's output at most 20, and its gradients equal
    finite differences with the ceiling in play."""
    layer = _lstm(activation="clipped_relu", gate_activation="hard_sigmoid")
    x, lengths = _batch()
    x = x * 15.0  # candidates far past the ceiling
    ref = _reference(layer, x, lengths)
    out = layer.per_direction(x, lengths)
    assert max(float(r.max()) for per_utt in ref for r in per_utt) > 10.0
    for d in range(2):
        for b, n in enumerate(lengths.tolist()):
            np.testing.assert_allclose(out[d, b, :n].detach().numpy(), ref[d][b], rtol=1e-10, atol=1e-12)
    assert out.max() <= 20.0 and out.min() >= 0.0
    relu = _lstm(activation="relu", gate_activation="hard_sigmoid")
    assert relu.per_direction(x, lengths).max() > 20.0  # the same weights without the ceiling go past it
    x.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: layer(x, lengths), (x,), eps=1e-6, atol=1e-6)


def test_relu_and_tanh_cells_differ() -> None:
    """The activation field changes the layer: the same weights give other outputs."""
    x, lengths = _batch()
    relu, tanh = _lstm(activation="relu"), _lstm(activation="tanh")
    tanh.load_state_dict(relu.state_dict())
    with torch.no_grad():
        assert (relu(x, lengths) - tanh(x, lengths)).abs().max() > 1e-2


@pytest.mark.parametrize(
    ("activation", "gate", "shared", "bidirectional"),
    [
        ("relu", "sigmoid", False, True),
        ("tanh", "sigmoid", False, True),
        ("relu", "hard_sigmoid", True, True),
        ("relu", "sigmoid", False, False),
    ],
)
def test_gradients_equal_finite_differences(
    activation: str, gate: str, shared: bool, bidirectional: bool
) -> None:
    """The hand-written backward pass through time, for the input and every parameter, in float64."""
    layer = _lstm(
        activation=activation, gate_activation=gate, share_input_weights=shared, bidirectional=bidirectional
    )
    x, lengths = _batch()
    x.requires_grad_(True)
    names = [n for n, _ in layer.named_parameters()]
    params = [p.detach().clone().requires_grad_(True) for p in layer.parameters()]

    def summed(x: torch.Tensor, *ps: torch.Tensor) -> torch.Tensor:
        return functional_call(layer, dict(zip(names, ps, strict=True)), (x, lengths), strict=True)

    assert torch.autograd.gradcheck(summed, (x, *params), eps=1e-6, atol=1e-6)
    # each direction's outputs on their own (D, B, T, H), with respect to the input
    assert torch.autograd.gradcheck(lambda x: layer.per_direction(x, lengths), (x,), eps=1e-6, atol=1e-6)


def _autograd_reference(layer: KerasLSTM, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """The layer's output (B, T, H), 0 on padding, by a plain loop over time in torch's autograd: Keras'
    equations term by term (gates i, f, g, o; the hard sigmoid written as clip(0.2 z + 0.5, 0, 1), not
    folded into the weights), each utterance on its own, the backward direction over it flipped."""
    H = layer.hidden_size
    act = {"relu": torch.relu, "tanh": torch.tanh, "clipped_relu": lambda z: z.clamp(0.0, RELU_CLIP)}[
        layer.activation
    ]
    hard = layer.gate_activation == "hard_sigmoid"
    gate = (lambda z: (0.2 * z + 0.5).clamp(0.0, 1.0)) if hard else torch.sigmoid
    rows = []
    for b, n in enumerate(lengths.tolist()):
        total = x.new_zeros(n, H)
        for d in range(layer.n_directions):
            k = 0 if layer.share_input_weights else d
            xs = x[b, :n] if d == 0 else x[b, :n].flip(0)
            h = c = x.new_zeros(H)
            outs = []
            for t in range(n):
                z = layer.weight_ih[k] @ xs[t] + layer.bias[k] + layer.weight_hh[d] @ h
                i, f, g, o = gate(z[:H]), gate(z[H : 2 * H]), act(z[2 * H : 3 * H]), gate(z[3 * H :])
                c = f * c + i * g
                h = o * act(c)
                outs.append(h)
            out = torch.stack(outs)
            total = total + (out if d == 0 else out.flip(0))
        rows.append(torch.cat([total, x.new_zeros(x.shape[1] - n, H)]))
    return torch.stack(rows)


@pytest.mark.parametrize(
    ("activation", "gate", "input_scale"),
    [("relu", "sigmoid", 1.0), ("relu", "hard_sigmoid", 1.0), ("clipped_relu", "sigmoid", 12.0),
     ("tanh", "sigmoid", 1.0)],
)  # fmt: skip
def test_long_sequence_gradients_equal_plain_autograd(activation: str, gate: str, input_scale: float) -> None:
    """The hand-written backward pass through time over 1000 frames (both directions, unequal lengths, Keras'
    initialisation) against autograd through the plain loop, float64: the gradients for the input and for
    every parameter agree to 1e-12 relative. (This is what showed that the paper preset's exploding gradient
    on whole utterances is the ReLU cell's, not this code's: docs/model.md, "Training the ReLU LSTM".)"""
    torch.manual_seed(0)
    layer = KerasLSTM(4, 6, activation=activation, gate_activation=gate, init="keras").double()
    g = torch.Generator().manual_seed(1)
    T, lengths = 1000, torch.tensor([1000, 730])
    x = (torch.randn(2, T, 4, generator=g, dtype=torch.float64) * input_scale).requires_grad_(True)
    mask = frame_mask(lengths, T)[..., None]
    weights = torch.randn(2, T, 6, generator=g, dtype=torch.float64) * mask  # a loss on the real frames
    params = list(layer.parameters())
    ours = layer(x, lengths)
    ref = _autograd_reference(layer, x, lengths)
    torch.testing.assert_close(ours * mask, ref, rtol=1e-12, atol=1e-12)
    if activation == "clipped_relu":  # the ceiling is reached, so its zero derivative is exercised
        assert ref.max() > RELU_CLIP
    grads = torch.autograd.grad((ours * weights).sum(), [x, *params])
    ref_grads = torch.autograd.grad((ref * weights).sum(), [x, *params])
    for name, a, b in zip(
        ["input", *(n for n, _ in layer.named_parameters())], grads, ref_grads, strict=True
    ):
        assert b.norm() > 1.0, name  # a gradient that matters, not a vanishing one
        assert (a - b).norm() <= 1e-12 * b.norm(), f"{name}: {(a - b).norm() / b.norm():.2e} relative"


def test_flushed_denormals_change_nothing_measurable() -> None:
    """In float32 a ReLU cell state that only decays (candidate 0, forget gate 0.8) passes through the
    denormal range, which the layer flushes to zero while its loops run: outputs and gradients agree with the
    float64 reference (no flushing) to float32 precision."""
    layer = KerasLSTM(1, 2, activation="relu", bidirectional=False).double()
    H = 2
    with torch.no_grad():
        layer.weight_ih.zero_()
        layer.weight_hh.zero_()
        layer.bias.zero_()
        layer.weight_ih[0, 2 * H : 3 * H, 0] = torch.tensor([1.0, 0.5])  # the candidate follows the input
        layer.bias[0, H : 2 * H] = math.log(0.8 / 0.2)  # forget gate 0.8
        layer.weight_hh[0, 3 * H :, :] = 0.1  # the output gate reads h, so the gradient flows through time
    T = 600
    x = torch.full((1, T, 1), -3.0, dtype=torch.float64)
    x[0, :20] = 3.0  # drive, then a negative input: candidate 0 for the rest
    lengths = torch.tensor([T])
    weights = torch.linspace(1.0, 2.0, T, dtype=torch.float64)[None, :, None].expand(1, T, H)
    x64 = x.clone().requires_grad_(True)
    ref = _autograd_reference(layer, x64, lengths)
    c = ref[0, :, 0] / torch.sigmoid(torch.tensor(0.0))  # h = o c with o = sigmoid(0.1 (h1 + h2)) ~ 0.5
    assert ((c.abs() < 1.2e-38) & (c.abs() > 1.5e-45)).any()  # the float32 denormal range is crossed
    (ref_grad,) = torch.autograd.grad((ref * weights).sum(), [x64])
    layer32 = layer.float()
    x32 = x.float().requires_grad_(True)
    ours = layer32(x32, lengths)
    (grad,) = torch.autograd.grad((ours * weights.float()).sum(), [x32])
    torch.testing.assert_close(ours.double(), ref.detach(), rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(grad.double(), ref_grad, rtol=1e-5, atol=1e-6)


def test_tanh_cell_equals_torch_lstm() -> None:
    """With tanh and sigmoid gates the cell is torch's: two nn.LSTMs (bias_hh = 0) with the same weights, the
    second over the reversed utterance, as GestureNet runs torch's layer."""
    layer = _lstm(activation="tanh", n_in=5, hidden=6)
    x = torch.randn(3, 9, 5, dtype=torch.float64)
    lengths = torch.tensor([9, 7, 2])
    torch_dirs = [torch.nn.LSTM(5, 6, batch_first=True).double() for _ in range(2)]
    with torch.no_grad():
        for d, rnn in enumerate(torch_dirs):
            rnn.weight_ih_l0.copy_(layer.weight_ih[d])
            rnn.weight_hh_l0.copy_(layer.weight_hh[d])
            rnn.bias_ih_l0.copy_(layer.bias[d])
            rnn.bias_hh_l0.zero_()
        out = layer.per_direction(x, lengths)
        for b, n in enumerate(lengths.tolist()):
            forward, _ = torch_dirs[0](x[b : b + 1, :n])
            backward, _ = torch_dirs[1](x[b : b + 1, :n].flip(1))
            torch.testing.assert_close(out[0, b, :n], forward[0])
            torch.testing.assert_close(out[1, b, :n], backward[0].flip(0))


def test_keras_initialisation() -> None:
    """glorot-uniform input kernels, orthogonal recurrent kernels, zero biases with forget-gate bias 1."""
    torch.manual_seed(0)
    H, n_in = 64, 96
    layer = KerasLSTM(n_in, H, activation="relu", init="keras")
    bound = np.sqrt(6.0 / (n_in + 4 * H))
    w = layer.weight_ih.detach()
    assert w.abs().max() <= bound
    assert w.var().item() == pytest.approx(bound**2 / 3, rel=0.05)  # uniform(-a, a) has variance a^2 / 3
    for d in range(2):
        u = layer.weight_hh[d].detach()  # (4H, H): Keras' (H, 4H) kernel transposed
        torch.testing.assert_close(u.T @ u, torch.eye(H), atol=1e-5, rtol=0)
    assert not torch.equal(layer.weight_hh[0], layer.weight_hh[1])  # Bidirectional's copy: its own draw
    bias = layer.bias.detach()
    assert (
        torch.all(bias[:, H : 2 * H] == 1)
        and torch.all(bias[:, :H] == 0)
        and torch.all(bias[:, 2 * H :] == 0)
    )


def test_keras_initialisation_of_the_whole_network() -> None:
    torch.manual_seed(0)
    net = GestureNet(ModelConfig(hidden_units=32, init="keras"), n_mfcc=5, context=2, n_out=9)
    assert isinstance(net.recurrent, torch.nn.LSTM)  # tanh: torch's layer, initialised as Keras'
    for layer in [*net.dense, net.out]:
        fan_out, fan_in = layer.weight.shape
        assert layer.weight.abs().max() <= np.sqrt(6.0 / (fan_in + fan_out))
        assert torch.all(layer.bias == 0)
    for rnn in (net.recurrent, net.recurrent_backward):
        u = rnn.weight_hh_l0.detach()
        torch.testing.assert_close(u.T @ u, torch.eye(32), atol=1e-5, rtol=0)
        forget = (rnn.bias_ih_l0 + rnn.bias_hh_l0).detach()[32:64]
        assert torch.all(forget == 1)


def test_padding_never_reaches_real_frames() -> None:
    """An utterance alone gives what it gives padded in a batch, whatever the padding holds, in values and in
    the gradients reaching its frames."""
    layer = _lstm(activation="relu")
    x, lengths = _batch()
    n = int(lengths[1])
    alone = x[1:2, :n].clone().requires_grad_(True)
    batch = x.clone()
    batch[1, n:] = 1e3
    batch.requires_grad_(True)
    out_alone = layer(alone, lengths[1:2])
    out_batch = layer(batch, lengths)
    torch.testing.assert_close(out_batch[1, :n], out_alone[0])
    (out_alone[0] ** 2).sum().backward()
    (out_batch[1, :n] ** 2).sum().backward()
    torch.testing.assert_close(batch.grad[1, :n], alone.grad[0])
    assert torch.all(batch.grad[1, n:] == 0)
    with torch.no_grad():
        torch.testing.assert_close(layer(batch, lengths)[1, :n], out_alone[0].detach())


def test_inference_in_stretches_equals_the_whole_sequence() -> None:
    """The no-autograd path carries each direction's state across stretches of frames exactly."""
    layer = _lstm(activation="relu", hidden=5)
    x = torch.randn(2, CHUNK_FRAMES + 37, 3, dtype=torch.float64)
    lengths = torch.tensor([CHUNK_FRAMES + 37, CHUNK_FRAMES - 5])
    whole = layer.per_direction(x, lengths).sum(0).detach()
    mask = frame_mask(lengths, x.shape[1])
    for chunk in (CHUNK_FRAMES, 7):
        with torch.no_grad():
            torch.testing.assert_close(layer._summed_in_stretches(x, lengths, chunk)[mask], whole[mask])


def test_denormal_flushing_is_switched_off_again() -> None:
    """The layer flushes denormals only while its loops run: the process's arithmetic is left as it was."""
    layer = _lstm(activation="relu")
    x, lengths = _batch()
    layer(x, lengths).sum().backward()
    with torch.no_grad():
        layer(x, lengths)
    assert (torch.tensor([1e-39]) * 1.0).item() != 0.0  # float32 denormal survives


# --------------------------------------------------------------------------------------------------------
# GestureNet and its configuration


def test_gesture_net_uses_keras_lstm_for_the_paper_cell() -> None:
    torch.manual_seed(0)
    net = GestureNet(ModelConfig(hidden_units=8, activation="relu"), n_mfcc=5, context=2, n_out=9)
    assert isinstance(net.recurrent, KerasLSTM) and net.recurrent_backward is None
    assert net.recurrent.n_directions == 2 and net.recurrent.weight_ih.shape == (2, 32, 8)
    shared = GestureNet(
        ModelConfig(hidden_units=8, activation="relu", share_input_weights=True), n_mfcc=5, context=2, n_out=9
    )
    assert shared.recurrent.weight_ih.shape == (1, 32, 8) and shared.recurrent.weight_hh.shape == (2, 32, 8)
    default = GestureNet(ModelConfig(hidden_units=8), n_mfcc=5, context=2, n_out=9)
    assert isinstance(default.recurrent, torch.nn.LSTM)  # existing presets and checkpoints: torch's layer
    rnn = GestureNet(
        ModelConfig(hidden_units=8, recurrent="rnn", bidirectional=False, activation="relu"),
        n_mfcc=5,
        context=2,
        n_out=9,
    )
    assert isinstance(rnn.recurrent, torch.nn.RNN) and rnn.recurrent.nonlinearity == "relu"


def test_paper_preset_uses_the_paper_recurrent_layer() -> None:
    """The issue: the paper preset had torch's tanh LSTM; it is Keras' LSTM with the plain ReLU of the paper's
    text, Keras' hard-sigmoid gates and initialisers; paper-clipped differs only in DeepSpeech's ceiling."""
    preset, clipped = get_preset("paper"), get_preset("paper-clipped")
    net = GestureNet(preset.model, n_mfcc=preset.features.n_mfcc, context=preset.features.context, n_out=153)
    assert isinstance(net.recurrent, KerasLSTM)
    assert net.recurrent.activation == "relu" and net.recurrent.hidden_size == 256
    assert net.recurrent.gate_activation == "hard_sigmoid"
    assert preset.model.init == "keras" and preset.model.bn_momentum == pytest.approx(0.01)
    assert clipped.model == replace(preset.model, activation="clipped_relu")
    assert replace(clipped, name="paper", model=preset.model) == preset


def test_gesture_net_with_the_relu_lstm_trains_and_ignores_padding() -> None:
    torch.manual_seed(0)
    net = GestureNet(
        ModelConfig(hidden_units=16, dropout=0.0, activation="relu", init="keras"),
        n_mfcc=5,
        context=3,
        n_out=9,
    )
    g = torch.Generator().manual_seed(1)
    x = torch.randn(3, 40, 5, generator=g)
    lengths = torch.tensor([40, 23, 9])
    mask = frame_mask(lengths, 40)
    target = torch.randn(3, 40, 9, generator=g) * mask[..., None]
    net.eval()
    with torch.no_grad():
        batched = net(x, lengths)
        for b, n in enumerate(lengths.tolist()):
            torch.testing.assert_close(batched[b, :n], net(x[b : b + 1, :n])[0], atol=1e-5, rtol=1e-5)
    net.train()
    losses = fitting_losses(net, x, lengths, target)
    assert losses[-1] < 0.7 * losses[0]


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"activation": "gelu"}, "activation must be one of"),
        ({"gate_activation": "softsign"}, "gate_activation must be one of"),
        ({"init": "xavier"}, "init must be one of"),
        ({"recurrent": "rnn", "gate_activation": "hard_sigmoid"}, "a simple RNN has no gates"),
        ({"share_input_weights": True, "bidirectional": False}, "needs a bidirectional LSTM"),
        ({"share_input_weights": True, "recurrent": "rnn"}, "needs a bidirectional LSTM"),
        ({"share_input_weights": "yes"}, "share_input_weights must be true or false"),
    ],
)
def test_bad_recurrent_config_is_refused(fields: dict, message: str) -> None:
    with pytest.raises(ModelError, match=message):
        ModelConfig(**fields)


def test_config_without_the_new_fields_still_loads() -> None:
    """A checkpoint written before these fields existed records none of them: torch's tanh LSTM, as then."""
    old = {k: v for k, v in ModelConfig().to_dict().items()}
    for name in ("activation", "gate_activation", "share_input_weights", "init"):
        del old[name]
    cfg = ModelConfig.from_dict(old)
    assert cfg.torch_lstm and cfg.init == "torch"
    paper = ModelConfig(
        activation="relu", gate_activation="hard_sigmoid", share_input_weights=True, init="keras"
    )
    assert ModelConfig.from_dict(paper.to_dict()) == paper


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_equals_cpu() -> None:
    layer = _lstm(activation="relu").float()
    x, lengths = _batch()
    x = x.float()
    expected = layer(x, lengths)
    cuda = _lstm(activation="relu").float().cuda()
    cuda.load_state_dict(layer.state_dict())
    torch.testing.assert_close(cuda(x.cuda(), lengths.cuda()).cpu(), expected, atol=1e-5, rtol=1e-5)
