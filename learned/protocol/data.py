"""ETH/UCY data protocol (SPEC 4): read Social-GAN text files and cut them into 20-frame windows.

Pure NumPy. The middle of the project works on the arrays returned here; file formats live at the edge
(`read_sgan_txt` here, the rest in `learned.protocol.formats`).

Protocol (Social GAN's `TrajectoryDataset`, made exact):
* the unique frame ids of one file, sorted, define the time axis; a window is 20 *consecutive unique
  frames* (8 observed + 12 predicted), whatever the gaps between their ids are;
* windows start at every unique frame (`skip = 1`) and never span two files;
* a pedestrian belongs to a window only if it has a row in each of the 20 frames;
* a window counts when it holds at least `min_peds` such pedestrians. Social GAN's loader keeps a window
  when `num_peds_considered > min_ped`, so its `min_ped=1` is our `min_peds=2` and its `min_ped=0` is our
  default `min_peds=1`;
* positions are rounded to 4 decimals (Social GAN does the same with `np.around(..., decimals=4)`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import os
from pathlib import Path
from typing import Final, Sequence

import numpy as np

DT: Final = 0.4  # s per dataset step: 10 video frames at 25 fps (SPEC 1; ETH really is ~0.67 s, see learned/protocol/assets/README.md)
OBS_LEN: Final = 8  # observed steps, 3.2 s (paper section 5)
PRED_LEN: Final = 12  # predicted steps, 4.8 s (paper section 5)
GRID_EPS: Final = 1e-6  # s: a live frame this close to a grid time t0 + n DT is on it (a regular tracker's float stamps)
DECIMALS: Final = 4  # rounding of positions, as Social GAN's loader
SCENES: Final = ("eth", "hotel", "zara1", "zara2", "univ")  # the paper's column order
SPLITS: Final = ("train", "val", "test")

# The data is package data of this package (learned/protocol/assets, with its provenance in README.md there):
# a checkout, an editable install and an installed wheel all find it. `data_root` says where it is read from.
PACKAGE_DATA: Final = Path(__file__).resolve().parent / "assets" / "eth_ucy"
DATA_ENV: Final = "SOFGAN_DATA"


def data_root(root: str | Path | None = None) -> Path:
    """The folder of ``<scene>/<split>/*.txt`` trajectories: the first of ``root`` (an argument, or
    ``--data DIR`` on the command line), the environment variable ``SOFGAN_DATA``, and the package's own
    copy ``learned/protocol/assets/eth_ucy`` (installed with the package; the same folder in a checkout).

    Raises:
        ValueError: the folder named by ``root`` or ``SOFGAN_DATA`` does not exist (no silent fallback to
            another data set), or none is given and the package's copy is missing; the message names
            every place tried.
    """
    env = os.environ.get(DATA_ENV) or None
    for origin, candidate in (("the argument", root), (f"${DATA_ENV}", env)):
        if candidate is not None:
            path = Path(candidate).expanduser()
            if not path.is_dir():
                raise ValueError(f"no ETH/UCY data folder {path} (given by {origin})")
            return path
    if PACKAGE_DATA.is_dir():
        return PACKAGE_DATA
    raise ValueError(f"no ETH/UCY data: tried the argument (none), ${DATA_ENV} (unset) and the package data "
                     f"{PACKAGE_DATA} (missing); pass --data DIR or set {DATA_ENV} to a folder of "
                     "<scene>/<split>/*.txt")


# --------------------------------------------------------------------------------------------- reading
def read_sgan_txt(path: str | Path) -> np.ndarray:
    """Read one Social-GAN trajectory file.

    The format is one row per (frame, pedestrian): ``frame ped x y``, separated by tabs or spaces, no
    header. Blank lines are skipped.

    Args:
        path: the ``.txt`` file.

    Returns:
        float64 array ``(R, 4)``: ``[frame, ped, x, y]`` in file order; x, y in metres, values as written
        (not rounded).

    Raises:
        ValueError: naming the file and the 1-based line when a line does not hold exactly 4 numbers, holds
            NaN or inf, or repeats a (frame, ped) pair seen on an earlier line.
    """
    path = Path(path)
    rows: list[tuple[float, float, float, float]] = []
    first_line: dict[tuple[float, float], int] = {}
    with path.open("r", encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) != 4:
                raise ValueError(
                    f"{path}: line {lineno}: expected 4 columns 'frame ped x y', got {len(fields)}: {line.strip()!r}"
                )
            try:
                values = tuple(float(f) for f in fields)
            except ValueError:
                raise ValueError(f"{path}: line {lineno}: not a number in {line.strip()!r}") from None
            if not all(np.isfinite(values)):
                raise ValueError(f"{path}: line {lineno}: NaN or inf in {line.strip()!r}")
            key = (values[0], values[1])
            if key in first_line:
                raise ValueError(
                    f"{path}: line {lineno}: frame {values[0]:g} ped {values[1]:g} already given on line "
                    f"{first_line[key]}"
                )
            first_line[key] = lineno
            rows.append(values)  # type: ignore[arg-type]
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


# --------------------------------------------------------------------------------------- frame tables
@dataclass(frozen=True, eq=False)
class FrameTable:
    """Every row of one file, grouped by frame: who is present where, complete over a window or not.

    The features step needs every pedestrian present in a raw frame (SPEC 4), not only the ones that are
    complete over the window; this table answers that in O(log F) per query.

    Attributes:
        frames: ``(F,)`` int64, the file's unique frame ids, sorted.
        offsets: ``(F + 1,)`` int64; the rows of ``frames[i]`` are ``offsets[i]:offsets[i + 1]``.
        ped_ids: ``(R,)`` int64, sorted by frame, then by id.
        positions: ``(R, 2)`` float64 in metres, rounded to 4 decimals like the windows.
    """

    frames: np.ndarray
    offsets: np.ndarray
    ped_ids: np.ndarray
    positions: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.ped_ids)
        if self.offsets.shape != (len(self.frames) + 1,) or self.positions.shape != (n, 2):
            raise ValueError(
                f"inconsistent frame table: {len(self.frames)} frames, offsets {self.offsets.shape}, "
                f"{n} ids, positions {self.positions.shape}"
            )
        # Queries hand out views of these arrays; read-only keeps a caller from editing the table.
        for arr in (self.frames, self.offsets, self.ped_ids, self.positions):
            arr.flags.writeable = False

    def index_of(self, frame_id: int) -> int:
        """Index of ``frame_id`` in ``frames``; ValueError if the file has no row at that frame."""
        i = int(np.searchsorted(self.frames, frame_id))
        if i == len(self.frames) or self.frames[i] != frame_id:
            raise ValueError(f"frame {frame_id} is not in this file")
        return i

    def at_index(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Pedestrians present at the i-th unique frame: ids ``(n,)`` int64 and positions ``(n, 2)``."""
        if not 0 <= i < len(self.frames):
            raise ValueError(f"frame index {i} out of range [0, {len(self.frames)})")
        lo, hi = self.offsets[i], self.offsets[i + 1]
        return self.ped_ids[lo:hi], self.positions[lo:hi]

    def at(self, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
        """Pedestrians present at raw frame ``frame_id``: ids ``(n,)`` int64 and positions ``(n, 2)``."""
        return self.at_index(self.index_of(frame_id))

    def to_rows(self) -> np.ndarray:
        """The table back as ``(R, 4)`` float64 rows ``[frame, ped, x, y]`` (sorted by frame, then ped)."""
        counts = np.diff(self.offsets)
        return np.column_stack(
            [np.repeat(self.frames, counts).astype(np.float64), self.ped_ids.astype(np.float64), self.positions]
        )


# ------------------------------------------------------------------------------------------- windows
@dataclass(frozen=True, eq=False)
class Windows:
    """Windows of one or more files, packed Social-GAN style (pedestrians of window w are
    ``seq_start_end[w, 0]:seq_start_end[w, 1]``, windows in file order, then by first frame; pedestrians
    of a window sorted by id).

    Attributes:
        traj: ``(P, obs_len + pred_len, 2)`` float64, absolute positions in metres, rounded to 4 decimals.
        seq_start_end: ``(W, 2)`` int64 ranges into P; contiguous, covering ``0:P``.
        ped_ids: ``(P,)`` int64, pedestrian ids (unique only within a file).
        frames: ``(W, obs_len + pred_len)`` int64, the raw frame ids of each window.
        start_index: ``(W,)`` int64, index of each window's first frame in its file's ``FrameTable.frames``
            (``start_index - 1`` is the frame before the window, when ``start_index > 0``).
        source: ``(W,)`` int64, index into ``files`` / ``tables`` of the file each window comes from.
        files: the source files (as given).
        tables: one `FrameTable` per file: every pedestrian present at every frame.
        obs_len: observed steps.
        pred_len: predicted steps.
        scene, split, root: where `load_split` read them from (the leave-one-out scene, ``train``/``val``/
            ``test`` and the data folder); None for windows of other files (`load_files`, `windows`).
    """

    traj: np.ndarray
    seq_start_end: np.ndarray
    ped_ids: np.ndarray
    frames: np.ndarray
    start_index: np.ndarray
    source: np.ndarray
    files: tuple[str, ...]
    tables: tuple[FrameTable, ...]
    obs_len: int = OBS_LEN
    pred_len: int = PRED_LEN
    scene: str | None = None
    split: str | None = None
    root: Path | None = None

    def __post_init__(self) -> None:
        seq_len = self.obs_len + self.pred_len
        p, w = len(self.traj), len(self.seq_start_end)
        if self.traj.shape != (p, seq_len, 2):
            raise ValueError(f"traj has shape {self.traj.shape}, expected ({p}, {seq_len}, 2)")
        for name, arr, shape in (
            ("seq_start_end", self.seq_start_end, (w, 2)),
            ("ped_ids", self.ped_ids, (p,)),
            ("frames", self.frames, (w, seq_len)),
            ("start_index", self.start_index, (w,)),
            ("source", self.source, (w,)),
        ):
            if arr.shape != shape:
                raise ValueError(f"{name} has shape {arr.shape}, expected {shape}")
        if len(self.files) != len(self.tables):
            raise ValueError(f"{len(self.files)} files but {len(self.tables)} frame tables")
        # Read-only: windows are shared between metrics, features and models; a silent in-place edit in
        # one of them would corrupt the others.
        for arr in (self.traj, self.seq_start_end, self.ped_ids, self.frames, self.start_index, self.source):
            arr.flags.writeable = False

    @property
    def num_peds(self) -> int:
        """P, the number of pedestrian-windows."""
        return len(self.traj)

    @property
    def num_windows(self) -> int:
        """W, the number of windows."""
        return len(self.seq_start_end)

    @property
    def obs(self) -> np.ndarray:
        """``(P, obs_len, 2)`` observed positions."""
        return self.traj[:, : self.obs_len]

    @property
    def pred(self) -> np.ndarray:
        """``(P, pred_len, 2)`` ground-truth future positions."""
        return self.traj[:, self.obs_len :]

    @property
    def window_of(self) -> np.ndarray:
        """``(P,)`` int64, the window index of each pedestrian-window."""
        return np.repeat(np.arange(self.num_windows), np.diff(self.seq_start_end, axis=1)[:, 0])

    def frame_positions(self, file_index: int, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
        """Every pedestrian present in file ``file_index`` at raw frame ``frame_id``.

        Returns:
            ids ``(n,)`` int64 sorted, positions ``(n, 2)`` float64 in metres (rounded to 4 decimals).
        """
        if not 0 <= file_index < len(self.tables):
            raise ValueError(f"file_index {file_index} out of range [0, {len(self.tables)})")
        return self.tables[file_index].at(frame_id)

    def present(self, window: int, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Every pedestrian present at step ``step`` (0..seq_len-1, or -1 for the frame before the window)
        of window ``window``, complete over the window or not.

        Returns:
            ids ``(n,)`` int64 sorted and positions ``(n, 2)``; empty when ``step == -1`` and the window
            starts at the file's first frame.
        """
        seq_len = self.obs_len + self.pred_len
        if not 0 <= window < self.num_windows:
            raise ValueError(f"window {window} out of range [0, {self.num_windows})")
        if not -1 <= step < seq_len:
            raise ValueError(f"step {step} out of range [-1, {seq_len})")
        table = self.tables[int(self.source[window])]
        i = int(self.start_index[window]) + step
        if i < 0:
            return np.zeros(0, np.int64), np.zeros((0, 2))
        return table.at_index(i)


def _as_int_ids(values: np.ndarray, what: str, origin: str) -> np.ndarray:
    ints = np.rint(values)
    bad = np.flatnonzero(ints != values)
    if bad.size:
        raise ValueError(f"{origin}: row {bad[0]}: {what} {float(values[bad[0]])!r} is not an integer")
    return ints.astype(np.int64)


def _frame_table(data: np.ndarray, origin: str) -> tuple[FrameTable, np.ndarray, np.ndarray]:
    """Validate rows and build the frame table; also return each row's frame index and the row order."""
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != 4:
        raise ValueError(f"{origin}: rows must have shape (R, 4) [frame, ped, x, y], got {data.shape}")
    bad = np.flatnonzero(~np.isfinite(data).all(axis=1))
    if bad.size:
        raise ValueError(f"{origin}: row {bad[0]} has NaN or inf: {data[bad[0]].tolist()}")
    frame = _as_int_ids(data[:, 0], "frame id", origin)
    ped = _as_int_ids(data[:, 1], "ped id", origin)
    order = np.lexsort((ped, frame))  # by frame, then ped
    f_sorted, p_sorted = frame[order], ped[order]
    dup = np.flatnonzero((f_sorted[1:] == f_sorted[:-1]) & (p_sorted[1:] == p_sorted[:-1]))
    if dup.size:
        a, b = sorted((order[dup[0]], order[dup[0] + 1]))
        raise ValueError(f"{origin}: rows {a} and {b} both give frame {frame[a]} ped {ped[a]}")
    frames, frame_index_sorted = np.unique(f_sorted, return_inverse=True)
    offsets = np.searchsorted(f_sorted, frames, side="left")
    offsets = np.append(offsets, len(f_sorted)).astype(np.int64)
    table = FrameTable(
        frames=frames.astype(np.int64),
        offsets=offsets,
        ped_ids=p_sorted,
        positions=np.round(data[order, 2:4], DECIMALS),
    )
    return table, frame_index_sorted.astype(np.int64), p_sorted


def _cut(
    table: FrameTable, frame_index: np.ndarray, ped: np.ndarray, seq_len: int, min_peds: int, skip: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Window starts, and for each complete pedestrian-window its ped id and the table rows of its track.

    Sparse on purpose (O(R log R), no frames x peds matrix): a pedestrian is complete over the window
    starting at frame index s exactly when its run of consecutive frame indices containing s is at least
    ``seq_len - (offset of s in the run)`` long.

    Returns:
        starts ``(W,)``, counts ``(W,)``, ped ids ``(P,)``, row indices ``(P, seq_len)`` into the table.
    """
    order = np.lexsort((frame_index, ped))  # rows by ped, then frame: each ped's track in time order
    fi, pi = frame_index[order], ped[order]
    new_run = np.ones(len(fi), dtype=bool)
    new_run[1:] = (pi[1:] != pi[:-1]) | (fi[1:] != fi[:-1] + 1)
    run_id = np.cumsum(new_run) - 1
    run_begin = np.flatnonzero(new_run)
    run_len = np.diff(np.append(run_begin, len(fi)))
    remaining = run_len[run_id] - (np.arange(len(fi)) - run_begin[run_id])
    ok = remaining >= seq_len
    if skip > 1:
        ok &= fi % skip == 0
    cand = np.flatnonzero(ok)
    # Social GAN order: windows by start frame; inside a window, pedestrians by id.
    cand = cand[np.lexsort((pi[cand], fi[cand]))]
    starts_all = fi[cand]
    starts, counts = np.unique(starts_all, return_counts=True)
    keep_window = counts >= min_peds
    keep = np.repeat(keep_window, counts)
    cand = cand[keep]
    rows = order[cand[:, None] + np.arange(seq_len)]
    return starts[keep_window], counts[keep_window], pi[cand], rows


def windows(
    data: np.ndarray,
    obs_len: int = OBS_LEN,
    pred_len: int = PRED_LEN,
    min_peds: int = 1,
    skip: int = 1,
    *,
    origin: str = "<array>",
) -> Windows:
    """Cut the rows of one file into windows (SPEC 4).

    Args:
        data: ``(R, 4)`` rows ``[frame, ped, x, y]`` of ONE file (ped ids are only unique per file), any
            order; frame and ped ids must be integers (stored as floats is fine).
        obs_len: observed steps (8).
        pred_len: predicted steps (12).
        min_peds: minimum number of complete pedestrians for a window to count (1 = every window with
            somebody in it; 2 = Social GAN's ``min_ped=1``).
        skip: stride in unique frames between window starts; windows start at frame indices that are
            multiples of ``skip``, as in Social GAN.
        origin: name used in error messages and stored as ``files[0]``.

    Returns:
        `Windows` with a single source (``source == 0``).

    Raises:
        ValueError: bad shapes or parameters, NaN/inf, non-integer ids, or a repeated (frame, ped) pair.
    """
    if obs_len < 1 or pred_len < 1:
        raise ValueError(f"obs_len and pred_len must be >= 1, got {obs_len} and {pred_len}")
    if min_peds < 1:
        raise ValueError(f"min_peds must be >= 1, got {min_peds}")
    if skip < 1:
        raise ValueError(f"skip must be >= 1, got {skip}")
    return _concat([_windows_one(data, obs_len, pred_len, min_peds, skip, origin)], obs_len, pred_len)


def _windows_one(
    data: np.ndarray, obs_len: int, pred_len: int, min_peds: int, skip: int, origin: str
) -> tuple[str, FrameTable, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    seq_len = obs_len + pred_len
    table, frame_index, ped = _frame_table(data, origin)
    starts, counts, ped_ids, rows = _cut(table, frame_index, ped, seq_len, min_peds, skip)
    traj = table.positions[rows]  # (P, seq_len, 2)
    return origin, table, starts, counts, ped_ids, traj


def _concat(parts: Sequence[tuple], obs_len: int, pred_len: int) -> Windows:
    seq_len = obs_len + pred_len
    files, tables, trajs, ids, frames, starts_all, sources, counts_all = [], [], [], [], [], [], [], []
    for k, (origin, table, starts, counts, ped_ids, traj) in enumerate(parts):
        files.append(origin)
        tables.append(table)
        trajs.append(traj)
        ids.append(ped_ids)
        frames.append(table.frames[starts[:, None] + np.arange(seq_len)].reshape(-1, seq_len))
        starts_all.append(starts)
        sources.append(np.full(len(starts), k, dtype=np.int64))
        counts_all.append(counts)
    counts = np.concatenate(counts_all).astype(np.int64)
    ends = np.cumsum(counts)
    return Windows(
        traj=np.ascontiguousarray(np.concatenate(trajs).reshape(-1, seq_len, 2)),
        seq_start_end=np.column_stack([ends - counts, ends]).astype(np.int64).reshape(-1, 2),
        ped_ids=np.concatenate(ids).astype(np.int64),
        frames=np.concatenate(frames).astype(np.int64),
        start_index=np.concatenate(starts_all).astype(np.int64),
        source=np.concatenate(sources),
        files=tuple(files),
        tables=tuple(tables),
        obs_len=obs_len,
        pred_len=pred_len,
    )


def select_windows(windows: Windows, keep: np.ndarray) -> Windows:
    """The windows ``keep`` (indices, in the order given) with their pedestrians; files and frame tables are
    kept whole. The result is no longer a whole split, so its ``split`` is None (its scene and folder stay)."""
    keep = np.asarray(keep, dtype=np.int64).reshape(-1)
    if keep.size and (keep.min() < 0 or keep.max() >= windows.num_windows):
        raise ValueError(f"window index out of range for {windows.num_windows} windows")
    sse = windows.seq_start_end[keep]
    rows = np.concatenate([np.arange(a, b) for a, b in sse]) if keep.size else np.empty(0, np.int64)
    counts = sse[:, 1] - sse[:, 0]
    ends = np.cumsum(counts)
    return replace(
        windows,
        traj=np.ascontiguousarray(windows.traj[rows]),
        seq_start_end=np.column_stack([ends - counts, ends]).astype(np.int64).reshape(-1, 2),
        ped_ids=windows.ped_ids[rows].copy(),
        frames=windows.frames[keep].copy(),
        start_index=windows.start_index[keep].copy(),
        source=windows.source[keep].copy(),
        split=None,
    )


def load_files(
    paths: Sequence[str | Path],
    min_peds: int = 1,
    obs_len: int = OBS_LEN,
    pred_len: int = PRED_LEN,
    skip: int = 1,
) -> Windows:
    """Read Social-GAN files and cut each into windows separately (a window never spans two files).

    Args:
        paths: the files, in the order their windows are packed (``source`` indexes this list).
        min_peds, obs_len, pred_len, skip: as in `windows`.
    """
    if min_peds < 1:
        raise ValueError(f"min_peds must be >= 1, got {min_peds}")
    if not paths:
        raise ValueError("no files given")
    parts = [
        _windows_one(read_sgan_txt(p), obs_len, pred_len, min_peds, skip, str(p)) for p in paths
    ]
    return _concat(parts, obs_len, pred_len)


def split_files(scene: str, split: str, root: str | Path | None = None) -> list[Path]:
    """The sorted ``*.txt`` files of ``<root>/<scene>/<split>/`` (root: see `data_root`)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    base = data_root(root)
    folder = base / scene / split
    if not folder.is_dir():
        known = sorted(p.name for p in base.iterdir() if p.is_dir()) if base.is_dir() else []
        raise ValueError(f"no folder {folder} (scenes under {base}: {known})")
    files = sorted(folder.glob("*.txt"))
    if not files:
        raise ValueError(f"no .txt files in {folder}")
    return files


def load_split(
    scene: str, split: str, min_peds: int = 1, root: str | Path | None = None, skip: int = 1
) -> Windows:
    """Windows of one leave-one-out split, e.g. ``load_split("eth", "test")``.

    Args:
        scene: ``eth``, ``hotel``, ``univ``, ``zara1`` or ``zara2`` (any folder under ``root``).
        split: ``train``, ``val`` or ``test``.
        min_peds: minimum complete pedestrians per window (1 = default evaluation; 2 = Social GAN).
        root: folder holding ``<scene>/<split>/*.txt``; default: `data_root` (``$SOFGAN_DATA`` or the package's).
        skip: stride between window starts in unique frames.

    Returns:
        `Windows` of all files of the split (sorted by name), packed in that order, carrying ``scene``,
        ``split`` and the data folder they came from.
    """
    windows = load_files(split_files(scene, split, root), min_peds=min_peds, skip=skip)
    return replace(windows, scene=scene, split=split, root=data_root(root))
