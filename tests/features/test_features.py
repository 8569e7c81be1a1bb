"""SoFGAN input features (SPEC 6) with no future leak (SPEC 4), and their on-disk cache."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import box

import sfm
from learned.features import dataset as F
from learned.protocol.data import DT, load_split, read_sgan_txt, split_files, windows
from learned.protocol import scenes as S
from learned.protocol.scenes import scene_obstacles

OBS = 8
INPUTS = ("X_rel", "f_goal", "R_p", "F_total_obs", "X_r", "velocity", "desired_speed")  # all but g_r_GT


def _write(path: Path, rows) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{r[0]:.1f}\t{r[1]:.1f}\t{r[2]:.4f}\t{r[3]:.4f}\n" for r in rows))
    return path


@pytest.fixture(scope="module")
def zara1_slice() -> np.ndarray:
    """The first 60 unique frames of crowds_zara01.txt: windows with plenty of incomplete pedestrians."""
    rows = read_sgan_txt(split_files("zara1", "test")[0])
    frames = np.unique(rows[:, 0])[:60]
    return rows[np.isin(rows[:, 0], frames)]


def _features_of(rows: np.ndarray, obstacles) -> tuple[F.Features, object]:
    w = windows(rows, origin="crowds_zara01.txt")
    return F.compute_features(w, [obstacles]), w


# ------------------------------------------------------------------------------ hand-checked values
def _tiny_rows() -> list[tuple[float, float, float, float]]:
    # Ped 1 over 21 frames, x = 0.1 t², y = 0.5 t: velocity and acceleration known in closed form.
    # Ped 2 stands still at (3, 0) over the same frames; ped 3 appears only at frames 2-4.
    rows = []
    for t in range(21):
        rows.append((10.0 * t, 1, 0.1 * t * t, 0.5 * t))
        rows.append((10.0 * t, 2, 3.0, 0.0))
    rows += [(10.0 * t, 3, 1.0, 4.0 - t) for t in (2, 3, 4)]
    return rows


def test_hand_checked_values_on_a_tiny_file(tmp_path: Path) -> None:
    _write(tmp_path / "tiny" / "test" / "tiny.txt", _tiny_rows())
    f = F.split_features("tiny", "test", obstacles="none", data_root=tmp_path, cache_dir=tmp_path / "c")
    # Two windows (starts 0 and 1), peds 1 and 2 in each.
    assert f.seq_start_end.tolist() == [[0, 2], [2, 4]] and f.ped_ids.tolist() == [1, 2, 1, 2]
    for p, s in ((0, 0), (2, 1)):  # ped 1 in window 0 and window 1
        t = np.arange(s, s + OBS, dtype=float)
        x = np.column_stack([0.1 * t * t, 0.5 * t])
        x_rel = np.zeros((OBS, 2))
        x_rel[1:] = np.column_stack([0.1 * (2 * t[1:] - 1), np.full(OBS - 1, 0.5)])
        np.testing.assert_allclose(f.X_rel[p], x_rel, atol=1e-12)
        f_tot = np.zeros((OBS, 2))
        f_tot[1] = x_rel[1]  # at rest before x_0
        f_tot[2:] = (0.2, 0.0)  # d²x = 0.2 per step², d²y = 0
        np.testing.assert_allclose(f.F_total_obs[p], f_tot, atol=1e-12)
        np.testing.assert_allclose(f.X_r[p], x - x[0], atol=1e-12)
        end = s + 19
        np.testing.assert_allclose(f.g_r_GT[p], [0.1 * end * end - 0.1 * s * s, 0.5 * (end - s)], atol=1e-12)
        # Velocity at step 0: from the frame before when there is one (window 1), else zero (window 0).
        v0 = [0.0, 0.0] if s == 0 else [0.1 * (2 * s - 1) / DT, 0.5 / DT]
        np.testing.assert_allclose(f.velocity[p, 0], v0, atol=1e-12)
        np.testing.assert_allclose(f.velocity[p, 1:], x_rel[1:] / DT, atol=1e-12)
        speed = np.linalg.norm(x_rel[1:], axis=1).mean() / DT
        assert f.desired_speed[p] == pytest.approx(speed, abs=1e-12)
    # The standing pedestrian: everything zero but the forces from ped 1.
    assert np.all(f.X_rel[1] == 0) and np.all(f.velocity[1] == 0) and np.all(f.f_goal[1] == 0)
    # Integrating F_total_obs twice from x_0 at rest gives the observed track back.
    v = np.cumsum(f.F_total_obs, axis=1)
    np.testing.assert_allclose(np.cumsum(v, axis=1), f.X_r, atol=1e-12)


def test_goal_term_is_compute_forces_goal_with_the_mean_observed_speed(tmp_path: Path) -> None:
    _write(tmp_path / "tiny" / "test" / "tiny.txt", _tiny_rows())
    f = F.split_features("tiny", "test", obstacles="none", data_root=tmp_path, use_cache=False)
    x = f.X_r[0]  # window 0 starts at the origin, so relative positions are the positions
    goals = np.repeat(x[-1:], OBS, axis=0)
    direct = sfm.compute_forces(x, f.velocity[0], goals, desired_speed=np.full(OBS, f.desired_speed[0]))
    np.testing.assert_allclose(f.f_goal[0], direct.goal, atol=1e-12)
    # On its goal at the last step, the pedestrian's desired velocity is zero: f_goal = -k v.
    np.testing.assert_allclose(f.f_goal[0, -1], -sfm.Params().k_person * f.velocity[0, -1], atol=1e-12)
    assert np.linalg.norm(f.f_goal[0, 3]) > 0.1


# ------------------------------------------------------------------------------------- R_p vs sfm
def test_R_p_equals_a_direct_compute_forces_call_on_the_raw_frame(tmp_path: Path) -> None:
    f = F.split_features("zara1", "test", cache_dir=tmp_path)
    w = load_split("zara1", "test")
    obstacles = scene_obstacles("zara1", "mask")
    checked = outsiders_matter = 0
    for win in (0, 1, 137, 400, w.num_windows - 1):
        lo, hi = w.seq_start_end[win]
        for t in (0, 3, OBS - 1):
            ids, pos = w.present(win, t)
            prev_ids, prev_pos = w.present(win, t - 1)
            prev = dict(zip(prev_ids.tolist(), prev_pos))
            vel = np.array([(p - prev[i]) / DT if i in prev else (0.0, 0.0) for i, p in zip(ids.tolist(), pos)])
            vel = vel.reshape(-1, 2)
            direct = sfm.compute_forces(pos, vel, pos, obstacles=obstacles, n_bins=4, bin_frame="heading")
            mine = np.searchsorted(ids, w.ped_ids[lo:hi])
            assert np.array_equal(ids[mine], w.ped_ids[lo:hi])
            np.testing.assert_array_equal(f.R_p[lo:hi, t, 0], direct.agent_bins[mine])
            np.testing.assert_array_equal(f.R_p[lo:hi, t, 1], direct.obstacle_bins[mine])
            np.testing.assert_array_equal(f.velocity[lo:hi, t], vel[mine])
            checked += hi - lo
            # The same call on the window's complete pedestrians alone would give other forces.
            alone = sfm.compute_forces(pos[mine], vel[mine], pos[mine], obstacles=obstacles, n_bins=4,
                                       bin_frame="heading")
            outsiders_matter += not np.array_equal(alone.agent_bins, f.R_p[lo:hi, t, 0])
    assert checked > 20 and outsiders_matter >= 3


def test_shapes_and_counts_of_a_real_split(tmp_path: Path) -> None:
    f = F.split_features("hotel", "test", cache_dir=tmp_path)
    P = 1197  # SPEC 4 table
    shapes = {name: arr.shape for name, arr in f.arrays().items()}
    assert shapes == {
        "X_rel": (P, OBS, 2), "f_goal": (P, OBS, 2), "R_p": (P, OBS, 2, 4, 2), "F_total_obs": (P, OBS, 2),
        "X_r": (P, OBS, 2), "g_r_GT": (P, 2), "velocity": (P, OBS, 2), "desired_speed": (P,),
        "seq_start_end": (445, 2), "ped_ids": (P,), "frames": (445, 20),
    }
    assert all(np.all(np.isfinite(a)) for a in f.arrays().values())
    # Obstacles act on somebody, agents on somebody: neither bin set is all zeros.
    assert np.abs(f.R_p[:, :, 0]).max() > 0.1 and np.abs(f.R_p[:, :, 1]).max() > 0.1
    # Forces come from several directions: some pedestrian has agent forces in at least 2 bins.
    assert np.count_nonzero(np.abs(f.R_p[:, :, 0]).sum(axis=-1) > 0, axis=-1).max() >= 2


# ---------------------------------------------------------------------------------- no future leak
def test_no_future_leak_changing_the_future_of_the_raw_data(zara1_slice: np.ndarray) -> None:
    obstacles = scene_obstacles("zara1", "mask")
    base, w = _features_of(zara1_slice, obstacles)
    frames = np.unique(zara1_slice[:, 0])
    rng = np.random.default_rng(3)
    assert w.num_windows >= 10
    for win in (0, 7, w.num_windows - 1):
        last_obs = frames[w.start_index[win] + OBS - 1]
        rows = zara1_slice.copy()
        future = rows[:, 0] > last_obs  # every pedestrian, in the window or not
        rows[future, 2:4] += rng.normal(0, 0.5, (future.sum(), 2))
        changed, w2 = _features_of(rows, obstacles)
        assert np.array_equal(w2.seq_start_end, w.seq_start_end)  # presence unchanged, so same windows
        lo, hi = w.seq_start_end[win]
        for name in INPUTS:
            np.testing.assert_array_equal(getattr(changed, name)[lo:hi], getattr(base, name)[lo:hi], err_msg=name)
        # The perturbation did reach the data: the target and the later windows changed.
        assert not np.array_equal(changed.g_r_GT[lo:hi], base.g_r_GT[lo:hi])
        if win < w.num_windows - 1:
            assert not np.array_equal(changed.X_rel[hi:], base.X_rel[hi:])


def test_changing_an_observed_position_changes_the_features(zara1_slice: np.ndarray) -> None:
    obstacles = scene_obstacles("zara1", "mask")
    base, w = _features_of(zara1_slice, obstacles)
    frames = np.unique(zara1_slice[:, 0])
    win = 5
    lo, _ = w.seq_start_end[win]
    frame = frames[w.start_index[win] + 3]
    rows = zara1_slice.copy()
    hit = (rows[:, 0] == frame) & (rows[:, 1] == w.ped_ids[lo])
    rows[hit, 2] += 0.3
    changed, _ = _features_of(rows, obstacles)
    assert changed.X_rel[lo, 3, 0] == pytest.approx(base.X_rel[lo, 3, 0] + 0.3, abs=1e-9)
    assert not np.array_equal(changed.f_goal[lo, 3], base.f_goal[lo, 3])  # the direction to the goal moved
    assert not np.array_equal(changed.R_p[:, 3], base.R_p[:, 3])  # and the forces at that frame


def test_a_pedestrian_outside_the_window_acts_through_R_p(tmp_path: Path) -> None:
    # Peds 1 and 2 walk towards each other over 20 frames; ped 3, present only at frames 2-4 and so in no
    # window, walks at ped 1. Moving ped 3 at observed frame 3 must change ped 1's R_p at step 3, and
    # nothing at steps that do not see ped 3.
    def rows(y3: float):
        out = []
        for t in range(20):
            out.append((10.0 * t, 1, 0.5 * t, 0.0))
            out.append((10.0 * t, 2, 20.0 - 0.5 * t, 0.3))
        out += [(10.0 * t, 3, 0.5 * t + 2.0 - 0.4 * (t - 2), y3 if t == 3 else 0.1) for t in (2, 3, 4)]
        return np.array(out)

    wall = sfm.Obstacles.from_geometries([box(-5, -2.3, 25, -2.0)])
    a = F.compute_features(windows(rows(0.1)), [wall])
    b = F.compute_features(windows(rows(0.6)), [wall])
    assert a.ped_ids.tolist() == [1, 2]
    assert not np.allclose(a.R_p[0, 3, 0], b.R_p[0, 3, 0])
    # Step 4 also changes (ped 3's backward velocity there uses frame 3); steps 0-2 and 5-7 do not.
    for t in (0, 1, 2, 5, 6, 7):
        np.testing.assert_array_equal(a.R_p[:, t], b.R_p[:, t])
    assert np.abs(a.R_p[0, :, 1]).max() > 0  # the wall acts too


# ------------------------------------------------------------------------------------------- cache
def test_cache_key_changes_with_every_parameter(tmp_path: Path) -> None:
    files = split_files("eth", "test")
    obst = F.obstacle_paths(files, "mask")
    p0 = sfm.Params()
    variants = [
        (p0, 4, "mask", 1),
        (dataclasses.replace(p0, k_person=1.5), 4, "mask", 1),
        (dataclasses.replace(p0, person_from_person=sfm.Interaction(A=1.13, B=0.7, d=0.0)), 4, "mask", 1),
        (dataclasses.replace(p0, obstacle_cutoff=2.5), 4, "mask", 1),
        (dataclasses.replace(p0, delta="predicted"), 4, "mask", 1),
        (p0, 8, "mask", 1),
        (p0, 4, "none", 1),
        (p0, 4, "mask", 2),
    ]
    keys = {F.cache_key(files, obst, p, m, o, mp) for p, m, o, mp in variants}
    assert len(keys) == len(variants)
    assert F.cache_key(files, obst, p0, 4, "mask", 1) == F.cache_key(files, obst, sfm.Params(), 4, "mask", 1)
    # The obstacle files are part of the key too.
    other = tmp_path / "obstacles_mask.wkt"
    other.write_text("POLYGON ((0 0, 1 0, 1 1, 0 0))\n")
    assert F.cache_key(files, [other], p0, 4, "mask", 1) != F.cache_key(files, obst, p0, 4, "mask", 1)


def test_cache_is_reused_and_rebuilt_when_data_or_parameters_change(tmp_path: Path, monkeypatch) -> None:
    data = tmp_path / "data"
    src = _write(data / "tiny" / "test" / "tiny.txt", _tiny_rows())
    cache = tmp_path / "cache"
    calls = []
    real = F.compute_features
    monkeypatch.setattr(F, "compute_features", lambda *a, **k: calls.append(1) or real(*a, **k))
    kw = dict(obstacles="none", data_root=data, cache_dir=cache)

    first = F.split_features("tiny", "test", **kw)
    assert len(calls) == 1 and F.cache_path("tiny", "test", cache).is_file()
    again = F.split_features("tiny", "test", **kw)
    assert len(calls) == 1  # read back, not recomputed
    for name, arr in first.arrays().items():
        np.testing.assert_array_equal(again.arrays()[name], arr, err_msg=name)
    assert again.key == first.key

    rows = _tiny_rows()
    rows[4] = (rows[4][0], rows[4][1], rows[4][2] + 0.25, rows[4][3])  # ped 1 at frame 20 moves
    _write(src, rows)
    changed = F.split_features("tiny", "test", **kw)
    assert len(calls) == 2 and changed.key != first.key
    assert not np.array_equal(changed.X_rel, first.X_rel)
    assert F.split_features("tiny", "test", **kw).key == changed.key and len(calls) == 2

    F.split_features("tiny", "test", params=dataclasses.replace(sfm.Params(), t_min=0.2), **kw)
    assert len(calls) == 3
    # A damaged cache file is rebuilt, not trusted.
    F.cache_path("tiny", "test", cache).write_bytes(b"not an npz")
    F.split_features("tiny", "test", params=dataclasses.replace(sfm.Params(), t_min=0.2), **kw)
    assert len(calls) == 4


def test_obstacle_choice_per_sequence() -> None:
    files = split_files("eth", "train")
    paths = dict(zip([S.sequence_of(f) for f in files], F.obstacle_paths(files, "map")))
    assert paths["biwi_hotel"].name == "obstacles_map.wkt" and paths["biwi_hotel"].parent.name == "hotel"
    assert paths["crowds_zara03"].parent.name == "zara2" and paths["crowds_zara03"].name == "obstacles_mask.wkt"
    assert paths["uni_examples"] is None
    with pytest.raises(ValueError, match="unknown sequence 'tiny'"):
        F.obstacle_paths(["x/tiny.txt"], "mask")
    with pytest.raises(ValueError, match="obstacles must be one of"):
        F.obstacle_paths(files, "oracle")  # type: ignore[arg-type]
