"""Obstacles: shapely geometries converted once into flat arrays that the kernels read (SPEC 3).

Layout (all C-contiguous):

* ``vertices``  ``[V, 2]`` float64, world metres. Each chain lists its vertices once; a closed chain's
  last segment joins its last vertex back to its first.
* ``chain_start`` ``[C + 1]`` int64 offsets into ``vertices``; ``chain_closed`` ``[C]`` bool.
* ``shape_start`` ``[S + 1]`` int64 offsets into chains; ``shape_solid`` ``[S]`` bool.
  A solid shape is a polygon (exterior ring then its holes, exterior counter-clockwise, holes clockwise, so
  the solid is always on the left of a segment); a non-solid shape is one line string (a wall).
* ``shape_bbox`` ``[S, 4]`` (xmin, ymin, xmax, ymax).

A uniform grid over the shapes' bounding boxes, widened by the cut-off, lets each agent visit only the
shapes that can be within the cut-off (:meth:`Obstacles.grid`); the same grid over the boundary segments'
boxes (:meth:`Obstacles.segment_grid`) gives the few segments near a point, for the crowd preset's walls.
"""
from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np
import shapely
from shapely.geometry import LinearRing, LineString, MultiLineString, MultiPolygon, Polygon
from shapely.geometry.polygon import orient
from shapely.validation import explain_validity

from sfm.maps import homography_transform, mask_to_polygons, read_occupancy_grid

# Vertices closer than this are merged so that no segment has zero length.
_MIN_SEGMENT = 1e-9


@dataclass(frozen=True)
class ObstacleGrid:
    """Boxes (of shapes, or of segments) registered in the cells that the box, widened by ``cutoff``, overlaps.

    Attributes:
        origin: ``[2]`` world position of the lower-left corner of cell (0, 0).
        cell: cell side in m.
        shape: (nx, ny) number of cells.
        cell_start: ``[nx * ny + 1]`` offsets into ``items``; cell (ix, iy) is ``iy * nx + ix``.
        items: shape indices (`Obstacles.grid`) or segment indices (`Obstacles.segment_grid`), ascending
            within a cell.
    """

    origin: np.ndarray
    cell: float
    nx: int
    ny: int
    cell_start: np.ndarray
    items: np.ndarray

    def kernel_args(self) -> tuple:
        """``(origin, cell, nx, ny, cell_start, items)``, as `sfm._obstacles.obstacle_forces` takes them."""
        return self.origin, self.cell, self.nx, self.ny, self.cell_start, self.items


