"""File formats users bring: Social-GAN text and TrajNet++ ndjson. Everything here turns files into the
``(R, 4)`` row array ``[frame, ped, x, y]`` that `learned.protocol.data.windows` takes, and back. Predictions
of a test set are exported in the Joint-Metrics-Matter layout (`write_jmm`, `read_jmm`) for other evaluators.

TrajNet++ (Kothari et al., "Human trajectory forecasting in crowds: a deep learning perspective", T-ITS
2021) writes one JSON object per line, as its ``trajnetplusplustools`` reader/writer do:

* ``{"scene": {"id": int, "p": int, "s": int, "e": int, "fps": float, "tag": ...}}``: scene ``id`` with
  primary pedestrian ``p`` from frame ``s`` to frame ``e`` (inclusive);
* ``{"track": {"f": int, "p": int, "x": float, "y": float}}``: pedestrian ``p`` at frame ``f``; prediction
  files add ``"prediction_number"`` and ``"scene_id"`` to track rows.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from learned.protocol.data import DT, Windows, read_sgan_txt

__all__ = [
    "TrajnetScene",
    "read_sgan_txt",
    "write_sgan_txt",
    "read_trajnet_ndjson",
    "write_trajnet_ndjson",
    "write_jmm",
    "read_jmm",
]


def _check_rows(rows: np.ndarray) -> np.ndarray:
    rows = np.asarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != 4:
        raise ValueError(f"rows must have shape (R, 4) [frame, ped, x, y], got {rows.shape}")
    bad = np.flatnonzero(~np.isfinite(rows).all(axis=1))
    if bad.size:
        raise ValueError(f"rows has NaN or inf at row {bad[0]}")
    return rows


def write_sgan_txt(path: str | Path, rows: np.ndarray) -> None:
    """Write rows as a Social-GAN file: tab-separated ``frame ped x y``, LF line endings, no header.

    Floats are written with Python's shortest round-trip repr, so `read_sgan_txt` gives back exactly
    the same array.

    Args:
        path: output file.
        rows: ``(R, 4)`` float64 ``[frame, ped, x, y]``.
    """
    rows = _check_rows(rows)
    text = "".join("\t".join(repr(float(v)) for v in row) + "\n" for row in rows.tolist())
    Path(path).write_text(text, encoding="utf-8", newline="\n")


@dataclass(frozen=True)
class TrajnetScene:
    """One TrajNet++ scene row: primary pedestrian ``p`` from frame ``s`` to frame ``e`` (inclusive)."""

    id: int
    p: int
    s: int
    e: int
    fps: float | None = None
    tag: Any = None


def _int_field(obj: dict, key: str, where: str) -> int:
    if key not in obj:
        raise ValueError(f"{where}: missing field {key!r}")
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
        raise ValueError(f"{where}: field {key!r} must be an integer, got {value!r}")
    return int(value)


def _float_field(obj: dict, key: str, where: str) -> float:
    if key not in obj:
        raise ValueError(f"{where}: missing field {key!r}")
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: field {key!r} must be a finite number, got {value!r}")
    return float(value)


def read_trajnet_ndjson(path: str | Path) -> tuple[np.ndarray, list[TrajnetScene]]:
    """Read a TrajNet++ ndjson file of observations.

    Args:
        path: the ``.ndjson`` file.

    Returns:
        rows ``(R, 4)`` float64 ``[frame, ped, x, y]`` of the track rows, in file order, and the scene rows
        in file order.

    Raises:
        ValueError: naming the file and the 1-based line for invalid JSON, a line that is neither a scene
            nor a track, a missing or mistyped field, a repeated (frame, ped) track, or a prediction row
            (``prediction_number`` set: a prediction file, not observations).
    """
    path = Path(path)
    rows: list[tuple[float, float, float, float]] = []
    scenes: list[TrajnetScene] = []
    seen: dict[tuple[int, int], int] = {}
    with path.open("r", encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            where = f"{path}: line {lineno}"
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{where}: invalid JSON ({exc.msg})") from None
            if not isinstance(obj, dict):
                raise ValueError(f"{where}: expected a JSON object, got {type(obj).__name__}")
            if isinstance(obj.get("track"), dict):
                track = obj["track"]
                if track.get("prediction_number") is not None:
                    raise ValueError(f"{where}: track has 'prediction_number' (a prediction file)")
                f, p = _int_field(track, "f", where), _int_field(track, "p", where)
                x, y = _float_field(track, "x", where), _float_field(track, "y", where)
                if (f, p) in seen:
                    raise ValueError(f"{where}: frame {f} ped {p} already given on line {seen[f, p]}")
                seen[f, p] = lineno
                rows.append((float(f), float(p), x, y))
            elif isinstance(obj.get("scene"), dict):
                sc = obj["scene"]
                fps = sc.get("fps")
                scenes.append(
                    TrajnetScene(
                        id=_int_field(sc, "id", where),
                        p=_int_field(sc, "p", where),
                        s=_int_field(sc, "s", where),
                        e=_int_field(sc, "e", where),
                        fps=None if fps is None else _float_field(sc, "fps", where),
                        tag=sc.get("tag"),
                    )
                )
            else:
                raise ValueError(f"{where}: expected a 'scene' or 'track' object, got keys {sorted(obj)}")
    return np.array(rows, dtype=np.float64).reshape(-1, 4), scenes


def write_trajnet_ndjson(
    path: str | Path, windows: Windows, source: int | None = None, tag: Any = None
) -> None:
    """Write windows of one source file as TrajNet++ ndjson.

    Scene rows come first: one per complete pedestrian-window (that pedestrian is the primary one, as in
    TrajNet++), ids numbered from 0 in window order, ``s``/``e`` the window's first and last raw frame,
    ``fps`` = 1 / DT. Then every track row of the source file (all pedestrians at all frames, not only
    the complete ones, so that neighbours and the unique-frame axis survive: reading the file back and
    cutting it with the same parameters gives the same windows).

    Args:
        path: output file.
        windows: windows from `learned.protocol.data`.
        source: index of the source file to write; may be omitted when ``windows`` has one file.
            Ped ids are unique only within a file, so one ndjson file holds one source.
        tag: the scene ``tag`` value; TrajNet++ uses ``[main, [sub, ...]]`` categories, which we do not
            compute, so it is null unless given.
    """
    if source is None:
        if len(windows.files) != 1:
            raise ValueError(f"windows come from {len(windows.files)} files; pass source=<file index>")
        source = 0
    if not 0 <= source < len(windows.files):
        raise ValueError(f"source {source} out of range [0, {len(windows.files)})")
    lines: list[str] = []
    scene_id = 0
    fps = 1.0 / DT
    for w in np.flatnonzero(windows.source == source):
        a, b = windows.seq_start_end[w]
        s, e = int(windows.frames[w, 0]), int(windows.frames[w, -1])
        for pid in windows.ped_ids[a:b].tolist():
            scene = {"id": scene_id, "p": int(pid), "s": s, "e": e, "fps": fps, "tag": tag}
            lines.append(json.dumps({"scene": scene}))
            scene_id += 1
    for f, p, x, y in windows.tables[source].to_rows().tolist():
        lines.append(json.dumps({"track": {"f": int(f), "p": int(p), "x": x, "y": y}}))
    Path(path).write_text("".join(line + "\n" for line in lines), encoding="utf-8", newline="\n")


# ------------------------------------------------------------------------------ Joint-Metrics-Matter
JMM_FMT = ("%d", "%d", "%.6f", "%.6f")  # frame_id agent_id x y (m: micrometre rounding)


def _jmm_rows(frames: np.ndarray, ids: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Rows ``[frame, id, x, y]`` of ``xy [n, t, 2]``, ordered by frame then agent."""
    n, t = xy.shape[:2]
    return np.column_stack([np.repeat(frames, n), np.tile(ids, t), xy.transpose(1, 0, 2).reshape(-1, 2)])


