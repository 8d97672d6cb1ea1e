"""The study's stimuli: donor choice, loudness, the manifest contract and check-stimuli, on the demo corpus."""

from __future__ import annotations

import numpy as np
import pytest

from generator import stimuli
from generator.stimuli import StimuliConfig, StimuliError

# ------------------------------------------------------------------------------------------ donor choice


def _chain_case():
    need = {"a": 100, "b": 110, "c": 120, "d": 130}
    return need, [dict(need), {"long": 200, "longer": 300}]


def test_donors_are_the_next_longer_held_out_utterance_and_one_fallback():
    need, pools = _chain_case()
    donors = stimuli.choose_donors(need, pools, fps=60.0, seed=0, jitter_s=0.0)
    # the smallest total gap: each takes the next longer one; only the longest needs the fallback, the shorter one
    assert donors == {"a": "b", "b": "c", "c": "d", "d": "long"}


def test_donors_are_never_self_never_short_distinct_and_seeded():
    rng = np.random.default_rng(3)
    names = [f"u{i:02d}" for i in range(15)]
    need = {n: int(f) for n, f in zip(names, rng.integers(120, 480, size=15), strict=True)}
    pools = [dict(need), {f"v{i}": int(f) for i, f in enumerate(rng.integers(300, 500, size=5))}]
    available = pools[0] | pools[1]
    first = stimuli.choose_donors(need, pools, fps=60.0, seed=7, jitter_s=0.5)
    assert set(first) == set(names)
    assert all(donor != name for name, donor in first.items())
    assert all(available[donor] >= need[name] for name, donor in first.items())
    assert len(set(first.values())) == len(first)
    assert stimuli.choose_donors(need, pools, fps=60.0, seed=7, jitter_s=0.5) == first
    # the fallback pool is used no more often than needed: only for utterances no longer held-out one can take
    n_fallback = sum(d.startswith("v") for d in first.values())
    longest = max(need.values())
    assert n_fallback == sum(f == longest for f in need.values())


def test_no_donor_long_enough_names_the_utterance():
    need = {"a": 100, "b": 400}
    with pytest.raises(StimuliError, match=r"no donor long enough for b: .* at least 400 frames"):
        stimuli.choose_donors(need, [dict(need), {"v": 300}], fps=60.0, seed=0)


def test_two_utterances_competing_for_one_long_donor_is_an_error():
    # each motion is a frame shorter than its audio, so both need the one long fallback
    need = {"a": 400, "b": 400}
    with pytest.raises(StimuliError, match=r"distinct donor .* the 2 longest utterances, frames needed: a \(400\), b \(400\), can only take the 1 motion\(s\) v \(450\)"):
        stimuli.choose_donors(need, [{"a": 399, "b": 399}, {"v": 450}], fps=60.0, seed=0)
    # equal lengths may donate to each other
    assert stimuli.choose_donors({"a": 400, "b": 400}, [{"a": 400, "b": 400}], fps=60.0, seed=0) == {
        "a": "b",
        "b": "a",
    }


# ------------------------------------------------------------------------------------- utterance choice


def test_select_utterances():
    names = [f"t{i}" for i in range(20)]
    with pytest.raises(StimuliError, match="holds 20 held-out .* fewer than the 25 asked for"):
        stimuli.select_utterances(names, 25, seed=0)
    assert stimuli.select_utterances(names[:15], 15, seed=0) == sorted(names[:15])
    picked = stimuli.select_utterances(names, 15, seed=4)
    assert len(set(picked)) == 15 and set(picked) <= set(names)
    assert picked == stimuli.select_utterances(list(reversed(names)), 15, seed=4)


# ------------------------------------------------------------------------------------------------ loudness

SR = 16000


def _tone(seconds: float, amplitude: float, hz: float = 220.0) -> np.ndarray:
    t = np.arange(int(seconds * SR)) / SR
    return (amplitude * np.sin(2 * np.pi * hz * t)).astype(np.float32)


def test_loudness_equalises_the_non_silent_part():
    cfg = StimuliConfig(study_id="t", target_dbfs=-20.0)
    quiet = _tone(2.0, 0.01)
    gappy = np.concatenate([_tone(1.0, 0.5), np.zeros(SR, np.float32), _tone(1.0, 0.5)])  # half silence
    out, level = stimuli.normalise_loudness(
        {"quiet": quiet, "gappy": gappy}, sr={"quiet": SR, "gappy": SR}, cfg=cfg
    )
    assert level == -20.0
    for x in out.values():
        assert stimuli.active_level_dbfs(x, sr=SR, cfg=cfg) == pytest.approx(-20.0, abs=0.01)
    # the silence does not count: both tones end with the same amplitude (a sine at -20 dBFS RMS)
    expected_amplitude = np.sqrt(2) * 10 ** (-20 / 20)
    assert np.abs(out["quiet"]).max() == pytest.approx(expected_amplitude, rel=1e-3)
    assert np.abs(out["gappy"]).max() == pytest.approx(expected_amplitude, rel=1e-3)


def test_loudness_lowers_the_whole_set_rather_than_clip_a_peak():
    cfg = StimuliConfig(study_id="t", target_dbfs=-10.0, peak_ceiling_dbfs=-1.0)
    clicky = _tone(2.0, 0.01)
    clicky[SR] = 0.9  # crest factor far above 9 dB
    plain = _tone(2.0, 0.3)
    out, level = stimuli.normalise_loudness({"c": clicky, "p": plain}, sr={"c": SR, "p": SR}, cfg=cfg)
    assert level < -10.0
    assert max(np.abs(x).max() for x in out.values()) == pytest.approx(10 ** (-1 / 20), rel=1e-4)
    levels = [stimuli.active_level_dbfs(x, sr=SR, cfg=cfg) for x in out.values()]
    assert levels == pytest.approx([level, level], abs=0.01)


def test_silent_audio_cannot_be_normalised():
    cfg = StimuliConfig(study_id="t")
    with pytest.raises(StimuliError, match=r"silent\.wav: no 50 ms frame is louder than -70"):
        stimuli.active_level_dbfs(np.zeros(SR, np.float32), sr=SR, cfg=cfg, source="silent.wav")


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("study_id", "a/b", "study_id"),
        ("n_utterances", 0, "n_utterances"),
        ("postprocess", "blur", "postprocess"),
        ("target_dbfs", 0.0, "target_dbfs"),
        ("fps", -1.0, "fps"),
    ],
)
def test_config_validation(field, value, message):
    kwargs = {"study_id": "ok", field: value}
    with pytest.raises(StimuliError, match=message):
        StimuliConfig(**kwargs)
