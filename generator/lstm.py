"""The paper's recurrent layer: Keras' LSTM with a choice of cell activation (the paper's ReLU, plain or
clipped as in DeepSpeech), one or two directions summed, scripted loops over time with a hand-written backward
pass.

Used by generator/model.py's GestureNet between the dense layers and the output layer:
(B, T, H_in) frames + lengths -> (B, T, H), the directions' outputs summed.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, Literal

import torch
from torch import Tensor, nn
from torch.nn import functional as F

Activation = Literal["tanh", "relu", "clipped_relu"]
GateActivation = Literal["sigmoid", "hard_sigmoid"]
Init = Literal["torch", "keras"]
ACTIVATIONS: tuple[str, ...] = ("tanh", "relu", "clipped_relu")
# DeepSpeech's clipped ReLU min(max(0, z), 20) (Hannun et al. 2014, the architecture the paper follows; not in
# the paper's text): the ceiling of activation="clipped_relu"
RELU_CLIP = 20.0
# the activations as the scripted loops take them (TorchScript reads no module constants: the codes are
# written out there as 0, 1, 2 and the ceiling is an argument)
_ACTIVATION_CODE = {"tanh": 0, "relu": 1, "clipped_relu": 2}
GATE_ACTIVATIONS: tuple[str, ...] = ("sigmoid", "hard_sigmoid")
INITS: tuple[str, ...] = ("torch", "keras")

# Frames per stretch when the layer runs without autograd (inference): the input projection of a stretch is
# (CHUNK_FRAMES, B, 4H), so memory does not grow with the utterance beyond the (B, T, H) output.
CHUNK_FRAMES = 2048


def reverse_within_length(lengths: Tensor, n_frames: int) -> Tensor:
    """(B, T) time indices reversing frames 0..length-1 of each utterance, its padding left in place."""
    t = torch.arange(n_frames, device=lengths.device)[None, :]
    return torch.where(t < lengths[:, None], lengths[:, None] - 1 - t, t)


def _script(fn: Callable[..., Any]) -> Any:
    """TorchScript of a loop over time (the helpers it calls are compiled with it). torch 2.13 deprecates
    torch.jit.script for torch.compile, but torch.compile unrolls a Python loop over T steps into a graph of T
    copies (minutes to compile, again for every new length), so the loops stay scripted and only this
    deprecation warning is silenced, here."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", r"`torch\.jit\.script` is deprecated", DeprecationWarning)
        return torch.jit.script(fn)


# --------------------------------------------------------------------------------------------------------
# The loops over time, one direction each, compiled by TorchScript: no Python runs per time step.
# Layout: time-major, z (T, B, 4H), the gates in loop order o, i, f, g (g: the cell candidate), so that one
# call activates the three gates and one the candidate; the parameters keep Keras' and torch's order i, f, g,
# o, and _loop_order rearranges them (inside autograd) on every call.
# One direction at a time keeps that direction's recurrent kernel (4H x H, 1 MB at H = 256) in the core's
# cache for the whole loop; stepping both directions in one batched product per step was slower on CPU.


def _act(z: Tensor, act: int, ceiling: float) -> Tensor:
    """The cell activation by code (_ACTIVATION_CODE): 0 tanh, 1 ReLU, 2 ReLU clipped at `ceiling`."""
    if act == 1:
        return torch.relu(z)
    if act == 2:
        return torch.clamp(z, 0.0, ceiling)
    return torch.tanh(z)


def _act_(z: Tensor, act: int, ceiling: float) -> Tensor:
    """_act in place."""
    if act == 1:
        return z.relu_()
    if act == 2:
        return z.clamp_(0.0, ceiling)
    return z.tanh_()


def _act_grad(y: Tensor, act: int, ceiling: float) -> Tensor:
    """d act / dz, from the activation's output y = act(z)."""
    if act == 1:
        return (y > 0).to(y.dtype)
    if act == 2:
        return ((y > 0) & (y < ceiling)).to(y.dtype)
    return 1.0 - y * y


