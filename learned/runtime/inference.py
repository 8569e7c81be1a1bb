"""Fast test-time sampling of a trained `learned.model.networks.Generator` on a CPU.

`FastGenerator` computes the same function as `Generator.run` and `GoalCVAE.sample_prior` (the tests hold
them equal), for inference only:

* each LSTM step of the encoder and of the decoder is one torch matrix product plus one compiled, fused gate
  update (`learned.runtime._lstm_kernels`), instead of a product and six element-wise torch passes; the decoder's
  output head is fused into the same pass;
* with ``precision="bf16"`` the recurrent products and the hidden layers of the CVAE goal decoder θ_d run
  in bfloat16 (``torch.mm`` on bfloat16 goes to oneDNN, which uses AMX / AVX512-BF16 where the CPU has
  them; θ_d's layers as fused linear + ReLU on pre-packed weights). Weights and hidden states are rounded to
  bfloat16 for the products; gates, cell states, the outputs, θ_d's last layer (a goal in bfloat16 would be
  2 cm off at 5 m) and every sum stay in float32. `bf16_native` says whether this CPU has the instructions;
  without them bfloat16 is emulated (slower than float32), so ``"auto"`` (`resolve_precision`) then takes
  float32.

`sample_fast` draws the random numbers `learned.model.sampling.sample` draws for the scene as one chunk, in the
same order, and then computes blocks of pedestrians on worker threads: with ``"fp32"`` it agrees with
`learned.model.sampling.sample` to float32 rounding, and its result never depends on the number of threads.
Where the time goes and what the bf16 path costs in accuracy: docs/predictor.md.
"""
from __future__ import annotations

import itertools
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Literal, Sequence

import numpy as np
import torch

from learned.model.networks import Generator
from learned.model.options import SamplingOptions
from learned.model.rollout import RolloutParams, Surroundings, roll_out
from learned.model.sampling import cluster
from learned.runtime._lstm_kernels import dense_bf16, lstm_step_bf16, lstm_step_f32

Precision = Literal["auto", "bf16", "fp32", "exact"]
PRECISIONS = ("auto", "bf16", "fp32", "exact")
MAX_ROWS = 4096  # generator rows per block: the arrays of one step stay in the L2/L3 caches


def bf16_native() -> bool:
    """Whether this CPU multiplies bfloat16 matrices natively (AMX or AVX512-BF16, through oneDNN)."""
    try:
        if not torch.backends.mkldnn.is_available():
            return False
        cpu = torch.cpu
        has_isa = bool(cpu._is_amx_tile_supported() or cpu._is_avx512_bf16_supported())
        return has_isa and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False  # an older or a non-x86 build: no way to tell, so no bf16


