"""Loudness of the study's speech clips: the RMS level over non-silent frames, and one common level for a set.

Every clip is set to the same RMS level over its non-silent frames (`loudness_frame_s` frames whose mean
square is within `silence_gate_db` of the clip's loudest frame and above `silence_floor_dbfs`; dBFS relative
to a full-scale square wave). The common level is `target_dbfs`, lowered for the whole set if some clip would
otherwise peak above `peak_ceiling_dbfs`, so no clip is clipped or limited and all stay at one loudness.
Used by generator/stimuli.py, whose StimuliConfig holds these settings.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Protocol

import numpy as np

from generator.errors import InputError

log = logging.getLogger(__name__)


class LoudnessError(InputError):
    """Audio that cannot be set to a loudness (silent throughout)."""


class LoudnessSettings(Protocol):
    """The settings the functions here read (generator.stimuli.StimuliConfig has them)."""

    @property
    def target_dbfs(self) -> float: ...
    @property
    def peak_ceiling_dbfs(self) -> float: ...
    @property
    def silence_gate_db(self) -> float: ...
    @property
    def silence_floor_dbfs(self) -> float: ...
    @property
    def loudness_frame_s(self) -> float: ...


def _db(power: np.ndarray | float) -> np.ndarray | float:
    return 10.0 * np.log10(np.maximum(power, 1e-30))


def active_level_dbfs(audio: np.ndarray, *, sr: int, cfg: LoudnessSettings, source: str = "<audio>") -> float:
    """RMS level (dBFS) of mono audio (n_samples,) over its non-silent frames (module docstring)."""
    frame_len = max(1, round(cfg.loudness_frame_s * sr))
    n_full = audio.size // frame_len
    frames = audio[: n_full * frame_len].reshape(n_full, frame_len) if n_full else audio[None, :]
    power = np.mean(np.square(frames, dtype=np.float64), axis=1)  # (n_frames,)
    power_db = _db(power)
    active = (power_db >= power_db.max() - cfg.silence_gate_db) & (power_db > cfg.silence_floor_dbfs)
    if not active.any():
        raise LoudnessError(
            f"{source}: no {cfg.loudness_frame_s * 1000:g} ms frame is louder than "
            f"{cfg.silence_floor_dbfs} dBFS "
            f"(loudest {power_db.max():.1f} dBFS): silent audio cannot be loudness-normalised"
        )
    return float(_db(power[active].mean()))


def normalise_loudness(
    clips: Mapping[str, np.ndarray], *, sr: Mapping[str, int], cfg: LoudnessSettings
) -> tuple[dict[str, np.ndarray], float]:
    """Scale mono clips (n_samples,) to one common active RMS level; returns the clips and the level (dBFS).

    The level is cfg.target_dbfs unless a clip's peak would then pass cfg.peak_ceiling_dbfs; then the whole
    set is set lower, to the highest level at which every clip's peak stays under the ceiling (logged).
    """
    levels = {name: active_level_dbfs(x, sr=sr[name], cfg=cfg, source=name) for name, x in clips.items()}
    peaks = {name: float(20.0 * np.log10(max(float(np.max(np.abs(x))), 1e-15))) for name, x in clips.items()}
    # the level a clip can reach before its peak meets the ceiling
    reachable = {name: levels[name] + cfg.peak_ceiling_dbfs - peaks[name] for name in clips}
    limiting = min(reachable, key=reachable.__getitem__)
    level = min(cfg.target_dbfs, reachable[limiting])
    if level < cfg.target_dbfs:
        log.warning(
            "audio set to %.2f dBFS, not the target %.2f dBFS: at the target %s would peak above %.1f dBFS",
            level,
            cfg.target_dbfs,
            limiting,
            cfg.peak_ceiling_dbfs,
        )
    scaled = {
        name: (x * 10.0 ** ((level - levels[name]) / 20.0)).astype(np.float32) for name, x in clips.items()
    }
    return scaled, level
