"""SPEC 5 metrics on hand-made cases, the compiled %c against a slow NumPy twin, GT %c on the test sets,
and the evaluation driver (`learned.protocol.evaluate`, `sofgan evaluate`)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from learned import cli
from learned.protocol import data as D
from learned.protocol import evaluate as E
from learned.protocol.metrics import ade_fde, collision_pct, colliding_per_frame

# --------------------------------------------------------------------------------- mADE / mFDE
# Three pedestrians in two windows ([0, 2) and [2, 3)), T = 2 steps, k = 2 samples. Each sample is the
# ground truth plus an offset whose length is the wanted error at each step (3-4-5 vectors check the norm).
GT = np.array([[[1.0, 1.0], [2.0, 1.0]], [[0.0, 0.0], [0.0, 1.0]], [[5.0, 5.0], [6.0, 6.0]]])
SSE = np.array([[0, 2], [2, 3]])
ERRORS = np.array(  # (k, P, T) wanted Euclidean errors
    [
        [[1.0, 1.0], [3.0, 1.0], [2.0, 2.0]],  # sample 0
        [[2.0, 2.0], [0.0, 1.0], [5.0, 5.0]],  # sample 1
    ]
)


def _pred_with_errors(errors: np.ndarray) -> np.ndarray:
    direction = np.array([0.6, -0.8])  # unit length
    return GT[None] + errors[..., None] * direction


def test_scene_mode_hand_case_ade_and_fde_pick_their_own_sample() -> None:
    # Window 0: ADE sums per sample = (1 + 2), (2 + 0.5) -> best 2.5 (sample 1);
    #           FDE sums per sample = (1 + 1), (2 + 1)   -> best 2   (sample 0).
    # Window 1: ADE 2 vs 5, FDE 2 vs 5 -> sample 0.
    ade, fde = ade_fde(_pred_with_errors(ERRORS), GT, SSE, mode="scene")
    assert ade == pytest.approx((2.5 + 2.0) / 3, abs=1e-12)
    assert fde == pytest.approx((2.0 + 2.0) / 3, abs=1e-12)  # one sample for both would give 5/3


def test_agent_mode_hand_case_differs_from_scene_mode() -> None:
    # Per pedestrian: ADE min(1, 2), min(2, 0.5), min(2, 5); FDE min(1, 2), min(1, 1), min(2, 5).
    ade, fde = ade_fde(_pred_with_errors(ERRORS), GT, SSE, mode="agent")
    assert ade == pytest.approx((1.0 + 0.5 + 2.0) / 3, abs=1e-12)
    assert fde == pytest.approx((1.0 + 1.0 + 2.0) / 3, abs=1e-12)
    s_ade, _ = ade_fde(_pred_with_errors(ERRORS), GT, SSE, mode="scene")
    assert ade < s_ade


def test_single_sample_modes_agree_and_equal_plain_errors() -> None:
    pred = _pred_with_errors(ERRORS[:1])
    for mode in ("scene", "agent"):
        ade, fde = ade_fde(pred, GT, SSE, mode=mode)
        assert ade == pytest.approx(np.mean(ERRORS[0]), abs=1e-12)
        assert fde == pytest.approx(np.mean(ERRORS[0, :, -1]), abs=1e-12)


def test_ade_fde_input_errors() -> None:
    pred = _pred_with_errors(ERRORS)
    with pytest.raises(ValueError, match="mode"):
        ade_fde(pred, GT, SSE, mode="best")
    with pytest.raises(ValueError, match="contiguous"):
        ade_fde(pred, GT, np.array([[0, 1], [2, 3]]))
    with pytest.raises(ValueError, match="row 1 is empty"):
        ade_fde(pred, GT, np.array([[0, 3], [3, 3]]))
    with pytest.raises(ValueError, match="gt has shape"):
        ade_fde(pred, GT[:, :1], SSE)
    bad = pred.copy()
    bad[1, 2, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or inf for pedestrian 2"):
        ade_fde(bad, GT, SSE)


# ---------------------------------------------------------------------------------------- %c
def _collision_case() -> tuple[np.ndarray, np.ndarray]:
    """Window A (3 pedestrians) and window B (1 pedestrian), T = 2, k = 2."""
    pred = np.zeros((2, 4, 2, 2))
    # sample 0, t=0: peds 0 and 1 0.05 m apart, ped 2 far; t=1: all 1 m apart.
    pred[0, :3, 0] = [[0.0, 0.0], [0.05, 0.0], [3.0, 0.0]]
    pred[0, :3, 1] = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    # sample 1, t=0: exactly 0.1 m apart (not a collision: strictly closer is required);
    #           t=1: a chain 0.06 m + 0.06 m: everybody is within 0.1 m of somebody.
    pred[1, :3, 0] = [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]]
    pred[1, :3, 1] = [[0.0, 0.0], [0.06, 0.0], [0.12, 0.0]]
    # Window B's pedestrian sits on top of window A's ped 0: different windows never collide.
    pred[:, 3] = pred[:, 0]
    return pred, np.array([[0, 3], [3, 4]])


def test_collision_hand_case() -> None:
    pred, sse = _collision_case()
    counts = colliding_per_frame(pred, sse)
    assert counts.tolist() == [[[2, 0], [0, 0]], [[0, 3], [0, 0]]]
    # Sample 0: (100·2/3 + 0 + 0 + 0) / 4; sample 1: (0 + 100·3/3 + 0 + 0) / 4; then the mean.
    expected = ((200 / 3) / 4 + 100 / 4) / 2
    assert collision_pct(pred, sse) == pytest.approx(expected, abs=1e-12)
    # A larger threshold turns sample 1, t=0 into a full collision and window A into 3 colliders.
    assert colliding_per_frame(pred, sse, threshold=0.15)[1, 0, 0] == 3


def _naive_counts(pred: np.ndarray, sse: np.ndarray, threshold: float) -> np.ndarray:
    k, _, t, _ = pred.shape
    out = np.zeros((k, len(sse), t), dtype=np.int64)
    for j in range(k):
        for w, (a, b) in enumerate(sse):
            x = pred[j, a:b]  # (n, T, 2)
            d = np.linalg.norm(x[:, None] - x[None], axis=-1)  # (n, n, T)
            d[np.arange(b - a), np.arange(b - a)] = np.inf
            out[j, w] = (d < threshold).any(axis=1).sum(axis=0)
    return out


def test_collision_kernel_matches_naive_numpy_on_random_scenes() -> None:
    rng = np.random.default_rng(7)
    sizes = rng.integers(1, 9, size=40)
    ends = np.cumsum(sizes)
    sse = np.column_stack([ends - sizes, ends])
    pred = rng.uniform(0.0, 0.6, size=(3, ends[-1], 5, 2))  # dense: many close pairs
    for threshold in (0.05, 0.1, 0.3):
        assert np.array_equal(colliding_per_frame(pred, sse, threshold), _naive_counts(pred, sse, threshold))


@pytest.mark.parametrize(
    "scene, expected", [("eth", 0.0), ("hotel", 0.0), ("zara1", 0.0), ("zara2", 0.0), ("univ", 0.012)]
)
def test_ground_truth_collision_pct_matches_spec(scene: str, expected: float) -> None:
    w = D.load_split(scene, "test", min_peds=1)
    assert round(collision_pct(w.pred[None], w.seq_start_end), 3) == expected


# -------------------------------------------------------------------------------- evaluation
def test_evaluate_json_shape_and_counts() -> None:
    out = E.evaluate(E.ground_truth_forecast, samples=20, scenes=("eth", "hotel"), progress=False, name="gt")
    assert out["model"] == "gt" and out["samples"] == 1 and out["min_peds"] == 1
    assert list(out["results"]) == ["eth", "hotel", "avg"]
    eth, hotel, avg = (out["results"][k] for k in ("eth", "hotel", "avg"))
    assert (eth["num_pedestrians"], eth["num_windows"]) == (364, 253)
    assert (hotel["num_pedestrians"], hotel["num_windows"]) == (1197, 445)
    for r in (eth, hotel, avg):
        assert set(r) == {"scene_mode", "agent_mode", "collision_pct", "crossing_pct", "num_pedestrians",
                          "num_windows"}
        assert r["crossing_pct"] == {"predicted": 0.0, "true": 0.0}  # the true paths, on the scene maps
        assert r["scene_mode"] == {"ade": 0.0, "fde": 0.0} and r["agent_mode"] == {"ade": 0.0, "fde": 0.0}
    assert avg["num_pedestrians"] == 364 + 1197
    json.dumps(out)  # plain Python types only


def test_evaluate_average_is_plain_mean_and_seeding_is_per_scene() -> None:
    a = E.evaluate(E.cvm_s_forecast, samples=5, scenes=("eth", "zara1"), seed=3, progress=False)
    b = E.evaluate(E.cvm_s_forecast, samples=5, scenes=("zara1",), seed=3, progress=False)
    assert a["samples"] == 5
    assert a["results"]["zara1"] == b["results"]["zara1"]  # independent of the other scenes
    r = a["results"]
    assert r["avg"]["scene_mode"]["ade"] == pytest.approx(
        (r["eth"]["scene_mode"]["ade"] + r["zara1"]["scene_mode"]["ade"]) / 2, abs=1e-15
    )
    c = E.evaluate(E.cvm_s_forecast, samples=5, scenes=("zara1",), seed=4, progress=False)
    assert c["results"]["zara1"]["scene_mode"] != b["results"]["zara1"]["scene_mode"]


def test_evaluate_min_peds_two_uses_social_gan_counts() -> None:
    out = E.evaluate(E.cvm_forecast, scenes=("eth",), min_peds=2, progress=False)
    assert out["results"]["eth"]["num_pedestrians"] == 181 and out["results"]["eth"]["num_windows"] == 70


def test_a_forecast_function_plugs_in() -> None:
    def shifted_gt(windows: D.Windows, samples: int, rng: np.random.Generator) -> np.ndarray:
        return np.asarray(windows.pred)[None] + np.array([0.3, 0.4])  # 0.5 m off everywhere

    result = E.evaluate(shifted_gt, scenes=("hotel",), progress=False)
    out = result["results"]["hotel"]
    assert out["scene_mode"]["ade"] == pytest.approx(0.5) and out["agent_mode"]["fde"] == pytest.approx(0.5)
    assert result["model"] == "shifted_gt"  # the function's name unless one is given
    with pytest.raises(ValueError, match="returned shape"):
        E.evaluate(lambda w, k, rng: np.zeros((1, 3, 2)), scenes=("hotel",), progress=False)
    with pytest.raises(ValueError, match="forecast must be a function"):
        E.evaluate("nope", progress=False)  # type: ignore[arg-type]


def test_format_tables_layout() -> None:
    res = {
        "model": "cvm-s",
        "samples": 20,
        "min_peds": 1,
        "results": {
            s: {"scene_mode": {"ade": 0.125, "fde": 1.0}, "agent_mode": {"ade": 0.5, "fde": 0.75},
                "collision_pct": 2.4425, "num_pedestrians": 1, "num_windows": 1}
            for s in (*D.SCENES, "avg")
        },
    }
    text = E.format_tables([res, {**res, "model": "gt", "samples": 1}])
    assert text.count("| model | ETH | HOTEL | ZARA1 | ZARA2 | UNIV | AVG |") == 3
    assert "| CVM-S-20 | " + " | ".join(["0.12/1.00"] * 6) + " |" in text
    assert "| CVM-S-20 | " + " | ".join(["0.50/0.75"] * 6) + " |" in text
    assert "| GT | " + " | ".join(["2.442"] * 6) + " |" in text
    assert text.index("scene mode") < text.index("agent mode") < text.index("%c")


def test_cli_evaluate_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "gt.json"
    rc = cli.main(["evaluate", "--model", "gt", "--scenes", "eth", "univ", "--no-progress", "--json", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "| GT | 0.000 | 0.012 | 0.006 |" in printed  # avg of 0 and 0.0125
    saved = json.loads(out.read_text())
    assert list(saved["results"]) == ["eth", "univ", "avg"]
    assert saved["results"]["univ"]["num_pedestrians"] == 24334
    assert cli.main(["evaluate", "--model", "nope", "--scenes", "eth", "--no-progress"]) == 2
    assert "unknown model 'nope'" in capsys.readouterr().err


def test_crossing_pct_counts_paths_through_obstacles_not_along_them() -> None:
    from shapely.geometry import LineString, box

    from learned.protocol.metrics import crossing_pct

    start = np.zeros((3, 2))
    t = np.linspace(0.5, 6.0, 12)[:, None]
    paths = np.stack([np.hstack([t, 0 * t]),            # through the box
                      np.hstack([t, 0 * t + 2.0]),      # along its top edge: no crossing
                      np.hstack([0 * t, -t])])          # away from it, through the wall below
    box_ = box(2.0, -1.0, 3.0, 2.0)
    wall = LineString([(-1.0, -3.0), (1.0, -3.0)])
    assert crossing_pct(paths, start, [box_]) == pytest.approx(100 / 3)
    assert crossing_pct(paths, start, [box_, wall]) == pytest.approx(200 / 3)
    start[1] = (0.0, 2.0)  # the second path now runs on the edge from its start
    assert crossing_pct(paths[None], start, [box_]) == pytest.approx(100 / 3)
    closed = LineString(box_.exterior.coords)  # a closed wall outlines a solid (HOTEL's bench)
    assert crossing_pct(paths, start, [closed]) == pytest.approx(100 / 3)
    assert crossing_pct(paths, start, []) == 0.0
    with pytest.raises(ValueError, match="start has shape"):
        crossing_pct(paths, np.zeros((2, 2)), [box_])