def resolve_precision(precision: str) -> str:
    """``"auto"`` -> ``"bf16"`` where `bf16_native`, else ``"fp32"``; other values are checked and returned."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if precision == "auto":
        return "bf16" if bf16_native() else "fp32"
    return precision


def bucket_rows(n: int) -> int:
    """The row count a bfloat16 product of ``n`` rows is padded to: 64, 128, 256, 512, then multiples of 512.

    oneDNN compiles a kernel for every new matrix shape (20-50 ms each here), and the number of rows changes
    with the number of people in every frame; padding to a dozen sizes lets its cache serve every frame after
    `learned.runtime.predictor.Predictor.warmup`. The padding rows cost at most 2x on tiny products, < 13 % above 4k.
    """
    if n <= 64:
        return 64
    if n <= 512:
        return 1 << (n - 1).bit_length()
    return -(-n // 512) * 512


def _u16(t: torch.Tensor) -> np.ndarray:
    """The bits of a contiguous bfloat16 tensor as a uint16 array (no copy)."""
    return t.view(torch.int16).numpy().view(np.uint16)


def _gate_constants(H: int) -> tuple[np.ndarray, np.ndarray]:
    """(scale, offset) ``[4H]`` of `learned.runtime._lstm_kernels`: sigmoid for i, f, o and tanh for g."""
    scale = np.full(4 * H, 0.5, np.float32)
    offset = np.full(4 * H, 0.5, np.float32)
    scale[2 * H: 3 * H] = 1.0
    offset[2 * H: 3 * H] = 0.0
    return scale, offset


class FastGenerator:
    """`Generator.run` and the CVAE prior for inference, with the weights folded once (module docstring).

    Args:
        model: the trained generator, in eval mode (read once: later changes to its weights are not seen).
        precision: ``"fp32"`` or ``"bf16"`` (the matrix products of the recurrences and of θ_d).
    """

    def __init__(self, model: Generator, precision: Literal["fp32", "bf16"] = "fp32") -> None:
        if precision not in ("fp32", "bf16"):
            raise ValueError(f"FastGenerator precision must be 'fp32' or 'bf16', got {precision!r}")
        if model.training:
            raise ValueError("the model must be in eval mode (model.eval()): batch norm uses running statistics")
        self.model = model
        self.precision = precision
        self.bf16 = precision == "bf16"
        mm = torch.bfloat16 if self.bf16 else torch.float32
        self.mm_dtype = mm
        self.candidate_dtype = torch.bfloat16 if self.bf16 else None  # θ_d of `GoalCVAE.sample_prior`
        c = model.config
        with torch.no_grad():
            self._theta_d = None
            if model.cvae is not None:
                # θ_d with its batch norms folded (as GoalCVAE.sample_prior); the last layer (1024 -> 2) stays
                # float32: a bfloat16 goal would be rounded to 8 significant bits, 2 cm at 5 m.
                self._theta_d = model.cvae._folded_decoder(mm)[:-1] + model.cvae._folded_decoder(torch.float32)[-1:]
            self._enc_whh_t = model.encoder.weight_hh_l0.detach().T.contiguous().to(mm)  # [He, 4He]
            ctx = model.context[0]
            self._ctx_w_t = ctx.weight.detach().T.contiguous()  # [He, Hd - noise]
            self._ctx_b = ctx.bias.detach().clone()
            dec = model.decoder
            w_ih, w_hh = dec.weight_ih.detach(), dec.weight_hh.detach()
            w_out = torch.cat([model.hidden2rel.weight, model.hidden2force.weight], 0).detach()  # [4, Hd]
            b_out = torch.cat([model.hidden2rel.bias, model.hidden2force.bias], 0).detach()
            w_emb, b_emb = model.dec_embedding.weight.detach(), model.dec_embedding.bias.detach()
            b = (dec.bias_ih + dec.bias_hh).detach()
            # As Generator.decode: the first step reads emb([X_rel, F_total_obs] at the last observed step);
            # later steps read emb(W_out h + b_out), folded into one recurrent matrix.
            self._dec_whh_t = w_hh.T.contiguous().to(mm)  # [Hd, 4Hd]
            self._dec_weff_t = (w_hh + w_ih @ w_emb @ w_out).T.contiguous().to(mm)
            self._dec_beff = (b + w_ih @ (w_emb @ b_out + b_emb)).reshape(1, -1).contiguous().numpy()
            self._dec_in0_t = (w_ih @ w_emb).T.contiguous()  # [4, 4Hd]
            self._dec_b0 = (b + w_ih @ b_emb).contiguous()
            self._w_out = w_out.contiguous().numpy()
            self._b_out = b_out.contiguous().numpy()
        self._enc_gates = _gate_constants(c.encoder_hidden)
        self._dec_gates = _gate_constants(c.decoder_hidden)
        self._theta_d_fused = self._fuse_theta_d() if self.bf16 and self._theta_d is not None else None
        if self._theta_d is not None:
            self._theta_d_last_w = self._theta_d[-1][0].T.contiguous().numpy()  # [2, K] float32
        # Rows of one θ_d block: MAX_ROWS of θ_d's 256-wide activations, as many more of a narrower decoder
        # (the distilled one's 64: 4x, the same bytes in cache; fewer blocks, less Python per frame). bfloat16
        # products keep MAX_ROWS: `warmup` prepares oneDNN's kernels up to that many rows.
        widest = max((w.shape[1] for w, _, _ in self._theta_d[:-1]), default=256) if self._theta_d else 256
        self.goal_rows = MAX_ROWS if self.bf16 else MAX_ROWS * max(1, 256 // widest)

    def _fuse_theta_d(self) -> list | None:
        """θ_d's bfloat16 layers as oneDNN linear + ReLU primitives on pre-packed weights (one pass instead
        of a product and a ReLU: ~25 % less time). These are torch's internal oneDNN ops (what its compiler
        emits on CPU); if they are missing or disagree with ``addmm`` + ``relu``, None: the plain path."""
        try:
            fused = []
            for w_t, b, relu in self._theta_d[:-1]:
                packed = torch.ops.mkldnn._reorder_linear_weight(w_t.T.contiguous(), MAX_ROWS)
                fused.append((packed, b, "relu" if relu else "none"))
            x = torch.randn(64, self._theta_d[0][0].shape[0], generator=torch.Generator().manual_seed(0)).to(self.mm_dtype)
            a = b_ = x
            for (w_t, b, relu), (packed, _, attr) in zip(self._theta_d[:-1], fused):
                a = torch.addmm(b, a, w_t)
                if relu:
                    a = a.relu()
                b_ = torch.ops.mkldnn._linear_pointwise(b_, packed, b, attr, [], "")
            if not torch.allclose(a.float(), b_.float(), rtol=1e-2, atol=1e-2):
                return None
            return fused
        except (AttributeError, RuntimeError, TypeError):
            return None

    def _theta_d_hidden(self, h: torch.Tensor) -> torch.Tensor:
        """θ_d up to its last layer, on rows ``h`` in the product dtype."""
        with torch.no_grad():
            if self._theta_d_fused is not None:
                for packed, b, attr in self._theta_d_fused:
                    h = torch.ops.mkldnn._linear_pointwise(h, packed, b, attr, [], "")
                return h
            for w, b, relu in self._theta_d[:-1]:
                h = torch.addmm(b, h.to(w.dtype), w)
                if relu:
                    h.relu_()
            return h

    def warmup(self) -> None:
        """Run every bfloat16 product once at every padded row count (`bucket_rows`), so that no frame pays
        for oneDNN compiling a kernel (about 1-3 s once per process; nothing to do in float32)."""
        if not self.bf16:
            return
        sizes = sorted({bucket_rows(n) for n in range(1, MAX_ROWS + 1)})
        with torch.no_grad():
            for m in sizes:
                if self._theta_d is not None:
                    self._theta_d_hidden(torch.zeros(m, self._theta_d[0][0].shape[0], dtype=self.mm_dtype))
                for w in (self._enc_whh_t, self._dec_whh_t, self._dec_weff_t):
                    x = torch.zeros(m, w.shape[0], dtype=w.dtype)
                    torch.mm(x, w)
                    torch.mm(x, w, out=torch.empty(m, w.shape[1], dtype=w.dtype))

    # -------------------------------------------------------------------------------------------- CVAE
    def draw_latents(self, k: int, P: int, generator: torch.Generator | None, joint: bool = False) -> torch.Tensor:
        """The latents `GoalCVAE.sample_prior` draws, z ~ N(0, α I): ``[k, P, latent]``, or with ``joint`` one
        per sample shared by all P pedestrians (the scene as one window, ``latent_sharing="window"``)."""
        if self.model.cvae is None:
            raise ValueError("this generator has no CVAE")
        c = self.model.cvae.config
        z = torch.randn(k, 1 if joint else P, c.latent_dim, generator=generator)
        if c.test_variance != 1.0:  # a pass over k P latents (1.6 M at N = 100 with k-means) only where it scales
            z *= math.sqrt(c.test_variance)
        return z.expand(k, P, -1) if joint else z

    def prior_goals(self, X_r: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """`GoalCVAE.sample_prior` for given latents: goals ``[k, P, 2]`` from ``X_r [P, T, 2]`` and
        ``z [k, P, latent]`` (already scaled by √α)."""
        if self._theta_d is None:
            raise ValueError("this generator has no CVAE")
        k, P = z.shape[:2]
        obs = self.model.cvae.observation(X_r).unsqueeze(0).expand(k, -1, -1)
        x = torch.cat([obs, z.to(X_r.dtype)], dim=2).reshape(k * P, -1)
        out = torch.empty(k * P, 2, dtype=X_r.dtype)
        with torch.no_grad():
            for start in range(0, x.shape[0], self.goal_rows):
                rows = x[start: start + self.goal_rows]
                n = rows.shape[0]
                h = self._theta_d_hidden(self._padded(rows.to(self.mm_dtype)))
                w, b, relu = self._theta_d[-1]  # float32, [K, 2]
                if self.bf16 and not relu:
                    res = np.empty((n, w.shape[1]), np.float32)
                    dense_bf16(_u16(h.contiguous())[:n], self._theta_d_last_w, b.numpy(), res)
                    out[start: start + n] = torch.from_numpy(res)
                    continue
                h = torch.addmm(b, h.to(w.dtype), w)
                if relu:
                    h.relu_()
                out[start: start + n] = h[:n]
        return self.model.cvae.goal_from_output(X_r, out.reshape(k, P, 2))

    # ------------------------------------------------------------------------------------------ LSTM
    def _rows_for(self, n: int) -> int:
        return bucket_rows(n) if self.bf16 else n

    def _padded(self, x: torch.Tensor) -> torch.Tensor:
        """``x [n, d]`` with zero rows appended up to `_rows_for` (bfloat16 products only)."""
        n = x.shape[0]
        m = self._rows_for(n)
        if m == n:
            return x
        return torch.cat([x, x.new_zeros(m - n, x.shape[1])])

    def _lstm(self, steps: int, R: int, H: int, w_t: torch.Tensor, gates: tuple[np.ndarray, np.ndarray],
              shared: Callable[[int], np.ndarray], per_row: Callable[[int], np.ndarray | None],
              first_gemm: torch.Tensor | None, head: tuple[np.ndarray, np.ndarray, np.ndarray] | None
              ) -> np.ndarray:
        """``steps`` LSTM steps over R rows from a zero cell state; returns the last hidden state ``[R, H]``.

        ``shared(t)`` (``[P, 4H]``) and ``per_row(t)`` (``[R, 4H]`` or None) are the input terms of step t;
        ``first_gemm`` is the recurrent term of step 0 (``[Rp, 4H]`` in the product dtype; None: zero initial
        hidden state); later steps add ``h_{t-1} @ w_t``. ``head = (w_out [M, H], b_out [M], out [steps, R,
        M])`` writes the output head of every step.
        """
        scale, offset = gates
        Rp = self._rows_for(R)  # the products run over Rp rows (see bucket_rows), the gates over R
        cell = np.zeros((R, H), np.float32)
        h = torch.zeros(Rp, H)
        hb = torch.zeros(Rp, H, dtype=torch.bfloat16) if self.bf16 else None
        gemm = torch.empty(Rp, 4 * H, dtype=w_t.dtype)
        no_row = np.zeros((1, 4 * H), np.float32)
        w_out, b_out, out = head if head is not None else (np.zeros((1, H), np.float32), np.zeros(1, np.float32),
                                                            None)
        no_out = np.zeros((R, w_out.shape[0]), np.float32)
        hn = h.numpy()[:R]
        hbn = _u16(hb)[:R] if self.bf16 else None
        for t in range(steps):
            if t == 0:
                g, has_gemm = first_gemm, first_gemm is not None
            else:
                torch.mm(hb if self.bf16 else h, w_t, out=gemm)
                g, has_gemm = gemm, True
            row = per_row(t)
            o = out[t] if out is not None else no_out
            if self.bf16:
                lstm_step_bf16(_u16(g) if has_gemm else np.zeros((1, 1), np.uint16), has_gemm, shared(t),
                               no_row if row is None else row, row is not None, scale, offset, cell, hn,
                               hbn, w_out, b_out, o, out is not None)
            else:
                lstm_step_f32(g.numpy() if has_gemm else no_row, has_gemm, shared(t),
                              no_row if row is None else row, row is not None, scale, offset, cell, hn,
                              w_out, b_out, o, out is not None)
        return hn

    def encode(self, batch, goals: torch.Tensor | None) -> torch.Tensor:
        """`Generator.encode`: ``[P, He]`` without CVAE goals, ``[k * P, He]`` (sample-major) with them."""
        model, c = self.model, self.model.config
        with torch.no_grad():
            gates, goal_matrix = model._input_gates(batch)  # [P, T, 4He], shared by the samples
        P, T = gates.shape[:2]
        per_row: Callable[[int], np.ndarray | None] = lambda t: None  # noqa: E731
        R = P
        if c.goal_input == "cvae":
            if goals is None:
                raise ValueError("goal_input='cvae' needs goals [k, P, 2]")
            k = goals.shape[0]
            R = k * P
            with torch.no_grad():
                if c.goal_encoding == "offset":
                    const = (goals @ goal_matrix).reshape(R, -1).contiguous().numpy()  # constant over t
                    per_row = lambda t: const  # noqa: E731
                else:
                    w2 = model.encoder.weight_ih_l0.split(c.embedding_dim, dim=1)[1]
                    per = (model._tf(model._goal_force_toward(goals, batch)) @ (w2 @ model.phi2.weight).T
                           + w2 @ model.phi2.bias)  # [k, P, T, 4He]
                    per_row = lambda t: per[:, :, t].reshape(R, -1).contiguous().numpy()  # noqa: E731
        shared = [gates[:, t].contiguous().numpy() for t in range(T)]
        h = self._lstm(T, R, c.encoder_hidden, self._enc_whh_t, self._enc_gates, lambda t: shared[t], per_row,
                       None, None)
        return torch.from_numpy(h)

    def run(self, batch, goals: torch.Tensor | None, noise: torch.Tensor):
        """`Generator.run`: a `learned.model.networks.GeneratorOutput` for goals ``[k, P, 2]`` (None without a CVAE)
        and noise ``[k, P, noise_dim]``."""
        model, c = self.model, self.model.config
        k, P = noise.shape[:2]
        if noise.shape != (k, P, c.noise_dim) or P != batch.X_rel.shape[0]:
            raise ValueError(f"noise has shape {tuple(noise.shape)}, expected (k, {batch.X_rel.shape[0]}, "
                             f"{c.noise_dim})")
        if model.cvae is not None and (goals is None or goals.shape != (k, P, 2)):
            raise ValueError(f"goals must have shape {(k, P, 2)}, got "
                             f"{None if goals is None else tuple(goals.shape)}")
        R, Hd, L = k * P, c.decoder_hidden, c.pred_len
        with torch.no_grad():
            h_enc = self.encode(batch, goals)  # [kP or P, He]
            ctx = torch.relu(torch.addmm(self._ctx_b, h_enc, self._ctx_w_t))
            if ctx.shape[0] != R:
                ctx = ctx.unsqueeze(0).expand(k, -1, -1).reshape(R, -1)
            h0 = torch.cat([ctx, noise.reshape(R, c.noise_dim).to(ctx.dtype)], dim=1)
            prev = torch.cat([batch.X_rel[:, -1], batch.F_total_obs[:, -1]], dim=-1)  # [P, 4]
            shared0 = torch.addmm(self._dec_b0, prev, self._dec_in0_t).contiguous().numpy()  # [P, 4Hd]
            first = torch.mm(self._padded(h0.to(self.mm_dtype)), self._dec_whh_t)
            out = np.empty((L, R, self._w_out.shape[0]), np.float32)
            self._lstm(L, R, Hd, self._dec_weff_t, self._dec_gates,
                       lambda t: shared0 if t == 0 else self._dec_beff, lambda t: None, first,
                       (self._w_out, self._b_out, out))
            out_t = torch.from_numpy(out).permute(1, 0, 2).reshape(k, P, L, -1)
            result = model._outputs(batch, out_t, goals)
        result.goals = goals
        return result


# -------------------------------------------------------------------------------------------- sampling
@dataclass
class Timings:
    """Seconds of wall time spent in each part of `sample_fast`."""

    network: float = 0.0  # CVAE goal decoder, encoder, decoder
    kmeans: float = 0.0  # clustering the candidates
    rollout: float = 0.0  # the scene rollout (path "rollout")
    other: float = 0.0  # drawing the random numbers, batching, copies


@dataclass(frozen=True)
class FastSamples:
    """k trajectories per pedestrian relative to its last observed position (m, float64).

    Attributes:
        traj: ``[k, P, L, 2]`` SoFGAN (summed displacements).
        ftraj: ``[k, P, L, 2]`` fSoFGAN (integrated forces).
        timings: where the time went.
    """

    traj: np.ndarray
    ftraj: np.ndarray
    timings: Timings = field(default_factory=Timings)


def _blocks(P: int, per_block: int, workers: int) -> list[tuple[int, int]]:
    """Pedestrian ranges of at most ``per_block``, at least ``workers`` of them when P allows."""
    size = max(1, min(per_block, math.ceil(P / max(1, workers))))
    return [(a, min(P, a + size)) for a in range(0, P, size)]


def _map(pool: ThreadPoolExecutor | None, fn, items: Sequence) -> list:
    """``[fn(x) for x in items]``, on this thread and the pool's when there is more than one item.

    The calling thread works too, and every thread takes the next item nobody has taken yet, so nothing
    waits for a worker the OS has not scheduled: on a core shared with another busy process a pool worker
    can sit descheduled for a whole time slice, and a plain ``pool.map`` would wait that long for its share
    (bench/shared_cpu.py). A helper that has not started
    when the work is done is cancelled; only an item already in a worker's hands is waited for. Every thread
    runs torch single-threaded: the parallelism is across items, and an OpenMP team per thread would
    oversubscribe the cores."""
    if pool is None or len(items) < 2:
        return [fn(x) for x in items]
    results: list = [None] * len(items)
    claim = itertools.count()  # next() on a count is atomic under the GIL: each item is taken once

    def drain() -> None:
        torch.set_num_threads(1)  # this thread only (OpenMP and MKL thread counts are per thread)
        for i in iter(claim.__next__, None):
            if i >= len(items):
                return
            results[i] = fn(items[i])

    helpers = [pool.submit(drain) for _ in range(min(_workers(pool), len(items)) - 1)]
    before = torch.get_num_threads()
    try:
        drain()
    finally:
        torch.set_num_threads(before)
        for helper in helpers:
            if not helper.cancel():  # started: it holds an item (or is about to find none left)
                helper.result()
    return results


def shares_latents(model: Generator) -> bool:
    """Whether the model draws one latent and noise vector per window and sample (``latent_sharing =
    "window"``) rather than per pedestrian."""
    return getattr(model.config, "latent_sharing", "pedestrian") == "window"


def _cluster(cand: np.ndarray, opts: SamplingOptions, rng: np.random.Generator, joint: bool,
             pool: ThreadPoolExecutor | None = None) -> np.ndarray:
    """k-means centres ``[k, n, d]`` of ``cand [N, n, d]``: per pedestrian (their point sets spread over the
    pool's threads), or (``joint``) of the whole scene as one window, as `learned.model.sampling` clusters
    shared draws."""
    map_fn = None if pool is None else (lambda fn, items: _map(pool, fn, list(items)))
    return cluster(cand, opts.k, rng, np.zeros(cand.shape[1], np.int64) if joint else None, map_fn=map_fn,
                   kmeans_fn=opts.kmeans)


def sample_fast(
    fast: FastGenerator,
    batch,
    options: SamplingOptions = SamplingOptions(),
    *,
    generator: torch.Generator | None = None,
    rng: np.random.Generator | None = None,
    kmeans_chunk: int = 128,
    pool: ThreadPoolExecutor | None = None,
    surroundings: Surroundings | None = None,
) -> FastSamples:
    """``options.k`` samples of every pedestrian of ``batch`` (one scene) through ``fast``.

    The random numbers are those of `learned.model.sampling.sample` on the same pedestrians as ONE chunk, drawn
    through the model's own methods in the same order (rng seed, goals or goal candidates, noise), so for a
    scene that fits one chunk of `learned.model.sampling.sample` (20 direct samples: up to 204 pedestrians; k-means:
    up to 128) the two draw the same samples; with ``"fp32"`` they then agree to float32 rounding. The
    LSTMs run in blocks of pedestrians on ``pool``; the result depends on it only through float32 rounding (a
    block's matrix products may round differently from the whole's: a few 1e-7 m).

    Args:
        fast: the fast path of the model.
        batch: a `learned.model.batching.Batch` of the scene's pedestrians (one window when the model shares
            latents per window).
        options: as `learned.model.sampling.sample`: k, the method and the candidates; the model's own
            sampling (`SamplingOptions.plain`: no k-means mode, oracle goals or baseline path), with its
            generator or (``path="rollout"``) the scene rollout toward the goals (`learned.model.rollout`).
        generator, rng: as `learned.model.sampling.sample`.
        kmeans_chunk: pedestrians clustered together; more of them are clustered in parallel chunks, each
            chunk seeded by its own child of ``rng`` (``Generator.spawn``).
        pool: worker threads, or None.
        surroundings: the scene's obstacles and robots, for the rollout (None: none).
    """
    opts = options
    if not isinstance(opts, SamplingOptions) or opts.kmeans_mode is not None or opts.goal_source != "prior" \
            or opts.path == "baseline" or (opts.path == "rollout" and fast.model.cvae is None):
        raise ValueError("sample_fast draws the model's own sampling: pass SamplingOptions without kmeans_mode, "
                         "oracle goals or the baseline path (learned.model.sampling.sample has them); the rollout "
                         f"needs a model with a CVAE; got {opts!r}")
    k, method = opts.k, opts.method
    timings = Timings()
    t0 = time.perf_counter()
    if rng is None:
        rng = np.random.default_rng(int(torch.randint(0, 2**62, (1,), generator=generator)))
    P, L = batch.num_peds, fast.model.config.pred_len
    joint = shares_latents(fast.model)
    traj = np.empty((k, P, L, 2))
    ftraj = np.empty((k, P, L, 2))
    timings.other += time.perf_counter() - t0
    with torch.no_grad():
        if method == "kmeans" and fast.model.cvae is None:
            _clustered_paths(fast, batch, opts, generator, rng, joint, pool, timings, traj, ftraj)
        else:
            _paths_to_goals(fast, batch, opts, generator, rng, joint, kmeans_chunk, pool, timings, traj, ftraj,
                            surroundings)
    return FastSamples(traj=traj, ftraj=ftraj, timings=timings)


def _workers(pool: ThreadPoolExecutor | None) -> int:
    return pool._max_workers if pool is not None else 1


def _clustered_paths(fast: FastGenerator, batch, opts: SamplingOptions, generator: torch.Generator | None,
                     rng: np.random.Generator, joint: bool, pool: ThreadPoolExecutor | None, timings: Timings,
                     traj: np.ndarray, ftraj: np.ndarray) -> None:
    """``"kmeans"`` without a CVAE: ``n_candidates`` whole trajectories per pedestrian, clustered into k (the
    SoFGAN and fSoFGAN ones separately), written into ``traj`` and ``ftraj`` ``[k, P, L, 2]``."""
    P, N = batch.num_peds, opts.n_candidates
    t1 = time.perf_counter()
    noise = fast.model.noise(N, P, generator, batch.X_rel, batch.window_of if joint else None)
    outs = _map(pool, lambda ab: fast.run(batch.rows(*ab), None, noise[:, ab[0]:ab[1]]),
                _blocks(P, max(1, MAX_ROWS // N), _workers(pool)))
    t2 = time.perf_counter()
    for part, dest in (("traj", traj), ("ftraj", ftraj)):
        tr = torch.cat([getattr(o, part) for o in outs], 1)
        dest[:] = _cluster(tr.reshape(N, P, -1).double().numpy(), opts, rng, joint, pool).reshape(dest.shape)
    timings.network += t2 - t1
    timings.kmeans += time.perf_counter() - t2


def _paths_to_goals(fast: FastGenerator, batch, opts: SamplingOptions, generator: torch.Generator | None,
                    rng: np.random.Generator, joint: bool, kmeans_chunk: int, pool: ThreadPoolExecutor | None,
                    timings: Timings, traj: np.ndarray, ftraj: np.ndarray,
                    surroundings: Surroundings | None = None) -> None:
    """k goals per pedestrian (CVAE prior draws, or with ``"kmeans"`` the centres of ``n_candidates`` of them;
    none without a CVAE), then the generator's paths to them (or the scene rollout toward them), written into
    ``traj`` and ``ftraj``."""
    model, P, k = fast.model, batch.num_peds, opts.k
    cvae = model.cvae is not None
    t1 = time.perf_counter()
    z = goals = None
    if cvae:
        z = fast.draw_latents(opts.n_candidates if opts.method == "kmeans" else k, P, generator, joint)
    if opts.method == "kmeans":
        goals = _kmeans_goals(fast, batch.X_r, z, opts, rng, joint, kmeans_chunk, pool, timings, t1)
    if opts.path == "rollout":
        if goals is None:  # direct: the prior goals themselves
            goals = torch.cat(_map(pool, lambda ab: fast.prior_goals(batch.X_r[ab[0]:ab[1]], z[:, ab[0]:ab[1]]),
                                   _blocks(P, max(1, fast.goal_rows // k), _workers(pool))), dim=1)
            timings.network += time.perf_counter() - t1
        t2 = time.perf_counter()
        last = batch.last_pos.numpy()
        rel = goals.double().numpy() - batch.X_r[None, :, -1].double().numpy()
        futures = roll_out(last, batch.X_rel[:, -1].double().numpy(), last[None] + rel, np.zeros(P, np.int64),
                           opts.rollout or RolloutParams(), surroundings or Surroundings(), pred_len=traj.shape[2])
        traj[:] = futures - last[None, :, None]
        ftraj[:] = traj
        timings.rollout += time.perf_counter() - t2
        return
    t3 = time.perf_counter()
    noise = model.noise(k, P, generator, batch.X_rel, batch.window_of if joint else None)
    timings.other += time.perf_counter() - t3

    def run_block(ab):
        a, b = ab
        sub = batch.rows(a, b)
        g = goals[:, a:b] if goals is not None else (fast.prior_goals(sub.X_r, z[:, a:b]) if cvae else None)
        out = fast.run(sub, g, noise[:, a:b])
        traj[:, a:b] = out.traj.numpy()
        ftraj[:, a:b] = out.ftraj.numpy()

    t4 = time.perf_counter()
    _map(pool, run_block, _blocks(P, max(1, MAX_ROWS // k), _workers(pool)))
    timings.network += time.perf_counter() - t4


def _kmeans_goals(fast: FastGenerator, X_r: torch.Tensor, z: torch.Tensor, opts: SamplingOptions,
                  rng: np.random.Generator, joint: bool, kmeans_chunk: int, pool: ThreadPoolExecutor | None,
                  timings: Timings, t1: float) -> torch.Tensor:
    """``[k, P, 2]`` k-means centres of the CVAE goals of the latents ``z [n_candidates, P, latent]`` (the
    network time since ``t1`` and the clustering time go to ``timings``)."""
    P = X_r.shape[0]
    cands = _map(pool, lambda ab: fast.prior_goals(X_r[ab[0]:ab[1]], z[:, ab[0]:ab[1]]),
                 _blocks(P, max(1, fast.goal_rows // opts.n_candidates), _workers(pool)))
    cand = torch.cat(cands, dim=1).double().numpy()  # [N_c, P, 2]
    t2 = time.perf_counter()
    timings.network += t2 - t1
    step = P if joint else max(1, kmeans_chunk)
    starts = list(range(0, P, step))
    if len(starts) == 1:  # one chunk: the seeding draws of learned.model.sampling.sample
        centres = [_cluster(cand, opts, rng, joint, pool)]
    else:  # chunks in parallel (the compiled k-means releases the GIL), each seeded by its own child of rng
        rngs = rng.spawn(len(starts))
        centres = _map(pool, lambda j: _cluster(cand[:, starts[j]: starts[j] + step], opts, rngs[j], joint),
                       list(range(len(starts))))
    goals = torch.from_numpy(np.concatenate(centres, axis=1)).float()
    timings.kmeans += time.perf_counter() - t2
    return goals
