"""Overlay pictures ``docs/scenes/<scene>.png``: obstacles and the recorded trajectories on ``reference.png``.

World geometry is taken to pixels through ``inv(H_sgan)``; a homography maps straight lines to straight
lines, so mapping the vertices maps the shapes. If the obstacles, the image and the tracks line up here,
the homography, the mask and the data agree.
"""
from __future__ import annotations

from pathlib import Path
from typing import Final, Sequence

import numpy as np
from shapely.geometry import Polygon

from learned.protocol.data import SCENES, read_sgan_txt, split_files
from learned.protocol.scenes import (
    MAP_SCENES,
    image_size,
    inside_any,
    read_homography,
    read_wkt,
    obstacle_file,
    scene_dir,
    scene_tracks,
)

DOCS_SCENES: Final = Path(__file__).resolve().parents[2] / "docs" / "scenes"
N_TRACKS: Final = 40  # pedestrians drawn as full tracks; every other test position is a faint dot


def world_to_pixel(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """World ``[K, 2]`` m -> pixel ``[K, 2]`` (col, row) through ``inv(H)``, ``[x, y, 1]^T ~ H [col, row, 1]^T``."""
    ph = np.column_stack([points, np.ones(len(points))]) @ np.linalg.inv(H).T
    return ph[:, :2] / ph[:, 2:3]


def draw_scene(
    scene: str,
    out: str | Path,
    rng: np.random.Generator,
    *,
    scenes_root: str | Path | None = None,
    data_root: str | Path | None = None,
    n_tracks: int = N_TRACKS,
) -> dict[str, float]:
    """Draw one scene's overlay and return the share of its recorded positions outside each obstacle source.

    The scene map (``obstacles_scene.wkt``) is filled red, the mask it was opened from outlined in orange
    (dashed), map.xml obstacles (ETH, HOTEL) drawn in blue; every recorded position of the scene (all its
    files, every split: `learned.protocol.scenes.scene_tracks`) is a dot (yellow, magenta when inside a
    scene-map obstacle); ``n_tracks`` test pedestrians drawn at random with ``rng`` are lines, with a circle at
    their first position.

    Returns:
        ``{"scene": pct, "mask": pct, "map": pct}`` (map only for ETH/HOTEL): percent of the positions outside.
    """
    from matplotlib import colormaps
    from matplotlib.figure import Figure  # not pyplot: no backend chosen for the whole process
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath
    from PIL import Image

    H = read_homography(scene, scenes_root)
    width, height = image_size(scene, scenes_root)
    positions = np.concatenate(scene_tracks(scene, data_root))
    scene_geoms = read_wkt(obstacle_file(scene, "scene", scenes_root))
    mask_geoms = read_wkt(obstacle_file(scene, "mask", scenes_root))
    inside = inside_any(scene_geoms, positions)
    pct = {"scene": 100.0 * (1.0 - inside.mean()), "mask": 100.0 * (1.0 - inside_any(mask_geoms, positions).mean())}

    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1))
    with Image.open(scene_dir(scene, scenes_root) / "reference.png") as img:
        ax.imshow(np.asarray(img.convert("RGB")), extent=(-0.5, width - 0.5, height - 0.5, -0.5))
    for geom in scene_geoms:
        ax.add_patch(PathPatch(_polygon_path(H, geom, MplPath), facecolor=(1, 0, 0, 0.28),
                               edgecolor=(1, 0.1, 0.1, 0.9), lw=1.2))
    for geom in mask_geoms:
        ax.add_patch(PathPatch(_polygon_path(H, geom, MplPath), facecolor="none", edgecolor=(1, 0.6, 0, 0.9),
                               lw=1.0, ls="--"))
    if scene in MAP_SCENES:
        map_geoms = read_wkt(obstacle_file(scene, "map", scenes_root))
        pct["map"] = 100.0 * (1.0 - inside_any(map_geoms, positions).mean())
        for geom in map_geoms:
            if isinstance(geom, Polygon):
                ax.add_patch(PathPatch(_polygon_path(H, geom, MplPath), facecolor=(0, 0.3, 1, 0.5),
                                       edgecolor="blue", lw=1.5))
            else:
                px = world_to_pixel(H, np.asarray(geom.coords))
                ax.plot(px[:, 0], px[:, 1], color="blue", lw=2.5)
    px = world_to_pixel(H, positions)
    ax.scatter(px[~inside, 0], px[~inside, 1], s=0.6, c="yellow", alpha=0.35, linewidths=0)
    ax.scatter(px[inside, 0], px[inside, 1], s=2.0, c="magenta", alpha=0.8, linewidths=0)
    # Tracks of a random sample: ped ids are unique per file, so key a pedestrian by (file, id).
    keys = []
    for k, f in enumerate(split_files(scene, "test", data_root)):
        keys.extend((k, int(p)) for p in np.unique(read_sgan_txt(f)[:, 1]))
    chosen = rng.choice(len(keys), size=min(n_tracks, len(keys)), replace=False)
    file_rows = [read_sgan_txt(f) for f in split_files(scene, "test", data_root)]
    colours = colormaps["tab20"]
    for j, idx in enumerate(sorted(chosen)):
        k, ped = keys[idx]
        r = file_rows[k][file_rows[k][:, 1] == ped]
        track = world_to_pixel(H, r[np.argsort(r[:, 0]), 2:4])
        ax.plot(track[:, 0], track[:, 1], color=colours(j % 20), lw=1.4)
        ax.plot(track[:1, 0], track[:1, 1], "o", ms=3.5, mfc="none", mec=colours(j % 20))
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.axis("off")
    text = (f"{scene}, all recorded positions outside obstacles: scene map (red) {pct['scene']:.2f}%, "
            f"mask (orange) {pct['mask']:.1f}%")
    if "map" in pct:
        text += f", map.xml (blue) {pct['map']:.1f}%"
    ax.text(6, 16, text, color="white", fontsize=9, bbox=dict(facecolor="black", alpha=0.6, lw=0))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return pct


def _polygon_path(H: np.ndarray, polygon: Polygon, MplPath):
    """A matplotlib path of a polygon with holes, in pixels (holes cut out by the even-odd rule)."""
    verts, codes = [], []
    for ring in (polygon.exterior, *polygon.interiors):
        px = world_to_pixel(H, np.asarray(ring.coords))
        verts.extend(px.tolist())
        codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(px) - 2) + [MplPath.CLOSEPOLY])
    return MplPath(verts, codes)


def draw_all(
    scenes: Sequence[str] = SCENES, out_dir: str | Path = DOCS_SCENES, seed: int = 0
) -> dict[str, dict[str, float]]:
    """Draw every scene to ``<out_dir>/<scene>.png``; return the percentages of `draw_scene` per scene."""
    return {
        scene: draw_scene(scene, Path(out_dir) / f"{scene}.png", np.random.default_rng([seed, i]))
        for i, scene in enumerate(scenes)
    }
