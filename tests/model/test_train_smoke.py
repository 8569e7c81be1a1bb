"""Training (learned/model/train.py): the two-pass best-of-k gradient, a tiny overfit, files, exact resume, CLI."""
from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.cli import main
from learned.model import losses
from learned.model.checkpoint import load_generator
from learned.model.networks import CVAEConfig, GeneratorConfig
from learned.model.generator_stage import _errors, _pick, build_nets, train_step
from learned.model.train import train
from learned.model.train_config import TrainConfig, config_from_json, variant_config
from tests.learned_fixtures import synthetic_set

SMALL_G = GeneratorConfig(embedding_dim=16, encoder_hidden=32, decoder_hidden=48, noise_dim=8,
                          cvae=CVAEConfig(decoder_dims=(64, 32, 64)))
SMALL = TrainConfig(batch_size=16, samples=8, val_samples=5, generator=SMALL_G,
                    discriminator={"mlp_dims": [32], "embedding_dim": 16, "hidden": 16})


def test_two_pass_variety_gradient_equals_the_full_best_of_k_gradient() -> None:
    # train_step finds the best sample without autograd and back-propagates through the winners only;
    # that must be the gradient of the best-of-k loss over all k samples, CVAE goals included.
    nets = build_nets(replace(SMALL, samples=20), seed=1)
    G = nets.G.double()
    data = synthetic_set([3, 1, 4, 2], seed=2)
    b = data.select_windows(np.arange(4))
    b = b.replace(**{f: getattr(b, f).double() for f in ("X_rel", "f_goal", "R_p", "F_total_obs", "X_r",
                                                         "velocity", "desired_speed", "g_r_GT", "future")})
    k, P = 20, b.num_peds
    goals = (torch.randn(k, P, 2, dtype=torch.float64) * 3).requires_grad_(True)
    noise = torch.randn(k, P, G.config.noise_dim, dtype=torch.float64)
    params = [*G.parameters(), goals]
    full = losses.variety_loss(_errors(G.run(b, goals, noise), b.future, 1.0), b.window_of, b.num_windows)
    g_full = torch.autograd.grad(full, params, allow_unused=True)
    with torch.no_grad():
        idx = losses.best_of_k(_errors(G.run(b, goals, noise), b.future, 1.0), b.window_of, b.num_windows)
    pair = G.run(b, _pick(goals, idx)[None], _pick(noise, idx)[None])
    two = losses.reduce_over_windows(_errors(pair, b.future, 1.0)[0], b.window_of, b.num_windows)
    g_two = torch.autograd.grad(two, params, allow_unused=True)
    assert two.item() == pytest.approx(full.item(), rel=1e-12)
    for a, c in zip(g_full, g_two):
        if a is not None:
            torch.testing.assert_close(a, c, rtol=1e-9, atol=1e-12)
    assert int((g_two[-1].abs().sum(-1) > 0).sum()) == P  # exactly one goal per pedestrian gets a gradient


def test_tiny_overfit() -> None:
    torch.set_num_threads(2)
    data = synthetic_set([2, 3, 1], seed=0)
    config = replace(SMALL, samples=20, rotate=False, mirror=False, lr_g=3e-3, lr_d=1e-3)
    nets = build_nets(config, seed=0)
    gen = torch.Generator().manual_seed(0)
    batch = data.select_windows(np.arange(3))
    history = [train_step(nets, batch, config, gen) for _ in range(250)]
    # best-of-20 ADE of the SoFGAN and the fSoFGAN trajectories (m, tracks of about 8 m)
    first = history[0]["best_ade"], history[0]["best_fade"]
    last = [np.mean([h[key] for h in history[-10:]]) for key in ("best_ade", "best_fade")]
    assert max(last) < 0.2 and all(b < 0.3 * a for a, b in zip(first, last)), (first, last)
    assert history[-1]["goal"] < 0.2 * history[0]["goal"]  # the CVAE learns the goals too
    assert all(np.isfinite(list(h.values())).all() for h in history)


