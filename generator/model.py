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


def reverse_within_length(lengths: torch.Tensor, n_frames: int) -> torch.Tensor:
    """(B, T) time indices reversing frames 0..length-1 of each utterance, its padding left in place."""
    t = torch.arange(n_frames, device=lengths.device)[None, :]
    return torch.where(t < lengths[:, None], lengths[:, None] - 1 - t, t)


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
        rnn_cls = nn.LSTM if cfg.recurrent == "lstm" else nn.RNN
        kwargs = {} if cfg.recurrent == "lstm" else {"nonlinearity": "tanh"}
        # a bidirectional layer as two one-directional ones: the backward one reads each utterance reversed
        # within its own length, so on padded batches it starts at the last real frame without packing
        # (torch's packed-sequence backward on CPU costs time quadratic in the utterance length)
        self.recurrent = rnn_cls(H, H, batch_first=True, **kwargs)
        self.recurrent_backward = rnn_cls(H, H, batch_first=True, **kwargs) if cfg.bidirectional else None
        self.recurrent_bn = MaskedBatchNorm(H, eps=cfg.bn_eps, momentum=cfg.bn_momentum)
        self.dropout = nn.Dropout(cfg.dropout)
        self.out = nn.Linear(H, n_out)

    def forward(self, mfcc: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        B, T, _ = mfcc.shape
        if lengths is None:
            lengths = torch.full((B,), T, dtype=torch.long, device=mfcc.device)
        self.check_input(mfcc, lengths)
        mask = frame_mask(lengths, T)  # (B, T)
        return self.sequence_layers(self.frame_layers(mfcc, lengths, mask), lengths, mask)

    def check_input(self, mfcc: torch.Tensor, lengths: torch.Tensor) -> None:
        B, T, D = mfcc.shape
        if D != self.n_mfcc:
            raise ModelError(f"input has {D} features per frame, the model was built for {self.n_mfcc}")
        if lengths.shape != (B,) or int(lengths.min()) < 1 or int(lengths.max()) > T:
            raise ModelError(f"lengths must be (B,)={B} values in [1, {T}], got {lengths.tolist()}")

    def frame_layers(self, mfcc: torch.Tensor, lengths: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Context stacking and the dense layers, each frame on its own: (B, T, n_mfcc) -> (B, T, H).

        In eval mode a frame's output depends only on its 2C+1 input frames, so inference may run this on
        overlapping stretches of a long utterance (generator/infer.py does) to bound memory.
        """
        h = stack_context(mfcc, self.context, lengths)  # (B, T, (2C+1)*n_mfcc)
        for layer, bn in zip(self.dense, self.dense_bn, strict=True):
            h = self.dropout(bn(F.relu(layer(h)), mask))  # (B, T, H)
        return h

    def sequence_layers(self, h: torch.Tensor, lengths: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The recurrent layer over whole utterances and the output layer: (B, T, H) -> (B, T, n_out)."""
        r, _ = self.recurrent(h)  # (B, T, H); padding comes after the real frames, so it never reaches them
        if self.recurrent_backward is not None:
            rev = reverse_within_length(lengths, h.shape[1])  # (B, T) time indices
            rb, _ = self.recurrent_backward(_gather_time(h, rev))
            r = r + _gather_time(rb, rev)  # forward + backward outputs summed: (B, T, H)
        h = self.dropout(self.recurrent_bn(r, mask))
        return self.out(h) * mask[..., None]  # (B, T, n_out)
