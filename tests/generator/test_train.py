"""Training (generator/train.py, targets.py, losses.py) and presets: reproducibility, checkpoints, resume,
Ctrl-C, target encodings, and on the demo corpus the paper's ordering BiLSTM < simple RNN < mean pose."""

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
from generator.bvh import Motion, Skeleton, write_bvh
from generator.dataset import load_examples
from generator.kinematics import forward_kinematics
from generator.losses import torch_fk, torch_matrices
from generator.model import ModelConfig
from generator.presets import PRESETS, Preset, PresetError, TargetConfig, TrainConfig, get_preset
from generator.rotations import euler_to_matrix_joints, geodesic_angle_deg
from generator.split import SplitConfig
from generator.targets import decode_euler, encode_targets
from generator.train import TrainError, train

ORDERS = ("ZXY", "ZYX", "XYZ", "YXZ", "XZY", "YZX")
SR, FPS = 16000, 50.0


def _write_dataset(root: Path, n: int = 6) -> Path:
    """n short utterances on a 4-joint skeleton whose arm follows the loudness (paper layout)."""
    rng = np.random.default_rng(3)
    names = ("Hips", "Spine", "Arm", "Hand")
    chans = (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),) + (
        ("Zrotation", "Xrotation", "Yrotation"),
    ) * 3
    offsets = np.array([[0, 90, 0], [0, 20, 0], [-15, 20, 0], [-25, 0, 0]])
    sk = Skeleton(names, np.array([-1, 0, 1, 2]), offsets, chans, (None, None, None, np.array([-8.0, 0, 0])))
    (root / "speech").mkdir(parents=True)
    (root / "motion").mkdir()
    for i in range(n):
        dur = 0.8 + 0.1 * i
        t = np.arange(int(dur * SR)) / SR
        env = 0.5 + 0.5 * np.sin(2 * np.pi * (1.2 + 0.3 * i) * t)
        sf.write(
            root / "speech" / f"u{i}.wav", (0.3 * env * np.sin(2 * np.pi * 200 * t)).astype(np.float32), SR
        )
        tm = np.arange(int(round(dur * 60)) + 1) / 60
        euler = rng.normal(0, 1, (tm.size, 4, 3))
        euler[:, 2, 0] += 50 * (0.5 + 0.5 * np.sin(2 * np.pi * (1.2 + 0.3 * i) * tm))
        motion = Motion(sk, 1 / 60, np.zeros((1, sk.n_channels))).with_rotations(euler)
        write_bvh(motion, root / "motion" / f"u{i}.bvh")
    return root


def _preset(**train_kw) -> Preset:
    return Preset(
        "tiny",
        features=FeatureConfig(hop_s=1 / FPS, window_s=0.025, context=2),
        model=ModelConfig(hidden_units=12),
        train=TrainConfig(**({"epochs": 2, "batch_size": 2} | train_kw)),
        split=SplitConfig(n_test=1, val_fraction=0.2),
    )


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory) -> Path:
    return _write_dataset(tmp_path_factory.mktemp("tiny") / "data")


def _losses(result) -> list[tuple[float, float, float]]:
    return [
        (h["train_loss"], h["val_loss"], h["val_euler_mse_deg2"], h["val_wrapped_euler_mse_deg2"])
        for h in result.history
    ]


# ------------------------------------------------------------------------------------------- runs and files


def test_same_seed_same_losses_other_seed_other_losses(tiny_data: Path, tmp_path: Path) -> None:
    a = train(tiny_data, _preset(), tmp_path / "a", seed=5, progress=False)
    b = train(tiny_data, _preset(), tmp_path / "b", seed=5, progress=False)
    c = train(tiny_data, _preset(), tmp_path / "c", seed=6, progress=False)
    assert len(a.history) == 2
    assert _losses(a) == _losses(b)
    assert _losses(a) != _losses(c)