def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_train_writes_its_files_and_resumes_exactly(tmp_path: Path) -> None:
    train_set, val_set = synthetic_set([1, 2, 3, 4, 2, 1, 5] * 3, seed=0), synthetic_set([2, 3, 1] * 2, seed=5)
    config = replace(SMALL, epochs=2)
    a = train("syn", config, tmp_path / "a", data=(train_set, val_set), progress=False)
    assert not a.interrupted and a.epochs_done == 2 and len(a.history) == 2
    for name in ("generator.safetensors", "generator.json", "state.safetensors", "log.csv", "curves.png"):
        assert (tmp_path / "a" / name).is_file(), name
    rows = _read_csv(tmp_path / "a" / "log.csv")
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert {"d_loss", "g_adv", "g_variety", "kl", "goal", "val_ade", "val_fde", "val_fade"} <= set(rows[0])
    assert (tmp_path / "a" / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    best = load_generator(tmp_path / "a")
    assert best.metadata["epoch"] == a.best_epoch
    assert best.metadata["validation"]["val_ade"] == pytest.approx(a.best_val_ade)
    assert a.best_val_ade == min(float(r["val_ade"]) for r in rows)

    # interrupted in the middle of epoch 2 (steps per epoch: 4), then resumed with the saved config
    b1 = train("syn", config, tmp_path / "b", data=(train_set, val_set), progress=False, max_steps=6)
    assert b1.interrupted and b1.epochs_done == 1
    b2 = train("syn", None, tmp_path / "b", resume=True, data=(train_set, val_set), progress=False)
    assert not b2.interrupted and b2.epochs_done == 2
    wa, wb = load_generator(tmp_path / "a").state_dict(), load_generator(tmp_path / "b").state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    ra, rb = _read_csv(tmp_path / "a" / "log.csv"), _read_csv(tmp_path / "b" / "log.csv")
    assert list(ra[0]) == list(rb[0])  # same columns, same order
    for x, y in zip(ra, rb):
        assert {k: v for k, v in x.items() if "seconds" not in k} == {k: v for k, v in y.items() if "seconds" not in k}

    # more epochs may be added on resume; anything else changed is refused
    with pytest.raises(ValueError, match="another config"):
        train("syn", replace(config, lr_g=1e-3), tmp_path / "b", resume=True, data=(train_set, val_set),
              progress=False)
    with pytest.raises(ValueError, match="exists: resume it"):
        train("syn", config, tmp_path / "b", data=(train_set, val_set), progress=False)
    with pytest.raises(ValueError, match="nothing to resume"):
        train("syn", config, tmp_path / "c", resume=True, data=(train_set, val_set), progress=False)


def test_variants_and_json_configs() -> None:
    assert variant_config("paper") == TrainConfig()
    assert variant_config("sofgan").goal_stage == "separate"
    wo1 = variant_config("wo1")
    assert wo1.generator.goal_input == "force" and wo1.rotate and wo1.mirror
    wo2 = variant_config("wo2")
    assert wo2.generator.goal_input == "force" and not (wo2.rotate or wo2.mirror)
    nf = variant_config("noforce")
    assert not nf.generator.use_bins and not nf.generator.use_total_force
    assert replace(nf, generator=replace(nf.generator, use_bins=True, use_total_force=True)) == variant_config("sofgan")
    c = config_from_json('{"epochs": 3, "generator": {"goal_encoding": "force", "cvae": {"test_variance": 2}}}')
    assert c.epochs == 3 and c.generator.goal_encoding == "force" and c.generator.cvae.test_variance == 2
    assert c.generator.cvae.decoder_dims == variant_config("sofgan").generator.cvae.decoder_dims  # untouched fields keep their defaults
    assert TrainConfig(**json.loads(json.dumps(__import__("dataclasses").asdict(c)))) == c
    with pytest.raises(ValueError, match="unknown"):
        config_from_json('{"epoch": 3}')
    with pytest.raises(ValueError, match="unknown"):
        config_from_json('{"generator": {"hidden": 3}}')
    with pytest.raises(ValueError, match="variant"):
        variant_config("full")


def test_cli_errors_are_exit_code_2(tmp_path: Path, capsys) -> None:
    assert main(["train", "--scene", "nowhere", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "sofgan train: error" in capsys.readouterr().err
    assert main(["evaluate", "--model", "sofgan", "--weights", str(tmp_path / "none"), "--scenes", "eth",
                 "--no-progress"]) == 2
    assert "no SoFGAN weights" in capsys.readouterr().err


def test_truth_goals_reach_the_generator_and_not_through_the_cvae() -> None:
    # generator_goals="truth": the generator reads g_r_GT, so moving the true goal moves its gradient; the
    # variety loss then sends no gradient into θ_d (only the KL and goal terms train the CVAE).
    data = synthetic_set([3, 2], seed=3)
    batch = data.select_windows(np.arange(2))
    grads = {}
    for mode in ("cvae", "truth"):
        config = replace(SMALL, samples=4, rotate=False, mirror=False, generator_goals=mode,
                         lambda_adv=0.0, lambda_kl=0.0, lambda_goal=0.0)
        nets = build_nets(config, seed=0)
        train_step(nets, batch, config, torch.Generator().manual_seed(0))
        grads[mode] = nets.G.cvae.theta_d[0].weight.grad
    assert grads["cvae"] is not None and float(grads["cvae"].abs().sum()) > 0
    assert grads["truth"] is None or float(grads["truth"].abs().sum()) == 0.0
    with pytest.raises(ValueError, match="generator_goals"):
        replace(SMALL, generator_goals="oracle")


def test_patience_stops_training_after_epochs_without_improvement(tmp_path: Path) -> None:
    from learned.model.train import _out_of_patience, _State

    config = replace(SMALL, patience=2)
    assert not _out_of_patience(_State(epoch=0, best_epoch=-1), config)
    assert not _out_of_patience(_State(epoch=4, best_epoch=3), config)
    assert _out_of_patience(_State(epoch=5, best_epoch=3), config)
    assert not _out_of_patience(_State(epoch=50, best_epoch=3), replace(config, patience=0))
    # a run with lr 0 and no batch norm (no CVAE) validates the same every epoch: it never improves after
    # its first epoch and stops after 1 + patience epochs
    train_set = synthetic_set([2, 3, 1, 2], seed=4)
    frozen = replace(config, epochs=10, lr_g=0.0, lr_d=0.0, generator=replace(SMALL_G, goal_input="force"))
    r = train("syn", frozen, tmp_path / "p", data=(train_set, train_set), progress=False)
    assert r.best_epoch == 1 and r.epochs_done == 3
    with pytest.raises(ValueError, match="patience"):
        replace(SMALL, patience=-1)
