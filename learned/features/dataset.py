"""SoFGAN inputs (`learned.features.inputs`) for every window of a split, computed by `sfm` with no future
leak (SPEC 4).

``R_p`` at step ``t`` comes from one `sfm.compute_forces` call on EVERY pedestrian present in the raw file at
that frame (complete over the window or not), with velocities as above (backward differences; zero for
someone absent from the previous frame) and the scene's obstacles. Those forces depend on the frame only,
not on the window, so they are computed once per raw frame and gathered for every window containing it.
Nothing after a window's last observed frame enters any field but ``g_r_GT``. The goal term uses
observed data from later observed steps (goal = last observed position), as SPEC 6 defines it.

Splits are cached on disk (`split_features`): one ``<scene>_<split>.npz`` per split under ``cache_dir``,
holding a key that hashes the trajectory files' bytes, the obstacle files' bytes, every parameter, the
source of `sfm` and of this module, and `FEATURES_VERSION`; a file whose key differs is rebuilt.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Final, Literal, Sequence

import numpy as np

import sfm
from learned.features import inputs
from learned.features.inputs import _FIELDS, N_BINS, Features, assemble
from learned.protocol.data import DT, SCENES, SPLITS, FrameTable, Windows, load_split, split_files
from learned.protocol.scenes import MAP_SCENES, obstacle_file, obstacle_scene, read_wkt

FEATURES_VERSION: Final = 1  # bump when the definitions of learned.features.inputs change
CACHE_ENV: Final = "SOFGAN_CACHE"


def default_cache_dir() -> Path:
    """``$SOFGAN_CACHE``, else ``.cache/features`` of the checkout this package runs from (a folder with a
    ``pyproject.toml`` above the package), else ``$XDG_CACHE_HOME/sofgan/features`` (``~/.cache``): an
    installed package never writes into its own folder."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    checkout = Path(__file__).resolve().parents[2]
    if (checkout / "pyproject.toml").is_file():
        return checkout / ".cache" / "features"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "sofgan" / "features"


ObstacleChoice = Literal["mask", "map", "scene", "none"]
OBSTACLE_CHOICES: Final = ("mask", "map", "scene", "none")


@dataclass(frozen=True, eq=False)
class FrameForces:
    """Per-row results for one file's `FrameTable` (rows sorted by frame, then ped id).

    Attributes:
        velocity: ``[R, 2]`` m/s, backward difference to the previous unique frame (zero if absent there).
        agent_bins: ``[R, M, 2]`` m/s², heading frame, from all pedestrians present at the row's frame.
        obstacle_bins: ``[R, M, 2]`` m/s², heading frame.
    """

    velocity: np.ndarray
    agent_bins: np.ndarray
    obstacle_bins: np.ndarray


# --------------------------------------------------------------------------------------- per frame
def _row_keys(table: FrameTable) -> tuple[np.ndarray, np.ndarray, int, int]:
    """A strictly increasing int64 key per row, ``frame_index * K + (ped - ped_min)``, and the frame index."""
    frame_index = np.repeat(np.arange(len(table.frames), dtype=np.int64), np.diff(table.offsets))
    ped_min = int(table.ped_ids.min()) if len(table.ped_ids) else 0
    width = (int(table.ped_ids.max()) - ped_min + 1) if len(table.ped_ids) else 1
    return frame_index * width + (table.ped_ids - ped_min), frame_index, width, ped_min


def backward_velocities(table: FrameTable) -> np.ndarray:
    """``[R, 2]`` m/s: ``(x_i - x_{i-1}) / DT`` against the previous unique frame, zero where the pedestrian
    is absent there (its first frame, or after a gap)."""
    keys, frame_index, width, _ = _row_keys(table)
    prev = keys - width
    j = np.clip(np.searchsorted(keys, prev), 0, max(len(keys) - 1, 0))
    found = (frame_index > 0) & (keys[j] == prev) if len(keys) else np.zeros(0, bool)
    velocity = np.zeros((len(keys), 2))
    velocity[found] = (table.positions[found] - table.positions[j[found]]) / DT
    return velocity


def frame_forces(
    table: FrameTable, obstacles: sfm.Obstacles | None, params: sfm.Params, n_bins: int = N_BINS
) -> FrameForces:
    """Agent and obstacle bins of every pedestrian at every frame of one file: one `sfm.compute_forces`
    call per frame over everyone present in it."""
    velocity = backward_velocities(table)
    rows = len(table.ped_ids)
    agent_bins = np.zeros((rows, n_bins, 2))
    obstacle_bins = np.zeros((rows, n_bins, 2))
    positions = np.ascontiguousarray(table.positions)
    for i in range(len(table.frames)):
        lo, hi = int(table.offsets[i]), int(table.offsets[i + 1])
        if hi == lo:
            continue
        pos = positions[lo:hi]
        # Goals are irrelevant here (the goal term is per window, see window_features); on-goal agents
        # make it zero work.
        forces = sfm.compute_forces(pos, velocity[lo:hi], pos, obstacles=obstacles, params=params,
                                    n_bins=n_bins, bin_frame="heading")
        agent_bins[lo:hi] = forces.agent_bins
        obstacle_bins[lo:hi] = forces.obstacle_bins
    return FrameForces(velocity=velocity, agent_bins=agent_bins, obstacle_bins=obstacle_bins)


