"""The demo corpus: a deterministic, licence-clean synthetic speech + motion dataset in the paper's layout.

`python -m generator demo-corpus -o DIR` writes what dataset-info, train, stimuli and the study can run on
without real data; SPEECH and MOTION_RULE below say what is in it (both are saved in DIR/demo_corpus.json).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf
from scipy.ndimage import gaussian_filter1d

from generator.bvh import Motion, Skeleton, write_bvh
from generator.errors import InputError
from generator.progress import progress_bar
from generator.split import SplitConfig, make_split, save_split

log = logging.getLogger(__name__)

# What the audio is; saved in demo_corpus.json.
SPEECH = """\
16 kHz mono, 16-bit. Syllables at about 4.5 Hz in phrases of 3-9 with pauses of 0.25-0.7 s between them;
each syllable is a harmonic source on a moving pitch contour (declination over the phrase, accents on
stressed syllables) shaped by two vowel formants, with a noise burst at some onsets. Peak level 0.5.
"""

# How the motion follows the audio; saved in demo_corpus.json, checked by tests/generator/test_democorpus.py.
MOTION_RULE = """\
60 fps, a 51-joint humanoid with 3-joint fingers, root 6 channels, all rotations ZXY. With e(t) the syllable
loudness envelope (0 in pauses, up to 1) smoothed by a Gaussian of 0.15 s, b(t) the beats (e smoothed by
0.04 s minus e) and p(t) the relative pitch (f0 / speaker mean - 1 where voiced, smoothed by 0.08 s), at frame
time t with the lead L (lead_s, default 0.4 s: the gesture stroke comes before the speech):
- arms: the upper arm rises (40 deg per unit) and swings forward (45), the elbow flexes (80) with e(t + L),
  the right arm with full gain (x0.9-1.1 per utterance), the left with 0.55 of it; the wrist bends (10) with
  it; b(t + L) flicks the elbow (30) and the wrist (40);
