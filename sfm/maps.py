"""Raster maps to obstacle polygons: ROS ``map_server`` occupancy grids and walkable masks (SPEC 3).

Both paths share one mechanism: occupied pixels are merged into connected polygons in pixel space
(pixel centres at integer (col, row), so pixel (r, c) covers ``[c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]``),
simplified within half a pixel, and only then mapped to world metres. A homography maps straight lines to
straight lines, so mapping the vertices maps the polygons.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Callable

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon, box

PixelToWorld = Callable[[np.ndarray], np.ndarray]


def homography_transform(homography: np.ndarray) -> PixelToWorld:
    """Pixel ``[K, 2]`` (col, row) -> world ``[K, 2]`` through ``[x, y, 1]^T ~ H [col, row, 1]^T``."""
    H = np.asarray(homography, dtype=np.float64)
    if H.shape != (3, 3):
        raise ValueError(f"homography must have shape (3, 3), got {H.shape}")
    if not np.all(np.isfinite(H)):
        raise ValueError("homography has NaN or inf entries")
    if abs(np.linalg.det(H)) < 1e-15:
        raise ValueError("homography is singular")

    def apply(pixels: np.ndarray) -> np.ndarray:
        ph = np.column_stack([pixels, np.ones(len(pixels))]) @ H.T
        w = ph[:, 2]
        if np.any(np.abs(w) < 1e-12) or (np.any(w > 0) and np.any(w < 0)):
            raise ValueError("homography maps part of the image to infinity (the horizon crosses the mask)")
        return ph[:, :2] / w[:, None]

    return apply


def ros_transform(resolution: float, origin: tuple[float, float, float], height: int) -> PixelToWorld:
    """The affine pixel->world map of a ROS map: row 0 is the top of the image, ``origin`` its lower-left."""
    ox, oy, yaw = origin
    c, s = math.cos(yaw), math.sin(yaw)

    def apply(pixels: np.ndarray) -> np.ndarray:
        lx = (pixels[:, 0] + 0.5) * resolution
        ly = (height - pixels[:, 1] - 0.5) * resolution
        return np.column_stack([ox + c * lx - s * ly, oy + s * lx + c * ly])

    return apply


def mask_to_polygons(occupied: np.ndarray, to_world: PixelToWorld) -> list[Polygon]:
    """Merge the True pixels of ``occupied`` ``[rows, cols]`` into simplified world polygons."""
    occupied = np.asarray(occupied, dtype=bool)
    rows, cols = occupied.shape
    boxes = []
    # Horizontal runs: one box per run instead of one per pixel keeps the union cheap.
    padded = np.zeros((rows, cols + 2), dtype=np.int8)
    padded[:, 1:-1] = occupied
    edges = np.diff(padded, axis=1)
    for r in range(rows):
        starts = np.flatnonzero(edges[r] == 1)
        ends = np.flatnonzero(edges[r] == -1)
        for c0, c1 in zip(starts, ends):
            boxes.append(box(c0 - 0.5, r - 0.5, c1 - 0.5, r + 0.5))
    if not boxes:
        return []
    merged = shapely.union_all(boxes).simplify(0.5, preserve_topology=True)
    parts = list(merged.geoms) if isinstance(merged, MultiPolygon) else [merged]
    polygons = []
    for part in parts:
        if not isinstance(part, Polygon) or part.is_empty:
            continue
        exterior = to_world(np.asarray(part.exterior.coords))
        holes = [to_world(np.asarray(h.coords)) for h in part.interiors]
        poly = Polygon(exterior, holes)
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
        polygons.extend(_polygons_of(poly))
    return polygons


def _polygons_of(geom) -> list[Polygon]:
    if isinstance(geom, Polygon):
        return [geom] if not geom.is_empty and geom.area > 0 else []
    if hasattr(geom, "geoms"):
        return [p for g in geom.geoms for p in _polygons_of(g)]
    return []


def read_occupancy_grid(
    yaml_path: str | os.PathLike, *, unknown_is_obstacle: bool = False
) -> tuple[np.ndarray, PixelToWorld]:
    """Read a ROS ``map_server`` map: the occupied mask ``[rows, cols]`` and its pixel->world map.

    Follows map_server's rules: ``p = (255 - value) / 255`` (or ``value / 255`` when ``negate: 1``);
    occupied when ``p > occupied_thresh``, free when ``p < free_thresh``, unknown otherwise. ``mode: raw``
    reads values as occupancy percent (0-100 occupied above ``occupied_thresh * 100``, 255 unknown).
    """
    import yaml
    from PIL import Image, UnidentifiedImageError

    path = Path(yaml_path)
    try:
        meta = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read map file {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ValueError(f"map file {path} is not valid YAML: {exc}") from exc
    if not isinstance(meta, dict):
        raise ValueError(f"map file {path} is not a YAML mapping")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ValueError(f"map file {path} has no '{key}' key")
    resolution = _number(meta, "resolution", path)
    if resolution <= 0:
        raise ValueError(f"map file {path}: resolution must be > 0, got {resolution}")
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) == 3 and all(isinstance(v, int | float) for v in origin)):
        raise ValueError(f"map file {path}: origin must be [x, y, yaw], got {origin!r}")
    negate = int(meta.get("negate", 0))
    occ_t = _number(meta, "occupied_thresh", path, 0.65)
    free_t = _number(meta, "free_thresh", path, 0.196)
    mode = str(meta.get("mode", "trinary"))
    image_path = Path(meta["image"])
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    try:
        with Image.open(image_path) as img:
            values = np.asarray(img.convert("L"), dtype=np.float64)
    except (OSError, UnidentifiedImageError) as exc:
        raise ValueError(f"cannot read map image {image_path} (from {path}): {exc}") from exc

    if mode == "raw":
        occupied = (values <= 100) & (values > occ_t * 100)
        unknown = values > 100
    else:
        p = values / 255.0 if negate else (255.0 - values) / 255.0
        occupied = p > occ_t
        unknown = (p >= free_t) & ~occupied
    if unknown_is_obstacle:
        occupied = occupied | unknown
    transform = ros_transform(resolution, (float(origin[0]), float(origin[1]), float(origin[2])), values.shape[0])
    return occupied, transform


def _number(meta: dict, key: str, path: Path, default: float | None = None) -> float:
    value = meta.get(key, default)
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"map file {path}: '{key}' must be a number, got {value!r}")
    return float(value)
