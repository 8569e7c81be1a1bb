"""Scene obstacles (SPEC 3): the shipped WKT files parse, are valid, line up with the mask and the data."""
from __future__ import annotations

import csv
import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon, box

import sfm
from learned.apps import scene_build as B
from learned.protocol import scenes as S
from learned.protocol.data import SCENES, read_sgan_txt, split_files

SCENES_DIR = Path(__file__).resolve().parents[2] / "learned" / "protocol" / "assets" / "scenes"
SOURCES = [(scene, "mask") for scene in SCENES] + [(scene, "map") for scene in S.MAP_SCENES]
# issue 3 / shared data README: ZARA2's oracle misses people at the shop facade and entrance (89 %).
MIN_OUTSIDE_PCT = {"eth": 95.0, "hotel": 95.0, "zara1": 95.0, "zara2": 85.0, "univ": 95.0}


def _test_positions(scene: str) -> np.ndarray:
    """Every row of the scene's test file(s): ``[K, 4]`` frame, ped, x, y."""
    return np.concatenate([read_sgan_txt(f) for f in split_files(scene, "test")])


# --------------------------------------------------------------------------------------- the files
@pytest.mark.parametrize("scene,source", SOURCES)
def test_shipped_obstacle_files_parse_and_are_valid(scene: str, source: str) -> None:
    geoms = S.read_wkt(S.obstacle_file(scene, source))
    assert geoms, "no obstacles"
    for g in geoms:
        assert g.is_valid and not g.is_empty
        assert np.all(np.isfinite(shapely.get_coordinates(g)))
        assert isinstance(g, Polygon) if source == "mask" else isinstance(g, LineString | Polygon)
    if source == "mask":
        assert all(g.area >= B.MIN_AREA for g in geoms)
    obstacles = S.scene_obstacles(scene, source)
    assert isinstance(obstacles, sfm.Obstacles)
    assert obstacles.n_shapes == len(geoms)
    # The obstacles lie over the scene: inside the reference image's footprint in the world, widened a bit.
    H = S.read_homography(scene)
    w, h = S.image_size(scene)
    corners = np.column_stack([[-0.5, w - 0.5, w - 0.5, -0.5], [-0.5, -0.5, h - 0.5, h - 0.5], np.ones(4)]) @ H.T
    footprint = Polygon(corners[:, :2] / corners[:, 2:3]).buffer(1.0)
    assert all(footprint.contains(g) for g in geoms)


def test_expected_shapes_per_scene() -> None:
    # Exact counts guard against a silently changed builder or mask: ETH's mask is one region around the
    # walkway (a polygon with a hole), HOTEL's map is the bench outline plus 3 poles.
    counts = {(sc, src): len(S.read_wkt(S.obstacle_file(sc, src))) for sc, src in SOURCES}
    assert counts == {("eth", "mask"): 1, ("hotel", "mask"): 5, ("zara1", "mask"): 1, ("zara2", "mask"): 1,
                      ("univ", "mask"): 2, ("eth", "map"): 3, ("hotel", "map"): 4}
    eth = S.read_wkt(S.obstacle_file("eth", "mask"))[0]
    assert len(eth.interiors) == 1
    hotel = S.read_wkt(S.obstacle_file("hotel", "map"))
    assert hotel[0].is_closed and sum(isinstance(g, Polygon) for g in hotel) == 3


def test_shipped_files_are_what_the_builder_makes(tmp_path: Path) -> None:
    # The build script is kept in the repository; rebuilding from the shipped assets must reproduce the
    # shipped files byte for byte (a stale file or an edited builder fails here).
    for scene in SCENES:
        dst = tmp_path / scene
        dst.mkdir()
        for name in ("reference.png", "oracle.png", "H_sgan.txt", "map.xml"):
            if (SCENES_DIR / scene / name).is_file():
                shutil.copy(SCENES_DIR / scene / name, dst / name)
    built = B.build(root=tmp_path)
    assert len(built) == 12 and all(b.dropped == 0 for b in built)
    for b in built:
        shipped = SCENES_DIR / b.path.parent.name / b.path.name
        assert b.path.read_bytes() == shipped.read_bytes(), shipped


def test_scene_assets_match_their_manifest() -> None:
    with (SCENES_DIR / "MANIFEST.tsv").open() as fh:
        entries = list(csv.DictReader(fh, delimiter="\t"))
    assets = sorted(str(p.relative_to(SCENES_DIR)) for p in SCENES_DIR.rglob("*")
                    if p.is_file() and p.suffix in (".png", ".txt", ".xml"))
    assert assets == sorted(e["file"] for e in entries)
    for e in entries:
        blob = (SCENES_DIR / e["file"]).read_bytes()
        assert len(blob) == int(e["bytes"])
        assert hashlib.sha1(b"blob %d\0" % len(blob) + blob).hexdigest() == e["git_blob_sha1"], e["file"]


