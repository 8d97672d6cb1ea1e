"""The paper's training, exactly (issue 11): the `paper` and `rnn-baseline` presets regress the BVH's Euler
angles in degrees with a plain MSE and keep the final epoch's model; the number they log per epoch is the one
function that defines Table 1's loss (generator.metrics.euler_mse_deg2); `paper-revised` keeps our
improvements (normalisation, unwrapped targets, the best validation epoch)."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import torch

from generator import cli, metrics
from generator.audio import FeatureConfig
from generator.bvh import Motion, Skeleton, read_bvh, write_bvh
from generator.checkpoint import load_checkpoint
from generator.dataset import load_examples
from generator.infer import predict
from generator.model import ModelConfig
from generator.presets import PRESETS, Preset, TargetConfig, TrainConfig, get_preset
from generator.rotations import resample_motion
from generator.split import SplitConfig
from generator.targets import encode_targets
from generator.train import HISTORY_COLUMNS, TrainError, train

SR = 16000


def _write_dataset(root: Path, n: int = 6) -> Path:
    """n utterances at 60 fps on a 3-joint skeleton; the root's Z angle crosses +-180 in the file."""
    rng = np.random.default_rng(7)
    chans = (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),) + (
        ("Zrotation", "Xrotation", "Yrotation"),
    ) * 2
    offsets = np.array([[0, 90, 0], [-15, 40, 0], [-25, 0, 0]])
    sk = Skeleton(
        ("Hips", "Arm", "Hand"), np.array([-1, 0, 1]), offsets, chans, (None, None, np.array([-8.0, 0, 0]))
    )
    (root / "speech").mkdir(parents=True)
    (root / "motion").mkdir()
    for i in range(n):
        dur = 0.9 + 0.1 * i
        t = np.arange(int(dur * SR)) / SR
        env = 0.5 + 0.5 * np.sin(2 * np.pi * (1.1 + 0.3 * i) * t)
        wav = (0.3 * env * np.sin(2 * np.pi * 190 * t)).astype(np.float32)
        sf.write(root / "speech" / f"u{i}.wav", wav, SR)
        tm = np.arange(int(round(dur * 60)) + 1) / 60
        euler = rng.normal(0, 1, (tm.size, 3, 3))
        euler[:, 1, 0] += 45 * (0.5 + 0.5 * np.sin(2 * np.pi * (1.1 + 0.3 * i) * tm))
        euler[:, 0, 0] = (euler[:, 0, 0] + 172 + 12 * np.sin(2 * np.pi * tm) + 180) % 360 - 180
        motion = Motion(sk, 1 / 60, np.zeros((1, sk.n_channels))).with_rotations(
            euler, root_positions=np.tile([0.0, 90.0, 0.0], (tm.size, 1))
        )
        write_bvh(motion, root / "motion" / f"u{i}.bvh", precision=4)
    return root


def _preset(*, paper: bool, epochs: int = 3) -> Preset:
    """A tiny preset with the paper's target and checkpoint (paper=True) or the revised ones."""
    return Preset(
        "tiny-paper" if paper else "tiny-revised",
        features=FeatureConfig(hop_s=0.02, window_s=0.025, context=2),
        model=ModelConfig(hidden_units=12),
        train=TrainConfig(epochs=epochs, batch_size=2, model_checkpoint="final" if paper else "best"),
        target=TargetConfig(normalise=not paper, unwrap=not paper),
        split=SplitConfig(n_test=1, val_fraction=0.2),
    )


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return _write_dataset(tmp_path_factory.mktemp("paper") / "data")


@pytest.fixture(scope="module")
def paper_run(data, tmp_path_factory):
    return train(data, _preset(paper=True), tmp_path_factory.mktemp("run") / "paper", progress=False)


# ------------------------------------------------------------------------------------------------ presets