@dataclass(frozen=True, eq=False)
class Obstacles:
    """Static obstacles in world metres, ready for the kernels. Build with one of the ``from_*`` methods."""

    vertices: np.ndarray
    chain_start: np.ndarray
    chain_closed: np.ndarray
    shape_start: np.ndarray
    shape_solid: np.ndarray
    shape_bbox: np.ndarray
    geometries: tuple = ()
    merged: bool = False  # built with from_geometries(merge=True): no two pieces left to join
    _grids: dict = field(default_factory=dict, repr=False, compare=False)

    # ----------------------------------------------------------------------------------------- builders
    @classmethod
    def empty(cls) -> "Obstacles":
        """No obstacles at all."""
        return cls.from_geometries([])

    @classmethod
    def from_geometries(cls, geometries: Iterable, *, merge: bool = False) -> "Obstacles":
        """Build from shapely ``Polygon``, ``MultiPolygon``, ``LineString``, ``LinearRing`` or ``MultiLineString``.

        Polygons are solid: a point inside feels a force out of them (SPEC 2.2). Line strings are walls.

        Args:
            geometries: the shapes, each kept as given unless ``merge``.
            merge: first join abutting and overlapping pieces: the union of the polygons, and the line strings
                merged at shared end points (``shapely.ops.linemerge`` of their union). Each boundary chain
                pushes once per local minimum of its distance (SPEC 2.2), so a wall built from two abutting
                pieces pushes twice at the joint; merged, it pushes as one wall. Lines that cross stay split
                at the crossing. Off by default: the SoFGAN features and the shipped weights use the shapes as
                given.

        Raises:
            ValueError: naming the index of an empty, invalid or unsupported geometry.
        """
        if merge:
            geometries = _merged(list(geometries))
        chains: list[np.ndarray] = []
        closed: list[bool] = []
        shape_start = [0]
        solid: list[bool] = []
        kept: list = []
        for index, geom in enumerate(geometries):
            for part in _parts(geom, index):
                if isinstance(part, Polygon):
                    part = orient(part, sign=1.0)
                    rings = [part.exterior, *part.interiors]
                    for ring in rings:
                        chains.append(_ring_vertices(ring, index))
                        closed.append(True)
                    solid.append(True)
                else:
                    coords = _clean(np.asarray(part.coords, dtype=np.float64)[:, :2])
                    is_ring = len(coords) > 3 and np.allclose(coords[0], coords[-1], rtol=0, atol=_MIN_SEGMENT)
                    if is_ring:
                        coords = coords[:-1]
                    if len(coords) < 2:
                        raise ValueError(f"obstacle {index} is a line string with fewer than 2 distinct points")
                    chains.append(coords)
                    closed.append(bool(is_ring))
                    solid.append(False)
                shape_start.append(len(chains))
                kept.append(part)
        return cls._from_chains(chains, closed, shape_start, solid, tuple(kept), merged=merge)

    @classmethod
    def from_occupancy_grid(cls, yaml_path: str | os.PathLike, *, unknown_is_obstacle: bool = False) -> "Obstacles":
        """Load a ROS ``map_server`` map (YAML + PGM/PNG image) as obstacle polygons (SPEC 3).

        Occupied cells (``p > occupied_thresh``) are merged into connected polygons and simplified within
        half a cell. Unknown cells (between the thresholds) are free unless ``unknown_is_obstacle``.

        Raises:
            ValueError: the YAML or the image cannot be read, or a required key is missing or wrong.
        """
        occupied, transform = read_occupancy_grid(yaml_path, unknown_is_obstacle=unknown_is_obstacle)
        return cls.from_geometries(mask_to_polygons(occupied, transform))

    @classmethod
    def from_mask(cls, walkable: np.ndarray, homography: np.ndarray) -> "Obstacles":
        """Turn a binary walkable mask into obstacles through a pixel->world homography (SPEC 3).

        Args:
            walkable: ``[rows, cols]`` bool or 0/1 image, True where people can walk, indexed ``[row, col]``.
            homography: ``[3, 3]`` with ``[x, y, 1]^T ~ H [col, row, 1]^T``; pixel centres are at integer
                (col, row), so pixel (r, c) covers ``[c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]``.
        """
        walkable = np.asarray(walkable)
        if walkable.ndim != 2 or walkable.size == 0:
            raise ValueError(f"walkable must be a non-empty 2-D mask, got shape {walkable.shape}")
        return cls.from_geometries(mask_to_polygons(walkable == 0, homography_transform(homography)))

    @classmethod
    def _from_chains(cls, chains, closed, shape_start, solid, geometries, merged: bool = False) -> "Obstacles":
        counts = np.array([len(c) for c in chains], dtype=np.int64)
        chain_start = np.zeros(len(chains) + 1, dtype=np.int64)
        np.cumsum(counts, out=chain_start[1:])
        vertices = np.ascontiguousarray(np.concatenate(chains) if chains else np.zeros((0, 2)))
        shape_start_arr = np.asarray(shape_start, dtype=np.int64)
        bbox = np.zeros((len(solid), 4))
        for s in range(len(solid)):
            v = vertices[chain_start[shape_start_arr[s]] : chain_start[shape_start_arr[s + 1]]]
            bbox[s] = (*v.min(axis=0), *v.max(axis=0))
        return cls(
            vertices=vertices,
            chain_start=chain_start,
            chain_closed=np.asarray(closed, dtype=np.bool_),
            shape_start=shape_start_arr,
            shape_solid=np.asarray(solid, dtype=np.bool_),
            shape_bbox=bbox,
            geometries=geometries,
            merged=merged,
        )

    # ----------------------------------------------------------------------------------------- queries
    @property
    def n_shapes(self) -> int:
        return len(self.shape_solid)

    @property
    def n_segments(self) -> int:
        counts = np.diff(self.chain_start)
        return int(np.sum(np.where(self.chain_closed, counts, counts - 1)))

    def __len__(self) -> int:
        return self.n_shapes

    def __repr__(self) -> str:
        return f"Obstacles(shapes={self.n_shapes}, segments={self.n_segments})"

    def contains(self, points: np.ndarray) -> np.ndarray:
        """``[N]`` bool: which of the points ``[N, 2]`` (m) lie inside a solid shape (a polygon; walls hold
        nobody). Agents there are a tracker's error or a misplaced spawn: `State.create` with ``obstacles=``
        reports them, and `sfm.step` with walls that hold lets them out (docs/engine.md)."""
        from sfm._obstacles import inside_solid

        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        if not self.n_shapes or not len(pts):
            return np.zeros(len(pts), bool)
        return inside_solid(pts, *self.kernel_args())

    def nearest_free(self, points: np.ndarray, clearance: float | np.ndarray) -> np.ndarray:
        """``[N, 2]``: each point moved out of the solid shape it is in, to ``clearance`` m (scalar or ``[N]``)
        beyond the nearest point of that shape's boundary (points outside stay). A point that lands in another
        obstacle moves again; ValueError when one is still inside after three moves."""
        pts = np.array(points, dtype=np.float64).reshape(-1, 2)
        clearance = np.broadcast_to(np.asarray(clearance, dtype=np.float64), len(pts))
        solid = [g for g in self.geometries if isinstance(g, Polygon)]
        boundary = shapely.union_all(solid).boundary if solid else None
        inside = self.contains(pts)
        for _ in range(3):
            if not inside.any():
                return pts
            lines = shapely.shortest_line(shapely.points(pts[inside]), boundary)
            near = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 1]  # the boundary end of each line
            out = near - pts[inside]
            length = np.maximum(np.hypot(out[:, 0], out[:, 1]), 1e-12)
            pts[inside] = near + out / length[:, None] * clearance[inside][:, None]
            inside = self.contains(pts)
        if inside.any():
            raise ValueError(f"agents {np.flatnonzero(inside).tolist()} are inside an obstacle and no free point "
                             "was found near them")
        return pts

    def kernel_args(self) -> tuple:
        """``(vertices, chain_start, chain_closed, shape_start, shape_solid, shape_bbox)``, the layout of the
        module docstring as `sfm._obstacles.obstacle_forces` takes it."""
        return (self.vertices, self.chain_start, self.chain_closed, self.shape_start, self.shape_solid,
                self.shape_bbox)

    @functools.cached_property
    def abutting_pieces(self) -> int:
        """How many pairs of pieces touch or overlap (0 when built with ``merge=True``). Each boundary chain
        pushes once per local minimum of its distance, so at such a joint the crowd preset's walls push twice:
        `sfm.step` warns once per `Obstacles` when it meets them (`Obstacles.from_geometries`' ``merge``)."""
        if self.merged or len(self.geometries) < 2:
            return 0
        left, right = shapely.STRtree(self.geometries).query(self.geometries, predicate="intersects")
        return int(np.count_nonzero(left < right))

    @functools.cached_property
    def shape_of_chain(self) -> np.ndarray:
        """``[chains]`` the shape each boundary chain belongs to."""
        return np.repeat(np.arange(self.n_shapes, dtype=np.int64), np.diff(self.shape_start))

    @functools.cached_property
    def segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every boundary segment in shape, chain and segment order: ``(chain [K], index in the chain [K],
        box [K, 4])`` with boxes ``(x0, y0, x1, y1)``."""
        counts = np.diff(self.chain_start)
        n_seg = np.where(self.chain_closed, counts, counts - 1)
        chain = np.repeat(np.arange(len(n_seg), dtype=np.int64), n_seg)
        index = np.arange(len(chain), dtype=np.int64) - np.repeat(np.cumsum(n_seg) - n_seg, n_seg)
        a = self.chain_start[chain] + index
        b = self.chain_start[chain] + (index + 1) % counts[chain]
        va, vb = self.vertices[a], self.vertices[b]
        box = np.ascontiguousarray(np.concatenate([np.minimum(va, vb), np.maximum(va, vb)], axis=1))
        return chain, index, box

    def segment_grid(self, cutoff: float) -> ObstacleGrid:
        """A grid like `grid` over the boundary segments (items index `segments`), built on first use and
        cached: the few segments near a point, where a shape's grid gives its whole boundary (a room's walls)."""
        key = ("segments", float(cutoff))
        if key not in self._grids:
            self._grids[key] = _build_grid(self.segments[2], float(cutoff))
        return self._grids[key]

    def grid(self, cutoff: float) -> ObstacleGrid:
        """The shape grid for this cut-off, built on first use and cached."""
        key = float(cutoff)
        if key not in self._grids:
            self._grids[key] = _build_grid(self.shape_bbox, key)
        return self._grids[key]

    def to_geometries(self) -> list:
        """The shapes as shapely geometries (polygons oriented, vertices cleaned)."""
        return list(self.geometries)


def _merged(geometries: list) -> list:
    """`Obstacles.from_geometries`' ``merge``: the union of the polygons and the merged line strings."""
    from shapely.ops import linemerge, unary_union

    for index, geom in enumerate(geometries):
        _parts(geom, index)  # the same errors as unmerged, naming the input's index
    solids = [g for g in geometries if isinstance(g, Polygon | MultiPolygon)]
    lines = [g for g in geometries if not isinstance(g, Polygon | MultiPolygon)]
    out = []
    if solids:
        union = unary_union(solids)
        out += list(union.geoms) if hasattr(union, "geoms") else [union]
    if lines:
        union = unary_union(lines)
        # linemerge takes several lines; one line (a single closed ring, say) is already merged
        merged = linemerge(union) if hasattr(union, "geoms") else union
        out += list(merged.geoms) if hasattr(merged, "geoms") else [merged]
    return out


