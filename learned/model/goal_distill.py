"""A narrower CVAE goal decoder θ_d′ fitted to the trained θ_d, for the real-time predictor's 1000 candidates.

Why: with k-means sampling, θ_d decodes 1000 latents per person (20 000 rows at N = 20, 100 000 at N = 100) and
on a CPU without AMX that is most of a frame: θ_d is 32 -> 256 -> 256 -> 2 (74 k multiply-adds per row), and in
float32 the products run near the core's peak already (no library was faster here: docs/predictor.md). θ_d′
(32 -> 64 -> 64 -> 2, 6.3 k multiply-adds, 12x fewer) is fitted to reproduce θ_d's output for the same input,
so the sampling is unchanged: the same 1000 latents per person, drawn as SPEC 6 says, decoded by θ_d′, and
clustered by the same k-means.

The fit is a regression on θ_d itself (knowledge distillation): inputs are the observation part of the training
split's pedestrians (`GoalCVAE.observation`) with latents drawn from the prior at the test-time scale, 20 % of
them at 1.5x that scale (the k-means centres of 1000 draws reach into the prior's tails), a pool of 2^20 of
them decoded by θ_d once; the target is θ_d's output for that input, the loss its squared distance (m², θ_d
writes a goal offset in the heading frame, a rotation of the world, so this is the goal's error). Adam with a
cosine schedule, a fixed number of steps over batches drawn from the pool.
The record holds the fit's error on held-out inputs and, on the validation split, the k-means goal FDE with θ_d
and with θ_d′ (`learned.model.goals.goal_diagnostics`): θ_d′ is shipped only where validation says it is as
good (`MAX_FDE_LOSS`). No test set is read.

Files: ``goal_decoder.safetensors`` beside ``generator.safetensors`` (the folded layers, ``w{i}`` ``[in, out]``
and ``b{i}``), with the record in its header and a readable ``goal_decoder.json``. `load_goal_decoder` reads it;
`learned.model.checkpoint.load_generator` attaches it to the CVAE (`GoalCVAE.distilled`) unless asked for the
full θ_d, and only to the θ_d it was fitted to (`fingerprint`; another one: a warning, and θ_d).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Final

import torch
from torch import nn

GOAL_DECODER_FILE: Final = "goal_decoder.safetensors"
GOAL_DECODER_FORMAT: Final = "sofgan-goal-decoder/1"
MAX_FDE_LOSS: Final = 0.005  # m: θ_d′ may cost at most this much validation k-means goal FDE (agent mode)
Layers = list[tuple[torch.Tensor, torch.Tensor, bool]]
"""A folded MLP: ``(W^T [in, out], b [out], relu)`` per layer, as `GoalCVAE._folded_decoder` returns."""


@dataclass(frozen=True)
class DistillConfig:
    """How θ_d′ is fitted.

    Attributes:
        width: hidden units of each of θ_d′'s two hidden layers.
        steps: Adam steps of ``batch`` rows each.
        batch: rows per step, drawn from a pool of ``pool`` inputs decoded by θ_d once (θ_d's forward pass is
            6x the student's step: decoding every batch afresh made the fit 4x slower).
        pool: inputs (observation, latent) in the pool.
        lr: Adam's initial learning rate (cosine decay to 0 over ``steps``).
        wide_share: share of the latents drawn at ``wide_factor`` times the test-time scale.
        wide_factor: see ``wide_share``.
        seed: the draws (rows, latents) and the initial weights.
    """

    width: int = 64
    steps: int = 15000
    batch: int = 4096
    pool: int = 1 << 20
    lr: float = 2e-3
    wide_share: float = 0.2
    wide_factor: float = 1.5
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("width", "steps", "batch", "pool"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"distill {name} must be a positive int, got {getattr(self, name)!r}")
        if not (self.lr > 0 and 0 <= self.wide_share <= 1 and self.wide_factor > 0):
            raise ValueError(f"distill lr > 0, 0 <= wide_share <= 1 and wide_factor > 0, got {self}")


def run_layers(layers: Layers, x: torch.Tensor) -> torch.Tensor:
    """A folded MLP on rows ``x [n, in]``."""
    for w, b, relu in layers:
        x = torch.addmm(b, x, w)
        if relu:
            x = x.relu()
    return x


def _student(n_in: int, width: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(), nn.Linear(width, 2))


def _folded(student: nn.Sequential) -> Layers:
    linears = [m for m in student if isinstance(m, nn.Linear)]
    return [(m.weight.detach().T.contiguous().clone(), m.bias.detach().clone(), i < len(linears) - 1)
            for i, m in enumerate(linears)]


def _latents(n: int, latent: int, scale: float, generator: torch.Generator, wide_share: float = 0.0,
             wide_factor: float = 1.0) -> torch.Tensor:
    """``[n, latent]`` prior draws at ``scale``, a ``wide_share`` of them at ``wide_factor`` times it."""
    wide = torch.rand(n, 1, generator=generator) < wide_share
    return torch.randn(n, latent, generator=generator) * scale * torch.where(wide, wide_factor, 1.0)


def distill(cvae, observations: torch.Tensor, config: DistillConfig = DistillConfig(), *,
            held_out: torch.Tensor | None = None, progress: bool = True) -> tuple[Layers, dict]:
    """Fit θ_d′ to ``cvae``'s θ_d (eval mode, batch norm folded) on ``observations [P, 2T]`` (what θ_d reads of
    the training pedestrians); returns its folded layers and the fit's record (RMSE in m on ``held_out``
    observations, or on the training ones)."""
    from tqdm import tqdm

    teacher = cvae._folded_decoder(torch.float32, full=True)
    latent = cvae.config.latent_dim
    scale = math.sqrt(cvae.config.test_variance)
    obs = observations.float()
    gen = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)
    student = _student(obs.shape[1] + latent, config.width)
    opt = torch.optim.Adam(student.parameters(), lr=config.lr)
    t0 = time.perf_counter()
    rows = torch.randint(0, len(obs), (config.pool,), generator=gen)
    pool_x = torch.cat([obs[rows], _latents(config.pool, latent, scale, gen, config.wide_share, config.wide_factor)],
                       1)
    pool_y = torch.empty(config.pool, 2)
    with torch.no_grad():
        for a in range(0, config.pool, 1 << 14):
            pool_y[a:a + (1 << 14)] = run_layers(teacher, pool_x[a:a + (1 << 14)])
    bar = tqdm(range(config.steps), desc="distil θ_d", unit="step", disable=not progress)
    running = None
    for step in bar:
        pick = torch.randint(0, config.pool, (config.batch,), generator=gen)
        x, target = pool_x[pick], pool_y[pick]
        loss = ((student(x) - target) ** 2).sum(1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        for group in opt.param_groups:
            group["lr"] = config.lr * 0.5 * (1.0 + math.cos(math.pi * (step + 1) / config.steps))
        running = loss.item() if running is None else 0.98 * running + 0.02 * loss.item()
        if step % 50 == 0:
            bar.set_postfix_str(f"RMSE {math.sqrt(running):.4f} m")
    layers = _folded(student)
    check = obs if held_out is None else held_out.float()
    with torch.no_grad():
        x = torch.cat([check, _latents(len(check), latent, scale, gen)], 1)
        err = (run_layers(layers, x) - run_layers(teacher, x)).norm(dim=1)
    record = {"config": asdict(config), "seconds": round(time.perf_counter() - t0, 1),
              "rmse_m": float(err.pow(2).mean().sqrt()), "mean_error_m": float(err.mean()),
              "p99_error_m": float(err.quantile(0.99)), "rows": len(check),
              "multiply_adds": {"theta_d": _macs(teacher), "distilled": _macs(layers)}}
    return layers, record


def fingerprint(cvae) -> str:
    """SHA-256 of θ_d's weights and batch-norm statistics: a θ_d′ is fitted to one θ_d, and a goal module trained
    again in the same folder must not pick up the old θ_d′ (`learned.model.checkpoint.load_generator` checks)."""
    import hashlib

    digest = hashlib.sha256()
    for name, tensor in sorted(cvae.theta_d.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def _macs(layers: Layers) -> int:
    return int(sum(w.shape[0] * w.shape[1] for w, _, _ in layers))


def save_goal_decoder(folder: str | Path, layers: Layers, record: dict) -> Path:
    """Write θ_d′ to ``folder / goal_decoder.safetensors`` (and its readable ``.json``)."""
    from safetensors.torch import save_file

    path = Path(folder) / GOAL_DECODER_FILE
    header = {"format": GOAL_DECODER_FORMAT, "relu": [bool(r) for _, _, r in layers], "record": record}
    tensors = {}
    for i, (w, b, _) in enumerate(layers):
        tensors[f"w{i}"] = w.contiguous()
        tensors[f"b{i}"] = b.contiguous()
    save_file(tensors, str(path), metadata={"sofgan": json.dumps(header, sort_keys=True)})
    path.with_suffix(".json").write_text(json.dumps(header, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def load_goal_decoder(folder: str | Path) -> tuple[Layers, dict] | None:
    """θ_d′'s folded layers and record from ``folder``, or None where there is none."""
    from safetensors import safe_open

    path = Path(folder) / GOAL_DECODER_FILE
    if not path.is_file():
        return None
    with safe_open(str(path), framework="pt", device="cpu") as f:
        header = json.loads((f.metadata() or {}).get("sofgan", "{}"))
        if header.get("format") != GOAL_DECODER_FORMAT:
            raise ValueError(f"{path}: format {header.get('format')!r}, expected {GOAL_DECODER_FORMAT!r}")
        relu = header["relu"]
        layers = [(f.get_tensor(f"w{i}"), f.get_tensor(f"b{i}"), bool(r)) for i, r in enumerate(relu)]
    return layers, header["record"]


