"""Scene assets of the five ETH/UCY scenes (SPEC 3): readers of the images, homographies, maps and the
shipped WKT obstacle files, in world metres.

Two obstacle sources, both in the Social-GAN world frame of the ETH/UCY data (metres):

* ``"mask"`` (all five scenes): the walkable mask ``oracle.png`` (1 = walkable) taken through ``H_sgan.txt``
  (``[x, y, 1]^T ~ H_sgan [col, row, 1]^T``) by `sfm.Obstacles.from_mask`: one polygon per connected
  non-walkable region, simplified within half a pixel.
* ``"map"`` (ETH and HOTEL only; UCY has no such map): OpenTraj's ``map.xml``. Its segments, chained where
  one ends exactly where the next begins, become line strings (walls); its circles become polygons.
* ``"scene"`` (all five scenes): the mask opened where the recorded people walk (their tracks of every split,
  widened by a body radius, and continued out of view where they enter or leave it), so that no true position
  lies inside an obstacle: the map a rollout of people and the scene metrics use.

``sofgan scenes build`` (`learned.apps.scene_build`) writes ``assets/scenes/<scene>/obstacles_mask.wkt``,
``obstacles_scene.wkt`` and, for ETH/HOTEL, ``obstacles_map.wkt``; `scene_obstacles` reads those shipped files, so nothing is rebuilt at
run time. ``sofgan scenes draw`` makes the overlay pictures (`learned.apps.scene_pictures`).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Final, Literal, Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

import sfm
from learned.protocol.data import data_root, read_sgan_txt

ObstacleSource = Literal["mask", "map", "scene"]
OBSTACLE_SOURCES: Final = ("mask", "map", "scene")
MAP_SCENES: Final = ("eth", "hotel")  # the scenes with an OpenTraj map.xml

SCENES_ROOT: Final = Path(__file__).resolve().parent / "assets" / "scenes"  # package data (assets/README.md)

WKT_DECIMALS: Final = 6  # µm in world metres: far below the half-pixel (1 cm) simplification
_OPENTRAJ_NS: Final = "https://github.com/amiryanj/OpenTraj"


# ------------------------------------------------------------------------------------------- assets
def scene_dir(scene: str, root: str | Path | None = None) -> Path:
    """``<root>/<scene>`` (root defaults to the package's ``assets/scenes``); ValueError if missing."""
    base = Path(root) if root is not None else SCENES_ROOT
    folder = base / scene
    if not folder.is_dir():
        known = sorted(p.name for p in base.iterdir() if p.is_dir()) if base.is_dir() else []
        raise ValueError(f"no scene folder {folder} (scenes under {base}: {known})")
    return folder


def read_homography(scene: str, root: str | Path | None = None) -> np.ndarray:
    """``H_sgan`` ``[3, 3]``: ``[x, y, 1]^T ~ H [col, row, 1]^T``, reference.png pixels -> world metres."""
    path = scene_dir(scene, root) / "H_sgan.txt"
    try:
        H = np.loadtxt(path, dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read homography {path}: {exc}") from exc
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise ValueError(f"{path}: expected a finite 3x3 matrix, got shape {H.shape}")
    return H


def image_size(scene: str, root: str | Path | None = None) -> tuple[int, int]:
    """``(width, height)`` of the scene's ``reference.png`` in pixels: the frame ``H_sgan`` is defined on."""
    from PIL import Image

    with Image.open(scene_dir(scene, root) / "reference.png") as img:
        return img.size


def read_walkable(scene: str, root: str | Path | None = None) -> np.ndarray:
    """The walkable mask ``[rows, cols]`` bool (True = walkable), cropped to the reference image.

    ZARA2's ``oracle.png`` is 736 x 640: the 720 x 576 mask sits at the top-left and the rest is padding.
    Cropping keeps the padding from becoming a false obstacle below and right of the image (its row 576
    is even partly marked walkable, a padding artefact; shifting the mask by a row or a column makes it
    agree less with ZARA1's, which the same camera filmed).

    Raises:
        ValueError: the mask is not binary, or smaller than the reference image.
    """
    from PIL import Image

    path = scene_dir(scene, root) / "oracle.png"
    with Image.open(path) as img:
        mask = np.asarray(img.convert("L"))
    values = np.unique(mask)
    if not np.all(np.isin(values, (0, 1))):
        raise ValueError(f"{path}: expected a 0/1 mask, found values {values[:10].tolist()}")
    width, height = image_size(scene, root)
    if mask.shape[0] < height or mask.shape[1] < width:
        raise ValueError(f"{path}: mask {mask.shape[1]}x{mask.shape[0]} is smaller than reference.png {width}x{height}")
    return mask[:height, :width] == 1


def read_map_xml(path: str | Path) -> tuple[list[tuple[float, float, float, float]], list[tuple[float, float, float]]]:
    """Segments ``(x1, y1, x2, y2)`` and circles ``(x, y, radius)`` of an OpenTraj ``map.xml``, in metres.

    Raises:
        ValueError: unreadable XML, a missing or non-numeric attribute, a non-positive radius, or an obstacle
            element this reader does not know (so that nothing is silently left out).
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ValueError(f"cannot read map {path}: {exc}") from exc
    segments: list[tuple[float, float, float, float]] = []
    circles: list[tuple[float, float, float]] = []
    ns = f"{{{_OPENTRAJ_NS}}}"
    obstacles = list(root.iter(f"{ns}TrialObstacle"))
    if not obstacles:
        raise ValueError(f"{path}: no TrialObstacle element (namespace {_OPENTRAJ_NS})")
    for trial in obstacles:
        for group in trial:
            tag = group.tag.removeprefix(ns)
            if tag == "Lines":
                segments.extend(_floats(e, ("x1", "y1", "x2", "y2"), path) for e in group)
            elif tag == "Circles":
                for e in group:
                    x, y, r = _floats(e, ("x", "y", "radius"), path)
                    if r <= 0:
                        raise ValueError(f"{path}: circle at ({x}, {y}) has radius {r}")
                    circles.append((x, y, r))
            elif tag == "Points" and len(group) == 0:
                continue
            else:
                raise ValueError(f"{path}: unsupported obstacle element <{tag}> with {len(group)} children")
    return segments, circles


def _floats(element: ET.Element, names: Sequence[str], path: Path) -> tuple[float, ...]:
    try:
        values = tuple(float(element.attrib[n]) for n in names)
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{path}: <{element.tag.split('}')[-1]}> needs numeric {', '.join(names)}: {exc}") from None
    if not all(np.isfinite(values)):
        raise ValueError(f"{path}: non-finite value in <{element.tag.split('}')[-1]}> {element.attrib}")
    return values


# ----------------------------------------------------------------------------------------- sequences
# The scene whose obstacles act on each sequence. Train/val splits hold other scenes' sequences, and each
# file feels its own scene's obstacles. crowds_zara03 was filmed by the ZARA camera (OpenTraj gives it the
# same H.txt as zara01/02); 87 % of its positions fall on zara2's walkable pixels (zara1's: 87.2 %).
# uni_examples has no reference frame and its view is not documented (Y-Net's tracker:
# https://github.com/HarshayuGirase/Human-Path-Prediction/issues/46), so it gets none.
SEQUENCE_SCENE: Final[dict[str, str | None]] = {
    "biwi_eth": "eth",
    "biwi_hotel": "hotel",
    "crowds_zara01": "zara1",
    "crowds_zara02": "zara2",
    "crowds_zara03": "zara2",
    "students001": "univ",
    "students003": "univ",
    "uni_examples": None,
}


def sequence_of(path: str | Path) -> str:
    """The sequence of a Social-GAN file: ``crowds_zara01_train.txt`` -> ``crowds_zara01``."""
    stem = Path(path).stem
    for suffix in ("_train", "_val"):
        if stem.endswith(suffix):
            return stem[: -len(suffix)]
    return stem


def obstacle_scene(path: str | Path) -> str | None:
    """The scene whose obstacles act in file ``path`` (`SEQUENCE_SCENE`); ValueError if unknown."""
    seq = sequence_of(path)
    if seq not in SEQUENCE_SCENE:
        raise ValueError(f"{path}: unknown sequence {seq!r} (known: {sorted(SEQUENCE_SCENE)}); "
                         "pass obstacles='none' for data without scene obstacles")
    return SEQUENCE_SCENE[seq]


# ------------------------------------------------------------------------------------------- WKT files
def obstacle_file(scene: str, source: ObstacleSource = "mask", root: str | Path | None = None) -> Path:
    """Path of the shipped WKT file of ``scene`` and ``source``."""
    _check_source(scene, source)
    return scene_dir(scene, root) / f"obstacles_{source}.wkt"


def write_wkt(path: str | Path, geometries: Sequence, header: Sequence[str] = ()) -> None:
    """One WKT geometry per line after ``# `` header lines; coordinates rounded to `WKT_DECIMALS`.

    Raises:
        ValueError: a geometry that is invalid once rounded (so a broken file is never written).
    """
    lines = [f"# {h}" for h in header]
    for i, geom in enumerate(geometries):
        text = shapely.to_wkt(geom, rounding_precision=WKT_DECIMALS, trim=True)
        back = shapely.from_wkt(text)
        if not back.is_valid or back.is_empty:
            raise ValueError(f"{path}: geometry {i} is invalid after rounding to {WKT_DECIMALS} decimals")
        lines.append(text)
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_wkt(path: str | Path) -> list:
    """The geometries of a WKT file written by `write_wkt` (``#`` lines and blank lines skipped).

    Raises:
        ValueError: naming the file and 1-based line of text that is not WKT.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"cannot read obstacle file {path}: {exc}") from exc
    geometries = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            geometries.append(shapely.from_wkt(line))
        except shapely.errors.GEOSException as exc:
            raise ValueError(f"{path}: line {lineno} is not WKT: {exc}") from None
    return geometries


def scene_obstacles(scene: str, source: ObstacleSource = "mask", root: str | Path | None = None) -> sfm.Obstacles:
    """The shipped obstacles of a scene as `sfm.Obstacles` (world metres, SGAN frame).

    Args:
        scene: ``eth``, ``hotel``, ``univ``, ``zara1`` or ``zara2``.
        source: ``"mask"`` or ``"scene"`` (all scenes), or ``"map"`` (ETH and HOTEL).
        root: folder holding ``<scene>/obstacles_<source>.wkt``; defaults to the package's ``assets/scenes``.

    Raises:
        ValueError: unknown scene or source, a scene without that source, or a missing/unreadable file.
    """
    path = obstacle_file(scene, source, root)
    if not path.is_file():
        raise ValueError(f"no obstacle file {path}; build it with `sofgan scenes build`")
    return sfm.Obstacles.from_geometries(read_wkt(path))


def _check_source(scene: str, source: str) -> None:
    if source not in OBSTACLE_SOURCES:
        raise ValueError(f"obstacle source must be one of {OBSTACLE_SOURCES}, got {source!r}")
    if source == "map" and scene not in MAP_SCENES:
        raise ValueError(f"scene {scene!r} has no map.xml; the map source exists for {MAP_SCENES}")


def sources_of(scene: str) -> tuple[str, ...]:
    """The obstacle sources available for ``scene``."""
    return OBSTACLE_SOURCES if scene in MAP_SCENES else ("mask", "scene")


def inside_any(geometries: Sequence, points: np.ndarray) -> np.ndarray:
    """``[K]`` bool: the points ``[K, 2]`` (m) that lie inside (or on) an obstacle.

    A polygon holds its interior; a wall (line string) holds only its own points, except a closed one,
    which outlines an object (HOTEL's bench) and so holds the area it encloses.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    hit = np.zeros(len(points), dtype=bool)
    for geom in geometries:
        if isinstance(geom, LineString) and geom.is_closed and len(geom.coords) >= 4:
            geom = Polygon(geom.coords)
        hit |= shapely.intersects_xy(geom, points[:, 0], points[:, 1])
    return hit


def scene_tracks(scene: str, data: str | Path | None = None) -> list[np.ndarray]:
    """Every recorded track of ``scene`` ``[T_i, 2]`` (m, frame order): each trajectory file of the data
    folder whose sequence is filmed there (`learned.protocol.scenes.obstacle_scene`), read once by file name
    (the same file sits in several leave-one-out splits)."""
    files: dict[str, Path] = {}
    for f in sorted(data_root(data).glob("*/*/*.txt")):
        files.setdefault(f.name, f)
    tracks = []
    for f in files.values():
        if obstacle_scene(f) != scene:
            continue
        rows = read_sgan_txt(f)
        rows = rows[np.lexsort((rows[:, 0], rows[:, 1]))]  # by person, then frame
        cuts = np.flatnonzero(np.diff(rows[:, 1])) + 1
        tracks.extend(t[:, 2:4] for t in np.split(rows, cuts))
    return tracks