def _parts(geom, index: int) -> Sequence:
    if geom is None:
        raise ValueError(f"obstacle {index} is None")
    if not isinstance(geom, shapely.Geometry):
        raise ValueError(f"obstacle {index} is a {type(geom).__name__}, not a shapely geometry")
    if geom.is_empty:
        raise ValueError(f"obstacle {index} is empty")
    if isinstance(geom, MultiPolygon | MultiLineString):
        return [p for g in geom.geoms for p in _parts(g, index)]
    if isinstance(geom, Polygon):
        if not geom.is_valid:
            raise ValueError(f"obstacle {index} is not a valid polygon: {explain_validity(geom)}")
        if geom.area <= 0:
            raise ValueError(f"obstacle {index} is a polygon with zero area")
        return [geom]
    if isinstance(geom, LineString | LinearRing):
        coords = np.asarray(geom.coords)
        if not np.all(np.isfinite(coords)):
            raise ValueError(f"obstacle {index} has non-finite coordinates")
        return [geom]
    raise ValueError(f"obstacle {index} is a {geom.geom_type}; use Polygon, MultiPolygon or LineString")


def _clean(coords: np.ndarray) -> np.ndarray:
    """Drop consecutive duplicate vertices, which would make zero-length segments."""
    if len(coords) < 2:
        return coords
    step = np.linalg.norm(np.diff(coords, axis=0), axis=1)
    keep = np.concatenate([[True], step > _MIN_SEGMENT])
    return np.ascontiguousarray(coords[keep])


