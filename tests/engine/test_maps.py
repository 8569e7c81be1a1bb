"""ROS map_server occupancy grids and walkable masks turned into obstacles (SPEC 3)."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from shapely.geometry import box
from shapely.ops import unary_union

import sfm


def _write_map(tmp_path, pixels, *, fmt="pgm", **meta):
    image = tmp_path / f"map.{fmt}"
    Image.fromarray(np.asarray(pixels, dtype=np.uint8)).save(image)
    fields = dict(image=image.name, resolution=0.5, origin=[-1.0, -2.0, 0.0], negate=0,
                  occupied_thresh=0.65, free_thresh=0.196)
    fields.update(meta)
    lines = [f"{k}: {v}" for k, v in fields.items() if v is not None]
    path = tmp_path / "map.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _union(obstacles):
    return unary_union(obstacles.to_geometries())


@pytest.mark.parametrize("fmt", ["pgm", "png"])
def test_occupied_block_lands_where_map_server_puts_it(tmp_path, fmt):
    pixels = np.full((8, 10), 254)  # free
    pixels[2:5, 3:7] = 0  # occupied: rows 2-4, cols 3-6
    pixels[7, 0] = 205  # unknown
    obstacles = sfm.Obstacles.from_occupancy_grid(_write_map(tmp_path, pixels, fmt=fmt))
    assert obstacles.n_shapes == 1
    # x = origin_x + col * res; y = origin_y + (height - row) * res for the cell's top edge.
    expected = box(-1 + 3 * 0.5, -2 + (8 - 5) * 0.5, -1 + 7 * 0.5, -2 + (8 - 2) * 0.5)
    assert _union(obstacles).symmetric_difference(expected).area < 1e-12
    with_unknown = sfm.Obstacles.from_occupancy_grid(_write_map(tmp_path, pixels, fmt=fmt), unknown_is_obstacle=True)
    assert with_unknown.n_shapes == 2


def test_negate_thresholds_and_yaw(tmp_path):
    pixels = np.zeros((6, 6))
    pixels[1:3, 1:3] = 255  # with negate = 1, white is occupied
    obstacles = sfm.Obstacles.from_occupancy_grid(_write_map(tmp_path, pixels, negate=1, origin=[0.0, 0.0, np.pi / 2]))
    shape = _union(obstacles)
    assert shape.area == pytest.approx(4 * 0.25)
    # A quarter turn about the origin: local (x, y) -> world (-y, x).
    local = box(0.5, 1.5, 1.5, 2.5)
    turned = box(-2.5, 0.5, -1.5, 1.5)
    assert shape.symmetric_difference(turned).area < 1e-12 and not shape.equals(local)


def test_two_separate_blocks_and_a_ring(tmp_path):
    pixels = np.full((12, 12), 255)
    pixels[1:4, 1:4] = 0
    pixels[6:11, 6:11] = 0
    pixels[8, 8] = 255  # a hole in the second block
    obstacles = sfm.Obstacles.from_occupancy_grid(_write_map(tmp_path, pixels))
    assert obstacles.n_shapes == 2
    assert _union(obstacles).area == pytest.approx((9 + 25 - 1) * 0.25)


def test_unreadable_maps_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="cannot read map file"):
        sfm.Obstacles.from_occupancy_grid(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        sfm.Obstacles.from_occupancy_grid(bad)
    no_res = _write_map(tmp_path, np.zeros((2, 2)), resolution=None)
    with pytest.raises(ValueError, match="has no 'resolution' key"):
        sfm.Obstacles.from_occupancy_grid(no_res)
    (tmp_path / "map.pgm").write_bytes(b"not an image")
    broken = tmp_path / "broken.yaml"
    broken.write_text("image: map.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(ValueError, match="cannot read map image"):
        sfm.Obstacles.from_occupancy_grid(broken)
    neg = tmp_path / "neg.yaml"
    neg.write_text("image: map.pgm\nresolution: -0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(ValueError, match="resolution must be > 0"):
        sfm.Obstacles.from_occupancy_grid(neg)


def test_mask_with_homography_maps_pixels_to_world():
    walkable = np.ones((20, 30), dtype=bool)
    walkable[5:10, 12:18] = False  # rows 5-9, cols 12-17
    # x = 0.1 col + 2, y = -0.2 row + 7 (rows grow downwards, y upwards)
    H = np.array([[0.1, 0.0, 2.0], [0.0, -0.2, 7.0], [0.0, 0.0, 1.0]])
    obstacles = sfm.Obstacles.from_mask(walkable, H)
    expected = box(0.1 * 11.5 + 2, -0.2 * 9.5 + 7, 0.1 * 17.5 + 2, -0.2 * 4.5 + 7)
    assert _union(obstacles).symmetric_difference(expected).area < 1e-12
    # The flipped axis is handled: the polygon is stored counter-clockwise, so its inside pushes out.
    centre = np.array([[expected.centroid.x, expected.centroid.y + 0.4]])  # 0.1 m below the top
    f = sfm.compute_forces(centre, np.zeros((1, 2)), centre, obstacles=obstacles)
    assert f.obstacle[0, 1] > 0  # the nearest side is the top one


def test_mask_with_perspective_homography_keeps_straight_edges():
    walkable = np.ones((10, 10), dtype=bool)
    walkable[2:6, 2:6] = False
    H = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.01, 0.02, 1.0]])
    obstacles = sfm.Obstacles.from_mask(walkable, H)
    corners = np.array([[1.5, 1.5], [5.5, 1.5], [5.5, 5.5], [1.5, 5.5]])
    ph = np.column_stack([corners, np.ones(4)]) @ H.T
    world = ph[:, :2] / ph[:, 2:]
    from shapely.geometry import Polygon

    assert _union(obstacles).symmetric_difference(Polygon(world)).area < 1e-9


def test_bad_masks_and_homographies():
    with pytest.raises(ValueError, match="non-empty 2-D mask"):
        sfm.Obstacles.from_mask(np.ones(5), np.eye(3))
    with pytest.raises(ValueError, match="homography must have shape"):
        sfm.Obstacles.from_mask(np.ones((3, 3)), np.eye(2))
    with pytest.raises(ValueError, match="singular"):
        sfm.Obstacles.from_mask(np.zeros((3, 3)), np.zeros((3, 3)))
    H = np.array([[1.0, 0, 0], [0, 1.0, 0], [-0.5, 0, 1.0]])  # the horizon crosses column 2
    with pytest.raises(ValueError, match="infinity"):
        sfm.Obstacles.from_mask(np.zeros((3, 4)), H)
    assert sfm.Obstacles.from_mask(np.ones((4, 4)), np.eye(3)).n_shapes == 0
