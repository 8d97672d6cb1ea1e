"""The analysis's one base error: input it cannot use, reported by analysis.cli as one line and exit 1.

Each module keeps its own subclass (RatingsError, StatsError, SimulationError, ...); a bug is never one.
"""

from __future__ import annotations


class AnalysisError(ValueError):
    """Input the analysis cannot use; the message names the file, row or field and the values found."""
