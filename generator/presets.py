"""Named training presets: features + model + training schedule + target + split, as frozen dataclasses.

A Preset is what generator/train.py trains from and what every checkpoint (and the config.json beside it)
records, so generator/infer.py rebuilds exactly the network and features a checkpoint was trained with.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

from generator.audio import FeatureConfig
from generator.errors import InputError
from generator.model import ModelConfig
from generator.split import SplitConfig

Representation = Literal["euler", "sixd", "quat"]
ModelCheckpoint = Literal["final", "best"]
MODEL_CHECKPOINTS: tuple[str, ...] = ("final", "best")

# values per joint of each target representation
REPRESENTATION_WIDTH: dict[str, int] = {"euler": 3, "sixd": 6, "quat": 4}

# The revised setting drops the legs: for the paper's 51-joint skeleton the 8 joints Left/Right UpLeg, Leg,
# Foot, ToeBase; the same pattern catches other skeletons' spellings (Thigh, Knee, Shin, Toe_End).
LEG_JOINTS_PATTERN = r"(UpLeg|Leg|Thigh|Knee|Shin|Calf|Ankle|Foot|Toe)"


class PresetError(InputError):
    """A bad or unknown preset, or a preset dict that does not describe one."""


@dataclass(frozen=True)
class TrainConfig:
    """The optimisation schedule (Adam on the masked MSE of the targets) and which epoch is the model.

    `model_checkpoint`: "final", the last epoch's weights (final.pt; the paper compares its networks' final
    loss), or "best", the epoch of lowest validation loss (best.pt). Training writes both files either way;
    this says which one the run's model is (TrainResult.model_path, the train command's summary).
    """

    epochs: int = 100
    batch_size: int = 8  # sequences (utterances, or windows) per batch, padding masked out of the loss
    learning_rate: float = 1e-3  # Keras' Adam default, which the paper used
    # global L2 norm the gradient is scaled down to (generator/train.py's clip_gradient_norm, which cannot
    # overflow); None: no clipping, as the paper (and Keras by default) does
    grad_clip_norm: float | None = None
    model_checkpoint: ModelCheckpoint = "best"
    # Training sequences: None trains on whole utterances; N cuts each utterance into consecutive windows of
    # N feature frames (the last shorter), each run through the recurrent layer from a zero state, with the
    # audio context of its edge frames taken from the utterance (train_data.windows). Validation, the
    # logged val_loss and inference always run on whole utterances. docs/model.md says why `paper` uses it.
    window_frames: int | None = None

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise PresetError(f"epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            raise PresetError(f"batch_size must be >= 1, got {self.batch_size}")
        if not self.learning_rate > 0:
            raise PresetError(f"learning_rate must be > 0, got {self.learning_rate}")
        if self.grad_clip_norm is not None and not self.grad_clip_norm > 0:
            raise PresetError(f"grad_clip_norm must be > 0 or None, got {self.grad_clip_norm}")
        w = self.window_frames
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or w < 1):
            raise PresetError(f"window_frames must be a whole number >= 1 or None, got {w!r}")
        if self.model_checkpoint not in MODEL_CHECKPOINTS:
            raise PresetError(f"model_checkpoint must be 'final' or 'best', got {self.model_checkpoint!r}")


@dataclass(frozen=True)
class TargetConfig:
    """What the network regresses: each predicted joint's rotation as Euler degrees, 6-D (first two matrix
    columns) or a unit quaternion; plus an optional forward-kinematics position loss. Joints whose names match
    `exclude_joints` (a regex, case-insensitive) are not predicted.

    `normalise`: z-score each output column on the training utterances (False: the network regresses the
    values themselves and its loss is in their unit, deg^2 for Euler angles: the paper). `unwrap` (Euler
    only): unwrap each utterance's angles in time and shift them by whole turns (False: the angles as the BVH
    holds them: the paper). The defaults are the project's improvements, which the checkpoints written before
    these fields existed all used.
    """

    representation: Representation = "euler"
    fk_loss_weight: float = 0.0
    exclude_joints: str | None = None
    normalise: bool = True
    unwrap: bool = True

    def __post_init__(self) -> None:
        if self.representation not in REPRESENTATION_WIDTH:
            raise PresetError(
                f"target representation must be one of {sorted(REPRESENTATION_WIDTH)}, "
                f"got {self.representation!r}"
            )
        if not self.fk_loss_weight >= 0:
            raise PresetError(f"fk_loss_weight must be >= 0, got {self.fk_loss_weight}")
        for name in ("normalise", "unwrap"):
            if not isinstance(getattr(self, name), bool):
                raise PresetError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if self.exclude_joints is not None:
            try:
                re.compile(self.exclude_joints)
            except re.error as exc:
                raise PresetError(
                    f"exclude_joints {self.exclude_joints!r} is not a regular expression: {exc}"
                ) from exc

    @property
    def width(self) -> int:
        return REPRESENTATION_WIDTH[self.representation]

    def excludes(self, joint_name: str) -> bool:
        return (
            self.exclude_joints is not None and re.search(self.exclude_joints, joint_name, re.I) is not None
        )


@dataclass(frozen=True)
class Preset:
    name: str
    features: FeatureConfig = field(default_factory=FeatureConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    split: SplitConfig = field(default_factory=SplitConfig)

    def __post_init__(self) -> None:
        if not self.name:
            raise PresetError("a preset needs a name")

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "features": self.features.to_dict(),
            "model": self.model.to_dict(),
            "train": asdict(self.train),
            "target": asdict(self.target),
            "split": self.split.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Preset:
        expected = {"name", "features", "model", "train", "target", "split"}
        if set(d) != expected:
            raise PresetError(
                f"a preset dict has the keys {sorted(expected)}; got missing {sorted(expected - set(d))}, "
                f"unknown {sorted(set(d) - expected)}"
            )
        try:
            return cls(
                name=d["name"],
                features=FeatureConfig.from_dict(d["features"]),
                model=ModelConfig.from_dict(d["model"]),
                train=TrainConfig(**d["train"]),
                target=TargetConfig(**d["target"]),
                split=SplitConfig.from_dict(d["split"]),
            )
        except (TypeError, ValueError) as exc:  # unknown / missing fields or bad values inside a section
            raise PresetError(f"preset {d.get('name')!r}: {exc}") from exc

    def with_options(
        self,
        *,
        epochs: int | None = None,
        representation: Representation | None = None,
        fk_loss_weight: float | None = None,
    ) -> Preset:
        """A copy with command-line overrides applied; the name records that it was changed."""
        train, target, suffix = self.train, self.target, []
        if epochs is not None and epochs != train.epochs:
            train = replace(train, epochs=epochs)
        if representation is not None and representation != target.representation:
            target = replace(target, representation=representation)
            suffix.append(representation)
        if fk_loss_weight is not None and fk_loss_weight != target.fk_loss_weight:
            target = replace(target, fk_loss_weight=fk_loss_weight)
            suffix.append(f"fk{fk_loss_weight:g}")
        name = "+".join([self.name, *suffix])
        return replace(self, name=name, train=train, target=target)


def _presets() -> dict[str, Preset]:
    # The paper (sections 4-5): the BVH's Euler angles in degrees regressed with a plain MSE (no z-scoring, no
    # unwrapping), 100 epochs, and the final epoch's network is the one compared in Table 1.
    paper = Preset(
        "paper",
        # the paper's recurrent layer as its text writes it (Keras' LSTM with a ReLU cell candidate and
        # output, generator/lstm.py) with Keras' defaults where the paper is silent: the hard-sigmoid gates of
        # Keras before 2.3, its initialisers, batch-norm momentum 0.99 (0.01 in torch's convention). On the
        # demo corpus it diverges (NaN from the third Adam step; docs/model.md, "Training the ReLU LSTM"):
        # `paper-clipped` is the variant that trains
        model=ModelConfig(activation="relu", gate_activation="hard_sigmoid", init="keras", bn_momentum=0.01),
        train=TrainConfig(epochs=100, model_checkpoint="final"),
        target=TargetConfig(normalise=False, unwrap=False),
    )
    # the paper with one departure, named: DeepSpeech's clipped ReLU min(max(0, z), 20) for the cell
    # candidate and output (the architecture the paper follows; not in its text), which bounds h at any
    # sequence length and trains on whole utterances where the plain ReLU diverges
    clipped = replace(paper, name="paper-clipped", model=replace(paper.model, activation="clipped_relu"))
    # the paper's baseline: the same data, parameters and loss with a simple RNN in the LSTM's place (Keras'
    # SimpleRNN: tanh, forward only, no gates)
    rnn = replace(
        paper,
        name="rnn-baseline",
        model=replace(
            paper.model, recurrent="rnn", bidirectional=False, activation="tanh", gate_activation="sigmoid"
        ),
    )
    # the paper's own revision (section 8: 50 ms steps, +-30 frames, 500 epochs, no legs) with the project's
    # training improvements: normalised and unwrapped targets, the best validation epoch, and the recurrent
    # layer of `paper-clipped`
    revised = Preset(
        "paper-revised",
        # 50 ms steps; the window grows with the hop so that no audio between frames goes unseen
        features=replace(paper.features, hop_s=0.05, window_s=0.05, context=30),
        model=clipped.model,
        train=TrainConfig(epochs=500, model_checkpoint="best"),
        target=TargetConfig(exclude_joints=LEG_JOINTS_PATTERN),
    )
    # the demo corpus (generator/democorpus.py) on a CPU in minutes: 20 ms steps with +-12 frames (+-0.24 s,
    # about the paper's +-0.25 s), 128 units of torch's LSTM, a short schedule with a larger step size,
    # normalised targets and the best epoch
    demo = Preset(
        "demo",
        features=replace(paper.features, hop_s=0.02, context=12),
        model=ModelConfig(hidden_units=128),
        train=TrainConfig(epochs=30, batch_size=4, learning_rate=2e-3, grad_clip_norm=5.0),
    )
    demo_rnn = replace(demo, name="demo-rnn", model=replace(demo.model, recurrent="rnn", bidirectional=False))
    demo_sixd = replace(demo, name="demo-sixd", target=TargetConfig(representation="sixd"))
    demo_sixd_fk = replace(
        demo, name="demo-sixd-fk", target=TargetConfig(representation="sixd", fk_loss_weight=0.1)
    )
    return {p.name: p for p in (paper, clipped, revised, rnn, demo, demo_rnn, demo_sixd, demo_sixd_fk)}


PRESETS: dict[str, Preset] = _presets()


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise PresetError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None
