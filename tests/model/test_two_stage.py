"""The two-stage recipe: the heading-frame goal CVAE (learned.model.networks, learned.model.goals), the pinned
goal path, the stage-1 fit, the separate-stage training (learned.model.train), matched k-means
(learned.model.sampling)."""
from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.model.checkpoint import load_generator
from learned.model.goals import GoalTrainConfig, fit_goal_module, goal_diagnostics
from learned.model.networks import CVAEConfig, GeneratorConfig, Generator, GoalCVAE, goal_path_baseline
from learned.model.sampling import cluster, cluster_matched, sample
from learned.model.train import train
from learned.model.train_config import TrainConfig, two_stage_config
from learned.model.options import SamplingOptions
from tests.learned_fixtures import synthetic_set
from tests.network_reference import decode_reference

SMALL_CVAE = CVAEConfig(decoder_dims=(64, 32, 64), frame="heading")
SMALL_G = GeneratorConfig(embedding_dim=16, encoder_hidden=32, decoder_hidden=48, noise_dim=8, cvae=SMALL_CVAE,
                          goal_path="pinned")


def _rot(theta: float) -> torch.Tensor:
    c, s = math.cos(theta), math.sin(theta)
    return torch.tensor([[c, -s], [s, c]], dtype=torch.float64)


def test_constant_acceleration_baseline_ends_on_the_goal_with_one_constant_force() -> None:
    g = torch.Generator().manual_seed(0)
    v0 = torch.randn(5, 2, generator=g, dtype=torch.float64) * 0.4
    goal = torch.randn(3, 5, 2, generator=g, dtype=torch.float64) * 4
    path, w = goal_path_baseline(v0, goal, 12)
    torch.testing.assert_close(path[:, :, -1], goal, rtol=0, atol=1e-12)
    rel = torch.diff(path, dim=2, prepend=torch.zeros_like(path[:, :, :1]))
    torch.testing.assert_close(rel[:, :, 0] - v0, torch.diff(rel, dim=2)[:, :, 0])  # x_1 = v0 + a
    acc = torch.diff(rel, dim=2)  # the same force at every step
    torch.testing.assert_close(acc, acc[:, :, :1].expand_as(acc), rtol=0, atol=1e-12)
    assert w.shape == (12, 1) and float(w[-1]) == 1.0


def test_pinned_generator_starts_on_the_baseline_and_always_ends_on_its_goal() -> None:
    data = synthetic_set([2, 3, 1], seed=3)
    b = data.select_windows(np.arange(3))
    torch.manual_seed(0)
    G = Generator(**asdict(SMALL_G)).eval()
    gen = torch.Generator().manual_seed(1)
    goals = b.g_r_GT.unsqueeze(0) + torch.randn(4, b.num_peds, 2, generator=gen)
    noise = G.noise(4, b.num_peds, gen, b.X_rel)
    with torch.no_grad():
        out = G.run(b, goals, noise)
        base, _ = goal_path_baseline(b.X_rel[:, -1], goals - b.X_r[None, :, -1], 12)
        torch.testing.assert_close(out.traj, base)  # untrained: zero heads, the baseline exactly
        torch.testing.assert_close(out.ftraj, base)
        for p in G.parameters():  # any weights: both trajectories still end on the goal
            p.add_(torch.randn(p.shape, generator=gen) * 0.3)
        out = G.run(b, goals, noise)
        shifted = G.run(b, goals + torch.tensor([3.0, 0.0]), noise)
    end = goals - b.X_r[None, :, -1]
    assert (out.traj[:, :, 0] - base[:, :, 0]).abs().max() > 1e-3  # the correction does something
    torch.testing.assert_close(out.traj[:, :, -1], end, rtol=0, atol=1e-5)
    torch.testing.assert_close(out.ftraj[:, :, -1], end, rtol=0, atol=1e-5)
    shift = (shifted.traj[:, :, -1] - out.traj[:, :, -1]).norm(dim=-1)
    torch.testing.assert_close(shift, torch.full_like(shift, 3.0), rtol=0, atol=1e-5)
    torch.testing.assert_close(out.rel.cumsum(2), out.traj)  # rel are the path's displacements
    # decode_reference (step by step) is the same function
    with torch.no_grad():
        ref = decode_reference(G, b, G.encode(b, goals), noise, goals)
    torch.testing.assert_close(ref.traj, out.traj, rtol=1e-4, atol=1e-5)


