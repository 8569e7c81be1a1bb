"""`sofgan evaluate --save-trajectories` (the Joint-Metrics-Matter layout, read back and scored again), and
the sampling options of the evaluation: k-means modes, oracle goals, the constant-acceleration goal path."""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.cli import main
from learned.protocol.data import load_split
from learned.protocol.formats import read_jmm, write_jmm
from learned.protocol.metrics import ade_fde
from learned.model.networks import CVAEConfig, Generator, GeneratorConfig, goal_path_baseline
from learned.model.sampling import sample
from learned.model.options import SamplingOptions
from tests.learned_fixtures import synthetic_set

SMALL_G = GeneratorConfig(embedding_dim=16, encoder_hidden=32, decoder_hidden=48, noise_dim=8,
                          cvae=CVAEConfig(decoder_dims=(64, 32, 64), frame="heading"), goal_path="pinned")


def _rescore(folder: Path, scene: str) -> tuple[dict, int]:
    """Scene- and agent-mode mADE/mFDE recomputed from the exported files alone (an outside evaluator)."""
    wins = read_jmm(folder, scene)
    preds, gts, sizes = [], [], []
    for w in wins.values():
        preds.append(w.samples)
        gts.append(w.gt)
        sizes.append(len(w.ids))
    pred, gt = np.concatenate(preds, axis=1), np.concatenate(gts)
    ends = np.cumsum(sizes)
    sse = np.column_stack([ends - np.asarray(sizes), ends])
    out = {}
    for mode in ("scene", "agent"):
        err = np.linalg.norm(pred - gt[None], axis=-1)  # [k, P, L]
        ade, fde = err.mean(-1), err[..., -1]
        if mode == "agent":
            out[mode] = (ade.min(0).mean(), fde.min(0).mean())
        else:
            a = sum(ade[:, s:e].sum(1).min() for s, e in sse) / len(gt)
            f = sum(fde[:, s:e].sum(1).min() for s, e in sse) / len(gt)
            out[mode] = (a, f)
    return out, len(wins)


def test_saved_trajectories_read_back_give_the_json_numbers(tmp_path: Path) -> None:
    out = tmp_path / "jmm"
    js = tmp_path / "r.json"
    assert main(["evaluate", "--model", "cvm-s", "--scenes", "zara1", "--samples", "4", "--no-progress", "--json", str(js),
                 "--save-trajectories", str(out)]) == 0
    result = json.loads(js.read_text())["results"]["zara1"]
    scores, n_windows = _rescore(out, "zara1")
    assert n_windows == result["num_windows"]
    for mode in ("scene", "agent"):
        assert scores[mode][0] == pytest.approx(result[f"{mode}_mode"]["ade"], abs=2e-6)
        assert scores[mode][1] == pytest.approx(result[f"{mode}_mode"]["fde"], abs=2e-6)
    # the layout: <scene>/<file stem>/<last observed frame id>/{obs, gt, sample_000..019}.txt
    w = load_split("zara1", "test")
    stem = Path(w.files[w.source[0]]).stem
    first = out / "zara1" / stem / str(int(w.frames[0, 7]))
    assert sorted(p.name for p in first.iterdir()) == ["gt.txt", "obs.txt"] + [f"sample_{j:03d}.txt" for j in range(4)]
    rows = np.loadtxt(first / "obs.txt")
    a, b = w.seq_start_end[0]
    assert rows.shape == (8 * (b - a), 4)
    assert set(rows[:, 0].astype(int)) == set(w.frames[0, :8].tolist())
    assert set(rows[:, 1].astype(int)) == set(w.ped_ids[a:b].tolist())
    np.testing.assert_allclose(read_jmm(out, "zara1")[(stem, int(w.frames[0, 7]))].obs, w.traj[a:b, :8], atol=1e-6)


def test_write_jmm_rejects_a_wrong_shape(tmp_path: Path) -> None:
    w = load_split("zara1", "test")
    with pytest.raises(ValueError, match="pred has shape"):
        write_jmm(tmp_path, "zara1", w, np.zeros((2, w.num_peds, 11, 2)))


@pytest.fixture(scope="module")
def pinned_model() -> Generator:
    torch.manual_seed(0)
    G = Generator(**asdict(SMALL_G)).eval()
    with torch.no_grad():
        for p in G.parameters():
            p.add_(torch.randn(p.shape) * 0.05)
    return G


def test_goal_oracles_and_the_baseline_path(pinned_model: Generator) -> None:
    data = synthetic_set([2, 3, 1, 4], seed=2)
    gt = data.tensors["future"].double().numpy()
    sse = data.seq_start_end
    gen = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    truth = sample(pinned_model, data, SamplingOptions(5, "direct", goal_source="truth"), generator=gen())
    end = (data.tensors["g_r_GT"] - data.tensors["X_r"][:, -1]).double().numpy()
    np.testing.assert_allclose(truth.traj[:, :, -1], np.broadcast_to(end, truth.traj[:, :, -1].shape), atol=1e-5)
    assert ade_fde(truth.traj, gt, sse, mode="agent")[1] < 1e-5  # true goal: FDE zero
    base = sample(pinned_model, data, SamplingOptions(5, "kmeans", n_candidates=50, path="baseline"),
                  generator=gen(), rng=np.random.default_rng(0))
    b = data.peds(0, data.num_peds)
    goals = torch.from_numpy(base.traj[:, :, -1]).float() + b.X_r[None, :, -1]
    ref, _ = goal_path_baseline(b.X_rel[:, -1], goals - b.X_r[None, :, -1], 12)
    np.testing.assert_allclose(base.traj, ref.double().numpy(), atol=1e-5)
    np.testing.assert_array_equal(base.traj, base.ftraj)
    post = sample(pinned_model, data, SamplingOptions(5, "direct", goal_source="posterior"), generator=gen())
    assert np.isfinite(post.traj).all() and not np.allclose(post.traj, truth.traj)
    for mode in ("pedestrian", "joint", "matched"):
        s = sample(pinned_model, data, SamplingOptions(5, "kmeans", n_candidates=50, kmeans_mode=mode),
                   generator=gen(), rng=np.random.default_rng(0))
        assert s.traj.shape == (5, data.num_peds, 12, 2) and np.isfinite(s.traj).all()
    with pytest.raises(ValueError, match="kmeans_mode"):
        sample(pinned_model, data, SamplingOptions(5, "kmeans", kmeans_mode="window"))
    with pytest.raises(ValueError, match="goal_source"):
        sample(pinned_model, data, SamplingOptions(5, "direct", goal_source="future"))