def test_run_folder_contents_and_checkpoint_format(tiny_data: Path, tmp_path: Path) -> None:
    result = train(tiny_data, _preset(), tmp_path / "run", progress=False)
    run = tmp_path / "run"
    for name in ("final.pt", "best.pt", "last.pt", "config.json", "history.csv", "loss.png"):
        assert (run / name).is_file(), name
    ckpt = torch.load(run / "best.pt", weights_only=True)  # plain dicts and tensors only
    assert Preset.from_dict(ckpt["preset"]) == _preset()
    assert ckpt["epoch"] == result.best_epoch
    assert ckpt["predicted_joints"] == ["Hips", "Spine", "Arm", "Hand"]
    assert ckpt["skeleton"]["names"] == ["Hips", "Spine", "Arm", "Hand"]
    assert ckpt["normaliser"]["input_mean"].shape == (26,) and ckpt["normaliser"]["output_std"].shape == (12,)
    assert set(ckpt["split"]) == {"train", "val", "test"} and not set(ckpt["split"]["val"]) & set(
        ckpt["split"]["train"]
    )
    config = json.loads((run / "config.json").read_text())
    assert config["preset"] == _preset().to_dict() and config["seed"] == 0
    with (run / "history.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert float(rows[-1]["val_euler_mse_deg2"]) == pytest.approx(result.history[-1]["val_euler_mse_deg2"])
    assert ckpt["format_version"] == 2 and ckpt["constant_channels"] == ["Hips Xposition", "Hips Yposition",
                                                                       "Hips Zposition"]  # fmt: skip
    assert (run / "loss.png").read_bytes()[:4] == b"\x89PNG"


def test_normaliser_is_fitted_on_training_utterances_only(tiny_data: Path, tmp_path: Path) -> None:
    train(tiny_data, _preset(epochs=1), tmp_path / "run", progress=False)
    ckpt = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    cfg = _preset().features
    train_feats = np.concatenate(
        [ex.features for ex in load_examples(tiny_data, cfg, ckpt["split"]["train"], progress=False)]
    )
    all_names = ckpt["split"]["train"] + ckpt["split"]["val"]
    all_feats = np.concatenate(
        [ex.features for ex in load_examples(tiny_data, cfg, all_names, progress=False)]
    )
    mean = ckpt["normaliser"]["input_mean"].numpy()
    np.testing.assert_allclose(mean, train_feats.mean(0), rtol=1e-4, atol=1e-4)
    assert np.abs(mean - all_feats.mean(0)).max() > 1e-3


def test_resume_continues_exactly(tiny_data: Path, tmp_path: Path) -> None:
    straight = train(tiny_data, _preset(epochs=3), tmp_path / "straight", seed=1, progress=False)
    train(tiny_data, _preset(epochs=1), tmp_path / "resumed", seed=1, progress=False)
    resumed = train(tiny_data, _preset(epochs=1), tmp_path / "resumed", epochs=3, resume=True, progress=False)
    assert [h["epoch"] for h in resumed.history] == [1, 2, 3]
    assert _losses(resumed) == _losses(straight)


def test_existing_run_and_missing_resume_are_refused(tiny_data: Path, tmp_path: Path) -> None:
    with pytest.raises(TrainError, match="last.pt does not exist"):
        train(tiny_data, _preset(), tmp_path / "none", resume=True, progress=False)
    train(tiny_data, _preset(epochs=1), tmp_path / "run", progress=False)
    with pytest.raises(TrainError, match="already holds a run"):
        train(tiny_data, _preset(epochs=1), tmp_path / "run", progress=False)
    other = replace(_preset(), model=ModelConfig(hidden_units=8))
    with pytest.raises(TrainError, match="was trained with"):
        train(tiny_data, other, tmp_path / "run", resume=True, progress=False)


def test_ctrl_c_keeps_the_last_completed_epoch(
    tiny_data: Path, tmp_path: Path, interrupted_evaluation
) -> None:
    result = train(tiny_data, _preset(epochs=5), tmp_path / "run", progress=False)
    assert result.interrupted and len(result.history) == 1
    assert torch.load(result.last_path, weights_only=True)["epoch"] == 1
    assert (tmp_path / "run" / "loss.png").is_file()
    interrupted_evaluation.undo()
    resumed = train(tiny_data, _preset(epochs=2), tmp_path / "run", resume=True, progress=False)
    assert [h["epoch"] for h in resumed.history] == [1, 2] and not resumed.interrupted


@pytest.mark.parametrize(
    ("representation", "fk"), [("sixd", 0.0), ("quat", 0.0), ("sixd", 0.5), ("euler", 0.5)]
)
def test_continuous_targets_and_fk_loss_train(
    tiny_data: Path, tmp_path: Path, representation: str, fk: float
) -> None:
    preset = _preset(epochs=1).with_options(representation=representation, fk_loss_weight=fk)
    result = train(tiny_data, preset, tmp_path / "run", progress=False)
    h = result.history[0]
    assert np.isfinite([h["train_loss"], h["val_loss"], h["val_wrapped_euler_mse_deg2"]]).all()
    # the paper's loss is defined on Euler outputs only
    assert np.isfinite(h["val_euler_mse_deg2"]) == (representation == "euler")
    ckpt = torch.load(result.best_path, weights_only=True)
    assert ckpt["n_out"] == 4 * {"sixd": 6, "quat": 4, "euler": 3}[representation]
    assert (ckpt["normaliser"]["position_scale"] > 1.0) == (fk > 0)  # cm-scale spread of joint positions


def test_train_command(tiny_data: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setitem(PRESETS, "tiny", _preset())
    out = tmp_path / "cli"
    argv = ["train", str(tiny_data), "--preset", "tiny", "-o", str(out), "--epochs", "1", "--no-progress"]
    assert cli.main(argv + ["--target", "sixd"]) == 0
    captured = capsys.readouterr()
    assert f"model {out / 'best.pt'} (best epoch 1)" in captured.out
    assert "epoch 1/1  train_loss" in captured.err  # the per-epoch log line, on stderr without a terminal
    assert json.loads((out / "config.json").read_text())["preset"]["target"]["representation"] == "sixd"
    assert cli.main(argv) == 1  # the run folder exists: refused with a message, not a traceback
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "already holds a run" in err and "Traceback" not in err


# ------------------------------------------------------------------------------------------- target encoding


def test_euler_targets_are_unwrapped_and_centred() -> None:
    angles = np.zeros((5, 1, 3))
    angles[:, 0, 0] = [170, 178, -176, -170, -165]  # crosses +-180 in the file
    target = encode_targets(angles + 360, ["ZXY"], "euler")
    np.testing.assert_allclose(np.diff(target[:, 0]), [8, 6, 6, 5], atol=1e-5)
    assert -180 <= target[:, 0].mean() < 180


@pytest.mark.parametrize("representation", ["euler", "sixd", "quat"])
def test_decode_inverts_encode(representation: str) -> None:
    rng = np.random.default_rng(0)
    euler = np.cumsum(rng.normal(0, 5, (40, 6, 3)), axis=0)  # smooth, with wraps
    euler[:, :, 1] = np.clip(euler[:, :, 1], -80, 80)
    back = decode_euler(encode_targets(euler, ORDERS, representation), ORDERS, representation)
    angle = geodesic_angle_deg(euler_to_matrix_joints(back, ORDERS), euler_to_matrix_joints(euler, ORDERS))
    assert angle.max() < 1e-3
    assert metrics.wrapped_euler_mse_deg2(back, euler) < 1e-6  # same angles up to whole turns


@pytest.mark.parametrize("representation", ["euler", "sixd", "quat"])
def test_torch_rotations_match_numpy(representation: str) -> None:
    rng = np.random.default_rng(1)
    euler = rng.uniform(-170, 170, (7, 6, 3))
    euler[:, :, 1] = rng.uniform(-80, 80, (7, 6))
    y = encode_targets(euler, ORDERS, representation)
    m = torch_matrices(torch.as_tensor(y, dtype=torch.float64)[None], ORDERS, representation)[0].numpy()
    np.testing.assert_allclose(m, euler_to_matrix_joints(euler, ORDERS), atol=1e-6)


def test_torch_fk_matches_kinematics() -> None:
    rng = np.random.default_rng(2)
    names = ("Hips", "Spine", "Arm", "Hand", "Leg")
    chans = (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),) + tuple(
        tuple(f"{a}rotation" for a in order) for order in ("ZYX", "XYZ", "YXZ", "XZY")
    )
    sk = Skeleton(names, np.array([-1, 0, 1, 2, 0]), rng.normal(0, 10, (5, 3)), chans, (None,) * 5)
    euler = rng.uniform(-90, 90, (4, 5, 3))
    motion = Motion(sk, 0.01, np.zeros((1, sk.n_channels))).with_rotations(euler)
    local = torch.as_tensor(euler_to_matrix_joints(motion.rotations_deg(), sk.rotation_orders))[None]
    pos = torch_fk(local, torch.as_tensor(motion.positions()[0]), list(sk.parents))[0].numpy()
    np.testing.assert_allclose(pos, forward_kinematics(motion), atol=1e-9)  # root position channels hold 0


# ------------------------------------------------------------------------------------------- presets


def test_paper_presets() -> None:
    paper, revised, rnn = get_preset("paper"), get_preset("paper-revised"), get_preset("rnn-baseline")
    assert (paper.features.hop_s, paper.features.context, paper.features.fps) == (0.01, 25, 100.0)
    assert (paper.model.hidden_units, paper.model.dropout, paper.model.recurrent) == (256, 0.1, "lstm")
    assert paper.model.bidirectional and paper.train.epochs == 100 and paper.split.val_fraction == 0.1
    assert paper.target == TargetConfig(
        representation="euler", fk_loss_weight=0.0, exclude_joints=None, normalise=False, unwrap=False
    )
    assert (revised.features.hop_s, revised.features.context, revised.features.fps) == (0.05, 30, 20.0)
    assert revised.train.epochs == 500
    assert rnn.model.recurrent == "rnn" and replace(rnn, name="paper", model=paper.model) == paper
    assert get_preset("demo-sixd").target.representation == "sixd"


def test_revised_preset_drops_exactly_the_eight_leg_joints() -> None:
    legs = [f"{side}{part}" for side in ("Left", "Right") for part in ("UpLeg", "Leg", "Foot", "ToeBase")]
    rest = ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm"]
    rest += ["LeftHand", "LeftHandThumb1", "LeftHandIndex3", "RightHandPinky2", "RightArm", "Head_End"]
    target = get_preset("paper-revised").target
    assert [n for n in legs + rest if target.excludes(n)] == legs


def test_preset_dict_round_trip_and_bad_dicts() -> None:
    for preset in PRESETS.values():
        assert Preset.from_dict(json.loads(json.dumps(preset.to_dict()))) == preset
    d = get_preset("paper").to_dict()
    with pytest.raises(PresetError, match="unknown"):
        Preset.from_dict(d | {"extra": 1})
    with pytest.raises(PresetError, match="paper"):
        Preset.from_dict(d | {"train": d["train"] | {"epochs": 0}})
    with pytest.raises(PresetError, match="paper"):
        Preset.from_dict(d | {"model": d["model"] | {"units": 3}})
    with pytest.raises(PresetError, match="unknown preset 'papr'"):
        get_preset("papr")
    with pytest.raises(PresetError, match="representation"):
        TargetConfig(representation="axis-angle")  # type: ignore[arg-type]
    with pytest.raises(PresetError, match="regular expression"):
        TargetConfig(exclude_joints="(Leg")


def test_with_options_names_the_change() -> None:
    p = get_preset("paper").with_options(epochs=3, representation="sixd", fk_loss_weight=0.1)
    assert (p.name, p.train.epochs, p.target.representation, p.target.fk_loss_weight) == (
        "paper+sixd+fk0.1",
        3,
        "sixd",
        0.1,
    )
    assert get_preset("paper").with_options() == get_preset("paper")


# ------------------------------------------------------------------------------------------- the demo corpus


@pytest.fixture(scope="module")
def demo_corpus(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("demo") / "corpus"
    assert cli.main(["demo-corpus", "-o", str(root), "--no-progress"]) == 0
    return root


@pytest.mark.slow
def test_bilstm_beats_simple_rnn_beats_mean_pose_on_the_demo_corpus(
    demo_corpus: Path, tmp_path: Path
) -> None:
    """Table 1's ordering, in its unit (validation Euler MSE, deg^2), with a CI-sized schedule (5 epochs).

    At 20 epochs the demo presets gave BiLSTM 2.5, simple RNN 10.6, mean pose 20.5 deg^2.
    """
    bilstm = train(demo_corpus, get_preset("demo"), tmp_path / "bilstm", epochs=5, progress=False)
    rnn = train(demo_corpus, get_preset("demo-rnn"), tmp_path / "rnn", epochs=5, progress=False)
    assert bilstm.mean_pose_val_euler_mse_deg2 == pytest.approx(rnn.mean_pose_val_euler_mse_deg2)
    mean_pose = bilstm.mean_pose_val_euler_mse_deg2
    bilstm_mse = bilstm.row(bilstm.best_epoch)["val_euler_mse_deg2"]
    rnn_mse = rnn.row(rnn.best_epoch)["val_euler_mse_deg2"]
    assert bilstm_mse < 0.9 * rnn_mse
    assert rnn_mse < 0.9 * mean_pose
    assert bilstm_mse < 0.5 * mean_pose