def distill_split(scene: str, cvae, config: DistillConfig = DistillConfig(), *, data_root=None,
                  progress: bool = True) -> tuple[Layers, dict]:
    """Fit θ_d′ for the CVAE goal module ``cvae`` (a generator's, loaded with its full θ_d) on the training split
    of ``scene`` and score it on the validation split: the record gains ``validation`` (`goal_diagnostics`'
    k-means and direct goal FDE with θ_d and with θ_d′, 1000 candidates, seed 0) and ``accepted`` (θ_d′ within
    `MAX_FDE_LOSS` of θ_d in agent mode)."""
    from learned.model.batching import WindowSet
    from learned.model.goals import goal_diagnostics

    if cvae is None:
        raise ValueError("this generator has no CVAE goal module")
    if cvae.distilled is not None:
        raise ValueError("load the generator with goal_decoder='full': θ_d′ is fitted to the full θ_d")
    train = WindowSet.from_split(scene, "train", data_root=data_root)
    val = WindowSet.from_split(scene, "val", data_root=data_root)
    with torch.no_grad():
        obs_train = cvae.observation(train.peds(0, train.num_peds).X_r)
        obs_val = cvae.observation(val.peds(0, val.num_peds).X_r)
    layers, record = distill(cvae, obs_train, config, held_out=obs_val, progress=progress)
    keys = ("fde_kmeans_agent", "fde_kmeans_scene", "fde_direct_agent", "fde_direct_scene", "spread")
    full = goal_diagnostics(cvae, val, kmeans_candidates=1000)
    cvae.distilled = layers
    try:
        mine = goal_diagnostics(cvae, val, kmeans_candidates=1000)
    finally:
        cvae.distilled = None
    record["validation"] = {"theta_d": {k: full[k] for k in keys}, "distilled": {k: mine[k] for k in keys}}
    record["accepted"] = bool(mine["fde_kmeans_agent"] <= full["fde_kmeans_agent"] + MAX_FDE_LOSS)
    record["scene"] = scene
    record["theta_d_sha256"] = fingerprint(cvae)
    return layers, record


__all__ = ["DistillConfig", "GOAL_DECODER_FILE", "MAX_FDE_LOSS", "distill", "distill_split", "fingerprint",
           "load_goal_decoder", "run_layers", "save_goal_decoder"]
