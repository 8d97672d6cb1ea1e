"""What every report figure shares: the non-interactive backend, the colour-blind-safe palette, saving.

analysis.figure, analysis.sliders_figure and analysis.pairwise_figure draw; analysis/report.py saves.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, never a window: the report runs on servers and in CI
import matplotlib.pyplot as plt  # noqa: E402

# Okabe-Ito: distinguishable with the common colour-vision deficiencies and in greyscale print
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442")
HATCHES = ("", "//", "..", "xx", "\\\\", "++", "oo")
REFERENCE_COLOUR = "#BBBBBB"  # hidden references (natural motion) are drawn apart from the systems
HIGHER_COLOUR, LOWER_COLOUR, NEUTRAL_COLOUR = "#1A9850", "#D73027", "#F2F2F2"


def save_figure(fig: plt.Figure, png: Path, svg: Path, *, dpi: int = 200) -> None:
    """Write the figure as PNG (dpi) and SVG and free it."""
    fig.savefig(png, dpi=dpi)
    fig.savefig(svg)
    plt.close(fig)