def _ring_vertices(ring, index: int) -> np.ndarray:
    coords = _clean(np.asarray(ring.coords, dtype=np.float64)[:, :2])
    if np.linalg.norm(coords[0] - coords[-1]) <= _MIN_SEGMENT:
        coords = coords[:-1]
    if len(coords) < 3:
        raise ValueError(f"obstacle {index} has a ring with fewer than 3 distinct vertices")
    return coords


def _build_grid(bbox: np.ndarray, cutoff: float) -> ObstacleGrid:
    if len(bbox) == 0:
        return ObstacleGrid(np.zeros(2), 1.0, 1, 1, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64))
    lo = bbox[:, :2].min(axis=0) - cutoff
    hi = bbox[:, 2:].max(axis=0) + cutoff
    extent = hi - lo
    # Cells of about the cut-off, but never more than ~1e6 of them.
    cell = max(cutoff, math.sqrt(extent[0] * extent[1] / 1e6))
    nx = max(1, int(math.ceil(extent[0] / cell)))
    ny = max(1, int(math.ceil(extent[1] / cell)))
    ix0 = np.clip(np.floor((bbox[:, 0] - cutoff - lo[0]) / cell).astype(np.int64), 0, nx - 1)
    iy0 = np.clip(np.floor((bbox[:, 1] - cutoff - lo[1]) / cell).astype(np.int64), 0, ny - 1)
    ix1 = np.clip(np.floor((bbox[:, 2] + cutoff - lo[0]) / cell).astype(np.int64), 0, nx - 1)
    iy1 = np.clip(np.floor((bbox[:, 3] + cutoff - lo[1]) / cell).astype(np.int64), 0, ny - 1)
    # Every (box, cell) pair at once, box by box and row by row (no Python loop over the boxes: a map's
    # 20 000 segments took 0.36 s that way).
    width = ix1 - ix0 + 1
    count = width * (iy1 - iy0 + 1)
    shapes_a = np.repeat(np.arange(len(bbox), dtype=np.int64), count)
    local = np.arange(int(count.sum()), dtype=np.int64) - np.repeat(np.cumsum(count) - count, count)
    w = width[shapes_a]
    cells_a = (iy0[shapes_a] + local // w) * nx + ix0[shapes_a] + local % w
    order = np.argsort(cells_a, kind="stable")
    counts = np.bincount(cells_a, minlength=nx * ny)
    cell_start = np.zeros(nx * ny + 1, dtype=np.int64)
    np.cumsum(counts, out=cell_start[1:])
    return ObstacleGrid(lo.astype(np.float64), float(cell), nx, ny, cell_start, np.ascontiguousarray(shapes_a[order]))