# -------------------------------------------------------------------------------------- per window
def window_rows(windows: Windows, file_index: int, peds: np.ndarray) -> np.ndarray:
    """Row indices ``[p, T]`` into ``windows.tables[file_index]`` of the observed steps of the
    pedestrian-windows ``peds`` (all from that file)."""
    table = windows.tables[file_index]
    keys, _, width, ped_min = _row_keys(table)
    start = windows.start_index[windows.window_of[peds]]
    frame_index = start[:, None] + np.arange(windows.obs_len)
    wanted = frame_index * width + (windows.ped_ids[peds] - ped_min)[:, None]
    rows = np.searchsorted(keys, wanted)
    if np.any(rows >= len(keys)) or np.any(keys[np.minimum(rows, len(keys) - 1)] != wanted):
        raise ValueError(f"{windows.files[file_index]}: a window pedestrian is missing from its frame table")
    return rows


def compute_features(
    windows: Windows,
    obstacles: Sequence[sfm.Obstacles | None],
    params: sfm.Params | None = None,
    n_bins: int = N_BINS,
) -> Features:
    """Features of every pedestrian-window (no cache; see `split_features`).

    Args:
        windows: from `learned.protocol.data.load_split` / `load_files` / `windows`.
        obstacles: one `sfm.Obstacles` (or None) per file of ``windows.files``.
        params: engine parameters; ``sfm.Params()`` by default.
        n_bins: M, angle bins.

    Raises:
        ValueError: ``obstacles`` does not match the files, or ``n_bins`` < 1.
    """
    params = sfm.DEFAULT_PARAMS if params is None else params
    if len(obstacles) != len(windows.files):
        raise ValueError(f"got {len(obstacles)} obstacle sets for {len(windows.files)} files")
    if not isinstance(n_bins, int) or n_bins < 1:
        raise ValueError(f"n_bins must be a positive integer, got {n_bins!r}")
    T = windows.obs_len
    P = windows.num_peds
    velocity = np.zeros((P, T, 2))
    R_p = np.zeros((P, T, 2, n_bins, 2))
    source_of_ped = windows.source[windows.window_of]
    for k, table in enumerate(windows.tables):
        peds = np.flatnonzero(source_of_ped == k)
        if len(peds) == 0:
            continue
        per_frame = frame_forces(table, obstacles[k], params, n_bins)
        rows = window_rows(windows, k, peds)
        velocity[peds] = per_frame.velocity[rows]
        R_p[peds, :, 0] = per_frame.agent_bins[rows]
        R_p[peds, :, 1] = per_frame.obstacle_bins[rows]
    return assemble(windows.obs, velocity, R_p, params, final=windows.traj[:, -1],
                    seq_start_end=windows.seq_start_end, ped_ids=windows.ped_ids, frames=windows.frames)


def obstacle_paths(files: Sequence[str | Path], obstacles: ObstacleChoice,
                   scenes_root: str | Path | None = None) -> list[Path | None]:
    """The WKT file used for each trajectory file (None: no obstacles). ``"map"`` uses map.xml obstacles
    for ETH/HOTEL sequences and the mask for UCY ones, which have no map; ``"scene"`` the scene maps (the mask
    opened where people walk, `learned.protocol.scenes`)."""
    if obstacles not in OBSTACLE_CHOICES:
        raise ValueError(f"obstacles must be one of {OBSTACLE_CHOICES}, got {obstacles!r}")
    if obstacles == "none":
        return [None] * len(files)
    out: list[Path | None] = []
    for f in files:
        scene = obstacle_scene(f)
        if scene is None:
            out.append(None)
        else:
            source = "mask" if obstacles == "map" and scene not in MAP_SCENES else obstacles
            out.append(obstacle_file(scene, source, scenes_root))
    return out


def load_obstacles(paths: Sequence[Path | None]) -> list[sfm.Obstacles | None]:
    """Each WKT file read once, however many trajectory files share it."""
    loaded: dict[Path, sfm.Obstacles] = {}
    for p in paths:
        if p is not None and p not in loaded:
            loaded[p] = sfm.Obstacles.from_geometries(read_wkt(p))
    return [None if p is None else loaded[p] for p in paths]