# ------------------------------------------------------------------------------------ scene maps
DATA_DIR = Path(__file__).resolve().parents[2] / "learned" / "protocol" / "assets" / "eth_ucy"


@pytest.mark.parametrize("split", SCENES)
def test_scene_maps_hold_at_most_half_a_percent_of_every_parts_positions(split: str) -> None:
    # Every file of the split's train, val and test parts, scored against the scene map of the scene it was
    # filmed in (uni_examples has none).
    from learned.protocol.scenes import obstacle_scene

    for part in ("train", "val", "test"):
        inside = total = 0
        for f in sorted((DATA_DIR / split / part).glob("*.txt")):
            scene = obstacle_scene(f)
            if scene is None:
                continue
            xy = read_sgan_txt(f)[:, 2:4]
            inside += int(S.inside_any(S.read_wkt(S.obstacle_file(scene, "scene")), xy).sum())
            total += len(xy)
        assert total > 1000
        assert inside <= 0.005 * total, f"{split}/{part}: {inside} of {total} positions inside the scene map"


@pytest.mark.parametrize("scene", SCENES)
def test_scene_maps_open_the_mask_only_where_people_walk(scene: str) -> None:
    mask = shapely.union_all(S.read_wkt(S.obstacle_file(scene, "mask")))
    carved = shapely.union_all(S.read_wkt(S.obstacle_file(scene, "scene")))
    assert mask.buffer(0.011).contains(carved)  # nothing added (1 cm: the simplification)
    opened = mask.difference(carved.buffer(0.011))
    # Every opened place lies within the clearance of a recorded track, or within reach of the image border
    # (where people leave the view), but for the specks the carving cuts off (each below MIN_AREA, dropped).
    tree = shapely.STRtree([shapely.LineString(t) for t in S.scene_tracks(scene) if len(t) > 1])
    border = B.image_outline(scene).exterior
    rng = np.random.default_rng(0)
    lo_x, lo_y, hi_x, hi_y = opened.bounds
    pts = rng.uniform((lo_x, lo_y), (hi_x, hi_y), (40000, 2))
    pts = shapely.points(pts[shapely.contains_xy(opened, pts[:, 0], pts[:, 1])])
    _, track_distance = tree.query_nearest(pts, return_distance=True, all_matches=False)
    explained = (track_distance <= B.CLEARANCE + 0.02) | (shapely.distance(border, pts) <= B.EXIT_REACH + B.CLEARANCE)
    assert opened.area > 0.1 and len(pts) > 100
    assert (1 - explained.mean()) * opened.area < 2 * B.MIN_AREA


# ------------------------------------------------------------------------------------ alignment
@pytest.mark.parametrize("scene,source", SOURCES)
def test_test_positions_lie_outside_the_obstacles(scene: str, source: str) -> None:
    rows = _test_positions(scene)
    inside = S.inside_any(S.read_wkt(S.obstacle_file(scene, source)), rows[:, 2:4])
    outside_pct = 100.0 * (1.0 - inside.mean())
    assert outside_pct >= MIN_OUTSIDE_PCT[scene], f"{scene}/{source}: only {outside_pct:.2f} % outside"


@pytest.mark.parametrize("scene", S.MAP_SCENES)
def test_test_tracks_do_not_walk_through_map_walls(scene: str) -> None:
    # Walls have no inside, so the position test above says little about them; a misplaced wall would be
    # crossed by the tracks instead. At most 0.1 % of the steps may cross one (HOTEL: 1 of 5109).
    rows = _test_positions(scene)
    rows = rows[np.lexsort((rows[:, 0], rows[:, 1]))]
    same = rows[1:, 1] == rows[:-1, 1]
    steps = shapely.linestrings(np.stack([rows[:-1, 2:4], rows[1:, 2:4]], axis=1)[same])
    walls = shapely.union_all([g for g in S.read_wkt(S.obstacle_file(scene, "map")) if isinstance(g, LineString)])
    crossing = shapely.intersects(steps, walls)
    assert len(steps) > 4000
    assert crossing.mean() <= 0.001, f"{crossing.sum()} of {len(steps)} steps cross a wall"


