"""Which recordings play which role in the study: the held-out utterances used, and for each its mismatched
motion's donor (another non-training utterance at least as long). Used by generator/stimuli.py and, for the
mismatched control, generator/evaluate.py.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from generator.errors import InputError


class DonorError(InputError):
    """Too few held-out utterances for the set asked for, or no donor assignment that the rule allows."""


def select_utterances(
    test_names: Sequence[str], n: int, *, seed: int, source: str = "the split"
) -> list[str]:
    """n held-out utterances, sorted: all of them when there are exactly n, else a seeded sample."""
    names = sorted(test_names)
    if len(names) < n:
        raise DonorError(
            f"{source} holds {len(names)} held-out (test) utterances, fewer than the {n} asked for; "
            f"ask for --n {len(names)} or make a split with more test utterances"
        )
    if len(names) == n:
        return names
    picked = np.random.default_rng(seed).choice(len(names), size=n, replace=False)
    return sorted(names[i] for i in picked)


def choose_donors(
    need_frames: Mapping[str, int],
    pools: Sequence[Mapping[str, int]],
    *,
    fps: float,
    seed: int,
    jitter_s: float = 0.25,
) -> dict[str, str]:
    """Give every utterance in need_frames a distinct donor whose motion has at least as many frames.

    need_frames: utterance -> frames its mismatched motion must have. pools: donor name -> frames available,
    in order of preference (first the held-out utterances themselves, then other non-training ones); a later
    pool is used only as often as needed. Within that, the total length gap (s) is minimal up to a seeded
    jitter of at most jitter_s per pair, so the choice varies with the seed only among donors of similar
    length. Never the utterance itself. Raises DonorError when no such assignment exists, naming why.
    """
    rows = list(need_frames)
    cols = [name for pool in pools for name in pool]
    if len(set(cols)) != len(cols):
        raise DonorError(
            f"choose_donors: a donor appears in two pools: {sorted(c for c in cols if cols.count(c) > 1)}"
        )
    avail = np.array([pool[name] for pool in pools for name in pool], dtype=np.float64)  # (n_cols,)
    tier = np.concatenate([np.full(len(pool), i) for i, pool in enumerate(pools)]) if cols else np.zeros(0)
    need = np.array([need_frames[r] for r in rows], dtype=np.float64)  # (n_rows,)
    gap_s = (avail[None, :] - need[:, None]) / fps  # (n_rows, n_cols)
    allowed = (gap_s >= 0) & (np.array(rows)[:, None] != np.array(cols, dtype=object)[None, :])
    for i, name in enumerate(rows):
        if not allowed[i].any():
            longest = max((c for c in cols if c != name), key=lambda c: avail[cols.index(c)], default=None)
            other = (
                f"the longest other is {longest} ({int(avail[cols.index(longest)])} frames)"
                if longest
                else ""
            )
            raise DonorError(
                f"no donor long enough for {name}: it needs a motion of at least {need_frames[name]} frames "
                f"({(need_frames[name] - 1) / fps:.3f} s at {fps:g} fps) from another non-training "
                "utterance; "
                f"{other}"
            )
    jitter = np.random.default_rng([seed, 0xD0]).uniform(0.0, jitter_s, size=gap_s.shape)
    # a later pool costs more than any assignment within earlier pools can, so it is used only when needed
    penalty = 1.0 + float(np.sum(np.abs(gap_s[allowed]))) + jitter_s * len(rows)
    cost = np.where(allowed, gap_s + jitter + penalty * tier[None, :], np.inf)
    try:
        row_idx, col_idx = linear_sum_assignment(cost)
    except ValueError:
        # name the obstruction (Hall's condition): the k most demanding utterances and the fewer than k
        # motions any of them may take
        order = np.argsort(-need, kind="stable")
        for k in range(1, len(rows) + 1):
            usable = allowed[order[:k]].any(axis=0)
            if usable.sum() < k:
                break
        group = ", ".join(f"{rows[i]} ({need_frames[rows[i]]})" for i in order[:k])
        usable_names = ", ".join(f"{c} ({int(a)})" for c, a, u in zip(cols, avail, usable, strict=True) if u)
        raise DonorError(
            f"cannot give every utterance a distinct donor at least as long as it, never itself: the {k} "
            f"longest utterances, frames needed: {group}, can only take the {int(usable.sum())} motion(s) "
            f"{usable_names or '(none)'}; add non-training utterances or ask for fewer"
        ) from None
    return {rows[i]: cols[j] for i, j in zip(row_idx, col_idx, strict=True)}