def test_pinned_needs_cvae_goals() -> None:
    with pytest.raises(ValueError, match="pinned"):
        GeneratorConfig(goal_input="force", goal_path="pinned")
    with pytest.raises(ValueError, match="frame"):
        CVAEConfig(frame="world")


def test_heading_frame_goal_module_is_rotation_equivariant_and_its_target_invertible() -> None:
    data = synthetic_set([3, 2], seed=4)
    b = data.select_windows(np.arange(2))
    torch.manual_seed(0)
    cvae = GoalCVAE(**asdict(SMALL_CVAE)).double().eval()
    X_r, g = b.X_r.double(), b.g_r_GT.double()
    R = _rot(0.9)
    obs, obs_rot = cvae.observation(X_r), cvae.observation(X_r @ R.T)
    torch.testing.assert_close(obs, obs_rot)  # the heading frame does not see the rotation
    target = cvae.goal_target(X_r, g)
    torch.testing.assert_close(cvae.goal_from_output(X_r, target[None])[0], g)
    z = torch.randn(5, X_r.shape[0], SMALL_CVAE.latent_dim, dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(cvae.decode(X_r @ R.T, z), cvae.decode(X_r, z) @ R.T)
    # the constant-velocity end point is target (0, 0)
    v = X_r[:, -1] - X_r[:, -2]
    torch.testing.assert_close(cvae.goal_target(X_r, X_r[:, -1] + 12 * v), torch.zeros_like(g), rtol=0, atol=1e-12)
    # a track that never moved gets the +x frame, no NaN
    still = torch.zeros(1, 8, 2, dtype=torch.float64)
    assert torch.isfinite(cvae.observation(still)).all()
    torch.testing.assert_close(cvae.goal_target(still, torch.tensor([[1.0, 2.0]], dtype=torch.float64)),
                               torch.tensor([[1.0, 2.0]], dtype=torch.float64))


def test_first_frame_is_the_papers_flattened_track() -> None:
    data = synthetic_set([2], seed=1)
    b = data.select_windows(np.arange(1))
    cvae = GoalCVAE(**asdict(CVAEConfig(decoder_dims=(16,)))).eval()
    torch.testing.assert_close(cvae.observation(b.X_r), b.X_r.flatten(1))
    torch.testing.assert_close(cvae.goal_target(b.X_r, b.g_r_GT), b.g_r_GT)


def test_stage_one_learns_goals_better_than_constant_velocity() -> None:
    # Tracks that turn: the constant-velocity end point misses by metres, a goal model can learn the turn.
    torch.set_num_threads(1)
    train_set = synthetic_set([1, 2, 3, 2] * 30, seed=0, turn=0.08)
    val_set = synthetic_set([2, 1, 3] * 10, seed=7, turn=0.08)
    torch.manual_seed(0)
    cvae = GoalCVAE(**asdict(SMALL_CVAE))
    cfg = GoalTrainConfig(epochs=25, patience=0, batch_size=64, scales=(0.5, 1.0), scale_peds=60, n_candidates=100)
    fit = fit_goal_module(cvae, train_set, val_set, cfg, progress=False)
    d = fit.diagnostics
    assert d["fde_direct_agent"] < 0.5 * d["cv_end"], d
    assert d["fde_kmeans_agent"] < d["cv_end"] and d["fde_kmeans_scene"] >= d["fde_kmeans_agent"] - 1e-12
    assert d["kl"] > 0.5  # the posterior carries information (no collapse)
    assert cvae.config.test_variance == pytest.approx(fit.scale ** 2) and fit.scale in (0.5, 1.0)
    assert fit.history[-1]["recon"] < 0.5 * fit.history[0]["recon"]
    again = goal_diagnostics(cvae, val_set, scale=fit.scale, kmeans_candidates=100, max_peds=60)
    assert again == d  # diagnostics are deterministic for a seed


def test_matched_kmeans_keeps_each_pedestrians_centres_and_follows_the_joint_order() -> None:
    rng = np.random.default_rng(0)
    N, n = 300, 5
    z = rng.normal(size=(N, 1, 2))  # one shared latent per draw: pedestrians of a window move together
    cand = z * np.array([1.0, 0.5]) + rng.normal(size=(N, n, 2)) * 0.05 + np.arange(n)[None, :, None]
    window_of = np.array([0, 0, 0, 1, 1])
    own = cluster(cand, 6, np.random.default_rng(1))
    matched = cluster_matched(cand, 6, np.random.default_rng(1), window_of)
    for p in range(n):  # the same set of centres per pedestrian
        a = own[:, p][np.lexsort(own[:, p].T)]
        b = matched[:, p][np.lexsort(matched[:, p].T)]
        np.testing.assert_allclose(a, b)
    # the numbering is the assignment to the joint centres of least total squared distance (brute force)
    rng = np.random.default_rng(1)
    own_again, joint = cluster(cand, 6, rng), cluster(cand, 6, rng, window_of)
    np.testing.assert_array_equal(own_again, own)
    for p in (0, 4):
        cost = lambda order: ((own[list(order), p] - joint[:, p]) ** 2).sum()  # noqa: E731
        best = min(itertools.permutations(range(6)), key=cost)
        np.testing.assert_allclose(matched[:, p], own[list(best), p])
    # centre j of a window's pedestrians now comes from the same latents: their offsets agree far better
    def disagreement(c: np.ndarray) -> float:
        off = c - c.mean(0, keepdims=True)
        return float(np.abs(off[:, 0] - off[:, 1]).mean() + np.abs(off[:, 3] - off[:, 4]).mean())

    assert disagreement(matched) < 0.5 * disagreement(own), (disagreement(matched), disagreement(own))


def test_separate_stages_train_write_reuse_and_resume(tmp_path: Path) -> None:
    train_set, val_set = synthetic_set([1, 2, 3, 4, 2, 1, 5] * 3, seed=0), synthetic_set([2, 3, 1] * 2, seed=5)
    config = replace(two_stage_config(), epochs=2, batch_size=16, samples=8, val_samples=5, generator=SMALL_G,
                     discriminator={"mlp_dims": [32], "embedding_dim": 16, "hidden": 16},
                     goal_train=GoalTrainConfig(epochs=3, batch_size=16, scales=(0.5, 1.0), scale_peds=20,
                                                n_candidates=40))
    a = train("syn", config, tmp_path / "a", data=(train_set, val_set), progress=False)
    assert [r["epoch"] for r in a.history] == [0, 1, 2]  # epoch 0: the untrained constant-acceleration path
    for name in ("goal_stage.safetensors", "goal_stage.json", "goal_log.csv", "generator.safetensors"):
        assert (tmp_path / "a" / name).is_file(), name
    report = json.loads((tmp_path / "a" / "goal_stage.json").read_text())
    G = load_generator(tmp_path / "a")
    assert G.config.cvae.test_variance == pytest.approx(report["scale"] ** 2)
    assert G.metadata["goal_stage"]["scale"] == report["scale"]
    # the kept generator's samples end on its goals, which come from the frozen stage-1 module
    s = sample(G, val_set, SamplingOptions(4, "direct"), generator=torch.Generator().manual_seed(0))
    assert np.isfinite(s.traj).all()
    # stage 1 is reused, not retrained, by a second run in the same folder; an interrupted run resumes exactly
    b1 = train("syn", config, tmp_path / "b", data=(train_set, val_set), progress=False, max_steps=3)
    assert b1.interrupted
    b = train("syn", config, tmp_path / "b", data=(train_set, val_set), progress=False, resume=True)
    assert [r["val_ade"] for r in b.history] == [r["val_ade"] for r in a.history]
    ga, gb = load_generator(tmp_path / "a"), load_generator(tmp_path / "b")
    for (ka, va), (kb, vb) in zip(ga.state_dict().items(), gb.state_dict().items()):
        assert ka == kb and torch.equal(va, vb), ka
    goal_only = train("syn", config, tmp_path / "c", data=(train_set, val_set), progress=False, stage="goal")
    assert goal_only.history == [] and (tmp_path / "c" / "goal_stage.json").is_file()
    with pytest.raises(ValueError, match="needs stage 1"):
        train("syn", config, tmp_path / "e", data=(train_set, val_set), progress=False, stage="generator")
    gen_only = train("syn", config, tmp_path / "c", data=(train_set, val_set), progress=False, stage="generator")
    assert [r["epoch"] for r in gen_only.history] == [0, 1, 2]
    with pytest.raises(ValueError, match="stage="):
        train("syn", replace(config, goal_stage="joint"), tmp_path / "d", data=(train_set, val_set),
              progress=False, stage="goal")


def test_the_paper_configuration_stays_available() -> None:
    from learned.model.train_config import variant_config

    paper = variant_config("paper")
    assert paper == TrainConfig() and paper.goal_stage == "joint" and paper.generator.goal_path == "free"
    assert paper.generator.cvae.frame == "first" and paper.generator.cvae.test_variance == 3.0
    ours = variant_config("sofgan")
    assert ours.goal_stage == "separate" and ours.generator.goal_path == "pinned"
