"""Building the shipped scene obstacle files (``sofgan scenes build``): ``learned/protocol/assets/scenes/<scene>/obstacles_*.wkt``.

Two sources, both in the Social-GAN world frame of the ETH/UCY data (metres), read through
`learned.protocol.scenes`:

* ``"mask"`` (all five scenes): the walkable mask ``oracle.png`` (1 = walkable) taken through ``H_sgan.txt``
  by `sfm.Obstacles.from_mask`: one polygon per connected non-walkable region, simplified within half a pixel.
* ``"map"`` (ETH and HOTEL only): OpenTraj's ``map.xml``. Its segments, chained where one ends exactly where
  the next begins, become line strings (walls); its circles become polygons.

Run once, when an asset changes; everything else reads the WKT files (`learned.protocol.scenes.scene_obstacles`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Final, Sequence

import numpy as np
from shapely.geometry import LineString, Point

import sfm
from learned.protocol.data import SCENES
from learned.protocol.scenes import MAP_SCENES, obstacle_file, read_homography, read_map_xml, read_walkable, scene_dir, write_wkt

# Non-walkable regions smaller than this are dropped from the mask obstacles. A speck of a few pixels is
# annotation noise, not an obstacle, and each one would cost the kernels a shape. 0.05 m² is about
# 110 px in UCY (2.1 cm x 2.4 cm pixels); none of the current masks has such a speck (the smallest region,
# a HOTEL pole, is 1.75 m²), so nothing is dropped today; the build reports the count.
MIN_AREA: Final = 0.05  # m²

# Circles of map.xml become regular polygons with 4 * CIRCLE_QUAD_SEGS sides (32: the polygon's inradius
# is 0.5 % short of the radius, 1 mm for HOTEL's 0.2 m poles).
CIRCLE_QUAD_SEGS: Final = 8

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


# ------------------------------------------------------------------------------------------- building
@dataclass(frozen=True)
class BuiltFile:
    """What `build` wrote: the file, its shape count and (mask only) how many specks were dropped."""

    path: Path
    shapes: int
    dropped: int = 0


def build(
    scenes: Sequence[str] = SCENES, root: str | Path | None = None, min_area: float = MIN_AREA
) -> list[BuiltFile]:
    """Rebuild ``obstacles_mask.wkt`` (all scenes) and ``obstacles_map.wkt`` (ETH, HOTEL) under ``root``."""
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
