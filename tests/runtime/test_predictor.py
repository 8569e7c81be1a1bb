"""The public Predictor API (learned/runtime/predictor.py, learned/features/tracks.py) end to end: dataset features and
samples reproduced, the two history forms, padding, robots, determinism, and every bad input."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import sfm
from learned import Predictor
from learned.features.dataset import load_obstacles, obstacle_paths, split_features
from learned.features.tracks import fill_gaps, scene_features
from learned.model.batching import WindowSet
from learned.model.sampling import sample
from learned.protocol.data import DT, load_split
from learned.runtime.inference import bf16_native
from learned.runtime.predictor import PredictionResult, as_obstacles
from learned.model.options import SamplingOptions

INPUTS = ("X_rel", "f_goal", "R_p", "F_total_obs", "X_r", "velocity", "desired_speed")


@pytest.fixture(scope="module")
def zara1():
    w = load_split("zara1", "test")
    return w, split_features("zara1", "test"), load_obstacles(obstacle_paths(w.files, "mask"))[0]


# The generator's paths (rollout=None): these tests hold the network's fast path against the model's own code;
# the scene rollout on top has tests of its own (below, and tests/runtime/test_scene_probes.py).
@pytest.fixture(scope="module")
def exact():
    return Predictor.from_pretrained("zara1", threads=1, precision="exact", rollout=None)


@pytest.fixture(scope="module")
def fp32():
    return Predictor.from_pretrained("zara1", threads=1, precision="fp32", rollout=None)


def _window_history(w, win: int):
    """Everybody present in the 9 raw frames ending at window ``win``'s last observed frame (the 8 observed
    ones and the one before), as an array history with a mask; and the window's own pedestrians."""
    table = w.tables[int(w.source[win])]
    s0 = int(w.start_index[win])
    frames = [table.at_index(i) for i in range(max(0, s0 - 1), s0 + 8)]
    ids = np.unique(np.concatenate([f[0] for f in frames]))
    pos = np.full((len(ids), len(frames), 2), np.nan)
    mask = np.zeros((len(ids), len(frames)), bool)
    for j, (pid, p) in enumerate(frames):
        r = np.searchsorted(ids, pid)
        pos[r, j], mask[r, j] = p, True
    a, b = w.seq_start_end[win]
    return ids, pos, mask, w.ped_ids[a:b], (a, b)


