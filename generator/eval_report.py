"""The written result of scoring systems (generator/system_scores.py): CSV and Markdown tables, the figures
(speed histograms per system, jerk per joint group) and one self-contained HTML report with them inline.

Last stage of `evaluate-systems` and of `evaluate --report`; its files are listed in REPORT_FILES.
"""

from __future__ import annotations

import base64
import html
import io
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure  # no pyplot: no global backend, nothing drawn on a screen

from generator.fgd import FGDEncoder
from generator.files import write_text_atomic
from generator.system_scores import ScoreConfig, Scores

REPORT_FILES = (
    "metrics.csv",  # one row per system (system_scores.COLUMNS)
    "metrics.md",
    "per_joint.csv",  # per system and joint: group, histogram top, Hellinger, jerk and the reference's
    "per_group.csv",  # per system (and the reference) and joint group: jerk, acceleration
    "speed_histograms.png",
    "jerk_groups.png",
    "report.html",  # all of the above, images inline
)
# Okabe-Ito, distinguishable with the common colour-vision deficiencies; the reference is drawn in black/grey
_PALETTE = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442")
_REFERENCE = "#555555"


def _cell(v: Any) -> str:
    if isinstance(v, float | np.floating):
        return "" if np.isnan(v) else f"{v:.4g}"
    return str(v)


def markdown_table(table: pd.DataFrame) -> str:
    """A DataFrame as a GitHub Markdown table; numbers to 4 significant digits, NaN empty."""
    header = "| " + " | ".join(map(str, table.columns)) + " |"
    rule = "|" + "|".join("---:" if pd.api.types.is_numeric_dtype(table[c]) else "---" for c in table) + "|"
    body = ["| " + " | ".join(_cell(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join([header, rule, *body])


def _html_table(table: pd.DataFrame) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in table.columns)
    rows = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_cell(v))}</td>" for v in row) + "</tr>"
        for row in table.itertuples(index=False)
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"


def _png(fig: Figure) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    return buffer.getvalue()