def test_paper_presets_regress_the_bvh_angles_and_keep_the_final_epoch():
    paper, rnn = get_preset("paper"), get_preset("rnn-baseline")
    for preset in (paper, rnn):
        assert preset.target == TargetConfig(representation="euler", normalise=False, unwrap=False)
        assert preset.train.epochs == 100 and preset.train.model_checkpoint == "final"
        assert preset.features == FeatureConfig()  # 10 ms hop, 25 ms window, +-25 frames, 26 MFCC
    assert rnn.model.recurrent == "rnn" and not rnn.model.bidirectional
    assert paper.model.recurrent == "lstm" and paper.model.bidirectional and paper.model.hidden_units == 256
    # the paper's recurrent layer: Keras' LSTM(256, activation="relu") as the text writes it, Keras' 2017
    # defaults: hard-sigmoid gates, its initialisers, momentum 0.99
    assert (paper.model.activation, paper.model.gate_activation) == ("relu", "hard_sigmoid")
    assert (paper.model.init, paper.model.bn_momentum) == ("keras", 0.01)
    assert paper.train.window_frames is None and paper.train.grad_clip_norm is None  # whole utterances
    assert paper.train.learning_rate == 1e-3  # Keras' Adam default
    # Keras' SimpleRNN: tanh, and none of the LSTM's gates
    assert (rnn.model.activation, rnn.model.gate_activation) == ("tanh", "sigmoid")
    # paper-clipped: the one named departure, DeepSpeech's ceiling of 20 on that ReLU; the revision uses it
    clipped = get_preset("paper-clipped")
    assert clipped.model.activation == "clipped_relu" and clipped.name == "paper-clipped"
    assert replace(clipped, name="paper", model=paper.model) == paper
    assert get_preset("paper-revised").model == clipped.model


def test_revised_preset_keeps_our_improvements():
    revised = get_preset("paper-revised")
    assert revised.target.normalise and revised.target.unwrap and revised.target.exclude_joints
    assert revised.train.model_checkpoint == "best" and revised.train.epochs == 500


def test_demo_presets_train_as_before():
    """make demo's preset is not the paper's: its outputs change only where issue 11 requires."""
    demo = get_preset("demo")
    assert demo.model == ModelConfig(hidden_units=128)  # torch's tanh nn.LSTM, as before
    assert demo.target == TargetConfig() and demo.target.normalise and demo.target.unwrap
    assert demo.train.model_checkpoint == "best"
    assert get_preset("demo-rnn").train.model_checkpoint == "best"


def test_a_preset_dict_without_the_new_fields_reads_as_before():
    """Checkpoints written before these fields existed were all normalised, unwrapped and best-epoch."""
    d = get_preset("demo").to_dict()
    del d["target"]["normalise"], d["target"]["unwrap"], d["train"]["model_checkpoint"]
    assert Preset.from_dict(d) == get_preset("demo")


def test_bad_model_checkpoint_is_refused():
    with pytest.raises(ValueError, match="model_checkpoint must be 'final' or 'best', got 'last'"):
        TrainConfig(model_checkpoint="last")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------------ targets


def test_paper_targets_are_the_angles_as_the_file_holds_them():
    angles = np.zeros((5, 1, 3))
    angles[:, 0, 0] = [170, 178, -176, -170, -165]  # crosses +-180 in the file
    np.testing.assert_array_equal(
        encode_targets(angles, ["ZXY"], "euler", unwrap=False).reshape(5, 3), angles[:, 0]
    )
    unwrapped = encode_targets(angles, ["ZXY"], "euler", unwrap=True)
    assert np.diff(unwrapped[:, 0]).max() < 10  # the revised target is continuous instead


def test_resampling_keeps_each_angle_on_the_turn_the_file_holds():
    channels = (("Zrotation", "Xrotation", "Yrotation"),)
    sk = Skeleton(("Hips",), np.array([-1]), np.zeros((1, 3)), channels, (None,))
    z = np.array([170.0, 178.0, -176.0, -170.0, -165.0, -160.0, -150.0])
    motion = Motion(sk, 1 / 60, np.stack([z, np.zeros(7), np.zeros(7)], axis=1))
    continuous = resample_motion(motion, 50.0)
    recorded = resample_motion(motion, 50.0, turns="recorded")
    assert continuous.values[:, 0].max() > 180  # unwrapped on the first frame's turn
    assert recorded.values[:, 0].max() < 180 and recorded.values[:, 0].min() >= -180
    turns = (recorded.values - continuous.values) / 360.0  # the same angles, whole turns apart
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)
    same = resample_motion(motion, 60.0, turns="recorded")
    np.testing.assert_array_equal(same.values, motion.values)


def test_training_examples_hold_the_files_turns(data):
    (ex,) = load_examples(data, _preset(paper=True).features, ["u0"], cache=False, progress=False)
    z = ex.motion.rotations_deg()[:, 0, 0]
    recorded = read_bvh(data / "motion" / "u0.bvh").rotations_deg()[:, 0, 0]
    assert recorded.max() > 170 and recorded.min() < -170  # the file wraps ...
    assert z.max() < 180 and z.min() >= -180 and np.ptp(z) > 340  # ... and so does the paper's target