- fingers uncurl as e(t + L) rises; the shoulders shrug (6) and the spine leans forward (6 + 3 + 3) with it;
- head: nods by -25 * p(t + L - 0.1) degrees (up on high pitch) and 6 * b(t + L);
- idle: as e(t + L) falls to 0 a slow sway (0.2-0.3 Hz) of hips, spine, head and root takes over;
- noise: every rotation channel gets Gaussian noise smoothed over 0.25 s, noise_deg (1) degrees RMS.
L is longer than the paper's +-0.25 s feature context, so the future audio a bidirectional LSTM sees predicts
the motion better than the past a forward-only RNN sees, as in real gesture; a motion of another utterance
does not follow this audio, which is what the study's mismatched condition shows.
"""

CONFIG_FILE = "demo_corpus.json"
CONTROL_RATE_HZ = 1000  # rate of the plan curves (envelope, pitch, formants) before audio and motion sampling
ROOT_HEIGHT_CM = 95.0
MIN_DURATION_S = 1.5  # room for the lead-in and end silences and a phrase of at least two syllables

# (F1, F2) in Hz of five vowels (a, e, i, o, u); F3 is fixed
_VOWELS = np.array([[730.0, 1090.0], [530.0, 1840.0], [270.0, 2290.0], [570.0, 840.0], [300.0, 870.0]])
_F3_HZ = 2500.0
_FORMANT_BW_HZ = np.array([90.0, 130.0, 200.0])


class DemoCorpusError(InputError):
    """A bad demo-corpus configuration or an output folder the demo corpus may not write into."""


@dataclass(frozen=True)
class DemoConfig:
    """What the demo corpus is made of; saved as demo_corpus.json beside the files."""

    n: int = 64
    seed: int = 0
    sr: int = 16000
    fps: int = 60
    min_s: float = 2.0
    max_s: float = 8.0
    lead_s: float = 0.4  # the gesture stroke precedes the speech by this much
    syllable_hz: float = 4.5
    noise_deg: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.n, int) or self.n < 20:
            raise DemoCorpusError(f"DemoConfig.n = {self.n!r}: need at least 20 utterances (15 are held out)")
        if not isinstance(self.sr, int) or self.sr < 8000:
            raise DemoCorpusError(f"DemoConfig.sr = {self.sr!r}: expected an integer rate >= 8000 Hz")
        if not isinstance(self.fps, int) or not 1 <= self.fps <= 240:
            raise DemoCorpusError(f"DemoConfig.fps = {self.fps!r}: expected an integer from 1 to 240")
        if not MIN_DURATION_S <= self.min_s <= self.max_s:
            raise DemoCorpusError(
                f"DemoConfig: need {MIN_DURATION_S} <= min_s ({self.min_s}) <= max_s ({self.max_s})"
            )
        if not 0.0 <= self.lead_s <= 1.0:
            raise DemoCorpusError(f"DemoConfig.lead_s = {self.lead_s}: expected 0 to 1 s")
        if not 2.0 <= self.syllable_hz <= 8.0:
            raise DemoCorpusError(f"DemoConfig.syllable_hz = {self.syllable_hz}: expected 2 to 8 Hz")
        if self.noise_deg < 0:
            raise DemoCorpusError(f"DemoConfig.noise_deg = {self.noise_deg}: must be >= 0")

    @property
    def duration_step_s(self) -> float:
        """Durations are whole multiples of this, so every file has a whole number of samples and frames."""
        return (self.fps // math.gcd(self.fps, self.sr)) / self.fps

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ------------------------------------------------------------------------------------------------ skeleton

_FINGERS = ("Thumb", "Index", "Middle", "Ring", "Pinky")
# per finger: offset of joint 1 from the hand (left side, cm), then the length of joints 2, 3 and the tip
_FINGER_BASE = {
    "Thumb": ((3.0, -1.0, 3.0), (3.2, 2.6, 2.2)),
    "Index": ((9.0, 0.0, 2.4), (4.0, 2.5, 2.0)),
    "Middle": ((9.4, 0.0, 0.8), (4.4, 2.8, 2.1)),
    "Ring": ((9.0, 0.0, -0.8), (4.0, 2.6, 2.0)),
    "Pinky": ((8.2, 0.0, -2.3), (3.2, 2.0, 1.8)),
}
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
JOINT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")


def demo_skeleton() -> Skeleton:
    """The 51-joint demo humanoid (Y up, facing +Z, cm): hips, spine, spine1, neck, head, both arms with
    shoulder, arm, forearm, hand and five 3-joint fingers, both legs with up-leg, leg, foot, toe."""
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    end_sites: list[tuple[float, float, float] | None] = []

    def add(name: str, parent: str | None, offset: tuple[float, float, float], end=None) -> None:
        names.append(name)
        parents.append(-1 if parent is None else names.index(parent))
        offsets.append(offset)
        end_sites.append(end)

    add("Hips", None, (0.0, 0.0, 0.0))
    add("Spine", "Hips", (0.0, 12.0, 0.0))
    add("Spine1", "Spine", (0.0, 15.0, 0.0))
    add("Neck", "Spine1", (0.0, 21.0, 0.0))
    add("Head", "Neck", (0.0, 10.0, 1.0), end=(0.0, 17.0, 0.0))
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        add(f"{side}Shoulder", "Spine1", (s * 3.0, 18.0, 0.0))
        add(f"{side}Arm", f"{side}Shoulder", (s * 15.0, 0.0, 0.0))
        add(f"{side}ForeArm", f"{side}Arm", (s * 28.0, 0.0, 0.0))
        add(f"{side}Hand", f"{side}ForeArm", (s * 25.0, 0.0, 0.0))
        for finger in _FINGERS:
            (x, y, z), (l2, l3, tip) = _FINGER_BASE[finger]
            stem = f"{side}Hand{finger}"
            add(f"{stem}1", f"{side}Hand", (s * x, y, z))
            add(f"{stem}2", f"{stem}1", (s * l2, 0.0, 0.0))
            add(f"{stem}3", f"{stem}2", (s * l3, 0.0, 0.0), end=(s * tip, 0.0, 0.0))
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        add(f"{side}UpLeg", "Hips", (s * 9.0, -5.0, 0.0))
        add(f"{side}Leg", f"{side}UpLeg", (0.0, -43.0, 0.0))
        add(f"{side}Foot", f"{side}Leg", (0.0, -42.0, 0.0))
        add(f"{side}ToeBase", f"{side}Foot", (0.0, -6.0, 13.0), end=(0.0, 0.0, 6.0))
    return Skeleton(
        names=tuple(names),
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64),
        channels=(ROOT_CHANNELS,) + (JOINT_CHANNELS,) * (len(names) - 1),
        end_sites=tuple(None if e is None else np.array(e) for e in end_sites),
    )


# ------------------------------------------------------------------------------------------------ speech plan


@dataclass(frozen=True)
class _Plan:
    """Control curves of one utterance at CONTROL_RATE_HZ, each (N_c,)."""

    t_s: np.ndarray
    envelope: np.ndarray  # syllable loudness, 0 in pauses, peak 1
    burst: np.ndarray  # consonant noise loudness
    f0_hz: np.ndarray
    formants_hz: np.ndarray  # (N_c, 3)
    f0_mean_hz: float


def _plan(duration_s: float, cfg: DemoConfig, rng: np.random.Generator) -> _Plan:
    starts, lengths, amps, accents, vowels, bursts, phrase_bounds = [], [], [], [], [], [], []
    t = rng.uniform(0.15, 0.35)
    end = duration_s - rng.uniform(0.2, 0.4)
    mean_syllable_s = 1.0 / cfg.syllable_hz
    # a loop over syllables and phrases (tens per utterance), never over samples or frames
    while t + 2 * mean_syllable_s < end:
        phrase_start = t
        for k in range(int(rng.integers(3, 10))):
            length = rng.uniform(0.7, 1.3) * mean_syllable_s
            if t + length > end:
                break
            stressed = k == 0 or rng.random() < 0.3
            starts.append(t)
            lengths.append(length)
            amps.append(rng.uniform(0.75, 1.0) if stressed else rng.uniform(0.35, 0.7))
            accents.append(rng.uniform(0.15, 0.3) if stressed else rng.uniform(-0.05, 0.05))
            vowels.append(int(rng.integers(len(_VOWELS))))
            bursts.append(rng.uniform(0.02, 0.06) if rng.random() < 0.6 else 0.0)
            t += length
        phrase_bounds.append((phrase_start, t))
        t += rng.uniform(0.25, 0.7)

    n_c = int(round(duration_s * CONTROL_RATE_HZ)) + 1
    t_s = np.arange(n_c) / CONTROL_RATE_HZ
    starts_a, lengths_a = np.array(starts), np.array(lengths)
    idx = np.clip(np.searchsorted(starts_a, t_s, side="right") - 1, 0, None)  # syllable at or before t
    u = (t_s - starts_a[idx]) / lengths_a[idx]
    inside = (u >= 0) & (u < 1)
    shape = np.where(inside, np.sin(np.pi * np.clip(u, 0, 1)) ** 0.7, 0.0)
    envelope = np.array(amps)[idx] * shape
    burst_len = np.array(bursts)[idx]
    since = t_s - starts_a[idx]
    burst = np.where((since >= 0) & (since < burst_len), 0.5 * np.array(amps)[idx], 0.0)

    phrase_starts = np.array([a for a, _ in phrase_bounds])
    phrase_ends = np.array([b for _, b in phrase_bounds])
    p = np.clip(np.searchsorted(phrase_starts, t_s, side="right") - 1, 0, None)
    progress = np.clip((t_s - phrase_starts[p]) / np.maximum(phrase_ends[p] - phrase_starts[p], 1e-3), 0, 1)
    declination = 0.12 - 0.2 * progress
    accent = np.array(accents)[idx] * shape
    drift = gaussian_filter1d(rng.standard_normal(n_c), 0.3 * CONTROL_RATE_HZ) * 0.6
    f0_mean = rng.uniform(110.0, 210.0)
    f0 = f0_mean * (1.0 + declination + accent + drift)

    centres = starts_a + lengths_a / 2
    vowel_f = _VOWELS[np.array(vowels)] * rng.uniform(0.92, 1.08)  # (S, 2), speaker's vocal tract
    formants = np.stack(
        [
            np.interp(t_s, centres, vowel_f[:, 0]),
            np.interp(t_s, centres, vowel_f[:, 1]),
            np.full(n_c, _F3_HZ),
        ],
        axis=1,
    )
    return _Plan(t_s, envelope, burst, f0, formants, f0_mean)


def _speech(plan: _Plan, n_samples: int, sr: int, rng: np.random.Generator) -> np.ndarray:
    """(n_samples,) float32 audio of a plan: harmonics of f0 weighted by the formants, times the envelope."""
    pos = np.arange(n_samples) * (CONTROL_RATE_HZ / sr)  # sample times in control steps
    steps = np.arange(plan.t_s.size)
    n_harm = int(min(32, 3600.0 // (plan.f0_mean_hz * 0.9)))
    k = np.arange(1, n_harm + 1, dtype=np.float64)
    freqs = plan.f0_hz[:, None] * k  # (N_c, K)
    detuning = (freqs[:, :, None] - plan.formants_hz[:, None, :]) / _FORMANT_BW_HZ  # (N_c, K, 3)
    gain = (1.0 / (1.0 + detuning**2)).sum(axis=2)
    gain *= k**-0.6  # spectral tilt of a glottal source
    gain_by_harmonic = np.ascontiguousarray(gain.T, dtype=np.float32)  # (K, N_c)
    nearest = np.minimum(np.rint(pos).astype(np.int64), plan.t_s.size - 1)  # gains move slowly: 1 ms steps
    phase = 2 * np.pi * np.cumsum(np.interp(pos, steps, plan.f0_hz)) / sr  # (N,)
    step = np.exp(1j * phase).astype(np.complex64)
    carrier = step.copy()  # exp(i h phase) by repeated multiplication, cheaper than a sine per harmonic
    voiced = np.zeros(n_samples, dtype=np.float32)
    # one pass per harmonic (at most 32) keeps the work in (N,) vectors instead of an (N, K) array
    for h in range(n_harm):
        voiced += gain_by_harmonic[h][nearest] * carrier.imag
        carrier *= step
    envelope = np.interp(pos, np.arange(plan.t_s.size), plan.envelope)
    burst = np.interp(pos, np.arange(plan.t_s.size), plan.burst)
    hiss = np.diff(rng.standard_normal(n_samples + 1))  # first difference: a high-passed noise
    audio = envelope * voiced / max(float(np.abs(voiced).max()), 1e-9) + 0.3 * burst * hiss
    audio = 0.5 * audio / max(float(np.abs(audio).max()), 1e-9)
    audio += 1e-4 * rng.standard_normal(n_samples)  # room noise, so pauses are not digital silence
    return audio.astype(np.float32)


# ------------------------------------------------------------------------------------------------ motion


def _smooth(x: np.ndarray, sigma_s: float) -> np.ndarray:
    return gaussian_filter1d(x, sigma_s * CONTROL_RATE_HZ, mode="nearest")


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma_frames: float) -> np.ndarray:
    """(F, C) Gaussian noise low-passed along time, scaled back to unit RMS."""
    noise = gaussian_filter1d(rng.standard_normal(shape), sigma_frames, axis=0, mode="nearest")
    return noise / max(float(noise.std()), 1e-12)


def _motion_values(plan: _Plan, n_frames: int, cfg: DemoConfig, rng: np.random.Generator) -> np.ndarray:
    """(F, C) BVH channel values of the demo skeleton that follow the plan by the documented rule."""
    sk = demo_skeleton()
    t = np.arange(n_frames) / cfg.fps
    tc = plan.t_s

    def ahead(curve: np.ndarray, lead_s: float) -> np.ndarray:
        return np.interp(t + lead_s, tc, curve, left=float(curve[0]), right=0.0)

    e = ahead(_smooth(plan.envelope, 0.15), cfg.lead_s)  # (F,) arm drive, ~0..0.7
    beat = ahead(_smooth(plan.envelope, 0.04) - _smooth(plan.envelope, 0.15), cfg.lead_s)
    voiced = plan.envelope > 0.05
    pitch = ahead(_smooth(np.where(voiced, plan.f0_hz / plan.f0_mean_hz - 1.0, 0.0), 0.08), cfg.lead_s - 0.1)
    idle = 1.0 - np.clip(3.0 * e, 0.0, 1.0)
    sway_hz, phase = rng.uniform(0.2, 0.3), rng.uniform(0, 2 * np.pi)
    sway = np.sin(2 * np.pi * sway_hz * t + phase) * idle
    breath = np.sin(2 * np.pi * 0.25 * t + rng.uniform(0, 2 * np.pi))
    gain = rng.uniform(0.9, 1.1)

    zxy = np.zeros((n_frames, sk.n_joints, 3))  # (F, J, 3) Z, X, Y degrees: every joint's channel order

    def put(joint: str, *, z: Any = 0.0, x: Any = 0.0, y: Any = 0.0) -> None:
        # constants and (F,) curves alike become (F,) columns
        zxy[:, sk.joint_index(joint)] = np.stack(np.broadcast_arrays(z, x, y, t)[:3], axis=1)

    put("Hips", z=1.5 * sway, y=3.0 * sway)
    put("Spine", z=1.5 * sway, x=2.0 + 6.0 * e + 0.8 * breath)
    put("Spine1", x=1.0 + 3.0 * e, y=6.0 * beat)
    put("Neck", x=2.0 + 3.0 * e)
    put("Head", x=-25.0 * pitch + 6.0 * beat, y=5.0 * sway)
    for side, s, arm_gain in (("Left", 1.0, 0.55 * gain), ("Right", -1.0, gain)):
        drive = arm_gain * e
        put(f"{side}Shoulder", z=s * 6.0 * drive)
        put(f"{side}Arm", z=s * (-80.0 + 40.0 * drive), y=s * -(8.0 + 45.0 * drive))
        put(f"{side}ForeArm", y=s * -(20.0 + 80.0 * drive + 30.0 * arm_gain * beat))
        put(f"{side}Hand", z=s * -(5.0 + 40.0 * arm_gain * beat), x=-10.0 * drive)
        curl = 10.0 + 35.0 * np.clip(1.0 - 2.0 * drive, 0.0, 1.0)
        for finger in _FINGERS:
            for k in (1, 2, 3):
                name = f"{side}Hand{finger}{k}"
                if finger == "Thumb":
                    put(name, y=s * -0.5 * curl)
                else:
                    put(name, z=s * -curl * (1.0 if k > 1 else 0.7))
    for side in ("Left", "Right"):
        put(f"{side}UpLeg", x=-3.0)
        put(f"{side}Leg", x=5.0)
        put(f"{side}Foot", x=-2.0)

    rotations = zxy.reshape(n_frames, -1) + cfg.noise_deg * _smooth_noise(
        rng, (n_frames, 3 * sk.n_joints), 0.25 * cfg.fps
    )
    root = np.stack([2.0 * sway, ROOT_HEIGHT_CM + 0.5 * breath, np.zeros(n_frames)], axis=1)  # (F, 3) cm
    # the root's channels are X/Y/Z position then Z/X/Y rotation and every other joint's Z/X/Y, so the
    # columns are the root position followed by the (J, 3) angles flattened
    return np.concatenate([root, rotations], axis=1)


def synthesize(duration_s: float, *, cfg: DemoConfig, rng: np.random.Generator) -> tuple[np.ndarray, Motion]:
    """One utterance of `duration_s` (a multiple of cfg.duration_step_s): audio (n_samples,) float32 at cfg.sr
    and its Motion at cfg.fps, with n_samples / sr == (n_frames - 1) / fps == duration_s."""
    step = cfg.duration_step_s
    if duration_s < MIN_DURATION_S or abs(duration_s / step - round(duration_s / step)) > 1e-9:
        raise DemoCorpusError(
            f"duration_s = {duration_s} must be a multiple of {step} s, >= {MIN_DURATION_S} s"
        )
    n_samples = int(round(duration_s * cfg.sr))
    n_frames = int(round(duration_s * cfg.fps)) + 1
    plan = _plan(duration_s, cfg, rng)
    audio = _speech(plan, n_samples, cfg.sr, rng)
    values = _motion_values(plan, n_frames, cfg, rng)
    return audio, Motion(demo_skeleton(), 1.0 / cfg.fps, values)


def _durations(cfg: DemoConfig, names: list[str], split_cfg: SplitConfig) -> np.ndarray:
    """Seeded durations, then the longest held-out utterance is given a donor at least as long.

    The study's mismatched condition plays another utterance's motion cut at its end to the audio's length,
    so every held-out utterance needs another held-out or validation utterance at least as long.
    """
    step = cfg.duration_step_s
    rng = np.random.default_rng([cfg.seed, 0])
    durations = np.round(rng.uniform(cfg.min_s, cfg.max_s, cfg.n) / step) * step
    durations = np.clip(durations, math.ceil(cfg.min_s / step) * step, math.floor(cfg.max_s / step) * step)
    split = make_split(names, split_cfg)
    index = {n: i for i, n in enumerate(names)}
    test = [index[n] for n in split.test]
    others = [index[n] for n in split.test + split.val]
    if test:
        longest = max(test, key=lambda i: (durations[i], -i))
        donors = [i for i in others if i != longest and durations[i] >= durations[longest]]
        if not donors:
            pool = [index[n] for n in split.val] or [i for i in test if i != longest]
            durations[max(pool, key=lambda i: (durations[i], -i))] = durations[longest]
    return durations


def write_demo_corpus(
    root: str | Path,
    cfg: DemoConfig | None = None,
    *,
    split_cfg: SplitConfig | None = None,
    progress: bool = True,
) -> list[str]:
    """Write the demo corpus to `root` (paper layout, split.json, demo_corpus.json); return the names.

    `root` must be empty, absent, or a demo corpus written before (its files are replaced). Same config, same
    bytes in every file.
    """
    root = Path(root)
    cfg = DemoConfig() if cfg is None else cfg
    split_cfg = SplitConfig() if split_cfg is None else split_cfg
    if root.exists() and any(root.iterdir()) and not (root / CONFIG_FILE).is_file():
        raise DemoCorpusError(f"{root}: not empty and not a demo corpus ({CONFIG_FILE} absent); not writing")
    speech_dir, motion_dir = root / "speech", root / "motion"
    speech_dir.mkdir(parents=True, exist_ok=True)
    motion_dir.mkdir(parents=True, exist_ok=True)
    for old in [*speech_dir.glob("*.wav"), *motion_dir.glob("*.bvh"), root / "split.json"]:
        old.unlink(missing_ok=True)
    names = [f"utt_{i:04d}" for i in range(cfg.n)]
    durations = _durations(cfg, names, split_cfg)
    for i, name in enumerate(progress_bar(names, enabled=progress, desc="demo corpus", unit="utt")):
        audio, motion = synthesize(float(durations[i]), cfg=cfg, rng=np.random.default_rng([cfg.seed, 1, i]))
        sf.write(speech_dir / f"{name}.wav", audio, cfg.sr, subtype="PCM_16")
        write_bvh(motion, motion_dir / f"{name}.bvh", precision=4)
    save_split(root, make_split(names, split_cfg))
    record = {
        "config": cfg.to_dict(),
        "split": split_cfg.to_dict(),
        "speech": SPEECH,
        "motion_rule": MOTION_RULE,
        "durations_s": {n: round(float(d), 6) for n, d in zip(names, durations, strict=True)},
    }
    (root / CONFIG_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    log.info("%s: %d utterances, %.1f min", root, cfg.n, durations.sum() / 60)
    return names


def add_demo_corpus_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = DemoConfig()
    parser.add_argument(
        "-o", "--out", metavar="DIR", type=Path, required=True,
        help="output folder (empty, new, or an older demo corpus)",
    )  # fmt: skip
    parser.add_argument(
        "--n", type=int, default=defaults.n, help="number of utterances (default %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="random seed (default %(default)s)")
    parser.add_argument(
        "--lead-s", type=float, default=defaults.lead_s, help="how far the gesture leads the speech, seconds"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_demo_corpus(args: argparse.Namespace) -> int:
    cfg = DemoConfig(n=args.n, seed=args.seed, lead_s=args.lead_s)
    names = write_demo_corpus(args.out, cfg, progress=not args.no_progress)
    print(f"wrote {len(names)} utterances to {args.out} (speech/, motion/, split.json, {CONFIG_FILE})")
    return 0
