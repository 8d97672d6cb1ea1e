"""What the simulated exports of every protocol share: ids, timestamps, the export's columns, errors.

analysis.simulation.side_by_side, .sliders and .pairwise build on it; analysis/simulate.py writes them.
"""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError
from analysis.protocols import OTHER_CONDITION
from contracts import EXPORT_COLUMNS

# the export's columns; other_condition is written by every protocol (empty outside pairwise rows)
SIMULATED_COLUMNS = EXPORT_COLUMNS + (() if OTHER_CONDITION in EXPORT_COLUMNS else (OTHER_CONDITION,))


class SimulationError(AnalysisError):
    """A simulation config that cannot describe a study."""


def check_start(start: str) -> None:
    try:
        datetime.fromisoformat(start)
    except ValueError:
        raise SimulationError(f"start {start!r} is not an ISO 8601 time") from None


def participant_ids(n: int) -> np.ndarray:
    """sim0, sim1, ... zero-padded to sort in order."""
    width = len(str(n))
    return np.array([f"sim{i:0{width}d}" for i in range(n)])


def submitted_times(start: str, trial_duration_s: float, trial_index: np.ndarray) -> np.ndarray:
    """(participants, trials) ISO times: participant p starts p hours after the first, a trial is stored
    when it ends."""
    origin = np.datetime64(datetime.fromisoformat(start).astimezone(UTC).replace(tzinfo=None), "s")
    n_p = trial_index.shape[0]
    offset_s = 3600 * np.arange(n_p)[:, None] + np.rint(trial_duration_s * (trial_index + 1)).astype(int)
    return np.char.add(np.datetime_as_string(origin + offset_s.astype("timedelta64[s]"), unit="s"), "+00:00")


def shuffled_trial_index(rng: np.random.Generator, n_p: int, n_t: int) -> np.ndarray:
    """(participants, trials): the position of each trial in the participant's shuffled order."""
    order = np.argsort(rng.random((n_p, n_t)), axis=1)
    trial_index = np.empty((n_p, n_t), dtype=int)
    np.put_along_axis(trial_index, order, np.arange(n_t)[None, :].repeat(n_p, 0), axis=1)
    return trial_index


def finish_export(table: pd.DataFrame, *, other: bool) -> pd.DataFrame:
    """Sort by participant and trial and return the export's columns in order, other_condition empty
    unless the table has it (other=True)."""
    if not other:
        table = table.assign(**{OTHER_CONDITION: ""})
    table = table.sort_values(["participant_id", "trial_index"], kind="stable").reset_index(drop=True)
    return table[list(SIMULATED_COLUMNS)]
