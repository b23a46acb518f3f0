"""Association of measurements to tracks, shared by the trackers that associate on angle
(``cv``, ``ddpm_plus``/``cnn_plus``)."""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def associate(track_angles, meas_angles, gate_rad: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Optimal one-to-one assignment of measurements to tracks on |delta theta| (Hungarian).

    Returns ``index`` (Q_tracks,) of the measurement given to each track and ``ok`` (Q_tracks,)
    True where that pair is closer than ``gate_rad``."""
    cost = np.abs(np.asarray(track_angles)[:, None] - np.asarray(meas_angles)[None, :])
    rows, cols = linear_sum_assignment(cost)
    index = np.zeros(len(track_angles), dtype=int)
    index[rows] = cols
    ok = cost[np.arange(len(track_angles)), index] < gate_rad
    return index, ok