# ------------------------------------------------------------------------------------------------ training


def _validation_mse(run_dir: Path, checkpoint: str, data: Path) -> float:
    """The paper's loss recomputed from the files: the checkpoint's raw output on the validation utterances
    against their angles at the feature rate, through the one Table 1 function."""
    gen = load_checkpoint(run_dir / checkpoint)
    names = gen.info["split"]["val"]
    examples = load_examples(data, gen.preset.features, names, progress=False)
    pred = [predict(gen, ex.features).reshape(len(ex.features), len(gen.joints), 3) for ex in examples]
    true = [ex.motion.rotations_deg()[:, list(gen.joints)] for ex in examples]
    return metrics.euler_mse_deg2(np.concatenate(pred), np.concatenate(true))


def test_paper_loss_is_logged_in_degrees_squared_and_is_table_ones_function(paper_run, data):
    history = paper_run.history
    assert [h["epoch"] for h in history] == [1, 2, 3]
    for row in history:
        # the objective itself is the plain MSE of the angles: the same number as the metric, in deg^2
        assert row["val_loss"] == pytest.approx(row["val_euler_mse_deg2"], rel=1e-5)
    final = history[-1]
    assert _validation_mse(paper_run.out_dir, "final.pt", data) == pytest.approx(
        final["val_euler_mse_deg2"], rel=1e-5
    )
    assert final["val_euler_mse_deg2"] > 100  # degrees, not z-scores: the root sits near +-180
    # the wrap-aware error has its own name and is never larger
    assert final["val_wrapped_euler_mse_deg2"] <= final["val_euler_mse_deg2"] + 1e-9
    with (paper_run.out_dir / "history.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == HISTORY_COLUMNS
    assert float(rows[-1]["val_euler_mse_deg2"]) == pytest.approx(final["val_euler_mse_deg2"])


def test_paper_run_uses_raw_targets(paper_run):
    ckpt = torch.load(paper_run.final_path, weights_only=True)
    norm = ckpt["normaliser"]
    assert torch.equal(norm["output_mean"], torch.zeros_like(norm["output_mean"]))
    assert torch.equal(norm["output_std"], torch.ones_like(norm["output_std"]))


def test_the_final_epoch_is_the_paper_model_and_best_is_kept_as_such(paper_run):
    run = paper_run.out_dir
    assert paper_run.final_path == run / "final.pt" and paper_run.model_path == run / "final.pt"
    assert paper_run.best_path == run / "best.pt" and paper_run.best_path.is_file()
    final = torch.load(run / "final.pt", weights_only=True)
    best = torch.load(run / "best.pt", weights_only=True)
    assert final["epoch"] == 3
    losses = [h["val_loss"] for h in paper_run.history]
    assert best["epoch"] == paper_run.best_epoch == 1 + int(np.argmin(losses))
    for key, value in torch.load(run / "last.pt", weights_only=True)["model_state"].items():
        assert torch.equal(value, final["model_state"][key])  # last.pt: the same epoch, kept for --resume
    assert json.loads((run / "config.json").read_text())["preset"]["train"]["model_checkpoint"] == "final"


def test_revised_run_keeps_normalisation_and_the_best_epoch(data, tmp_path):
    result = train(data, _preset(paper=False), tmp_path / "revised", progress=False)
    assert result.model_path == result.best_path == tmp_path / "revised" / "best.pt"
    assert result.final_path == tmp_path / "revised" / "final.pt" and result.final_path.is_file()
    ckpt = torch.load(result.best_path, weights_only=True)
    std = ckpt["normaliser"]["output_std"]
    assert not torch.equal(std, torch.ones_like(std))
    row = result.history[result.best_epoch - 1]
    # normalised units are not degrees; the Euler MSE is still in deg^2, against the unwrapped target
    assert row["val_loss"] < 10 and row["val_euler_mse_deg2"] > row["val_loss"]
    # no prediction is half a turn off its target here, so the wrap-aware error is the same number
    assert row["val_wrapped_euler_mse_deg2"] == pytest.approx(row["val_euler_mse_deg2"], rel=1e-6)


def test_an_interrupted_run_has_no_final_model(data, tmp_path, interrupted_evaluation):
    result = train(data, _preset(paper=True, epochs=3), tmp_path / "run", progress=False)
    assert result.interrupted and result.final_path is None and result.model_path is None
    assert not (tmp_path / "run" / "final.pt").exists()
    interrupted_evaluation.undo()
    resumed = train(data, _preset(paper=True, epochs=3), tmp_path / "run", resume=True, progress=False)
    assert resumed.final_path == tmp_path / "run" / "final.pt"
    assert torch.load(resumed.final_path, weights_only=True)["epoch"] == 3


def test_train_command_names_the_model_and_the_papers_loss(data, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(PRESETS, "tiny-paper", _preset(paper=True, epochs=1))
    out = tmp_path / "cli"
    argv = ["train", str(data), "--preset", "tiny-paper", "-o", str(out), "--no-progress"]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert f"model {out / 'final.pt'} (final epoch 1)" in captured.out
    assert "deg^2" in captured.out and "Table 1" in captured.out
    assert "val_euler_mse_deg2" in captured.err  # the per-epoch log line


def _diverging_preset() -> Preset:
    """The paper's plain-ReLU LSTM at a step size that overflows it within two steps."""
    p = _preset(paper=True, epochs=3)
    model = ModelConfig(hidden_units=12, activation="relu", gate_activation="hard_sigmoid", init="keras")
    return replace(p, name="tiny-relu", model=model, train=replace(p.train, learning_rate=1e4))


def test_training_stops_when_the_weights_diverge_and_says_where(data, tmp_path, monkeypatch, capsys):
    """The paper's ReLU LSTM can diverge (docs/model.md): training stops at the step that left the weights
    non-finite rather than running its remaining epochs on NaN, and names the variant that trains."""
    with pytest.raises(TrainError) as info:
        train(data, _diverging_preset(), tmp_path / "run", progress=False)
    message = str(info.value)
    assert message.startswith("tiny-relu: training diverged at epoch 1, step 2: the batch loss is nan deg^2")
    assert "no epoch had finished" in message and "preset paper-clipped" in message
    assert not (tmp_path / "run" / "best.pt").exists() and not (tmp_path / "run" / "final.pt").exists()
    # the command line: exit 1 with the message, as for any input it cannot use
    monkeypatch.setitem(PRESETS, "tiny-relu", _diverging_preset())
    argv = ["train", str(data), "--preset", "tiny-relu", "-o", str(tmp_path / "cli"), "--no-progress"]
    assert cli.main(argv) == 1
    assert "error: tiny-relu: training diverged at epoch 1, step 2" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------ checkpoints


def _as_format_1(ckpt: dict) -> dict:
    """A checkpoint as this project wrote it before issue 11: no new preset fields, old metadata keys."""
    old = {k: v for k, v in ckpt.items() if not k.startswith("mean_pose") and k != "constant_channels"}
    old["preset"] = json.loads(json.dumps(ckpt["preset"]))
    del old["preset"]["target"]["normalise"], old["preset"]["target"]["unwrap"]
    del old["preset"]["train"]["model_checkpoint"]
    return old | {"format_version": 1, "mean_pose_val_euler_deg2": 1.0}


def test_format_1_checkpoints_load_for_inference_but_do_not_resume(data, tmp_path):
    result = train(data, _preset(paper=False, epochs=1), tmp_path / "run", progress=False)
    old = _as_format_1(torch.load(result.best_path, weights_only=True))
    torch.save(old, tmp_path / "old.pt")
    gen = load_checkpoint(tmp_path / "old.pt")
    assert gen.preset.target.normalise and gen.preset.target.unwrap  # what every format-1 run used
    assert gen.preset.train.model_checkpoint == "best"
    torch.save(old, tmp_path / "run" / "last.pt")
    with pytest.raises(ValueError, match=r"checkpoint format 1, this version writes 2"):
        train(data, _preset(paper=False, epochs=2), tmp_path / "run", resume=True, progress=False)


def test_a_newer_checkpoint_format_is_refused(paper_run, tmp_path):
    ckpt = torch.load(paper_run.final_path, weights_only=True)
    torch.save(ckpt | {"format_version": 3}, tmp_path / "new.pt")
    with pytest.raises(
        ValueError, match=r"new\.pt: checkpoint format version 3; this generator reads versions 1, 2"
    ):
        load_checkpoint(tmp_path / "new.pt")
