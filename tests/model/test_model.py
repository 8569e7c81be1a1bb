"""SoFGAN networks (learned/model/networks.py): shapes, per-pedestrian independence, the fast LSTM paths against
``nn.LSTM``/``nn.LSTMCell``, force integration by hand, the input transform, and the configs."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.features import dataset as features
from learned.model.networks import (
    N_BINS,
    CVAEConfig,
    Discriminator,
    DiscriminatorConfig,
    Generator,
    GeneratorConfig,
    config_dict,
    integrate_forces,
    transform_forces,
)
from tests.learned_fixtures import synthetic_set
from tests.network_reference import decode_reference, encode_reference

SMALL_CVAE = CVAEConfig(decoder_dims=(32, 16, 32))
VARIANTS = {
    "cvae-offset": GeneratorConfig(cvae=SMALL_CVAE),
    "cvae-force": GeneratorConfig(goal_encoding="force", cvae=SMALL_CVAE),
    "goal-force": GeneratorConfig(goal_input="force"),
    "noforce": GeneratorConfig(goal_input="none", use_bins=False, use_total_force=False),
}


def _gen(cfg: GeneratorConfig, seed: int = 0) -> Generator:
    torch.manual_seed(seed)
    return Generator(**config_dict(cfg))


def _goals(k: int, P: int, seed: int = 1) -> torch.Tensor:
    return torch.randn(k, P, 2, generator=torch.Generator().manual_seed(seed)) * 3


@pytest.mark.parametrize("name", list(VARIANTS))
@pytest.mark.parametrize("sizes", [[1], [4], [1, 5, 2, 1]])
def test_shapes_for_scenes_of_different_sizes(name: str, sizes: list[int]) -> None:
    data = synthetic_set(sizes, seed=3)
    batch = data.select_windows(np.arange(len(sizes)))
    P = sum(sizes)
    assert batch.num_peds == P and batch.seq_start_end.tolist()[-1][1] == P
    G = _gen(VARIANTS[name]).eval()
    k = 3
    out = G(batch, k, torch.Generator().manual_seed(0))
    for t in (out.rel, out.force, out.traj, out.ftraj):
        assert t.shape == (k, P, 12, 2) and torch.isfinite(t).all()
    assert (out.goals is None) == (not G.config.uses_cvae)
    if G.config.uses_cvae:
        assert out.goals.shape == (k, P, 2)
    logits = Discriminator()(batch.X_rel, out.rel[0])
    assert logits.shape == (P,)


@pytest.mark.parametrize("name", list(VARIANTS))
def test_a_pedestrian_does_not_depend_on_the_rest_of_the_batch(name: str) -> None:
    # The social context enters through each pedestrian's own inputs only: a window predicted alone gives
    # what it gives inside a batch of other windows (same goals and noise).
    sizes = [1, 5, 2, 3]
    data = synthetic_set(sizes, seed=4)
    G = _gen(VARIANTS[name]).eval()
    full = data.select_windows(np.arange(4))
    alone = data.select_windows(np.array([2]))
    k, P = 2, full.num_peds
    goals = _goals(k, P) if G.config.uses_cvae else None
    noise = torch.randn(k, P, G.config.noise_dim, generator=torch.Generator().manual_seed(5))
    rows = slice(6, 8)  # window 2's pedestrians
    a = G.run(full, goals, noise)
    b = G.run(alone, None if goals is None else goals[:, rows], noise[:, rows])
    torch.testing.assert_close(a.traj[:, rows], b.traj, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(a.ftraj[:, rows], b.ftraj, rtol=1e-5, atol=1e-6)
    # and the inputs do matter: another window's pedestrians get other trajectories
    assert not torch.allclose(a.traj[:, 6], a.traj[:, 0])


@pytest.mark.parametrize("name", list(VARIANTS))
def test_fast_encoder_and_decoder_equal_the_step_by_step_reference(name: str) -> None:
    data = synthetic_set([3, 2], seed=6)
    batch = data.select_windows(np.arange(2))
    G = _gen(VARIANTS[name]).double()
    batch = batch.replace(**{f: getattr(batch, f).double() for f in
                             ("X_rel", "f_goal", "R_p", "F_total_obs", "X_r", "velocity", "desired_speed")})
    k, P = 3, batch.num_peds
    goals = _goals(k, P).double() if G.config.uses_cvae else None
    h_fast, h_ref = G.encode(batch, goals), encode_reference(G, batch, goals)
    torch.testing.assert_close(h_fast, h_ref, rtol=1e-10, atol=1e-12)
    noise = torch.randn(k, P, G.config.noise_dim, dtype=torch.float64)
    h_enc = h_ref.detach().requires_grad_(True)
    fast, ref = G.decode(batch, h_enc, noise), decode_reference(G, batch, h_enc, noise)
    for x, y in ((fast.rel, ref.rel), (fast.force, ref.force), (fast.traj, ref.traj), (fast.ftraj, ref.ftraj)):
        torch.testing.assert_close(x, y, rtol=1e-10, atol=1e-12)
    # gradients too, for every parameter
    w = torch.randn_like(fast.traj)
    g_fast = torch.autograd.grad((fast.traj * w).sum() + fast.ftraj.sum(), [*G.parameters(), h_enc],
                                 allow_unused=True)
    g_ref = torch.autograd.grad((ref.traj * w).sum() + ref.ftraj.sum(), [*G.parameters(), h_enc],
                                allow_unused=True)
    for a, b in zip(g_fast, g_ref):
        if a is None or b is None:
            assert a is None and b is None or float((a if a is not None else b).abs().max()) == 0.0
        else:
            torch.testing.assert_close(a, b, rtol=1e-8, atol=1e-10)


def test_force_integration_by_hand() -> None:
    # v_t = v_{t-1} + F_t, x_t = x_{t-1} + v_t from x_0 = 0, v_0 = (0.5, 0)
    F = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    v0 = torch.tensor([0.5, 0.0])
    # v: (1.5, 0), (1.5, 1), (0.5, 1); x: (1.5, 0), (3, 1), (3.5, 2)
    expected = torch.tensor([[1.5, 0.0], [3.0, 1.0], [3.5, 2.0]])
    torch.testing.assert_close(integrate_forces(F, v0), expected)
    # batched and against the generator's own output
    torch.testing.assert_close(integrate_forces(F.expand(2, 4, 3, 2), v0.expand(2, 4, 2)),
                               expected.expand(2, 4, 3, 2))


def test_integrating_F_total_obs_from_rest_gives_the_observed_track() -> None:
    # the same rule turns the features' F_total_obs back into X_r (docs/features.md)
    data = synthetic_set([3, 1], seed=7)
    t = data.tensors
    x = integrate_forces(t["F_total_obs"][:, 1:].double(), torch.zeros(data.num_peds, 2, dtype=torch.float64))
    torch.testing.assert_close(x, t["X_r"][:, 1:].double(), rtol=0, atol=1e-5)


def test_ftraj_is_the_double_integral_of_the_predicted_forces() -> None:
    data = synthetic_set([2, 2], seed=8)
    batch = data.select_windows(np.arange(2))
    G = _gen(VARIANTS["goal-force"]).eval()
    out = G(batch, 2, torch.Generator().manual_seed(0))
    v = batch.X_rel[None, :, -1:] + torch.cumsum(out.force, dim=2)
    torch.testing.assert_close(out.ftraj, torch.cumsum(v, dim=2), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(out.traj, torch.cumsum(out.rel, dim=2))


def test_vlog_transform() -> None:
    f = torch.tensor([[3e-4, -4e-4], [0.0, 0.0], [3e10, 4e10], [-1.0, 0.0]], dtype=torch.float64)
    out = transform_forces(f, "vlog", 1.0, 100.0)
    torch.testing.assert_close(out[0], f[0], rtol=1e-3, atol=0)  # identity for small forces
    assert out[1].tolist() == [0.0, 0.0]  # no 0/0
    torch.testing.assert_close(out[2], torch.tensor([0.6, 0.8], dtype=torch.float64) * math.log1p(5e10))
    torch.testing.assert_close(out[3], torch.tensor([-math.log(2.0), 0.0], dtype=torch.float64))
    # commutes with a rotation (so augmentation can act before or after it)
    th = 0.7
    R = torch.tensor([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]], dtype=torch.float64)
    torch.testing.assert_close(transform_forces(f @ R.T, "vlog", 1.0, 1.0), out @ R.T)
    sym = transform_forces(torch.tensor([[-1e11, 2.0]]), "symlog", 1.0, 1.0)
    torch.testing.assert_close(sym, torch.tensor([[-math.log1p(1e11), math.log(3.0)]]))
    clip = transform_forces(torch.tensor([[300.0, 400.0], [3.0, 4.0]]), "clip", 1.0, 100.0)
    torch.testing.assert_close(clip, torch.tensor([[60.0, 80.0], [3.0, 4.0]]))


def test_huge_obstacle_bins_stay_informative_after_the_transform() -> None:
    data = synthetic_set([3], seed=9)
    batch = data.select_windows(np.arange(1))
    b9 = batch.replace(R_p=torch.ones_like(batch.R_p) * 1e9)
    b11 = batch.replace(R_p=torch.ones_like(batch.R_p) * 1e11)
    noise = torch.randn(1, 3, 32, generator=torch.Generator().manual_seed(0))
    G = _gen(VARIANTS["goal-force"]).eval()
    a, b = G.run(b9, None, noise).traj, G.run(b11, None, noise).traj
    assert torch.isfinite(a).all() and torch.isfinite(b).all()
    assert (a - b).abs().max() > 1e-3  # 1e9 and 1e11 m/s² still look different
    raw = _gen(replace(VARIANTS["goal-force"], force_transform="none")).eval()
    # untransformed, both saturate every gate they reach: the network cannot tell them apart
    torch.testing.assert_close(raw.run(b9, None, noise).traj, raw.run(b11, None, noise).traj)


def test_configs_round_trip_and_reject_unknown_or_bad_fields() -> None:
    for cfg in VARIANTS.values():
        G = Generator(**config_dict(cfg))
        assert G.config == cfg
        assert Generator(**config_dict(G.config)).config == cfg
    assert Discriminator(**config_dict(DiscriminatorConfig())).config == DiscriminatorConfig()
    with pytest.raises(TypeError, match="unknown GeneratorConfig"):
        Generator(hidden=3)
    with pytest.raises(ValueError, match="goal_input"):
        GeneratorConfig(goal_input="cave")
    with pytest.raises(ValueError, match="noise_dim"):
        GeneratorConfig(noise_dim=128)
    with pytest.raises(ValueError, match="test_variance"):
        CVAEConfig(test_variance=0.0)
    # every constructor argument is honoured
    G = Generator(embedding_dim=8, encoder_hidden=16, decoder_hidden=24, noise_dim=4, goal_input="force")
    assert G.phi1.out_features == 8 and G.encoder.hidden_size == 16 and G.decoder.hidden_size == 24
    assert G.cvae is None and G.context[0].out_features == 20


def test_paper_sizes() -> None:
    G = Generator()
    c = G.cvae
    assert [m.out_features for m in c.theta_g if isinstance(m, torch.nn.Linear)] == [8, 16, 16]
    assert [m.in_features for m in c.theta_e if isinstance(m, torch.nn.Linear)][0] == 32
    assert [m.out_features for m in c.theta_e if isinstance(m, torch.nn.Linear)] == [8, 50, 32]
    assert [m.in_features for m in c.theta_d if isinstance(m, torch.nn.Linear)][0] == 32
    assert [m.out_features for m in c.theta_d if isinstance(m, torch.nn.Linear)] == [1024, 512, 1024, 2]
    assert not isinstance(list(c.theta_d)[-1], (torch.nn.ReLU, torch.nn.BatchNorm1d))
    assert G.encoder.hidden_size == 64 and G.decoder.hidden_size == 128 and G.config.noise_dim == 32
    D = Discriminator()
    assert [m.out_features for m in D.psi if isinstance(m, torch.nn.Linear)] == [1024, 1]
    assert N_BINS == features.N_BINS


def test_folded_eval_decoder_equals_the_modules() -> None:
    torch.manual_seed(0)
    G = Generator(cvae=SMALL_CVAE)
    with torch.no_grad():  # give the batch norms non-trivial statistics
        G.train()
        G.cvae.decode(torch.randn(50, 8, 2), torch.randn(3, 50, 16) * 2)
    G.eval()
    X_r = torch.randn(7, 8, 2)
    a = G.cvae.sample_prior(X_r, 5, torch.Generator().manual_seed(1), rows_per_chunk=4)
    z = torch.randn(5, 7, 16, generator=torch.Generator().manual_seed(1)) * math.sqrt(3.0)
    torch.testing.assert_close(a, G.cvae.decode(X_r, z), rtol=1e-5, atol=1e-5)


def test_prior_variance_is_alpha() -> None:
    G = Generator(cvae=replace(SMALL_CVAE, test_variance=3.0)).eval()
    calls = {}
    orig = G.cvae.decode

    def spy(X_r, z):
        calls["z"] = z
        return orig(X_r, z)

    G.cvae.train()  # training mode uses decode(), which we can watch
    G.cvae.decode = spy
    with torch.no_grad():
        G.cvae.sample_prior(torch.zeros(400, 8, 2), 50, torch.Generator().manual_seed(0))
    assert abs(float(calls["z"].var()) - 3.0) < 0.05


def test_the_light_packages_do_not_import_torch() -> None:
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    code = ("import sys, sfm, learned, learned.cli, learned.protocol.evaluate, learned.features.dataset, learned.protocol.data; "
            "sys.exit(int('torch' in sys.modules))")
    env = {**os.environ, "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}
    assert subprocess.run([sys.executable, "-c", code], cwd=root, env=env).returncode == 0