# ----------------------------------------------------------------------------------------------- cache
def _code_digest() -> str:
    """Hash of the engine's source, this module's and the definitions' (`learned.features.inputs`): a changed
    force or definition means changed features."""
    h = hashlib.sha256()
    for path in sorted(Path(sfm.__file__).parent.glob("*.py")) + [Path(__file__), Path(inputs.__file__)]:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def cache_key(
    files: Sequence[str | Path],
    obstacle_files: Sequence[Path | None],
    params: sfm.Params,
    n_bins: int,
    obstacles: ObstacleChoice,
    min_peds: int,
) -> str:
    """SHA-256 over everything the features depend on: the bytes of every trajectory and obstacle file,
    every `sfm.Params` field, ``n_bins``, the obstacle choice, ``min_peds``, `FEATURES_VERSION` and the
    code (`_code_digest`)."""
    h = hashlib.sha256()
    meta = {
        "version": FEATURES_VERSION,
        "params": {f.name: repr(getattr(params, f.name)) for f in fields(params)},
        "n_bins": n_bins,
        "obstacles": obstacles,
        "min_peds": min_peds,
        "code": _code_digest(),
    }
    h.update(json.dumps(meta, sort_keys=True).encode())
    for f, o in zip(files, obstacle_files):
        h.update(b"\0file\0" + Path(f).name.encode() + b"\0" + hashlib.sha256(Path(f).read_bytes()).digest())
        h.update(b"\0obst\0" + (hashlib.sha256(o.read_bytes()).digest() if o is not None else b"none"))
    return h.hexdigest()


def cache_path(scene: str, split: str, cache_dir: str | Path | None = None) -> Path:
    """Where `split_features` keeps ``scene``/``split``: ``<cache_dir>/<scene>_<split>.npz``."""
    return Path(cache_dir if cache_dir is not None else default_cache_dir()) / f"{scene}_{split}.npz"


def _read_cache(path: Path, key: str) -> Features | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            return Features(**{name: z[name] for name in _FIELDS}, key=key)
    except (OSError, KeyError, ValueError):
        return None  # missing, stale layout or truncated: rebuild


def _write_cache(path: Path, features: Features) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    # Compressed: half of R_p is zeros (empty bins), so the files shrink about 4x for ~1 s per 50 MB.
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, key=np.array(features.key), **features.arrays())
    os.replace(tmp, path)  # atomic: a reader never sees half a file


def split_features(
    scene: str,
    split: str,
    *,
    params: sfm.Params | None = None,
    n_bins: int = N_BINS,
    obstacles: ObstacleChoice = "mask",
    min_peds: int = 1,
    data_root: str | Path | None = None,
    scenes_root: str | Path | None = None,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
) -> Features:
    """Features of every window of ``<scene>/<split>`` (`learned.protocol.data.load_split`), cached on disk.

    Args:
        scene, split: e.g. ``"eth"``, ``"train"``.
        params: engine parameters; ``sfm.Params()`` by default.
        n_bins: M, angle bins.
        obstacles: ``"mask"`` (oracle.png obstacles of each file's scene), ``"map"`` (map.xml for ETH/HOTEL
            files, the mask for UCY files) or ``"none"``.
        min_peds: minimum complete pedestrians per window, as in `load_split`.
        data_root: trajectory root (default: `learned.protocol.data.data_root`); scenes_root: scene assets
            (default: the package's ``assets/scenes``).
        cache_dir: default ``.cache/features`` in the repository.
        use_cache: False computes without reading or writing the cache.
    """
    params = sfm.DEFAULT_PARAMS if params is None else params
    if not isinstance(params, sfm.Params):
        raise ValueError(f"params must be an sfm.Params, got {type(params).__name__}")
    files = split_files(scene, split, data_root)
    obstacle_files = obstacle_paths(files, obstacles, scenes_root)
    key = cache_key(files, obstacle_files, params, n_bins, obstacles, min_peds)
    path = cache_path(scene, split, cache_dir)
    if use_cache:
        cached = _read_cache(path, key)
        if cached is not None:
            return cached
    windows = load_split(scene, split, min_peds=min_peds, root=data_root)
    features = compute_features(windows, load_obstacles(obstacle_files), params, n_bins)
    features = Features(**features.arrays(), key=key)
    if use_cache:
        _write_cache(path, features)
    return features


@dataclass(frozen=True)
class BuildReport:
    """One line of `build_all`: which split, how many pedestrian-windows, seconds, and the cache file."""

    scene: str
    split: str
    num_peds: int
    seconds: float
    path: Path
    bytes: int


def build_all(
    scenes: Sequence[str] = SCENES, splits: Sequence[str] = SPLITS, **kwargs
) -> list[BuildReport]:
    """`split_features` for every scene and split (building what is missing or stale); ``kwargs`` go to it."""
    reports = []
    for scene in scenes:
        for split in splits:
            t0 = time.perf_counter()
            f = split_features(scene, split, **kwargs)
            path = cache_path(scene, split, kwargs.get("cache_dir"))
            size = path.stat().st_size if path.is_file() else 0
            reports.append(BuildReport(scene, split, f.num_peds, time.perf_counter() - t0, path, size))
    return reports