def speed_histogram_figure(scores: Scores) -> bytes:
    """One panel per system: its pooled joint-speed histogram (bars) over the reference's (black line)."""
    systems = [s for s in scores.speed_hist if s != "reference"] or ["reference"]
    cols = min(3, len(systems))
    rows = -(-len(systems) // cols)
    fig = Figure(figsize=(4.2 * cols, 3.2 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)
    edges = scores.speed_edges
    ref = scores.speed_hist["reference"]
    hellinger = scores.table.set_index("system")["speed_hellinger"]
    for i, ax in enumerate(axes.ravel()):
        if i >= len(systems):
            ax.set_visible(False)
            continue
        name = systems[i]
        # one filled step patch, not a bar per bin: drawing stays fast with many bins and panels
        ax.stairs(scores.speed_hist[name], edges, fill=True, color=_PALETTE[i % len(_PALETTE)], alpha=0.8,
                  label="system")  # fmt: skip
        ax.stairs(ref, edges, color="black", linewidth=1.2, label="reference")
        h = hellinger.get(name, float("nan"))
        title = name + ("" if np.isnan(h) else f"  (Hellinger {h:.3f})")
        ax.set_title("\n".join(textwrap.wrap(title, 48)), fontsize=10)  # long names stay in their panel
        ax.set_yscale("log")
        ax.legend(fontsize=7, loc="upper right")
        if i % cols == 0:
            ax.set_ylabel("fraction of joint-frames")
        if i // cols == rows - 1:
            ax.set_xlabel(f"joint speed (u/s); last bin: {edges[-1]:.3g} and above")
    fig.suptitle(f"Joint speed histograms, all joints, {len(edges) - 1} bins, at {scores.fps:g} fps")
    return _png(fig)


def jerk_group_figure(scores: Scores) -> bytes:
    """Average jerk per joint group (bars per system, the reference first in grey), log scale."""
    table = scores.per_group
    groups = list(dict.fromkeys(table["group"]))
    systems = list(dict.fromkeys(table["system"]))
    # the bars get their own width; the legend beside them gets the rest
    fig = Figure(figsize=(min(14.0, max(6.0, 0.25 * len(groups) * len(systems))) + 2.5, 4.2),
                 layout="constrained")  # fmt: skip
    ax = fig.subplots()
    width = 0.8 / len(systems)
    x = np.arange(len(groups))
    for k, system in enumerate(systems):
        values = table[table["system"] == system].set_index("group")["jerk"].reindex(groups).to_numpy()
        colour = _REFERENCE if system == "reference" else _PALETTE[(k - 1) % len(_PALETTE)]
        centres = x - 0.4 + (k + 0.5) * width
        label = "\n".join(textwrap.wrap(system, 28))
        ax.bar(centres, np.where(values > 0, values, np.nan), width=width, color=colour, label=label)
        for centre in centres[~(values > 0)]:  # a log axis has no bar for 0 (a pose held still): say it
            ax.annotate("0", (centre, 0.0), xycoords=("data", "axes fraction"), ha="center", va="bottom",
                        fontsize=7, color=colour)  # fmt: skip
    ax.set_xticks(x, groups, rotation=20, ha="right")
    ax.set_yscale("log")
    ax.set_ylabel("average jerk (u/s³)")
    ax.set_title(f"Average jerk of joint positions per joint group, at {scores.fps:g} fps")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the bars, never over them
    return _png(fig)


_STYLE = (
    "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:1em 0;font-size:90%;display:block;overflow-x:auto}"
    "th,td{border:1px solid #bbb;padding:3px 7px;text-align:right}th{background:#eee}"
    "td:first-child,th:first-child{text-align:left}img{max-width:100%}li{margin:.3em 0}"
)


def write_report(out: str | Path, scores: Scores, *, title: str, notes: Sequence[str]) -> list[Path]:
    """Write REPORT_FILES into `out` (created) and return their paths. `notes` define what was computed."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "metrics.csv", scores.table.to_csv(index=False))
    write_text_atomic(out / "per_joint.csv", scores.per_joint.to_csv(index=False))
    write_text_atomic(out / "per_group.csv", scores.per_group.to_csv(index=False))
    markdown = [f"# {title}", "", markdown_table(scores.table), "", *[f"- {n}" for n in notes], ""]
    write_text_atomic(out / "metrics.md", "\n".join(markdown))
    figures = {
        "speed_histograms.png": speed_histogram_figure(scores),
        "jerk_groups.png": jerk_group_figure(scores),
    }
    for name, data in figures.items():
        (out / name).write_bytes(data)

    def img(name: str, alt: str) -> str:
        data = base64.b64encode(figures[name]).decode("ascii")
        return f"<figure><img src='data:image/png;base64,{data}' alt='{html.escape(alt)}'></figure>"

    wide = scores.per_group.pivot(index="group", columns="system", values="jerk")
    wide = wide.reindex(index=list(dict.fromkeys(scores.per_group["group"])),
                        columns=list(dict.fromkeys(scores.per_group["system"]))).reset_index()  # fmt: skip
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        _html_table(scores.table),
        "<h2>Definitions</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>",
        "<h2>Joint speed histograms</h2>",
        img("speed_histograms.png", "joint speed histograms per system over the reference's"),
        "<h2>Jerk per joint group</h2>",
        img("jerk_groups.png", "average jerk per joint group and system"),
        "<p>Average jerk (u/s³) per joint group (rows) and system (columns):</p>",
        _html_table(wide),
        "<details><summary>Per joint: speed-histogram Hellinger distance and jerk</summary>",
        _html_table(scores.per_joint),
        "</details></body></html>",
    ]
    write_text_atomic(out / "report.html", "\n".join(parts) + "\n")
    return [out / name for name in REPORT_FILES]


def definitions(
    scores: Scores,
    cfg: ScoreConfig,
    *,
    reference: str,
    audio: str | None,
    encoder: FGDEncoder | None,
    onset_hop_s: float,
    onset_min_gap_s: float,
) -> list[str]:
    """The report's notes: how every column was computed, with the numbers used."""
    top = scores.speed_edges[-1]
    tol = cfg.length_tolerance_s
    notes = [
        f"reference {reference}; systems matched to it by file name. Every file is read at its own frame "
        f"rate and rotation orders, resampled by slerp to {scores.fps:g} fps (the common evaluation rate) "
        "and posed by forward kinematics; positions in the skeleton's file units (u). A file written at a "
        "lower rate is upsampled along great circles, which adds jerk at its frames.",
        "ape: mean over frames and joints of the distance between a system's joint positions and the "
        "reference's (u).",
        "jerk, acceleration: mean norm of the third (second) time difference of joint positions x fps^3 "
        "(fps^2), in u/s^3 (u/s^2), over all joints and frames of all files; *_ref: the reference's on the "
        f"same frames. A system's file and the reference's are cut to the shorter (at most {tol} s apart).",
        f"speed_hellinger: sqrt(1 - sum sqrt(p q)) between histograms of joint speed, {cfg.speed_bins} "
        f"equal bins from 0 to {top:.4g} u/s (the reference's {cfg.speed_top_quantile:g} quantile over "
        "all joints and frames), faster speeds counted in the last bin. speed_hellinger_joints: the mean "
        "over joints of that distance per joint, each joint binned from 0 to its own reference quantile "
        "(per_joint.csv).",
    ]
    if audio is None:
        notes.append("beat_consistency: not computed (no --audio).")
    else:
        notes.append(
            f"beat_consistency: onsets of the speech in {audio} by librosa (spectral flux, {onset_hop_s} s "
            f"hop, at least {onset_min_gap_s} s apart); motion beats are the strict local minima of the "
            "mean joint speed; the mean over onsets of exp(-d^2 / (2 sigma^2)), d the distance to the "
            f"nearest motion beat, sigma {cfg.beat_sigma_s} s; *_ref: the reference's with the same onsets. "
            "Jittery motion has speed minima everywhere and scores high."
        )
    if encoder is None:
        notes.append("fgd: not computed.")
        return notes
    c, t = encoder.cfg, encoder.training
    loaded = f"; loaded from {t['loaded_from']}" if "loaded_from" in t else ""
    notes.append(
        "fgd: Frechet distance between Gaussians fitted to the reference's and the system's "
        f"{c.latent}-d codes of clips of {c.clip_frames} frames at {c.fps:g} fps ({c.clip_frames / c.fps:g}"
        f" s, one every {c.stride_frames} frames) of FK joint positions relative to the root, centred per "
        f"feature and divided by one global scale. Encoder: 1-D convolutions ({c.channels}, {c.channels}, "
        f"{2 * c.channels} channels, the last two of stride 2) and a linear layer to the code, trained as an "
        f"autoencoder (MSE, Adam {c.learning_rate:g}, batch {c.batch_size}, {c.epochs} epochs, seed "
        f"{c.seed}) on {t.get('source')} ({t.get('clips')} clips; final reconstruction MSE "
        f"{t.get('final_mse', float('nan')):.4f} of unit-variance features){loaded}."
    )
    return notes