def _gate_grad(y: Tensor, hard: bool) -> Tensor:
    """d gate / dz, from the gate's output y (hard: clip(z, 0, 1) of the pre-scaled z, see _loop_weights)."""
    if hard:
        return ((y > 0) & (y < 1)).to(y.dtype)
    return y * (1.0 - y)


def _lstm_forward_loop(
    z: Tensor, w_hh: Tensor, h0: Tensor, c0: Tensor, act: int, ceiling: float, hard: bool, keep: bool
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """One direction over time, gates in loop order (o, i, f, g). z (T, B, 4H): the input pre-activations
    (bias included), OVERWRITTEN with the activated gates; w_hh (4H, H); h0, c0 (B, H). -> outputs h
    (T, B, H), cell states (T, B, H) (empty unless `keep`), the last h and the last c (B, H)."""
    T = z.shape[0]
    H = w_hh.shape[1]
    # (H, 4H) contiguous: for small batches h @ w is about a third faster in this layout than through the
    # transposed view of (4H, H)
    w = w_hh.t().contiguous()
    out = torch.empty(z.shape[:-1] + (H,), dtype=z.dtype, device=z.device)
    cells = torch.empty_like(out) if keep else out.new_empty(0)
    # every step's views made up front, in one call each, rather than sliced step by step
    zs, sig, cand = z.unbind(0), z[:, :, : 3 * H].unbind(0), z[:, :, 3 * H :].unbind(0)
    o, i, f = z[:, :, :H].unbind(0), z[:, :, H : 2 * H].unbind(0), z[:, :, 2 * H : 3 * H].unbind(0)
    outs, cs = out.unbind(0), cells.unbind(0)
    h, c = h0, c0
    for t in range(T):
        zs[t].addmm_(h, w)  # (B, 4H)
        if hard:  # Keras' hard sigmoid, its 0.2 z + 0.5 folded into the gates' weights and biases
            sig[t].clamp_(0.0, 1.0)
        else:
            sig[t].sigmoid_()
        g = _act_(cand[t], act, ceiling)
        fc = f[t] * c
        c = torch.addcmul(fc, i[t], g, out=cs[t]) if keep else fc.addcmul_(i[t], g)
        h = torch.mul(o[t], _act(c, act, ceiling), out=outs[t])
    return out, cells, h, c


def _lstm_backward_loop(
    d_out: Tensor, w_hh: Tensor, cells: Tensor, gates: Tensor, act: int, ceiling: float, hard: bool
) -> Tensor:
    """Backpropagation through time for one direction, zero initial state, gates in loop order: d loss /
    d outputs (T, B, H) -> d loss / d pre-activations (T, B, 4H), written over `gates` (T, B, 4H). The
    weights' gradients follow from it as products over the whole sequence (in _Recurrence.backward)."""
    T, B, H4 = gates.shape
    H = H4 // 4
    # everything that does not depend on the incoming gradient, for all steps at once
    o, i, f, g = gates[..., :H], gates[..., H : 2 * H], gates[..., 2 * H : 3 * H], gates[..., 3 * H :]
    ac = _act(cells, act, ceiling)  # (T, B, H)
    c_prev = torch.cat([torch.zeros_like(cells[:1]), cells[:-1]], 0)
    through_h = o * _act_grad(ac, act, ceiling)  # d c_t / d h_t
    forget = f.clone()  # d c_{t-1} / d c_t
    factors = torch.empty_like(gates)  # d z / d h_t for o; d z / d c_t for i, f, g
    factors[..., :H] = ac * _gate_grad(o, hard)
    factors[..., H : 2 * H] = g * _gate_grad(i, hard)
    factors[..., 2 * H : 3 * H] = c_prev * _gate_grad(f, hard)
    factors[..., 3 * H :] = i * _act_grad(g, act, ceiling)
    dz = gates  # from here on gates[t] is read only through the factors above
    dzs, dz_h, dz_c = dz.unbind(0), dz[:, :, :H].unbind(0), dz[:, :, H:].view(T, B, 3, H).unbind(0)
    fac_h, fac_c = factors[:, :, :H].unbind(0), factors[:, :, H:].view(T, B, 3, H).unbind(0)
    d_outs, through, forgets = d_out.unbind(0), through_h.unbind(0), forget.unbind(0)
    dh = torch.zeros_like(cells[0])
    dc = torch.zeros_like(cells[0])
    for s in range(T):
        t = T - 1 - s
        dh = dh + d_outs[t]
        dc = torch.addcmul(dc, dh, through[t])
        torch.mul(fac_h[t], dh, out=dz_h[t])
        torch.mul(fac_c[t], dc[:, None, :], out=dz_c[t])
        dc = dc * forgets[t]
        dh = torch.mm(dzs[t], w_hh)  # (B, 4H) x (4H, H)
    return dz


lstm_forward_loop = _script(_lstm_forward_loop)
lstm_backward_loop = _script(_lstm_backward_loop)


def _loop_order(p: Tensor, dim: int) -> Tensor:
    """Gate blocks along `dim` from Keras' and torch's (i, f, g, o) to the loops' (o, i, f, g)."""
    H = p.shape[dim] // 4
    return torch.cat([p.narrow(dim, 3 * H, H), p.narrow(dim, 0, 3 * H)], dim)


@contextmanager
def _flush_denormals() -> Iterator[None]:
    """Denormal floats (below 1.2e-38) flushed to zero on this thread's CPU arithmetic for a block.

    Wherever the ReLU candidate is 0 a cell state decays geometrically (c_t = f c_{t-1}) into the denormal
    range, where x86 arithmetic is about 100 times slower: a measured 3x on a whole utterance. Values that
    small change no output. torch offers no getter for the setting, so its default (off) is restored.
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


class _Recurrence(torch.autograd.Function):
    """The recurrence of D directions from a zero state: (xg (D, T, B, 4H) input pre-activations,
    w_hh (D, 4H, H), gates in loop order) -> outputs (D, T, B, H). Each direction's time axis runs in its
    own reading order."""

    @staticmethod
    def forward(ctx, xg: Tensor, w_hh: Tensor, act: int, hard: bool) -> Tensor:  # type: ignore[override]
        D, T, B, _ = xg.shape
        zeros = xg.new_zeros(B, w_hh.shape[2])
        gates = xg.clone()  # the loop overwrites its input with the activated gates, kept for backward
        outs, cells = [], []
        with _flush_denormals():
            for d in range(D):
                out, cell, _, _ = lstm_forward_loop(
                    gates[d], w_hh[d], zeros, zeros, act, RELU_CLIP, hard, True
                )
                outs.append(out)
                cells.append(cell)
        out, cell = torch.stack(outs), torch.stack(cells)
        ctx.save_for_backward(w_hh, out, cell, gates)
        ctx.act, ctx.hard = act, hard
        return out

    @staticmethod
    def backward(ctx, d_out: Tensor):  # type: ignore[override]
        w_hh, out, cells, gates = ctx.saved_tensors
        D, T, B, H = out.shape
        d_out = d_out.contiguous()
        with _flush_denormals():
            dz = torch.stack(
                [
                    lstm_backward_loop(
                        d_out[d], w_hh[d], cells[d], gates[d].clone(), ctx.act, RELU_CLIP, ctx.hard
                    )
                    for d in range(D)
                ]
            )  # (D, T, B, 4H)
        d_w_hh = None
        if ctx.needs_input_grad[1]:
            # sum over t and b of dz_t^T h_{t-1} (h_{-1} = 0): one product per direction for the sequence
            h_prev = torch.cat([out.new_zeros(D, 1, B, H), out[:, :-1]], 1)
            d_w_hh = torch.bmm(dz.view(D, T * B, 4 * H).transpose(1, 2), h_prev.view(D, T * B, H))
        return dz, d_w_hh, None, None


class KerasLSTM(nn.Module):
    """Keras' LSTM(hidden_size, activation=..., recurrent_activation=...) over padded batches, one direction
    or two (Keras' Bidirectional with merge_mode="sum"): (B, T, input_size) + lengths (B,) -> (B, T, H).

    Per direction d and step t (gates i, f, o; cell candidate g):
        z_t = W_ih[d] x_t + b[d] + W_hh[d] h_{t-1},    i, f, o = gate(z_i, z_f, z_o),  g = act(z_g)
        c_t = f c_{t-1} + i g,                          h_t = o act(c_t)
    with act = tanh (torch's nn.LSTM), ReLU (the paper's text) or DeepSpeech's clipped ReLU min(max(0, z), 20)
    (the paper preset: the plain ReLU cell diverges on whole utterances, docs/model.md), and gate = sigmoid or
    Keras' hard sigmoid.
    The backward direction reads each utterance reversed within its own length, so it starts at the last
    real frame and padding (at the end of each utterance) never reaches a real frame in either direction.

    Parameters, in torch's (out, in) layout: weight_ih (n_in, 4H, input_size) and bias (n_in, 4H), where
    n_in = 1 when `share_input_weights` (one W(4), b(4) for both directions, as the paper's equations 2-3
    write) and the number of directions otherwise (Keras' Bidirectional copies the layer); weight_hh
    (D, 4H, H), always one per direction (the equations' W_r^(f), W_r^(b)). One bias per gate, as Keras'.
    """

    def __init__(
        self,
        input_size: int,
        hidden_size: int,
        *,
        bidirectional: bool = True,
        activation: Activation = "tanh",
        gate_activation: GateActivation = "sigmoid",
        share_input_weights: bool = False,
        init: Init = "torch",
    ) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        if gate_activation not in GATE_ACTIVATIONS:
            raise ValueError(f"gate_activation must be one of {GATE_ACTIVATIONS}, got {gate_activation!r}")
        self.input_size, self.hidden_size = input_size, hidden_size
        self.n_directions = 2 if bidirectional else 1
        self.activation, self.gate_activation = activation, gate_activation
        n_in = 1 if share_input_weights else self.n_directions
        H4 = 4 * hidden_size
        self.weight_ih = nn.Parameter(torch.empty(n_in, H4, input_size))
        self.bias = nn.Parameter(torch.empty(n_in, H4))
        self.weight_hh = nn.Parameter(torch.empty(self.n_directions, H4, hidden_size))
        self.reset_parameters(init)

    @property
    def share_input_weights(self) -> bool:
        return self.weight_ih.shape[0] == 1 and self.n_directions == 2

    def reset_parameters(self, init: Init = "torch") -> None:
        """Initial weights. "torch": nn.LSTM's uniform(+-1/sqrt(H)) for every weight and bias. "keras":
        Keras' LSTM defaults: glorot-uniform input kernels (fans input_size and 4H), orthogonal recurrent
        kernels (each direction's 4H x H matrix has orthonormal columns, as Keras' (H, 4H) kernel has
        orthonormal rows), zero biases but 1 for the forget gate (unit_forget_bias)."""
        if init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {init!r}")
        H = self.hidden_size
        with torch.no_grad():
            if init == "torch":
                k = 1.0 / math.sqrt(H)
                for p in (self.weight_ih, self.bias, self.weight_hh):
                    p.uniform_(-k, k)
                return
            bound = math.sqrt(6.0 / (self.input_size + 4 * H))
            self.weight_ih.uniform_(-bound, bound)
            for w in self.weight_hh:
                nn.init.orthogonal_(w)
            self.bias.zero_()
            self.bias[:, H : 2 * H] = 1.0

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        """(B, T, input_size), lengths (B,) -> (B, T, H): the directions' outputs summed."""
        if torch.is_grad_enabled() and (x.requires_grad or self.weight_hh.requires_grad):
            return self.per_direction(x, lengths).sum(0)
        return self._summed_in_stretches(x, lengths, CHUNK_FRAMES)

    def per_direction(self, x: Tensor, lengths: Tensor) -> Tensor:
        """(B, T, input_size), lengths (B,) -> (D, B, T, H), each direction's output at each frame, through
        autograd (the training path: whole sequences, the gates kept for the backward pass)."""
        B, T, _ = x.shape
        w_ih, bias, w_hh = self._loop_weights()
        rev = reverse_within_length(lengths, T) if self.n_directions == 2 else None
        xs = x.transpose(0, 1)[None]  # (1, T, B, in): time-major
        if rev is not None:
            xs = torch.cat([xs, _gather_time(x, rev).transpose(0, 1)[None]])  # (D, T, B, in)
        xs = xs.contiguous()
        D = xs.shape[0]
        if w_ih.shape[0] == 1:  # one input kernel for both directions
            xg = F.linear(xs, w_ih[0], bias[0])
        else:
            xg = torch.baddbmm(bias[:, None, :], xs.view(D, T * B, -1), w_ih.transpose(1, 2)).view(
                D, T, B, -1
            )
        out = _Recurrence.apply(
            xg, w_hh, _ACTIVATION_CODE[self.activation], self.gate_activation != "sigmoid"
        )
        out = out.transpose(1, 2)  # (D, B, T, H)
        if rev is None:
            return out
        return torch.stack([out[0], _gather_time(out[1], rev)])

    def _loop_weights(self) -> tuple[Tensor, Tensor, Tensor]:
        """weight_ih, bias, weight_hh as the loops take them (inside autograd): gate blocks in loop order, and
        for Keras' hard sigmoid clip(0.2 z + 0.5, 0, 1) the gates' rows scaled by 0.2 and their biases
        shifted by 0.5, so that a step's gates cost one clip."""
        w_ih, bias, w_hh = (_loop_order(p, 1) for p in (self.weight_ih, self.bias, self.weight_hh))
        if self.gate_activation == "hard_sigmoid":
            H = self.hidden_size
            scale = torch.ones(4 * H, dtype=bias.dtype, device=bias.device)
            scale[: 3 * H] = 0.2
            shift = torch.zeros_like(scale)
            shift[: 3 * H] = 0.5
            w_ih, w_hh, bias = w_ih * scale[:, None], w_hh * scale[:, None], bias * scale + shift
        return w_ih, bias, w_hh

    def _summed_in_stretches(self, x: Tensor, lengths: Tensor, chunk: int) -> Tensor:
        """The no-autograd path (inference): each direction runs over stretches of `chunk` frames in its own
        reading order, carrying its state across them, and adds its outputs into one (B, T, H) result."""
        B, T, _ = x.shape
        H = self.hidden_size
        act, hard = _ACTIVATION_CODE[self.activation], self.gate_activation != "sigmoid"
        w_ih, bias, w_hh = self._loop_weights()
        total = x.new_zeros(B, T, H)
        with _flush_denormals():
            for d in range(self.n_directions):
                k = 0 if w_ih.shape[0] == 1 else d
                order = (
                    torch.arange(T, device=x.device).expand(B, T)
                    if d == 0
                    else reverse_within_length(lengths, T)
                )
                h = c = x.new_zeros(B, H)
                for start in range(0, T, chunk):
                    idx = order[:, start : start + chunk]  # (B, n) frames in this direction's reading order
                    z = F.linear(_gather_time(x, idx), w_ih[k], bias[k]).transpose(0, 1).contiguous()
                    out, _, h, c = lstm_forward_loop(z, w_hh[d], h, c, act, RELU_CLIP, hard, False)
                    total.scatter_add_(1, idx[:, :, None].expand(-1, -1, H), out.transpose(0, 1))
        return total

    def extra_repr(self) -> str:
        return (
            f"{self.input_size}, {self.hidden_size}, directions={self.n_directions}, "
            f"activation={self.activation}, gate_activation={self.gate_activation}, "
            f"share_input_weights={self.share_input_weights}"
        )


def _gather_time(x: Tensor, idx: Tensor) -> Tensor:
    """x (B, T, C), idx (B, n) time indices -> (B, n, C)."""
    return torch.gather(x, 1, idx[:, :, None].expand(-1, -1, x.shape[-1]))
