"""Building the shipped scene obstacle files (``sofgan scenes build``): ``learned/protocol/assets/scenes/<scene>/obstacles_*.wkt``.

Two sources, both in the Social-GAN world frame of the ETH/UCY data (metres), read through
`learned.protocol.scenes`:

* ``"mask"`` (all five scenes): the walkable mask ``oracle.png`` (1 = walkable) taken through ``H_sgan.txt``
  by `sfm.Obstacles.from_mask`: one polygon per connected non-walkable region, simplified within half a pixel.
* ``"map"`` (ETH and HOTEL only): OpenTraj's ``map.xml``. Its segments, chained where one ends exactly where
  the next begins, become line strings (walls); its circles become polygons.
* ``"scene"`` (all five scenes): the mask polygons minus the area the recorded people walk (`walked_area`):
  every track of the scene (all its files, every split), widened by `CLEARANCE`, and continued by
  `EXIT_REACH` out of view where it starts or ends near the image border. The mask marks some places people
  use as non-walkable (ZARA2's shop fronts and door, HOTEL's tram doors, UNIV's lawns, ETH's entrance at the
  image border); a map that pushes people off the paths they walk is wrong for every force built on it.
  The free area grows only there (`carve_report` says by how much).

Run once, when an asset changes; everything else reads the WKT files (`learned.protocol.scenes.scene_obstacles`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Final, Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import unary_union

import sfm
from learned.protocol.data import SCENES
from learned.protocol.scenes import (
    MAP_SCENES,
    image_size,
    obstacle_file,
    read_homography,
    read_map_xml,
    read_walkable,
    scene_dir,
    scene_tracks,
    write_wkt,
)

# Non-walkable regions smaller than this are dropped from the mask obstacles. A speck of a few pixels is
# annotation noise, not an obstacle, and each one would cost the kernels a shape. 0.05 m² is about
# 110 px in UCY (2.1 cm x 2.4 cm pixels); none of the current masks has such a speck (the smallest region,
# a HOTEL pole, is 1.75 m²), so nothing is dropped today; the build reports the count.
MIN_AREA: Final = 0.05  # m²

# Circles of map.xml become regular polygons with 4 * CIRCLE_QUAD_SEGS sides (32: the polygon's inradius
# is 0.5 % short of the radius, 1 mm for HOTEL's 0.2 m poles).
CIRCLE_QUAD_SEGS: Final = 8

# The scene maps: the walked area is every track widened by a body radius (the crowd preset's 0.2 m), and a
# track that starts or ends within EXIT_REACH of the image border is continued that far along its first or
# last step, out of view: people enter and leave there, so the border is no obstacle for them.
CLEARANCE: Final = 0.2  # m
EXIT_REACH: Final = 2.0  # m

_CHAIN_TOL: Final = 1e-9  # m: segments whose ends are this close are joined into one line string


# ------------------------------------------------------------------------------------------ geometry
def chain_segments(segments: Sequence[tuple[float, float, float, float]]) -> list[LineString]:
    """Join segments, in order, into line strings wherever one ends where the next begins.

    A chain matters to the force: at a vertex shared by one line string the local-minimum rule of SPEC 2.2
    counts the corner once, while two separate segments would each push from their end point.
    """
    chains: list[list[tuple[float, float]]] = []
    for x1, y1, x2, y2 in segments:
        if chains and np.hypot(chains[-1][-1][0] - x1, chains[-1][-1][1] - y1) <= _CHAIN_TOL:
            chains[-1].append((x2, y2))
        else:
            chains.append([(x1, y1), (x2, y2)])
    return [LineString(c) for c in chains]


def map_geometries(scene: str, root: str | Path | None = None) -> list:
    """ETH/HOTEL ``map.xml`` obstacles in metres: wall line strings, then circle polygons."""
    if scene not in MAP_SCENES:
        raise ValueError(f"scene {scene!r} has no map.xml; the map source exists for {MAP_SCENES}")
    segments, circles = read_map_xml(scene_dir(scene, root) / "map.xml")
    walls = chain_segments(segments)
    discs = [Point(x, y).buffer(r, quad_segs=CIRCLE_QUAD_SEGS) for x, y, r in circles]
    return [*walls, *discs]


def mask_geometries(scene: str, root: str | Path | None = None, min_area: float = MIN_AREA) -> tuple[list, int]:
    """Mask obstacles in metres: the non-walkable regions of ``oracle.png`` through ``H_sgan``.

    Returns:
        The polygons (largest first) and how many smaller than ``min_area`` (m²) were dropped.
    """
    if min_area < 0:
        raise ValueError(f"min_area must be >= 0, got {min_area}")
    obstacles = sfm.Obstacles.from_mask(read_walkable(scene, root), read_homography(scene, root))
    polygons = sorted(obstacles.to_geometries(), key=lambda p: -p.area)
    kept = [p for p in polygons if p.area >= min_area]
    return kept, len(polygons) - len(kept)


def image_outline(scene: str, root: str | Path | None = None) -> Polygon:
    """The reference image's outline in world metres (its corners through ``H_sgan``)."""
    H = read_homography(scene, root)
    width, height = image_size(scene, root)
    corners = np.array([[0, 0, 1], [width, 0, 1], [width, height, 1], [0, height, 1]], dtype=np.float64) @ H.T
    return Polygon(corners[:, :2] / corners[:, 2:3])