def _walkers(n: int, steps: int = 8, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    start = rng.uniform(0, 8, (n, 1, 2))
    v = rng.normal(0, 0.4, (n, 1, 2))
    return start + v * np.arange(steps)[None, :, None]


# ---------------------------------------------------------------------------------------- features
def test_features_equal_the_cached_dataset_features(zara1) -> None:
    """The strongest check: a ZARA1 test window rebuilt from raw frames as a tracked scene (incomplete
    pedestrians included as context) gives exactly the dataset's features."""
    w, f, obstacles = zara1
    checked = 0
    for win in range(0, w.num_windows, 23):
        ids, pos, mask, peds, (a, b) = _window_history(w, win)
        sf = scene_features(pos, mask, targets=np.isin(ids, peds), obstacles=obstacles)
        np.testing.assert_array_equal(ids[sf.rows], peds)
        for name in INPUTS:
            np.testing.assert_allclose(getattr(sf.features, name), getattr(f, name)[a:b], rtol=1e-12, atol=1e-12,
                                       err_msg=f"{name}, window {win}")
        checked += b - a
    assert checked > 60


@pytest.mark.parametrize("sampling", ["direct", "kmeans"])
def test_predictions_equal_sampling_sample_on_dataset_windows(zara1, exact, fp32, sampling: str) -> None:
    w, f, obstacles = zara1
    torch.set_num_threads(1)  # as the predictors (threads=1): the same products, bit for bit
    for win in (5, 300, 600):
        ids, pos, mask, peds, (a, b) = _window_history(w, win)
        data = WindowSet.from_arrays(_rows(f, a, b), w.traj[a:b])
        ref = sample(exact.model, data, SamplingOptions(20, sampling, n_candidates=200),
                     generator=torch.Generator().manual_seed(win))
        last = w.obs[a:b, -1]
        for predictor, atol in ((exact, 0.0), (fp32, 5e-5)):
            r = predictor.predict(pos, mask=mask, obstacles=obstacles, targets=list(np.flatnonzero(np.isin(ids, peds))),
                                  seed=win, sampling=sampling, n_candidates=200)
            np.testing.assert_allclose(r.samples, last[None, :, None] + ref.traj, rtol=0, atol=atol + 1e-12)
            np.testing.assert_allclose(r.force_samples, last[None, :, None] + ref.ftraj, rtol=0, atol=2 * atol + 1e-12)


def _rows(f, a: int, b: int):
    from learned.features.inputs import Features

    return Features(**{name: (v[a:b] if name not in ("seq_start_end", "frames") else v)
                       for name, v in f.arrays().items()} | {"seq_start_end": np.array([[0, b - a]])})


# ------------------------------------------------------------------------------------------ the API
def test_mapping_and_array_forms_give_the_same_result(fp32) -> None:
    walk = _walkers(4)
    mapping = {"a": walk[0], "b": walk[1, 3:], 7: walk[2, 6:], "d": walk[3, 7:]}  # 8, 5, 2 and 1 observations
    r1 = fp32.predict(mapping, seed=3, time=10.0)
    mask = np.zeros((4, 8), bool)
    mask[0], mask[1, 3:], mask[2, 6:], mask[3, 7:] = True, True, True, True
    r2 = fp32.predict(np.where(mask[..., None], walk, np.nan), mask=mask, seed=3, time=10.0)
    assert r1.ids == ("a", "b", 7) and r1.skipped == ("d",)
    assert r2.ids == (0, 1, 2) and r2.skipped == (3,)
    np.testing.assert_array_equal(r1.samples, r2.samples)
    np.testing.assert_array_equal(r1.observed, [8, 5, 2])
    np.testing.assert_array_equal(r1.last_positions, walk[:3, -1])


def test_result_shapes_times_and_helpers(fp32) -> None:
    walk = _walkers(5)
    r = fp32.predict(walk, samples=7, seed=0, time=3.2)
    assert isinstance(r, PredictionResult) and len(r) == 5 and r.k == 7
    assert r.samples.shape == r.force_samples.shape == (7, 5, 12, 2)
    np.testing.assert_allclose(r.times, 3.2 + DT * np.arange(1, 13))
    assert r[4].shape == (7, 12, 2) and 4 in r and 5 not in r
    with pytest.raises(KeyError, match="not predicted"):
        r[5]
    # best(ground_truth): the sample the ground truth is; best(): the medoid, one of the samples.
    gt = r.samples[3].copy()
    np.testing.assert_array_equal(r.best(gt), gt)
    med = r.best()
    assert all(any(np.array_equal(med[n], r.samples[j, n]) for j in range(7)) for n in range(5))
    assert r.best(force=True).shape == (5, 12, 2)
    d = json.loads(json.dumps(r.to_dict()))
    assert d["times"] == pytest.approx(r.times.tolist()) and set(d["tracks"]) == {"0", "1", "2", "3", "4"}
    np.testing.assert_allclose(d["tracks"]["2"]["samples"], r.samples[:, 2])
    assert r.timings["total"] >= r.timings["features"] + r.timings["network"] - 1e-9
    with pytest.raises(ValueError):  # read-only arrays: a consumer cannot corrupt a shared result
        r.samples[0, 0, 0, 0] = 1.0


def test_samples_start_where_the_tracks_are_and_move_on(fp32) -> None:
    # Straight walkers at 1 m/s: every sample's first step is near the constant-velocity step, and the
    # walkers keep going their way.
    n = 6
    walk = _walkers(n, seed=1)
    r = fp32.predict(walk, seed=1)
    v = walk[:, -1] - walk[:, -2]
    first = r.samples[:, :, 0] - walk[None, :, -1]
    assert np.linalg.norm(first - v[None], axis=-1).mean() < 0.15
    progress = np.einsum("knd,nd->kn", r.samples[:, :, -1] - walk[None, :, -1], v / np.linalg.norm(v, axis=1)[:, None])
    assert (np.median(progress, axis=0) > 0).all()


def test_long_histories_are_cut_and_short_ones_padded(fp32) -> None:
    walk = _walkers(3, steps=15)
    r_long = fp32.predict(walk, seed=2)
    r_cut = fp32.predict(walk[:, -9:], seed=2)  # 8 steps and the one before them (the first velocity)
    np.testing.assert_array_equal(r_long.samples, r_cut.samples)
    # The step before the 8 gives the first observed velocity; without it that velocity is zero (SPEC 4).
    np.testing.assert_allclose(scene_features(walk[:, -9:]).features.velocity[:, 0], (walk[:, -8] - walk[:, -9]) / DT)
    np.testing.assert_array_equal(scene_features(walk[:, -8:]).features.velocity[:, 0], 0.0)
    # Padding: "cv" extends the first displacement backwards, "still" stands at the first position.
    short = walk[:, -3:]
    cv = scene_features(short, padding="cv").features
    still = scene_features(short, padding="still").features
    d = short[:, 1] - short[:, 0]
    np.testing.assert_allclose(cv.X_rel[:, 1:7], np.broadcast_to(d[:, None], (3, 6, 2)), atol=1e-12)
    np.testing.assert_allclose(cv.X_r[:, 5], short[:, 0] - (short[:, 0] - 5 * d), atol=1e-12)
    np.testing.assert_array_equal(still.X_rel[:, :6], 0.0)
    np.testing.assert_allclose(still.X_rel[:, 6:], np.diff(short, axis=1), atol=1e-12)
    np.testing.assert_array_equal(scene_features(short).observed, [3, 3, 3])


def test_gaps_are_interpolated() -> None:
    pos = np.array([[[0, 0], [9, 9], [9, 9], [3, 6], [4, 8]]], float)
    valid = np.array([[True, False, False, True, True]])
    filled, mask = fill_gaps(pos, valid)
    np.testing.assert_allclose(filled[0, :4], [[0, 0], [1, 2], [2, 4], [3, 6]])
    assert mask.all()
    lead = np.array([[False, True, True, False, False]])
    f2, m2 = fill_gaps(pos, lead)
    np.testing.assert_array_equal(m2, lead)  # nothing before the first or after the last observation


def test_robots_exert_forces_but_are_not_predicted(reads_forces) -> None:
    fp32 = reads_forces
    # A pedestrian walking along +x, a robot ahead of it walking towards it.
    p = np.column_stack([np.arange(8) * 0.5, np.zeros(8)])[None]
    robot = np.column_stack([8.0 - np.arange(8) * 0.3, np.full(8, 0.2)])[None]  # always ahead of it
    alone = scene_features(p).features
    with_robot = scene_features(p, robots=robot).features
    # The robot's force at each step, from the engine directly (kinds person, robot).
    for t in range(1, 8):
        vel = np.array([p[0, t] - p[0, t - 1], robot[0, t] - robot[0, t - 1]]) / DT
        ref = sfm.compute_forces(np.array([p[0, t], robot[0, t]]), vel, np.array([p[0, t], robot[0, t]]),
                                 kinds=[0, 1], n_bins=4, bin_frame="heading")
        np.testing.assert_allclose(with_robot.R_p[0, t, 0], ref.agent_bins[0], atol=1e-12)
    assert np.abs(with_robot.R_p[0, 1:, 0]).sum() > 0 and np.abs(alone.R_p).sum() == 0
    # A person in the robot's place pushes differently (SPEC 2.4: person <- robot has its own A, B, d).
    as_person = scene_features(np.concatenate([p, robot]), targets=np.array([True, False])).features
    assert not np.allclose(as_person.R_p[0, 1:, 0], with_robot.R_p[0, 1:, 0])
    # Through the API, in all three forms: the robot changes the samples and is never predicted.
    base = fp32.predict({1: p[0]}, seed=0)
    for robots in (robot, {"r2d2": robot[0]}, robot[:, -1]):
        r = fp32.predict({1: p[0]}, robots=robots, seed=0)
        assert r.ids == (1,) and not np.array_equal(r.samples, base.samples)
    np.testing.assert_array_equal(fp32.predict({1: p[0]}, robots=robot, seed=0).samples,
                                  fp32.predict({1: p[0]}, robots={"r": robot[0]}, seed=0).samples)


def test_obstacles_from_geometries_wkt_and_ros_maps(reads_forces, tmp_path) -> None:
    fp32 = reads_forces
    from PIL import Image
    from shapely.geometry import box

    wall = box(0.0, 0.4, 10.0, 0.6)
    o1 = as_obstacles([wall])
    (tmp_path / "o.wkt").write_text(wall.wkt + "\n")
    o2 = as_obstacles(tmp_path / "o.wkt")
    img = np.full((20, 100), 254, np.uint8)  # 0.1 m cells over [0, 10] x [0, 2]; row 0 is the top
    img[14:16, :] = 0  # occupied: y in [0.4, 0.6]
    Image.fromarray(img).save(tmp_path / "map.pgm")
    (tmp_path / "map.yaml").write_text("image: map.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                                       "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    o3 = as_obstacles(str(tmp_path / "map.yaml"))
    walk = np.column_stack([np.arange(8) * 0.4, np.full(8, 0.1)])[None]
    r0 = fp32.predict(walk, seed=0)
    rs = [fp32.predict(walk, obstacles=o, seed=0) for o in (o1, o2, o3)]
    np.testing.assert_array_equal(rs[0].samples, rs[1].samples)
    for r in rs:
        assert not np.array_equal(r.samples, r0.samples)
    f1, f3 = (scene_features(walk, obstacles=o).features.R_p[0, :, 1] for o in (o1, o3))
    np.testing.assert_allclose(f3, f1, rtol=0.05, atol=1e-9)  # the same wall, up to the grid's cells
    with pytest.raises(ValueError, match="must be a ROS map .yaml or a .wkt"):
        as_obstacles(tmp_path / "map.pgm")


def test_seeds_make_results_repeatable(fp32) -> None:
    walk = _walkers(6, seed=4)
    a, b = fp32.predict(walk, seed=11), fp32.predict(walk, seed=11)
    np.testing.assert_array_equal(a.samples, b.samples)
    assert not np.array_equal(a.samples, fp32.predict(walk, seed=12).samples)
    fresh = fp32.predict(walk)
    np.testing.assert_array_equal(fresh.samples, fp32.predict(walk, seed=fresh.seed).samples)
    for sampling in ("direct", "kmeans"):
        x = fp32.predict(walk, seed=5, sampling=sampling, n_candidates=100)
        np.testing.assert_array_equal(x.samples, fp32.predict(walk, seed=5, sampling=sampling, n_candidates=100).samples)


def test_threads_do_not_change_the_samples() -> None:
    walk = _walkers(120, seed=5)
    with Predictor.from_pretrained("zara1", threads=1) as one, Predictor.from_pretrained("zara1", threads=2) as two:
        assert one.precision == two.precision
        np.testing.assert_array_equal(one.predict(walk, seed=1).samples, two.predict(walk, seed=1).samples)


@pytest.mark.skipif(not bf16_native(), reason="no native bfloat16 on this CPU")
def test_bf16_keeps_zara1_errors_within_5_mm(zara1) -> None:
    """The issue's accuracy bound on real windows (the first 150 ZARA1 test windows, direct sampling)."""
    from learned.protocol.metrics import ade_fde

    w, f, _ = zara1
    a, b = 0, int(w.seq_start_end[150, 0])
    data = WindowSet.from_arrays(_rows(f, a, b), w.traj[a:b])
    batch = data.peds(0, data.num_peds)
    from learned.runtime.inference import FastGenerator, sample_fast

    model = Predictor.from_pretrained("zara1", threads=1).model
    gt, sse, last = w.pred[a:b], w.seq_start_end[:150], w.obs[a:b, -1]
    out = {}
    for prec in ("fp32", "bf16"):
        s = sample_fast(FastGenerator(model, prec), batch, SamplingOptions(20),
                        generator=torch.Generator().manual_seed(0))
        out[prec] = ade_fde(last[None, :, None] + s.traj, gt, sse) + ade_fde(last[None, :, None] + s.ftraj, gt, sse)
    assert np.abs(np.subtract(out["bf16"], out["fp32"])).max() < 0.005


def test_an_empty_scene_and_nobody_to_predict(fp32) -> None:
    r = fp32.predict({}, seed=0)
    assert len(r) == 0 and r.samples.shape == (20, 0, 12, 2) and r.best().shape == (0, 12, 2)
    r = fp32.predict({1: [[0.0, 0.0]], 2: [[1.0, 1.0]]}, seed=0)  # one observation each: context only
    assert len(r) == 0 and r.skipped == (1, 2)


# ----------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("history, kwargs, error, match", [
    ({1: [[0.0, 0.0], [np.nan, 1.0]]}, {}, ValueError, r"track 1 has NaN or inf at step 1"),
    ({1: [[0.0, 0.0], [0.4, np.inf]]}, {}, ValueError, "NaN or inf"),
    ({1.5: [[0.0, 0.0], [0.4, 0.0]]}, {}, TypeError, "track ids must be int or str"),
    ({True: [[0.0, 0.0], [0.4, 0.0]]}, {}, TypeError, "track ids must be int or str"),
    ({(1, 2): [[0.0, 0.0], [0.4, 0.0]]}, {}, TypeError, "track ids must be int or str"),
    ({1: [[0.0, 0.0, 0.0]]}, {}, ValueError, r"shape \(T, 2\)"),
    ({1: []}, {}, ValueError, r"T >= 1"),
    ({1: "abc"}, {}, ValueError, "positions must be numbers"),
    (np.zeros((2, 8)), {}, ValueError, r"shape \(N, T, 2\)"),
    (np.full((2, 8, 2), np.nan), {}, ValueError, "row 0, step 0"),
    (np.zeros((2, 8, 2)), {"mask": np.ones((2, 7), bool)}, ValueError, "mask of history has shape"),
    (np.zeros((2, 8, 2)), {"mask": np.ones((2, 8))}, ValueError, "must be boolean"),
    ({1: [[0.0, 0.0]]}, {"mask": np.ones((1, 1), bool)}, ValueError, "mask is for an array history"),
    ({1: [[0.0, 0.0]]}, {"sampling": "beam"}, ValueError, "sampling must be one of"),
    ({1: [[0.0, 0.0]]}, {"samples": 0}, ValueError, "samples must be a positive integer"),
    ({1: [[0.0, 0.0]]}, {"seed": -1}, ValueError, "seed must be a non-negative integer"),
    ({1: [[0.0, 0.0]]}, {"time": float("nan")}, ValueError, "time must be a finite number"),
    ({1: [[0.0, 0.0]]}, {"targets": [2]}, ValueError, "not in the history"),
    ({1: [[0.0, 0.0]]}, {"robots": np.zeros((1, 3, 2))}, ValueError, "robots has 3 steps but the history has 1"),
    ({1: [[0.0, 0.0]]}, {"robots": [[np.nan, 0.0]]}, ValueError, "robots has NaN or inf"),
    ({1: [[0.0, 0.0]]}, {"robots": np.zeros((2, 3))}, ValueError, "robots must have shape"),
    ({1: [[0.0, 0.0]]}, {"obstacles": 3}, ValueError, "cannot make obstacles"),
    ({1: [[0.0, 0.0]]}, {"sampling": "kmeans", "n_candidates": 5}, ValueError, "n_candidates"),
])
def test_bad_input_gets_a_clear_error(fp32, history, kwargs, error, match) -> None:
    with pytest.raises(error, match=match):
        fp32.predict(history, **kwargs)


