"""The speech -> gesture network of Takeuchi et al. (HAI 2017) and its simple-RNN baseline; architecture only.

Sits between the MFCC features of generator/audio.py and the rotation targets that generator/train.py fits and
generator/infer.py turns back into BVH motion.

The paper ("Speech-to-gesture generation with a Bi-Directional LSTM", section 4, figure 1; after DeepSpeech,
Hannun et al. 2014): the input at step t is the MFCC frame t with the C frames before and after it; three
per-frame dense ReLU layers (256 units), each followed by batch norm and 10 % dropout; a bidirectional LSTM
(256 units each way) over the whole utterance whose forward and backward outputs are SUMMED, then batch norm
and dropout; a linear output of n_joints x 3 Euler angles (x 6 for the 6-D target, x 4 for quaternions).

Padding. A batch holds whole utterances of different lengths, padded at the end, with `lengths` (B,) giving
the real frame counts. Padded frames never reach a real frame's output:
- context stacking repeats each utterance's own edge frames (not the padding), as audio.stack_context does;
- batch norm in training computes its mean and variance over the real frames only (MaskedBatchNorm, below);
- the backward direction of the recurrent layer reads each utterance reversed within its own length, so it
  starts at the utterance's last real frame;
- padded output frames are set to zero (the loss masks them anyway).

The recurrent layer (`ModelConfig.activation`, `gate_activation`, `share_input_weights`, `init`). The paper
writes g-bar as "the LSTM computation with activation by the ReLU function": Keras' LSTM(256,
activation="relu"), in which ReLU replaces tanh for the cell candidate and the output while the gates keep
Keras' recurrent_activation (the hard sigmoid in the Keras of 2017): the `paper` preset. On the demo corpus
that network diverges on whole utterances (docs/model.md, "Training the ReLU LSTM"); the `paper-clipped`
preset clips the ReLU at 20, as DeepSpeech does (activation="clipped_relu"; not in the paper's text). torch's
nn.LSTM has tanh built in, so that cell is generator/lstm.py's KerasLSTM (scripted loops with a hand-written
backward pass); with tanh and sigmoid gates and separate directions the layer stays torch's nn.LSTM, as every
checkpoint before these fields used. Where the paper is silent the paper's presets take Keras' defaults
(`init="keras"`: glorot-uniform kernels, orthogonal recurrent kernels, zero biases, forget-gate bias 1; batch
norm momentum 0.99, i.e. `bn_momentum=0.01` here, epsilon 1e-3).

One W(4), b(4) or two. Equations 2-3 give both directions the same input weights W(4) and bias b(4) and each
its own recurrent weights W_r^(f), W_r^(b). Our default reading gives each direction its own input weights
and bias (`share_input_weights=False`), because (1) the paper says the network was implemented in Keras, and
Keras' Bidirectional wrapper builds the backward layer as a copy of the forward one, with its own kernel,
recurrent kernel and bias; sharing the kernel needs a custom layer the paper never mentions; and (2) the
equations are DeepSpeech's (Hannun et al. 2014, eq. 3: the same symbols, g-bar in place of DeepSpeech's
clipped ReLU g), whose recurrent layer is a simple RNN with one weight matrix per term; for an LSTM, with four
gates' weights behind each symbol, the equations are a sketch of the data flow carried over from DeepSpeech,
not a list of the implementation's parameters. `share_input_weights=True` is the literal reading: one W(4),
b(4) for both directions, the recurrent kernels still one per direction.

The simple-RNN baseline. The paper says only "a simple RNN network trained on the same data with the same
parameters" and names the rows of Table 1 "Bi-Directional LSTM" and "Simple RNN". Our reading: the same
network with Keras' SimpleRNN (tanh, 256 units) in the LSTM's place, forward only: the paper was written in
Keras, where SimpleRNN is one-directional unless wrapped in Bidirectional, and the name contrasts
"Bi-Directional" with nothing. `ModelConfig.bidirectional` makes either reading available (a bidirectional
RNN also sums its two directions).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

import torch
from torch import nn
from torch.nn import functional as F

from generator.errors import InputError
from generator.lstm import (
    ACTIVATIONS,
    GATE_ACTIVATIONS,
    INITS,
    Activation,
    GateActivation,
    Init,
    KerasLSTM,
    reverse_within_length,
)

Recurrent = Literal["lstm", "rnn"]


class ModelError(InputError):
    """A bad model configuration or input shape."""


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the network. The input width and context come from audio.FeatureConfig, the output width from
    the target; both are given to GestureNet beside this config."""

    hidden_units: int = 256  # the three dense layers and each direction of the recurrent layer
    n_dense: int = 3
    dropout: float = 0.1
    recurrent: Recurrent = "lstm"
    bidirectional: bool = True
    bn_momentum: float = 0.1  # torch convention (Keras' momentum 0.99 is 0.01 here)
    bn_eps: float = 1e-3  # Keras' BatchNormalization default
    # the recurrent layer's cell candidate and output (Keras' `activation`); "relu" is the paper's g-bar,
    # "clipped_relu" DeepSpeech's min(max(0, z), 20) (not in the paper's text)
    activation: Activation = "tanh"
    # the LSTM's gates (Keras' `recurrent_activation`): "hard_sigmoid", clip(0.2 z + 0.5, 0, 1), was Keras'
    # default until 2.3 (2019), so in the Keras the paper used; "sigmoid" is torch's and today's Keras'
    gate_activation: GateActivation = "sigmoid"
    share_input_weights: bool = False  # one W(4), b(4) for both LSTM directions (module docstring)
    init: Init = "torch"  # "keras": glorot-uniform / orthogonal / zero (forget gate 1) as Keras' layers

    def __post_init__(self) -> None:
        if self.hidden_units < 1:
            raise ModelError(f"hidden_units must be >= 1, got {self.hidden_units}")
        if self.n_dense < 1:
            raise ModelError(f"n_dense must be >= 1, got {self.n_dense}")
        if not 0.0 <= self.dropout < 1.0:
            raise ModelError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.recurrent not in ("lstm", "rnn"):
            raise ModelError(f"recurrent must be 'lstm' or 'rnn', got {self.recurrent!r}")
        if not 0.0 < self.bn_momentum <= 1.0:
            raise ModelError(f"bn_momentum must be in (0, 1], got {self.bn_momentum}")
        if self.bn_eps <= 0:
            raise ModelError(f"bn_eps must be > 0, got {self.bn_eps}")
        for name, allowed in (
            ("activation", ACTIVATIONS), ("gate_activation", GATE_ACTIVATIONS), ("init", INITS)
        ):  # fmt: skip
            if getattr(self, name) not in allowed:
                raise ModelError(f"{name} must be one of {list(allowed)}, got {getattr(self, name)!r}")
        if not isinstance(self.share_input_weights, bool):
            raise ModelError(f"share_input_weights must be true or false, got {self.share_input_weights!r}")
        if self.recurrent == "rnn" and self.activation not in ("tanh", "relu"):
            raise ModelError(
                f"activation {self.activation!r} needs recurrent='lstm': torch's simple RNN has only tanh "
                "and relu"
            )
        if self.recurrent == "rnn" and self.gate_activation != "sigmoid":
            raise ModelError(
                f"gate_activation {self.gate_activation!r} needs recurrent='lstm': a simple RNN has no gates"
            )
        if self.share_input_weights and not (self.recurrent == "lstm" and self.bidirectional):
            raise ModelError(
                "share_input_weights needs a bidirectional LSTM (recurrent='lstm', bidirectional=true), got "
                f"recurrent={self.recurrent!r}, bidirectional={self.bidirectional}"
            )

    @property
    def torch_lstm(self) -> bool:
        """Whether the LSTM is torch's own nn.LSTM cell (tanh, sigmoid gates, a copy per direction)."""
        return (
            self.activation == "tanh" and self.gate_activation == "sigmoid" and not self.share_input_weights
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ModelError(f"unknown ModelConfig fields {sorted(unknown)}")
        return cls(**d)


def frame_mask(lengths: torch.Tensor, n_frames: int) -> torch.Tensor:
    """(B,) lengths -> (B, T) bool, True on real frames."""
    return torch.arange(n_frames, device=lengths.device)[None, :] < lengths[:, None]


def stack_context(x: torch.Tensor, context: int, lengths: torch.Tensor | None = None) -> torch.Tensor:
    """Frame t with frames t-C..t+C beside it: (B, T, D) -> (B, T, (2C+1)*D), oldest frame first.

    Beyond an utterance's edges its first / last REAL frame is repeated (replicate padding per utterance, so
    the padding of a shorter utterance in the batch is never read). Equals audio.stack_context for one
    utterance.
    """
    B, T, D = x.shape
    if lengths is not None:
        # put each utterance's last real frame into its padded tail before replicate-padding the batch
        idx = torch.minimum(torch.arange(T, device=x.device)[None, :], (lengths - 1).clamp(min=0)[:, None])
        x = torch.gather(x, 1, idx[:, :, None].expand(B, T, D))
    padded = F.pad(x.transpose(1, 2), (context, context), mode="replicate")  # (B, D, T + 2C)
    windows = padded.unfold(2, 2 * context + 1, 1)  # (B, D, T, 2C+1)
    return windows.permute(0, 2, 3, 1).reshape(B, T, (2 * context + 1) * D)


def _gather_time(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    return torch.gather(x, 1, idx[:, :, None].expand(-1, -1, x.shape[-1]))


class MaskedBatchNorm(nn.BatchNorm1d):
    """Batch norm over the feature axis of (B, T, D) whose training statistics come from real frames only.

    Same parameters and buffers as nn.BatchNorm1d (weight, bias, running_mean, running_var), so a state dict
    reads like Keras'/torch's ordinary batch norm; in eval mode it is the ordinary per-frame affine map.
    """

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:  # (B, T, D), (B, T)
        if not self.training:
            return F.batch_norm(
                x.reshape(-1, x.shape[-1]), self.running_mean, self.running_var, self.weight, self.bias,
                False, 0.0, self.eps,
            ).reshape(x.shape)  # fmt: skip
        m = mask[..., None].to(x.dtype)  # (B, T, 1)
        n = m.sum()
        if n < 2:
            raise ModelError(f"batch norm in training needs at least 2 real frames, got {int(n)}")
        mean = (x * m).sum(dim=(0, 1)) / n  # (D,)
        var = (((x - mean) ** 2) * m).sum(dim=(0, 1)) / n  # biased, as batch norm normalises with
        with torch.no_grad():
            self.num_batches_tracked += 1
            self.running_mean.lerp_(mean, self.momentum)
            self.running_var.lerp_(var * n / (n - 1), self.momentum)
        return (x - mean) * torch.rsqrt(var + self.eps) * self.weight + self.bias


class GestureNet(nn.Module):
    """MFCC frames (B, T, n_mfcc) + lengths (B,) -> rotation targets (B, T, n_out), zero on padded frames."""

    def __init__(self, cfg: ModelConfig, *, n_mfcc: int, context: int, n_out: int) -> None:
        super().__init__()
        if n_mfcc < 1 or context < 0 or n_out < 1:
            raise ModelError(f"need n_mfcc >= 1, context >= 0, n_out >= 1; got {n_mfcc}, {context}, {n_out}")
        self.cfg, self.n_mfcc, self.context, self.n_out = cfg, n_mfcc, context, n_out
        H = cfg.hidden_units
        widths = [(2 * context + 1) * n_mfcc] + [H] * cfg.n_dense
        self.dense = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:], strict=True))
        self.dense_bn = nn.ModuleList(
            MaskedBatchNorm(H, eps=cfg.bn_eps, momentum=cfg.bn_momentum) for _ in range(cfg.n_dense)
        )
        self.recurrent: nn.Module
        self.recurrent_backward: nn.Module | None = None
        if cfg.recurrent == "lstm" and not cfg.torch_lstm:
            self.recurrent = KerasLSTM(
                H, H, bidirectional=cfg.bidirectional, activation=cfg.activation,
                gate_activation=cfg.gate_activation, share_input_weights=cfg.share_input_weights,
                init=cfg.init,
            )  # fmt: skip
        else:
            rnn_cls = nn.LSTM if cfg.recurrent == "lstm" else nn.RNN
            kwargs = {} if cfg.recurrent == "lstm" else {"nonlinearity": cfg.activation}
            # a bidirectional layer as two one-directional ones: the backward one reads each utterance
            # reversed within its own length, so on padded batches it starts at the last real frame without
            # packing (torch's packed-sequence backward on CPU costs time quadratic in the utterance length)
            self.recurrent = rnn_cls(H, H, batch_first=True, **kwargs)
            if cfg.bidirectional:
                self.recurrent_backward = rnn_cls(H, H, batch_first=True, **kwargs)
        self.recurrent_bn = MaskedBatchNorm(H, eps=cfg.bn_eps, momentum=cfg.bn_momentum)
        self.dropout = nn.Dropout(cfg.dropout)
        self.out = nn.Linear(H, n_out)
        if cfg.init == "keras":
            self._keras_init()

    def _keras_init(self) -> None:
        """Keras' initialisers (glorot-uniform kernels, zero biases; the LSTM's own in KerasLSTM) in place of
        torch's; batch norm starts at scale 1, shift 0 in both."""
        with torch.no_grad():
            for layer in [*self.dense, self.out]:
                nn.init.xavier_uniform_(layer.weight)  # glorot uniform: fans in_features and out_features
                layer.bias.zero_()
            for rnn in (self.recurrent, self.recurrent_backward):
                if isinstance(rnn, nn.RNNBase):  # torch's nn.LSTM / nn.RNN, weights (gates x H, in)
                    nn.init.xavier_uniform_(rnn.weight_ih_l0)
                    nn.init.orthogonal_(rnn.weight_hh_l0)  # orthonormal columns, as Keras' (H, 4H) rows
                    rnn.bias_ih_l0.zero_()
                    rnn.bias_hh_l0.zero_()
                    if isinstance(rnn, nn.LSTM):  # unit_forget_bias (torch adds its two biases)
                        rnn.bias_ih_l0[rnn.hidden_size : 2 * rnn.hidden_size] = 1.0

    def forward(
        self, mfcc: torch.Tensor, lengths: torch.Tensor | None = None, *, with_context: bool = False
    ) -> torch.Tensor:
        """(B, T, n_mfcc) + lengths (B,) -> (B, T, n_out). With `with_context`, each row also holds the C
        frames of audio before its first frame and after its last real one (a window cut from a longer
        utterance, generator/train_data.py's `windows`): read as context only, so the input is
        (B, T + 2C, n_mfcc) and `lengths` counts the frames predicted."""
        B, T_in, _ = mfcc.shape
        T = T_in - 2 * self.context if with_context else T_in
        if lengths is None:
            lengths = torch.full((B,), T, dtype=torch.long, device=mfcc.device)
        self.check_input(mfcc, lengths, with_context=with_context)
        mask = frame_mask(lengths, T)  # (B, T)
        h = self.frame_layers(mfcc, lengths, mask, with_context=with_context)
        return self.sequence_layers(h, lengths, mask)

    def check_input(self, mfcc: torch.Tensor, lengths: torch.Tensor, *, with_context: bool = False) -> None:
        B, T, D = mfcc.shape
        if D != self.n_mfcc:
            raise ModelError(f"input has {D} features per frame, the model was built for {self.n_mfcc}")
        if with_context:
            T -= 2 * self.context
        if lengths.shape != (B,) or T < 1 or int(lengths.min()) < 1 or int(lengths.max()) > T:
            extra = f" (input frames less 2 x {self.context} of context)" if with_context else ""
            raise ModelError(f"lengths must be (B,)={B} values in [1, {T}]{extra}, got {lengths.tolist()}")

    def frame_layers(
        self, mfcc: torch.Tensor, lengths: torch.Tensor, mask: torch.Tensor, *, with_context: bool = False
    ) -> torch.Tensor:
        """Context stacking and the dense layers, each frame on its own: (B, T, n_mfcc) -> (B, T, H);
        with `with_context` (B, T + 2C, n_mfcc) -> (B, T, H) (see forward).

        In eval mode a frame's output depends only on its 2C+1 input frames, so inference may run this on
        overlapping stretches of a long utterance (generator/infer.py does) to bound memory.
        """
        C = self.context
        if with_context:
            # stack over the whole row, context frames included, then keep the frames predicted: each reads
            # its real neighbours across the window's edges
            h = stack_context(mfcc, C, lengths + 2 * C)[:, C : mfcc.shape[1] - C]
        else:
            h = stack_context(mfcc, C, lengths)  # (B, T, (2C+1)*n_mfcc)
        for layer, bn in zip(self.dense, self.dense_bn, strict=True):
            h = self.dropout(bn(F.relu(layer(h)), mask))  # (B, T, H)
        return h

    def sequence_layers(self, h: torch.Tensor, lengths: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The recurrent layer over whole utterances and the output layer: (B, T, H) -> (B, T, n_out)."""
        return self.output_layers(self.recurrent_layer(h, lengths), mask)

    def recurrent_layer(self, h: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """h4, over whole utterances: (B, T, H) -> (B, T, H), the forward and backward outputs summed."""
        if isinstance(self.recurrent, KerasLSTM):
            return self.recurrent(h, lengths)
        r, _ = self.recurrent(h)  # (B, T, H); padding comes after the real frames: never reaches them
        if self.recurrent_backward is not None:
            rev = reverse_within_length(lengths, h.shape[1])  # (B, T) time indices
            rb, _ = self.recurrent_backward(_gather_time(h, rev))
            r = r + _gather_time(rb, rev)
        return r

    def output_layers(self, r: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Batch norm, dropout and the linear output after the recurrent layer: (B, T, H) -> (B, T, n_out),
        zero on padded frames. Per frame in eval mode, so inference may run it on stretches of frames."""
        h = self.dropout(self.recurrent_bn(r, mask))
        return self.out(h) * mask[..., None]