def walked_area(tracks: Sequence[np.ndarray], outline: Polygon, clearance: float = CLEARANCE,
                exit_reach: float = EXIT_REACH):
    """The area the tracks cover, each widened by ``clearance`` (m); a track whose first (last) position is
    within ``exit_reach`` of the image ``outline`` and whose first (last) step points out of view is
    continued by ``exit_reach`` along that step, out of the image."""
    edge = outline.exterior
    pieces = []
    for track in tracks:
        if len(track) > 1:
            ends = []
            for end, step in ((track[0], track[0] - track[1]), (track[-1], track[-1] - track[-2])):
                norm = float(np.hypot(*step))
                beyond = end + step / max(norm, 1e-9) * exit_reach
                leaves = norm > 1e-3 and edge.distance(Point(end)) < exit_reach and not outline.contains(Point(beyond))
                ends.append(beyond[None] if leaves else np.empty((0, 2)))
            line = LineString(np.concatenate([ends[0], track, ends[1]]))
            pieces.append(line.buffer(clearance, quad_segs=4))
        else:
            pieces.append(Point(track[0]).buffer(clearance, quad_segs=4))
    return unary_union(pieces)


def scene_geometries(scene: str, root: str | Path | None = None, data: str | Path | None = None,
                     min_area: float = MIN_AREA) -> tuple[list, float, float]:
    """The scene map: the mask polygons minus `walked_area` of the scene's tracks, pieces smaller than
    ``min_area`` dropped, simplified within 1 cm.

    Returns:
        The polygons (largest first), the mask's area and the area taken off it (m²).
    """
    mask = unary_union(mask_geometries(scene, root, min_area)[0])
    carved = mask.difference(walked_area(scene_tracks(scene, data), image_outline(scene, root)))
    parts = [p.simplify(0.01) for p in getattr(carved, "geoms", [carved]) if p.area >= min_area]
    parts = sorted((p for p in parts if p.is_valid and not p.is_empty), key=lambda p: -p.area)
    return parts, float(mask.area), float(mask.area - sum(p.area for p in parts))


# ------------------------------------------------------------------------------------------- building
@dataclass(frozen=True)
class BuiltFile:
    """What `build` wrote: the file, its shape count and (mask only) how many specks were dropped."""

    path: Path
    shapes: int
    dropped: int = 0
    note: str = ""


def build(
    scenes: Sequence[str] = SCENES, root: str | Path | None = None, min_area: float = MIN_AREA,
    data: str | Path | None = None,
) -> list[BuiltFile]:
    """Rebuild ``obstacles_mask.wkt``, ``obstacles_scene.wkt`` (all scenes) and ``obstacles_map.wkt`` (ETH,
    HOTEL) under ``root``; ``data``: the trajectory folder the scene maps are carved with."""
    built = []
    for scene in scenes:
        polygons, dropped = mask_geometries(scene, root, min_area)
        path = obstacle_file(scene, "mask", root)
        write_wkt(path, polygons, [
            f"{scene} obstacles from oracle.png (1 = walkable) + H_sgan.txt via sfm.Obstacles.from_mask;",
            f"world metres, Social-GAN frame; {len(polygons)} polygons, {dropped} smaller than {min_area} m2 dropped.",
            "Built by `sofgan scenes build`; do not edit by hand.",
        ])
        built.append(BuiltFile(path, len(polygons), dropped))
        parts, area, taken = scene_geometries(scene, root, data, min_area)
        path = obstacle_file(scene, "scene", root)
        note = f"{taken:.1f} of the mask's {area:.1f} m2 opened ({100 * taken / area:.1f} %)"
        write_wkt(path, parts, [
            f"{scene} scene map: obstacles_mask.wkt minus the area its recorded tracks walk (every file of the scene,",
            f"every split; widened by {CLEARANCE} m, continued {EXIT_REACH} m out of view at the image border);",
            f"{note}; {len(parts)} polygons. Built by `sofgan scenes build`; do not edit by hand.",
        ])
        built.append(BuiltFile(path, len(parts), note=note))
        if scene in MAP_SCENES:
            geoms = map_geometries(scene, root)
            path = obstacle_file(scene, "map", root)
            write_wkt(path, geoms, [
                f"{scene} obstacles from OpenTraj map.xml: chained segments as LINESTRING walls, circles as "
                f"{4 * CIRCLE_QUAD_SEGS}-gon POLYGONs;",
                "world metres, Social-GAN frame. Built by `sofgan scenes build`; do not edit by hand.",
            ])
            built.append(BuiltFile(path, len(geoms)))
    return built
