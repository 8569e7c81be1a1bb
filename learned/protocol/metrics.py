"""Best-of-k displacement errors and the collision rate (SPEC 5).

* `ade_fde`: ``mADE_k`` / ``mFDE_k`` in two modes. ``scene`` is Social GAN's ``evaluate_helper``: for each
  window, the sample with the smallest error summed over the window's pedestrians, then the sum over
  windows divided by the number of pedestrians. ADE and FDE each choose their own best sample (as Social
  GAN's ``evaluate_model`` does), so the best-ADE and best-FDE samples of a window may differ. ``agent``
  takes the minimum per pedestrian. Agent mode is never larger than scene mode.
* `collision_pct`: ``%c`` of the paper's eq. 39.
* `crossing_pct`: the share of paths (the last observed position, then the predicted ones) that cross a static
  obstacle: enter a polygon's interior, or cross a wall.
"""
from __future__ import annotations

from typing import Literal

from typing import Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from learned.protocol._metric_kernels import colliding_counts

COLLISION_THRESHOLD = 0.1  # m, paper section 5 ("closer than 0.1 m in a frame")


def check_seq_start_end(seq_start_end: np.ndarray, num_peds: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate Social-GAN window ranges: ``(W, 2)`` int, non-empty, contiguous, covering ``0:num_peds``.

    Returns:
        starts ``(W,)`` and ends ``(W,)`` as int64.
    """
    sse = np.asarray(seq_start_end)
    if sse.ndim != 2 or sse.shape[1] != 2 or len(sse) == 0:
        raise ValueError(f"seq_start_end must have shape (W, 2) with W >= 1, got {sse.shape}")
    if not np.issubdtype(sse.dtype, np.integer):
        raise ValueError(f"seq_start_end must be integer, got {sse.dtype}")
    starts, ends = sse[:, 0].astype(np.int64), sse[:, 1].astype(np.int64)
    empty = np.flatnonzero(ends <= starts)
    if empty.size:
        raise ValueError(f"seq_start_end row {empty[0]} is empty: {sse[empty[0]].tolist()}")
    gap = np.flatnonzero(starts[1:] != ends[:-1])
    if starts[0] != 0 or ends[-1] != num_peds or gap.size:
        where = f"row {gap[0] + 1}" if gap.size else "the ends"
        raise ValueError(
            f"seq_start_end must be contiguous and cover 0:{num_peds} (check {where}); "
            f"got first {sse[0].tolist()}, last {sse[-1].tolist()}"
        )
    return starts, ends


def _check_pred(pred: np.ndarray, name: str = "pred") -> np.ndarray:
    pred = np.asarray(pred, dtype=np.float64)
    if pred.ndim != 4 or pred.shape[-1] != 2 or pred.shape[0] < 1:
        raise ValueError(f"{name} must have shape (k, P, T, 2) with k >= 1, got {pred.shape}")
    bad = ~np.isfinite(pred).all(axis=(0, 2, 3))
    if bad.any():
        raise ValueError(f"{name} has NaN or inf for pedestrian {int(np.flatnonzero(bad)[0])}")
    return pred


def ade_fde(
    pred: np.ndarray,
    gt: np.ndarray,
    seq_start_end: np.ndarray,
    mode: Literal["scene", "agent"] = "scene",
) -> tuple[float, float]:
    """Best-of-k average and final displacement errors.

    Args:
        pred: ``(k, P, T, 2)`` k predicted samples, metres.
        gt: ``(P, T, 2)`` ground truth, metres.
        seq_start_end: ``(W, 2)`` window ranges into P (contiguous, covering ``0:P``).
        mode: ``"scene"`` (Social GAN: best sample per window, chosen by the error summed over its
            pedestrians; separately for ADE and FDE) or ``"agent"`` (best sample per pedestrian).

    Returns:
        ``(mADE, mFDE)`` in metres, averaged over the P pedestrians (all windows weigh by their size).
    """
    pred = _check_pred(pred)
    gt = np.asarray(gt, dtype=np.float64)
    if gt.shape != pred.shape[1:]:
        raise ValueError(f"gt has shape {gt.shape}, expected {pred.shape[1:]} to match pred {pred.shape}")
    if not np.isfinite(gt).all():
        raise ValueError("gt has NaN or inf")
    starts, _ = check_seq_start_end(seq_start_end, gt.shape[0])
    err = np.linalg.norm(pred - gt[None], axis=-1)  # (k, P, T)
    ade_kp = err.mean(axis=2)  # (k, P)
    fde_kp = err[:, :, -1]  # (k, P)
    if mode == "agent":
        return float(ade_kp.min(axis=0).mean()), float(fde_kp.min(axis=0).mean())
    if mode != "scene":
        raise ValueError(f"mode must be 'scene' or 'agent', got {mode!r}")
    p = gt.shape[0]
    # reduceat sums the contiguous blocks [starts[w], starts[w + 1]); validated above to be the windows.
    ade_kw = np.add.reduceat(ade_kp, starts, axis=1)  # (k, W)
    fde_kw = np.add.reduceat(fde_kp, starts, axis=1)
    return float(ade_kw.min(axis=0).sum() / p), float(fde_kw.min(axis=0).sum() / p)


def colliding_per_frame(
    pred: np.ndarray, seq_start_end: np.ndarray, threshold: float = COLLISION_THRESHOLD
) -> np.ndarray:
    """Number of colliding pedestrians ``N_c`` per sample, window and frame.

    A pedestrian collides in a frame when it is strictly closer than ``threshold`` to another pedestrian of
    the same window in that frame; frames are not interpolated.

    Args:
        pred: ``(k, P, T, 2)`` positions, metres.
        seq_start_end: ``(W, 2)`` window ranges into P.
        threshold: collision distance, metres.

    Returns:
        ``(k, W, T)`` int64.
    """
    pred = np.ascontiguousarray(_check_pred(pred))
    if not threshold > 0:
        raise ValueError(f"threshold must be > 0, got {threshold}")
    starts, ends = check_seq_start_end(seq_start_end, pred.shape[1])
    out = np.zeros((pred.shape[0], len(starts), pred.shape[2]), dtype=np.int64)
    colliding_counts(pred, starts, ends, float(threshold), out)
    return out


def collision_pct(
    pred: np.ndarray, seq_start_end: np.ndarray, threshold: float = COLLISION_THRESHOLD
) -> float:
    """``%c`` (paper eq. 39): mean over samples j of the mean over (window, predicted frame) i of
    ``100 · N_c / N``.

    ``N`` is the number of pedestrians of the window (all present in every frame by construction). Windows
    with a single pedestrian count, with ``N_c = 0``: eq. 39 averages over every predicted timestep of the
    test set. On the ground truth of the test sets (``min_peds=1``) this gives eth, hotel, zara1, zara2
    0.000 and univ 0.0125 (0.012), as SPEC 5 states; univ has no single-pedestrian window, so the GT values
    cannot tell the two choices apart. Pooling instead (``100 · ΣN_c / ΣN``) would give univ 0.018.

    Args:
        pred: ``(k, P, T, 2)`` positions, metres.
        seq_start_end: ``(W, 2)`` window ranges into P.
        threshold: collision distance, metres (0.1).

    Returns:
        ``%c`` in percent.
    """
    counts = colliding_per_frame(pred, seq_start_end, threshold)  # (k, W, T)
    sizes = np.diff(np.asarray(seq_start_end, dtype=np.int64), axis=1)[:, 0]  # (W,)
    # Every sample has the same W*T frames, so the mean over (j, i) equals mean_j of mean_i.
    return float((100.0 * counts / sizes[None, :, None]).mean())


def crossing_pct(paths: np.ndarray, start: np.ndarray, obstacles: Sequence) -> float:
    """Percent of the paths that cross a static obstacle.

    A path is the polyline from ``start`` through its points. It crosses a polygon when it meets the
    polygon's interior (running along its edge is no crossing), and a wall (line string) when it meets it;
    a closed wall outlines an object and counts as the polygon it encloses (as
    `learned.protocol.scenes.inside_any`).

    Args:
        paths: ``[k, P, L, 2]`` m (or ``[P, L, 2]``).
        start: ``[P, 2]`` m, where each path starts (the last observed position).
        obstacles: shapely polygons and line strings (`learned.protocol.scenes.read_wkt`).
    """
    paths = _check_pred(paths if np.ndim(paths) == 4 else np.asarray(paths)[None])
    k, P, L, _ = paths.shape
    start = np.asarray(start, dtype=np.float64)
    if start.shape != (P, 2):
        raise ValueError(f"start has shape {start.shape}, expected ({P}, 2)")
    if not len(obstacles) or not k * P:
        return 0.0
    points = np.concatenate([np.broadcast_to(start, (k, P, 2))[:, :, None], paths], axis=2).reshape(k * P, L + 1, 2)
    lines = shapely.linestrings(points)
    solids, walls = [], []
    for geom in obstacles:
        if isinstance(geom, LineString) and geom.is_closed and len(geom.coords) >= 4:
            geom = Polygon(geom.coords)
        (solids if isinstance(geom, Polygon) else walls).append(geom)
    hit = np.zeros(k * P, dtype=bool)
    if solids:
        solid = shapely.union_all(solids)
        shapely.prepare(solid)
        hit |= shapely.intersects(solid, lines) & ~shapely.touches(solid, lines)
    if walls:
        wall = shapely.union_all(walls)
        shapely.prepare(wall)
        hit |= shapely.intersects(wall, lines)
    return 100.0 * float(hit.mean())