def write_jmm(root: str | Path, scene: str, windows: Windows, pred: np.ndarray) -> int:
    """Write every window of ``windows`` with its predictions in the Joint-Metrics-Matter layout.

    ``root/<scene>/<file stem>/<frame id of the last observed step>/`` holds ``obs.txt`` (obs_len frames),
    ``gt.txt`` and ``sample_000.txt`` ... (pred_len frames each), one line ``frame_id agent_id x y`` per agent
    and frame (world metres; the data's own frame and agent ids; agents in the window's order).

    Args:
        root: the output folder.
        scene: the first path level (the test scene).
        windows: the test windows.
        pred: ``[k, P, pred_len, 2]`` absolute predicted positions (m).

    Returns:
        The number of window folders written.
    """
    pred = np.asarray(pred, dtype=np.float64)
    T, L = windows.obs_len, windows.pred_len
    if pred.ndim != 4 or pred.shape[1:] != (windows.num_peds, L, 2):
        raise ValueError(f"pred has shape {pred.shape}, expected (k, {windows.num_peds}, {L}, 2)")
    stems = [Path(f).stem for f in windows.files]
    for w, (a, b) in enumerate(windows.seq_start_end):
        frames = windows.frames[w]
        ids = windows.ped_ids[a:b]
        folder = Path(root) / scene / stems[windows.source[w]] / str(int(frames[T - 1]))
        folder.mkdir(parents=True, exist_ok=True)
        np.savetxt(folder / "obs.txt", _jmm_rows(frames[:T], ids, windows.traj[a:b, :T]), fmt=JMM_FMT)
        np.savetxt(folder / "gt.txt", _jmm_rows(frames[T:], ids, windows.traj[a:b, T:]), fmt=JMM_FMT)
        for j in range(pred.shape[0]):
            np.savetxt(folder / f"sample_{j:03d}.txt", _jmm_rows(frames[T:], ids, pred[j, a:b]), fmt=JMM_FMT)
    return len(windows.seq_start_end)


