"""Test-time sampling of a trained generator (SPEC 6); the evaluation's ``sofgan`` / ``fsofgan`` forecasts
built on it are in `learned.model.forecast`.

* ``direct``: k generator samples per pedestrian (CVAE goals from the prior z ~ N(0, α I)).
* ``kmeans`` (Y-Net's test-time sampling, which the paper uses): with a CVAE, draw ``n_candidates`` = 1000
  goals per pedestrian, cluster them into k = 20 with k-means and run the generator once per cluster centre;
  without a CVAE, draw 1000 full trajectories and return the 20 cluster centres (the SoFGAN and fSoFGAN
  trajectories are clustered separately, each in its own 24-d space).

Pedestrians are processed in chunks of whole windows (a few thousand generator rows each), so latents shared
per window (``latent_sharing="window"``) stay shared. `kmeans` (`learned.model.kmeans`) is a compiled
Lloyd's algorithm with k-means++ seeding over all point sets of a chunk (seeded by the caller's generator); with shared
latents `cluster` clusters a window's pedestrians jointly, so that centre j is one configuration of the whole
window, as a direct sample is.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from learned.model.batching import Batch, WindowSet
from learned.model.kmeans import KmeansFn, MapFn, kmeans
from learned.model.networks import Generator, goal_path_baseline, shared_randn
from learned.model.options import SamplingOptions
from learned.model.rollout import RolloutParams, Surroundings, roll_out


# ---------------------------------------------------------------------------------------------- sampling
@dataclass(frozen=True)
class Samples:
    """k trajectories per pedestrian, relative to its last observed position (m, float64).

    Attributes:
        traj: ``[k, P, L, 2]`` SoFGAN (summed displacements).
        ftraj: ``[k, P, L, 2]`` fSoFGAN (integrated forces).
    """

    traj: np.ndarray
    ftraj: np.ndarray


def sample(
    model: Generator,
    data: WindowSet,
    options: SamplingOptions = SamplingOptions(),
    *,
    generator: torch.Generator | None = None,
    rng: np.random.Generator | None = None,
    rows_per_chunk: int = 4096,
    kmeans_chunk: int = 128,
    candidate_dtype: torch.dtype | None = None,
    device: torch.device | str = "cpu",
    surroundings: Surroundings | None = None,
) -> Samples:
    """``options.k`` samples for every pedestrian of ``data``.

    Args:
        model: a generator (put in eval mode here; restored afterwards).
        data: the pedestrians.
        options: what to draw (`learned.model.options.SamplingOptions`): k, the method (``"direct"`` or
            ``"kmeans"``, see the module docstring), the candidates clustered by ``"kmeans"``, and the
            k-means mode, goal source and path described below.
        generator: torch source of latents and noise.
        rng: NumPy source of the k-means seeding (default: seeded from ``generator``).
        rows_per_chunk: generator rows per forward pass (direct sampling, and trajectory candidates);
            bounds the memory.
        kmeans_chunk: pedestrians whose CVAE goal candidates are clustered together (``kmeans`` with a CVAE).
        candidate_dtype: dtype of the CVAE decoder for the goal candidates (None: the model's, float32;
            ``torch.bfloat16``: ~2.5x faster on CPUs with AMX; the centres and the generator stay float32).
        device: where the model runs.
        surroundings: the obstacles and robots of the windows, for the ``"rollout"`` path (None: none).

    The options' fields beyond k, method and candidates:
        kmeans_mode: how the samples of a window's pedestrians relate, for CVAE models (ignored without a
            CVAE; None: as the model was trained, ``"joint"`` when it shares latents per window, else
            ``"pedestrian"``). ``"pedestrian"``: independent latents and noise, and ``kmeans`` clusters each
            pedestrian's candidates alone; ``"joint"``: latents and noise shared per window (in ``direct``
            sampling too), and ``kmeans`` clusters a window's candidates as one point per draw;
            ``"matched"``: shared latents, each pedestrian's own k-means centres numbered after the joint ones
            (`cluster_matched`).
        goal_source: ``"prior"`` (the model at test time), or the labelled oracles ``"posterior"`` (goals
            from q(z | X, g_GT): the CVAE sees the true goal) and ``"truth"`` (every sample gets the true
            goal).
        path: ``"generator"``, or ``"baseline"``: no generator, the constant-acceleration path to each goal
            (`learned.model.networks.goal_path_baseline`; both trajectories are that path), or ``"rollout"``:
            no generator, one social force simulation of each window per sample toward its goals, among the
            ``surroundings`` (`learned.model.rollout.roll_out` with ``options.rollout``, default
            `learned.model.rollout.RolloutParams`; every window and sample in one engine call; both
            trajectories are the rollout).
    """
    opts = options
    if not isinstance(opts, SamplingOptions):
        raise ValueError(f"options must be a learned.model.options.SamplingOptions, got {type(opts).__name__}")
    k, method, n_candidates = opts.k, opts.method, opts.n_candidates
    if (opts.goal_source != "prior" or opts.path != "generator") and model.cvae is None:
        raise ValueError("oracle goals and the goal baseline path need a model with a CVAE")
    if rng is None:
        rng = np.random.default_rng(int(torch.randint(0, 2**62, (1,), generator=generator)))
    P = data.num_peds
    L = model.config.pred_len
    traj = np.empty((k, P, L, 2))
    ftraj = np.empty((k, P, L, 2))
    if method == "direct":
        chunk = max(1, rows_per_chunk // k)
    elif model.cvae is not None:
        chunk = kmeans_chunk
    else:
        chunk = max(1, rows_per_chunk // n_candidates)
    rollout = opts.path == "rollout"
    goals = np.empty((k, P, 2)) if rollout else None
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for start, stop in window_chunks(data.seq_start_end, chunk):
                batch = data.peds(start, stop).to(device)
                if rollout:  # the goals now, every window's rollout at once below
                    g = _goals(model, batch, opts, generator, rng, candidate_dtype)
                    goals[:, start:stop] = (g - batch.X_r[None, :, -1]).double().cpu().numpy()
                    continue
                t, f = _sample_chunk(model, batch, opts, generator, rng, candidate_dtype)
                traj[:, start:stop] = t
                ftraj[:, start:stop] = f
    finally:
        model.train(was_training)
    if rollout:
        last = data.tensors["last_pos"].numpy()
        steps = data.tensors["X_rel"][:, -1].double().numpy()
        futures = roll_out(last, steps, last[None] + goals, data.window_of, opts.rollout or RolloutParams(),
                           surroundings or Surroundings(), pred_len=L)
        traj[:] = futures - last[None, :, None]
        ftraj[:] = traj
    return Samples(traj=traj, ftraj=ftraj)


def window_chunks(seq_start_end: np.ndarray, max_peds: int) -> list[tuple[int, int]]:
    """Pedestrian ranges ``(start, stop)`` of whole consecutive windows, each at most ``max_peds`` pedestrians
    (a larger window is a range of its own): chunks never split a window, so latents shared per window stay
    shared, and the result does not depend on the chunk size but through the random stream."""
    sse = np.asarray(seq_start_end)
    out: list[tuple[int, int]] = []
    start = stop = int(sse[0, 0]) if len(sse) else 0
    for a, b in sse.tolist():
        if stop > start and b - start > max_peds:
            out.append((start, stop))
            start = a
        stop = b
    if stop > start:
        out.append((start, stop))
    return out


def cluster(candidates: np.ndarray, k: int, rng: np.random.Generator, window_of: np.ndarray | None = None,
            map_fn: MapFn | None = None, kmeans_fn: KmeansFn = kmeans) -> np.ndarray:
    """k-means centres ``[k, n, d]`` of ``candidates [N, n, d]`` (N draws for each of n pedestrians).

    Without ``window_of``, each pedestrian's N points are clustered alone. With ``window_of [n]`` (draws
    shared per window), a window's pedestrians are clustered jointly: draw j of a window is one point of
    dimension ``d · size``, so centre j is a joint configuration of the whole window, as its samples are
    (windows are zero-padded to the largest one: padding adds the same zeros to every point and centre and
    changes no distance). ``map_fn``: as `kmeans`'s (point sets on worker threads; the same result);
    ``kmeans_fn``: the clustering (`SamplingOptions.kmeans`).
    """
    N, n, d = candidates.shape
    if window_of is None:
        return kmeans_fn(candidates.transpose(1, 0, 2), k, rng, map_fn=map_fn).transpose(1, 0, 2)
    window_of = np.asarray(window_of, dtype=np.int64)
    W = int(window_of.max()) + 1
    first = np.full(W, n, dtype=np.int64)
    np.minimum.at(first, window_of, np.arange(n))
    pos = np.arange(n) - first[window_of]  # index of each pedestrian inside its window
    size = int(pos.max()) + 1
    joint = np.zeros((W, size, N, d), dtype=candidates.dtype)
    joint[window_of, pos] = candidates.transpose(1, 0, 2)
    centres = kmeans_fn(joint.transpose(0, 2, 1, 3).reshape(W, N, size * d), k, rng, map_fn=map_fn)  # [W, k, size*d]
    centres = centres.reshape(W, k, size, d)[window_of, :, pos]  # [n, k, d]
    return centres.transpose(1, 0, 2)


def cluster_matched(candidates: np.ndarray, k: int, rng: np.random.Generator, window_of: np.ndarray,
                    kmeans_fn: KmeansFn = kmeans) -> np.ndarray:
    """Per-pedestrian k-means centres ``[k, n, d]``, ordered so that centre j of a window's pedestrians is one
    coherent configuration of the window.

    The candidates must be drawn with latents shared per window (draw i of every pedestrian of a window
    comes from the same latent). Each pedestrian's own k-means centres (the best set of k for it alone, as
    in agent mode) are assigned one-to-one to the k joint centres of its window (`cluster` with
    ``window_of``) by the smallest total squared distance between its centre and its part of the joint
    centre (Hungarian algorithm), and renumbered by that assignment. The set of each pedestrian's centres
    is exactly its own k-means'; only their numbering, which scene mode scores, follows the joint solution.
    """
    from scipy.optimize import linear_sum_assignment

    own = cluster(candidates, k, rng, kmeans_fn=kmeans_fn)  # [k, n, d]
    joint = cluster(candidates, k, rng, window_of, kmeans_fn=kmeans_fn)  # [k, n, d]
    cost = ((own.transpose(1, 0, 2)[:, :, None] - joint.transpose(1, 0, 2)[:, None]) ** 2).sum(-1)  # [n, k, k]
    out = np.empty_like(own)
    for p in range(own.shape[1]):
        rows, cols = linear_sum_assignment(cost[p])
        out[cols, p] = own[rows, p]
    return out


def _sample_chunk(model: Generator, batch: Batch, opts: SamplingOptions, generator: torch.Generator | None,
                  rng: np.random.Generator, candidate_dtype: torch.dtype | None) -> tuple[np.ndarray, np.ndarray]:
    if model.cvae is not None and not opts.plain:  # without a CVAE the options fall back to plain
        return _sample_goals_then_paths(model, batch, opts, generator, rng, candidate_dtype)
    n, k, n_candidates = batch.num_peds, opts.k, opts.n_candidates
    if opts.method == "direct":
        out = model(batch, k, generator, posterior=False)
        return out.traj.double().cpu().numpy(), out.ftraj.double().cpu().numpy()
    share = model.shared_windows(batch)
    share_np = None if share is None else share.cpu().numpy()
    if model.cvae is not None:
        cand = model.cvae.sample_prior(batch.X_r, n_candidates, generator, dtype=candidate_dtype,
                                       window_of=share)  # [N_c, n, 2]
        goals = torch.from_numpy(cluster(cand.double().cpu().numpy(), k, rng, share_np,
                                         kmeans_fn=opts.kmeans)).to(batch.X_r)
        out = model.run(batch, goals, model.noise(k, n, generator, batch.X_rel, batch.window_of))
        return out.traj.double().cpu().numpy(), out.ftraj.double().cpu().numpy()
    out = model(batch, n_candidates, generator, posterior=False)
    res = []
    for tr in (out.traj, out.ftraj):
        pts = tr.reshape(n_candidates, n, -1).double().cpu().numpy()
        res.append(cluster(pts, k, rng, share_np, kmeans_fn=opts.kmeans).reshape(k, n, -1, 2))  # [k, n, L, 2]
    return res[0], res[1]


def _sample_goals_then_paths(model: Generator, batch: Batch, opts: SamplingOptions,
                             generator: torch.Generator | None, rng: np.random.Generator,
                             candidate_dtype: torch.dtype | None) -> tuple[np.ndarray, np.ndarray]:
    """CVAE models with an explicit k-means mode, oracle goals or the baseline path (see `sample`)."""
    n, k = batch.num_peds, opts.k
    share = batch.window_of if _kmeans_mode(model, opts) in ("joint", "matched") else None
    goals = _goals(model, batch, opts, generator, rng, candidate_dtype)
    if opts.path == "baseline":
        base, _ = goal_path_baseline(batch.X_rel[:, -1], goals - batch.X_r[None, :, -1], model.config.pred_len)
        b = base.double().cpu().numpy()
        return b, b.copy()
    noise = shared_randn(k, n, model.config.noise_dim, generator, batch.X_rel, share)
    out = model.run(batch, goals, noise)
    return out.traj.double().cpu().numpy(), out.ftraj.double().cpu().numpy()


def _kmeans_mode(model: Generator, opts: SamplingOptions) -> str:
    return opts.kmeans_mode or ("joint" if model.config.latent_sharing == "window" else "pedestrian")


def _goals(model: Generator, batch: Batch, opts: SamplingOptions, generator: torch.Generator | None,
           rng: np.random.Generator, candidate_dtype: torch.dtype | None) -> torch.Tensor:
    """``[k, n, 2]`` goals of a CVAE model (in the frame of ``batch.X_r``): prior, posterior or true, drawn
    directly or as k-means centres of ``n_candidates`` draws (see `sample`)."""
    k, method, goal_source = opts.k, opts.method, opts.goal_source
    mode = _kmeans_mode(model, opts)
    share = batch.window_of if mode in ("joint", "matched") else None
    cvae = model.cvae
    draws = opts.n_candidates if method == "kmeans" else k
    if goal_source == "truth":
        return batch.g_r_GT.unsqueeze(0).expand(k, -1, -1).contiguous()
    if goal_source == "posterior":
        cand = cvae.sample_posterior(batch.X_r, batch.g_r_GT, draws, generator, share)[0]
    else:
        cand = cvae.sample_prior(batch.X_r, draws, generator, dtype=candidate_dtype, window_of=share)
    if method != "kmeans":
        return cand
    c = cand.double().cpu().numpy()
    w = None if share is None else share.cpu().numpy()
    centres = (cluster_matched(c, k, rng, w, opts.kmeans) if mode == "matched"
               else cluster(c, k, rng, w, kmeans_fn=opts.kmeans))
    return torch.from_numpy(centres).to(batch.X_r)