@pytest.mark.parametrize("scene", SCENES)
def test_mask_obstacles_map_back_onto_the_mask(scene: str) -> None:
    # Pixel centres taken to the world through H_sgan must fall inside an obstacle exactly where the mask
    # says "not walkable" (up to the half-pixel simplification at region borders). A transposed homography
    # or a row/col mix-up gets this badly wrong.
    walkable = S.read_walkable(scene)
    H = S.read_homography(scene)
    rows, cols = np.mgrid[0 : walkable.shape[0] : 3, 0 : walkable.shape[1] : 3]
    pix = np.column_stack([cols.ravel(), rows.ravel(), np.ones(rows.size)]) @ H.T
    world = pix[:, :2] / pix[:, 2:3]
    inside = S.inside_any(S.read_wkt(S.obstacle_file(scene, "mask")), world)
    agree = (inside == ~walkable[rows.ravel(), cols.ravel()]).mean()
    assert agree >= 0.99, f"{scene}: mask and obstacles agree on only {100 * agree:.2f} % of pixels"


def test_zara2_padded_mask_is_cropped_to_the_reference_image() -> None:
    assert S.read_walkable("zara2").shape == (576, 720)
    assert S.image_size("zara2") == (720, 576)
    # Without the crop the padding would add obstacle area below y = 0 (rows 576-639 lie at y < 0).
    geoms = S.read_wkt(S.obstacle_file("zara2", "mask"))
    assert min(g.bounds[1] for g in geoms) >= -0.03


# ---------------------------------------------------------------------------------------- helpers
def test_map_xml_reader_and_chaining(tmp_path: Path) -> None:
    xml = tmp_path / "map.xml"
    xml.write_text(
        '<?xml version="1.0"?><Trial xmlns="https://github.com/amiryanj/OpenTraj"><obstacles><obstacle>'
        "<TrialObstacle><Lines>"
        '<Line x1="0" y1="0" x2="1" y2="0"/><Line x1="1" y1="0" x2="1" y2="1"/><Line x1="5" y1="5" x2="6" y2="5"/>'
        '</Lines><Points/><Circles><Circle x="3" y="3" radius="0.5"/></Circles>'
        "</TrialObstacle></obstacle></obstacles></Trial>"
    )
    segments, circles = S.read_map_xml(xml)
    assert segments == [(0, 0, 1, 0), (1, 0, 1, 1), (5, 5, 6, 5)] and circles == [(3, 3, 0.5)]
    chains = B.chain_segments(segments)
    assert [list(c.coords) for c in chains] == [[(0, 0), (1, 0), (1, 1)], [(5, 5), (6, 5)]]
    bad = tmp_path / "bad.xml"
    bad.write_text(xml.read_text().replace("<Points/>", '<Polygons><Polygon/></Polygons>'))
    with pytest.raises(ValueError, match="unsupported obstacle element <Polygons>"):
        S.read_map_xml(bad)
    bad.write_text(xml.read_text().replace('radius="0.5"', 'radius="-1"'))
    with pytest.raises(ValueError, match="radius -1"):
        S.read_map_xml(bad)


def test_inside_any_counts_closed_walls_as_solid_and_open_walls_as_lines() -> None:
    ring = LineString([(0, 0), (2, 0), (2, 2), (0, 2), (0, 0)])
    wall = LineString([(5, 0), (5, 2)])
    square = box(10, 0, 11, 1)
    pts = np.array([[1, 1], [5, 1], [5.01, 1], [10.5, 0.5], [3, 3]])
    assert S.inside_any([ring, wall, square], pts).tolist() == [True, True, False, True, False]


def test_wkt_round_trip_and_errors(tmp_path: Path) -> None:
    geoms = [box(0, 0, 1, 2), LineString([(0, 0), (1.1234567, 2)])]
    path = tmp_path / "o.wkt"
    S.write_wkt(path, geoms, ["a header"])
    assert path.read_text().startswith("# a header\n")
    back = S.read_wkt(path)
    assert back[0].equals(geoms[0]) and back[1].coords[1] == (1.123457, 2.0)
    path.write_text("POLYGON ((0 0, 1 0, 1 1, 0 0))\nnot wkt\n")
    with pytest.raises(ValueError, match="line 2 is not WKT"):
        S.read_wkt(path)


def test_scene_obstacles_rejects_unknown_sources_and_scenes() -> None:
    with pytest.raises(ValueError, match="has no map.xml"):
        S.scene_obstacles("zara1", "map")
    with pytest.raises(ValueError, match="obstacle source must be one of"):
        S.scene_obstacles("eth", "oracle")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="no scene folder"):
        S.scene_obstacles("zara3")