@dataclass(frozen=True)
class JmmWindow:
    """One window folder read back: agent ids ``[n]``, frames ``[T + L]``, ``obs [n, T, 2]``, ``gt [n, L, 2]``
    and ``samples [k, n, L, 2]`` (m)."""

    ids: np.ndarray
    frames: np.ndarray
    obs: np.ndarray
    gt: np.ndarray
    samples: np.ndarray


def _read_jmm_file(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = np.loadtxt(path, ndmin=2)
    if rows.shape[1] != 4:
        raise ValueError(f"{path}: expected 4 columns (frame_id agent_id x y), got {rows.shape[1]}")
    frames = np.unique(rows[:, 0]).astype(np.int64)
    ids = rows[: len(rows) // len(frames), 1].astype(np.int64)
    if len(ids) * len(frames) != len(rows):
        raise ValueError(f"{path}: not every agent has every frame")
    return frames, ids, rows[:, 2:].reshape(len(frames), len(ids), 2).transpose(1, 0, 2)


def read_jmm(root: str | Path, scene: str) -> dict[tuple[str, int], JmmWindow]:
    """The windows `write_jmm` wrote for ``scene``, keyed by ``(file stem, last observed frame id)``."""
    out = {}
    base = Path(root) / scene
    if not base.is_dir():
        raise ValueError(f"no Joint-Metrics-Matter folder {base}")
    for folder in sorted(p for p in base.glob("*/*") if p.is_dir()):
        f_obs, ids, obs = _read_jmm_file(folder / "obs.txt")
        f_gt, ids_gt, gt = _read_jmm_file(folder / "gt.txt")
        if not np.array_equal(ids, ids_gt):
            raise ValueError(f"{folder}: obs.txt and gt.txt have different agents")
        samples = []
        for s in sorted(folder.glob("sample_*.txt")):
            _, ids_s, xy = _read_jmm_file(s)
            if not np.array_equal(ids_s, ids):
                raise ValueError(f"{s}: agents differ from obs.txt")
            samples.append(xy)
        out[(folder.parent.name, int(folder.name))] = JmmWindow(
            ids=ids, frames=np.concatenate([f_obs, f_gt]), obs=obs, gt=gt, samples=np.stack(samples))
    return out
