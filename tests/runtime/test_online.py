"""OnlinePredictor (learned/runtime/online.py): frames at 2.5 Hz, 10 Hz and irregular rates against the batch
`Predictor.predict` on the same 0.4 s data, tracks appearing, disappearing and coming back, robots, a tracker
pause, determinism, and every bad frame."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned import OnlinePredictor, Predictor
from learned.protocol.data import DT


@pytest.fixture(scope="module")
def predictor():
    return Predictor.from_pretrained("zara1", threads=1, precision="fp32")


# Ground truth: track id -> (first grid step, end grid step, start position, velocity in m/s). Track 3 leaves
# after step 6, track 4 arrives at step 5, track 5 is there for two steps only.
TRACKS = {1: (0, 20, (0.0, 0.0), (1.0, 0.1)), 2: (0, 20, (6.0, 1.0), (-1.1, 0.0)), 3: (0, 7, (2.0, -2.0), (0.6, 0.5)),
          4: (5, 20, (9.0, -1.0), (-0.8, 0.3)), 5: (9, 11, (4.0, 3.0), (0.0, -1.2))}


def _truth(i: int, t: float) -> np.ndarray:
    """Track i at time t: piecewise linear, bending at every grid time (the velocity turns by 0.05 rad per
    step), so that a resampler that interpolates across a grid time would be caught."""
    a, _, x0, v = TRACKS[i]
    n = t / DT
    k = int(np.floor(n + 1e-9))
    pos = np.array(x0, float) + a * DT * np.array(v)
    for j in range(a, k):
        pos = pos + DT * _rot(np.array(v), 0.05 * (j - a))
    return pos + (n - k) * DT * _rot(np.array(v), 0.05 * (k - a))


def _rot(v: np.ndarray, ang: float) -> np.ndarray:
    c, s = np.cos(ang), np.sin(ang)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _expected_grid(n: int) -> tuple[list[int], np.ndarray, np.ndarray]:
    """The 0.4 s data of the 9 grid steps ending at step n, rows in order of first detection (then id)."""
    ids = sorted((i for i, (a, b, _, _) in TRACKS.items() if a <= n and b - 1 >= n - 8), key=lambda i: (TRACKS[i][0], i))
    pos = np.zeros((len(ids), 9, 2))
    mask = np.zeros((len(ids), 9), bool)
    for r, i in enumerate(ids):
        a, b = TRACKS[i][:2]
        for c, m in enumerate(range(n - 8, n + 1)):
            if a <= m < b and m >= 0:
                pos[r, c], mask[r, c] = _truth(i, m * DT), True
    return ids, pos, mask


def _frame(t: float) -> dict:
    """Detections at time t: the tracks present then (in id order)."""
    return {i: tuple(_truth(i, t)) for i, (a, b, _, _) in TRACKS.items() if a * DT - 1e-9 <= t <= (b - 1) * DT + 1e-9}


def _same_as_batch(predictor, online_result, n: int, atol: float = 1e-9) -> None:
    ids, pos, mask = _expected_grid(n)
    ref = predictor.predict(pos, mask=mask, seed=online_result.seed, time=n * DT)
    assert online_result.ids == tuple(ids[j] for j in ref.ids)
    assert online_result.time == pytest.approx(n * DT, abs=1e-9)
    np.testing.assert_allclose(online_result.samples, ref.samples, rtol=0, atol=atol)
    np.testing.assert_array_equal(online_result.observed, ref.observed)


@pytest.mark.parametrize("hz", [2.5, 10.0])
def test_regular_rates_equal_the_batch_predictor(predictor, hz: float) -> None:
    online = OnlinePredictor(predictor, seed=0)
    per_step = int(round(hz * DT))
    predictions = 0
    for m in range(int(16 * per_step) + 1):
        t = m / hz
        before = online.latest
        r = online.update(t, _frame(t))
        if m % per_step == 0:  # a grid time: a new prediction
            _same_as_batch(predictor, r, m // per_step)
            predictions += 1
        else:
            assert r is before  # no grid time completed: the latest prediction, unchanged
    assert predictions == 17
    # Along the way: tracks 3 and 5 left and were forgotten, 4 arrived.
    assert online.live_tracks == (1, 2, 4)


def test_irregular_rate_resamples_exactly_for_straight_tracks(predictor) -> None:
    rng = np.random.default_rng(0)
    times = np.cumsum(np.concatenate([[0.0], rng.uniform(0.03, 0.33, 60)]))
    times = times[times <= 6.5]
    straight = {i: (a, b, x0, v) for i, (a, b, x0, v) in TRACKS.items()}
    online = OnlinePredictor(predictor, seed=1, forget_after=2.0)
    first_seen: dict = {}
    last_seen: dict = {}
    for t in times:
        det = {i: tuple(np.array(x0) + t * np.array(v)) for i, (a, b, x0, v) in straight.items()
               if a * DT <= t <= (b - 1) * DT}
        for i in det:
            first_seen.setdefault(i, t)
            last_seen[i] = t
        r = online.update(float(t), det)
    # The grid at the end: each track at its exact position at every grid time between its first detection
    # and the frame that completed that grid time, provided it was detected in that frame.
    grid_t, ids, pos, mask = online.grid()
    for row, i in enumerate(ids):
        a, b, x0, v = straight[i]
        for c, tau in enumerate(grid_t):
            crossing = times[np.searchsorted(times, tau - 1e-6)] if tau <= times[-1] + 1e-6 else None
            expected = (crossing is not None and first_seen[i] <= tau + 1e-6 and a * DT <= crossing <= (b - 1) * DT)
            assert mask[row, c] == expected, (i, tau)
            if expected:
                np.testing.assert_allclose(pos[row, c], np.array(x0) + tau * np.array(v), atol=1e-9)
    ref = predictor.predict(pos, mask=mask, seed=r.seed, time=r.time)
    np.testing.assert_allclose(r.samples, ref.samples, atol=1e-4)
    assert r.ids == tuple(ids[j] for j in ref.ids)


def test_irregular_rate_interpolation_error_is_bounded_for_curved_tracks(predictor) -> None:
    # A walker on a circle of radius 3 m at 1.2 m/s, detected at random intervals of up to 0.3 s: linear
    # interpolation is off by at most v^2 h^2 / (8 r).
    rng = np.random.default_rng(1)
    times = np.cumsum(rng.uniform(0.02, 0.3, 40))
    r_, v = 3.0, 1.2
    def at(t):
        return r_ * np.array([np.cos(v * t / r_), np.sin(v * t / r_)])
    online = OnlinePredictor(predictor, seed=0)
    for t in times:
        online.update(float(t), {"w": tuple(at(t))})
    grid_t, ids, pos, mask = online.grid()
    h = np.diff(times).max()
    assert mask[0, -1] and mask.sum() == 9
    for c, tau in enumerate(grid_t):
        assert np.linalg.norm(pos[0, c] - at(tau)) <= v * v * h * h / (8 * r_) + 1e-9


def test_forgotten_tracks_come_back_as_new_tracks(predictor) -> None:
    online = OnlinePredictor(predictor, seed=0, forget_after=1.0)
    walk = lambda t: (0.5 * t, 0.0)  # noqa: E731
    for n in range(6):
        online.update(n * DT, {7: walk(n * DT), 8: (5.0, 0.5 * n * DT)})
    assert online.latest.observed[online.latest.index(7)] == 6
    # 7 is missed once (0.8 s gap: kept, the hole is interpolated), then gone for 1.2 s (forgotten).
    online.update(6 * DT, {8: (5.0, 0.5 * 6 * DT)})
    r = online.update(7 * DT, {7: walk(7 * DT), 8: (5.0, 0.5 * 7 * DT)})
    assert 7 in online.live_tracks and r.observed[r.index(7)] == 8  # the hole at step 6 counts (filled)
    times, ids, pos, mask = online.grid()
    assert mask[ids.index(7)].tolist() == [False] + [True] * 6 + [False, True]  # steps -1 .. 7
    for n in (8, 9, 10):
        online.update(n * DT, {8: (5.0, 0.5 * n * DT)})
    assert online.live_tracks == (8,)
    r = online.update(11 * DT, {7: (9.0, 9.0), 8: (5.0, 0.5 * 11 * DT)})
    assert 7 not in r and r.skipped == (7,)  # a new track with one observation
    r = online.update(12 * DT, {7: (9.2, 9.0), 8: (5.0, 0.5 * 12 * DT)})
    assert r.observed[r.index(7)] == 2
    times, ids, pos, mask = online.grid()
    assert ids.count(7) == 2  # the old 7 still acts where it was observed in the window, the new one is live


def test_robots_are_resampled_and_exert_forces(reads_forces) -> None:
    predictor = reads_forces
    online = OnlinePredictor(predictor, seed=0)
    plain = OnlinePredictor(predictor, seed=0)
    for m in range(33):  # 10 Hz
        t = m / 10
        det = {1: (0.5 * t, 0.0)}
        r = online.update(t, det, robot_pose=(6.0 - 0.5 * t, 0.1, np.pi))
        r0 = plain.update(t, det)
    assert r.ids == (1,) and not np.array_equal(r.samples, r0.samples)
    robots = online._robots
    ref = predictor.predict(online.grid()[2], mask=online.grid()[3], robots=robots.pos, robot_mask=robots.valid,
                            seed=r.seed, time=r.time)
    np.testing.assert_array_equal(r.samples, ref.samples)
    np.testing.assert_allclose(robots.pos[0, -1], (6.0 - 0.5 * 3.2, 0.1), atol=1e-9)
    # Several robots, by id.
    online.update(3.3, {1: (1.65, 0.0)}, robot_pose={"a": (4.0, 0.0), "b": (4.0, 1.0, 0.0)})
    assert online._robots.ids[-2:] == ["a", "b"]


def test_a_tracker_pause_longer_than_the_window(predictor) -> None:
    online = OnlinePredictor(predictor, seed=0)
    for n in range(5):
        online.update(n * DT, {1: (0.4 * n, 0.0)})
    r = online.update(30.0, {1: (12.0, 0.0)})  # 28 s later: 1 was forgotten, its history is gone
    assert len(r) == 0 and r.skipped == (1,) and r.time == pytest.approx(30.0, abs=1e-6)
    times, ids, pos, mask = online.grid()
    assert ids == (1,) and mask.sum() <= 1
    r = online.update(30.4, {1: (12.4, 0.0)})
    assert r.ids == (1,) and r.observed.tolist() == [2]


def test_seeded_replays_repeat(predictor) -> None:
    runs = []
    for seed in (3, 3, 4):
        online = OnlinePredictor(predictor, seed=seed)
        for m in range(10):
            r = online.update(m * DT, _frame(m * DT))
        runs.append(r)
    np.testing.assert_array_equal(runs[0].samples, runs[1].samples)
    assert not np.array_equal(runs[0].samples, runs[2].samples)


def test_an_empty_frame_means_nobody_is_there(predictor) -> None:
    online = OnlinePredictor(predictor, seed=0, forget_after=1.0)
    online.update(0.0, {1: (0.0, 0.0)})
    online.update(0.4, {1: (0.4, 0.0)})
    r = online.update(0.8, {})
    assert len(r) == 0 and r.skipped == () and online.live_tracks == (1,)
    online.update(1.2, {})
    r = online.update(1.6, {})
    assert online.live_tracks == () and len(r) == 0


@pytest.mark.parametrize("frame, error, match", [
    ((1.2, {1: (0.0, 0.0)}), ValueError, "not after the previous frame"),  # time going backwards
    ((1.6, {1: (0.0, 0.0)}), ValueError, "not after the previous frame"),  # the same time again
    ((float("inf"), {1: (0.0, 0.0)}), ValueError, "finite number"),
    ((2.0, {1: (np.nan, 0.0)}), ValueError, r"track 1 has NaN or inf"),
    ((2.0, {1: (0.0, 0.0), 2: (0.0, np.inf)}), ValueError, r"track 2 has NaN or inf"),
    ((2.0, {1.0: (0.0, 0.0)}), TypeError, "track ids must be int or str"),
    ((2.0, {None: (0.0, 0.0)}), TypeError, "track ids must be int or str"),
    ((2.0, {"1": (0.0, 0.0)}), TypeError, "is a str but the other ids are ints"),
    ((2.0, [(1, 0.0, 0.0)]), TypeError, "must be a mapping"),
    ((2.0, {1: (0.0, 0.0, 0.0)}), ValueError, r"must be \(x, y\)"),
    ((2.0, {1: "here"}), ValueError, "two numbers"),
    ((2.0, {1: (0.0, 0.0)}, (np.nan, 0.0)), ValueError, "robot_pose has NaN"),
    ((2.0, {1: (0.0, 0.0)}, (1.0,)), ValueError, "robot_pose"),
    ((2.0, {1: (0.0, 0.0)}, {2.5: (1.0, 1.0)}), TypeError, "robot id"),
])
def test_a_bad_frame_raises_and_changes_nothing(predictor, frame, error, match) -> None:
    def run(bad: bool):
        online = OnlinePredictor(predictor, seed=0)
        for n in range(5):
            online.update(n * DT, {1: (0.4 * n, 0.0), 2: (3.0, 0.3 * n)})
        if bad:
            with pytest.raises(error, match=match):
                online.update(*frame)
        for n in range(5, 9):
            r = online.update(n * DT, {1: (0.4 * n, 0.0), 2: (3.0, 0.3 * n)})
        return r, online.grid()

    good, good_grid = run(False)
    after_bad, bad_grid = run(True)
    np.testing.assert_array_equal(good.samples, after_bad.samples)
    for a, b in zip(good_grid[2:], bad_grid[2:]):
        np.testing.assert_array_equal(a, b)


def test_constructor_checks(predictor) -> None:
    with pytest.raises(ValueError, match="forget_after"):
        OnlinePredictor(predictor, forget_after=0)
    with pytest.raises(ValueError, match="must be a learned.Predictor"):
        OnlinePredictor("zara1")


def test_options_are_checked_before_any_frame(predictor) -> None:
    for kwargs, match in (({"samples": 0}, "samples"), ({"sampling": "beam"}, "sampling"),
                          ({"sampling": "kmeans", "n_candidates": 5}, "n_candidates")):
        with pytest.raises(ValueError, match=match):
            OnlinePredictor(predictor, **kwargs)


def test_a_backlog_fed_without_predictions_predicts_once_from_the_newest_frame(predictor) -> None:
    step_by_step, catch_up = OnlinePredictor(predictor, seed=0), OnlinePredictor(predictor, seed=0)
    for m in range(6 * 4 + 1):  # 10 Hz, through grid step 6
        step_by_step.update(m / 10, _frame(m / 10))
    for m in range(3 * 4 + 1):  # on time through step 3
        catch_up.update(m / 10, _frame(m / 10))
    at_3 = catch_up.latest
    for m in range(3 * 4 + 1, 6 * 4):  # then a backlog of 11 frames, steps 4 and 5 among them, held back
        assert catch_up.update(m / 10, _frame(m / 10), predict=False) is at_3
    r = catch_up.update(2.4, _frame(2.4))  # the newest frame, on grid step 6
    assert r is not at_3 and r.time == pytest.approx(2.4)
    np.testing.assert_array_equal(r.samples, step_by_step.latest.samples)
    assert r.ids == step_by_step.latest.ids
    # A deferred grid time is predicted by the next call that asks, even if that frame completes none.
    catch_up.update(2.5, _frame(2.5), predict=False)
    late = catch_up.update(2.6, _frame(2.6))
    assert late is r  # nothing new was completed: 2.5 and 2.6 lie between grid steps 6 and 7
    catch_up.update(2.8, _frame(2.8), predict=False)  # completes step 7, deferred
    step_by_step.update(2.5, _frame(2.5)), step_by_step.update(2.6, _frame(2.6))
    reference = step_by_step.update(2.8, _frame(2.8))
    np.testing.assert_array_equal(catch_up.update(2.9, _frame(2.9)).samples, reference.samples)


def test_each_grid_step_goes_through_the_engine_once_and_the_result_is_unchanged(predictor) -> None:
    """The step cache: a steady 2.5 Hz stream makes about one engine call per prediction instead of
    eight, and every prediction is bit-equal to the stateless `Predictor.predict` on the same grid."""
    online = OnlinePredictor(predictor, seed=0)
    calls = []
    for m in range(17):
        before = online.step_cache.misses
        r = online.update(m * DT, _frame(m * DT))
        calls.append(online.step_cache.misses - before)
        _, _, pos, mask = online.grid()
        ref = predictor.predict(pos, mask=mask, seed=r.seed, time=m * DT)  # no cache: every step computed
        np.testing.assert_array_equal(r.samples, ref.samples)
        np.testing.assert_array_equal(r.force_samples, ref.force_samples)
    # Frame 0 predicts nobody (one observation each); frame 1 computes steps 0 and 1; from then on only the
    # new step: arrivals and departures change no step already computed (they are not present there).
    assert calls == [0, 2] + [1] * 15, calls
    # Stateless, frame m would compute its min(m + 1, 8) steps with anybody present.
    assert online.step_cache.hits == sum(min(m + 1, 8) for m in range(1, 17)) - sum(calls), online.step_cache.hits
