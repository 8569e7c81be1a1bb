"""Compiled kernels behind `learned.protocol.metrics`. Private: call `learned.protocol.metrics.collision_pct`."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def colliding_counts(
    pred: np.ndarray,  # (k, P, T, 2) float64, positions in metres
    starts: np.ndarray,  # (W,) int64, first pedestrian of each window
    ends: np.ndarray,  # (W,) int64, one past the last pedestrian of each window
    threshold: float,  # m; a pair collides when its distance is strictly below this
    out: np.ndarray,  # (k, W, T) int64, written: number of colliding pedestrians
) -> None:
    k, _, n_t, _ = pred.shape
    n_w = starts.shape[0]
    flag = np.zeros(pred.shape[1], dtype=np.bool_)  # scratch, indexed by pedestrian
    for j in range(k):
        for w in range(n_w):
            a = starts[w]
            b = ends[w]
            for t in range(n_t):
                for p in range(a, b):
                    flag[p] = False
                # Each unordered pair once; both members of a close pair are colliding pedestrians.
                for p in range(a, b):
                    xp = pred[j, p, t, 0]
                    yp = pred[j, p, t, 1]
                    for q in range(p + 1, b):
                        dx = pred[j, q, t, 0] - xp
                        dy = pred[j, q, t, 1] - yp
                        if math.sqrt(dx * dx + dy * dy) < threshold:
                            flag[p] = True
                            flag[q] = True
                c = 0
                for p in range(a, b):
                    if flag[p]:
                        c += 1
                out[j, w, t] = c