def test_masked_out_entries_may_hold_nan(fp32) -> None:
    walk = _walkers(2)
    mask = np.ones((2, 8), bool)
    mask[1, :3] = False
    noisy = walk.copy()
    noisy[1, :3] = np.nan
    np.testing.assert_array_equal(fp32.predict(noisy, mask=mask, seed=0).samples,
                                  fp32.predict(walk, mask=mask, seed=0).samples)


def test_constructor_arguments_are_checked() -> None:
    model = Predictor.from_pretrained("zara1").model
    for kwargs, match in (({"threads": 0}, "threads"), ({"padding": "zero"}, "padding"),
                          ({"precision": "int8"}, "precision"), ({"params": {}}, "params")):
        with pytest.raises(ValueError, match=match):
            Predictor(model, **kwargs)
    with pytest.raises(ValueError, match="no shipped weights named 'mars'"):
        Predictor.from_pretrained("mars")
    with pytest.raises(ValueError, match="must be a learned.model.Generator"):
        Predictor("zara1")


def test_import_learned_stays_light() -> None:
    import subprocess
    import sys

    code = ("import sys, learned, sfm; assert 'torch' not in sys.modules, 'torch'; "
            "from learned import Predictor, OnlinePredictor; assert 'torch' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_shipped_decoder_is_the_scene_rollout_on_both_paths():
    # The exact path (learned.model.sampling) and the fast one (learned.runtime.inference) draw the same goals
    # to float32 rounding and roll them out with the same engine: the samples agree to well under a millimetre.
    exact_r = Predictor.from_pretrained("zara1", threads=1, precision="exact")
    fast_r = Predictor.from_pretrained("zara1", threads=1, precision="fp32")
    assert exact_r.path == fast_r.path == "rollout"
    walk = np.stack([np.column_stack([0.4 * np.arange(8) - 2.8, np.zeros(8)]),
                     np.column_stack([3.0 - 0.4 * np.arange(8), np.full(8, 0.6)])])
    for sampling in ("direct", "kmeans"):
        a = exact_r.predict(walk, robots=[[1.0, 0.3]], samples=5, sampling=sampling, seed=3, n_candidates=50)
        b = fast_r.predict(walk, robots=[[1.0, 0.3]], samples=5, sampling=sampling, seed=3, n_candidates=50)
        assert a.path == b.path == "rollout" and b.timings["rollout"] > 0
        np.testing.assert_allclose(a.samples, b.samples, rtol=0, atol=5e-4)
        np.testing.assert_array_equal(a.samples, a.force_samples)  # one path: the rollout


def test_robot_plans_are_checked():
    p = Predictor.from_pretrained("zara1", threads=1)
    walk = np.column_stack([0.4 * np.arange(8), np.zeros(8)])[None]
    with pytest.raises(ValueError, match=r"robot_plans must have shape \(1, L, 2\)"):
        p.predict(walk, robots=[[3.0, 0.0]], robot_plans=np.zeros((2, 12, 2)), samples=2)
    with pytest.raises(ValueError, match="NaN"):
        p.predict(walk, robots=[[3.0, 0.0]], robot_plans=np.full((1, 12, 2), np.nan), samples=2)
    no_cvae = p.model.__class__(**{**dataclasses.asdict(p.model.config), "goal_input": "force", "goal_path": "free"})
    with pytest.raises(ValueError, match="CVAE"):
        Predictor(no_cvae, rollout=p.rollout)
