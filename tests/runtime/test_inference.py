"""The fast inference path (learned/runtime/inference.py, _lstm_kernels.py) against the model's own code."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.model.networks import CVAEConfig, Generator, GeneratorConfig, config_dict
from learned.model.sampling import sample
from learned.runtime import inference as I
from learned.runtime._lstm_kernels import _tanh, dense_bf16, lstm_step_bf16, lstm_step_f32
from learned.model.options import SamplingOptions
from tests.learned_fixtures import synthetic_set

SMALL_CVAE = CVAEConfig(decoder_dims=(32, 16, 32))
VARIANTS = {
    "cvae-offset": GeneratorConfig(cvae=SMALL_CVAE),
    "cvae-force": GeneratorConfig(goal_encoding="force", cvae=SMALL_CVAE),
    "goal-force": GeneratorConfig(goal_input="force"),
    "noforce": GeneratorConfig(goal_input="none", use_bins=False, use_total_force=False, rel_residual=False),
}


def _gen(cfg: GeneratorConfig, seed: int = 0) -> Generator:
    torch.manual_seed(seed)
    G = Generator(**config_dict(cfg))
    # Non-trivial batch-norm statistics, so that folding them is tested.
    for m in G.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
    return G.eval()


def test_activations_match_numpy() -> None:
    from numba import njit

    @njit
    def tanh_all(x, out):
        for i in range(x.size):
            out[i] = _tanh(x[i])

    x = np.linspace(-120, 120, 200_001).astype(np.float32)
    out = np.empty_like(x)
    tanh_all(x, out)
    assert np.abs(out - np.tanh(x.astype(np.float64))).max() < 4e-7
    assert np.all(np.abs(out) <= 1.0)


def test_bf16_step_rounds_like_torch_and_matches_the_f32_step() -> None:
    rng = np.random.default_rng(9)
    R, H = 50, 32
    gemm = torch.from_numpy(rng.normal(0, 2, (R, 4 * H)).astype(np.float32)).bfloat16()
    shared = rng.normal(0, 2, (3, 4 * H)).astype(np.float32)
    scale, offset = I._gate_constants(H)
    w_out, b_out = np.ones((4, H), np.float32), np.zeros(4, np.float32)
    cell, h, hb, out = np.zeros((R, H), np.float32), np.empty((R, H), np.float32), np.empty((R, H), np.uint16), \
        np.empty((R, 4), np.float32)
    lstm_step_bf16(gemm.view(torch.int16).numpy().view(np.uint16), True, shared, shared, False, scale, offset, cell,
                   h, hb, w_out, b_out, out, True)
    # The bfloat16 copy is torch's round-to-nearest-even of the float32 state.
    np.testing.assert_array_equal(hb, torch.from_numpy(h).bfloat16().view(torch.int16).numpy().view(np.uint16))
    # The bfloat16 input is read exactly: the same step on its float32 value gives the same state.
    cell2, h2, out2 = np.zeros((R, H), np.float32), np.empty((R, H), np.float32), np.empty((R, 4), np.float32)
    lstm_step_f32(gemm.float().numpy(), True, shared, shared, False, scale, offset, cell2, h2, w_out, b_out, out2, True)
    np.testing.assert_array_equal(h, h2)
    np.testing.assert_array_equal(cell, cell2)
    np.testing.assert_allclose(out, out2, rtol=1e-6)


def test_lstm_step_is_one_lstm_cell_step() -> None:
    rng = np.random.default_rng(2)
    R, P, H = 37, 5, 16  # R is not a multiple of P on purpose: rows r read the shared row r % P
    gemm = rng.normal(0, 2, (R, 4 * H)).astype(np.float32)
    shared = rng.normal(0, 2, (P, 4 * H)).astype(np.float32)
    per_row = rng.normal(0, 1, (R, 4 * H)).astype(np.float32)
    cell0 = rng.normal(0, 1, (R, H)).astype(np.float32)
    w_out = rng.normal(0, 1, (4, H)).astype(np.float32)
    b_out = rng.normal(0, 1, 4).astype(np.float32)
    scale, offset = I._gate_constants(H)
    cell, h, out = cell0.copy(), np.empty((R, H), np.float32), np.empty((R, 4), np.float32)
    lstm_step_f32(gemm, True, shared, per_row, True, scale, offset, cell, h, w_out, b_out, out, True)
    a = torch.from_numpy(gemm + shared[np.arange(R) % P] + per_row).double()
    i, f, g, o = a.chunk(4, dim=1)
    c_ref = torch.sigmoid(f) * torch.from_numpy(cell0).double() + torch.sigmoid(i) * torch.tanh(g)
    h_ref = torch.sigmoid(o) * torch.tanh(c_ref)
    np.testing.assert_allclose(cell, c_ref.numpy(), atol=2e-6)
    np.testing.assert_allclose(h, h_ref.numpy(), atol=2e-6)
    np.testing.assert_allclose(out, h_ref.numpy() @ w_out.T + b_out, atol=1e-5)


def test_dense_bf16_is_the_float32_product_of_the_bf16_inputs() -> None:
    rng = np.random.default_rng(3)
    x = torch.from_numpy(rng.normal(0, 1, (33, 1024)).astype(np.float32)).bfloat16()
    w = rng.normal(0, 0.05, (2, 1024)).astype(np.float32)
    b = rng.normal(0, 1, 2).astype(np.float32)
    out = np.empty((33, 2), np.float32)
    dense_bf16(x.view(torch.int16).numpy().view(np.uint16), w, b, out)
    np.testing.assert_allclose(out, x.double().numpy() @ w.T.astype(np.float64) + b, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", list(VARIANTS))
def test_fast_run_equals_the_models_run(name: str) -> None:
    G = _gen(VARIANTS[name])
    data = synthetic_set([3, 1, 4], seed=4)
    batch = data.peds(0, data.num_peds)
    k, P = 5, batch.num_peds
    gen = torch.Generator().manual_seed(0)
    goals = torch.randn(k, P, 2, generator=gen) * 3 if G.cvae is not None else None
    noise = G.noise(k, P, gen, batch.X_rel)
    with torch.no_grad():
        ref = G.run(batch, goals, noise)
    out = I.FastGenerator(G, "fp32").run(batch, goals, noise)
    for a, b in ((out.traj, ref.traj), (out.ftraj, ref.ftraj), (out.rel, ref.rel), (out.force, ref.force)):
        torch.testing.assert_close(a, b, atol=2e-5, rtol=1e-5)


def test_prior_goals_equal_sample_prior() -> None:
    G = _gen(VARIANTS["cvae-offset"])
    data = synthetic_set([6, 2], seed=5)
    fast = I.FastGenerator(G, "fp32")
    ref = G.cvae.sample_prior(data.tensors["X_r"], 9, torch.Generator().manual_seed(3))
    mine = fast.prior_goals(data.tensors["X_r"], fast.draw_latents(9, 8, torch.Generator().manual_seed(3)))
    torch.testing.assert_close(mine, ref, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("method", ["direct", "kmeans"])
@pytest.mark.parametrize("name", ["cvae-offset", "goal-force"])
def test_sample_fast_draws_what_sample_draws(method: str, name: str) -> None:
    """One scene (one chunk of learned.model.sampling.sample): the same samples, to float32 rounding, whatever
    the number of worker threads (the pool's blocks of rows may round a matrix product differently from the
    whole: up to 5e-7 m seen here, depending on torch's own thread count)."""
    G = _gen(VARIANTS[name])
    data = synthetic_set([7], seed=6)
    opts = SamplingOptions(10, method, n_candidates=60)
    ref = sample(G, data, opts, generator=torch.Generator().manual_seed(11))
    fast = I.FastGenerator(G, "fp32")
    batch = data.peds(0, data.num_peds)
    one = I.sample_fast(fast, batch, opts, generator=torch.Generator().manual_seed(11))
    with ThreadPoolExecutor(2) as pool:
        two = I.sample_fast(fast, batch, opts, generator=torch.Generator().manual_seed(11), pool=pool)
    np.testing.assert_allclose(one.traj, ref.traj, atol=2e-5)
    np.testing.assert_allclose(one.ftraj, ref.ftraj, atol=5e-5)
    np.testing.assert_allclose(one.traj, two.traj, rtol=0, atol=2e-6)
    assert one.timings.network > 0 and (method == "direct") == (one.timings.kmeans == 0)


def test_blocks_cover_every_pedestrian_once() -> None:
    for P, per, workers in ((1, 204, 2), (100, 204, 2), (2000, 204, 2), (7, 1, 3), (10, 4, 1)):
        blocks = I._blocks(P, per, workers)
        covered = np.concatenate([np.arange(a, b) for a, b in blocks])
        np.testing.assert_array_equal(covered, np.arange(P))
        assert max(b - a for a, b in blocks) <= per
        assert len(blocks) >= min(workers, P)


def test_bucket_rows() -> None:
    sizes = {I.bucket_rows(n) for n in range(1, I.MAX_ROWS + 1)}
    assert sizes == {64, 128, 256, 512, *range(1024, 4097, 512)}
    for n in (1, 64, 65, 300, 513, 4080, 4096):
        assert n <= I.bucket_rows(n) <= max(64, 2 * n)


def test_precision_choice_and_fallback(monkeypatch) -> None:
    assert I.resolve_precision("fp32") == "fp32" and I.resolve_precision("exact") == "exact"
    with pytest.raises(ValueError, match="precision must be one of"):
        I.resolve_precision("fp16")
    monkeypatch.setattr(I, "bf16_native", lambda: False)
    assert I.resolve_precision("auto") == "fp32"
    monkeypatch.setattr(I, "bf16_native", lambda: True)
    assert I.resolve_precision("auto") == "bf16"


@pytest.mark.skipif(not I.bf16_native(), reason="no native bfloat16 on this CPU")
def test_bf16_path_stays_close_to_fp32() -> None:
    G = _gen(VARIANTS["cvae-offset"])
    data = synthetic_set([40], seed=7)
    batch = data.peds(0, data.num_peds)
    a = I.sample_fast(I.FastGenerator(G, "fp32"), batch, SamplingOptions(20),
                      generator=torch.Generator().manual_seed(0))
    b = I.sample_fast(I.FastGenerator(G, "bf16"), batch, SamplingOptions(20),
                      generator=torch.Generator().manual_seed(0))
    # Per-sample positions move by bfloat16 rounding only (millimetres), never by a different draw.
    err = np.linalg.norm(a.traj - b.traj, axis=-1)
    assert err.mean() < 0.01 and err.max() < 0.1


def test_fast_generator_refuses_a_training_model() -> None:
    G = Generator(**config_dict(VARIANTS["goal-force"]))
    with pytest.raises(ValueError, match="eval mode"):
        I.FastGenerator(G.train(), "fp32")
    with pytest.raises(ValueError, match="'fp32' or 'bf16'"):
        I.FastGenerator(G.eval(), "exact")


def test_kmeans_chunks_in_parallel_give_the_serial_result() -> None:
    """Chunks clustered on the pool, each with its own child of the rng: the serial centres, to the float32
    rounding of the network's blocks (test_sample_fast_draws_what_sample_draws); a chunk clustered with
    another seed or in another order would be off by centimetres."""
    G = _gen(VARIANTS["cvae-offset"])
    data = synthetic_set([10], seed=8)
    batch = data.peds(0, data.num_peds)
    fast = I.FastGenerator(G, "fp32")
    opts, kw = SamplingOptions(5, "kmeans", n_candidates=50), dict(kmeans_chunk=3)
    serial = I.sample_fast(fast, batch, opts, generator=torch.Generator().manual_seed(2), **kw)
    with ThreadPoolExecutor(2) as pool:
        parallel = I.sample_fast(fast, batch, opts, generator=torch.Generator().manual_seed(2), pool=pool, **kw)
    np.testing.assert_allclose(serial.traj, parallel.traj, rtol=0, atol=2e-6)
    other = I.sample_fast(fast, batch, opts, generator=torch.Generator().manual_seed(3), **kw)
    assert not np.array_equal(serial.traj, other.traj)


@pytest.mark.parametrize("method", ["direct", "kmeans"])
def test_latents_shared_per_window_are_drawn_as_sample_draws_them(method: str) -> None:
    """A model trained with one latent and noise draw per window: the scene is one window."""
    if "latent_sharing" not in GeneratorConfig.__dataclass_fields__:
        pytest.skip("this model version has no latent_sharing")
    G = _gen(GeneratorConfig(latent_sharing="window", cvae=SMALL_CVAE))
    data = synthetic_set([6], seed=9)
    ref = sample(G, data, SamplingOptions(8, method, n_candidates=40), generator=torch.Generator().manual_seed(4))
    out = I.sample_fast(I.FastGenerator(G, "fp32"), data.peds(0, 6), SamplingOptions(8, method, n_candidates=40),
                        generator=torch.Generator().manual_seed(4))
    np.testing.assert_allclose(out.traj, ref.traj, atol=2e-5)
