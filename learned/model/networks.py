"""SoFGAN networks (paper section 4 and "Implementation Details"; SPEC 6): generator, discriminator, CVAE.

Shapes: P pedestrian-windows, T = obs_len observed steps (8), L = pred_len predicted steps (12), M angle bins
(4), k samples. Every length is in metres, every step is one dataset step (Δt = 1 step, unit mass), so a
"velocity" is metres per step and a "force" metres per step², as for ``X_rel`` and ``F_total_obs``.

Generator (`Generator`)
    Per observed step t the linear embeddings φ1(X_rel_t), φ2(goal_t), φ3(R_p_t), φ4(F_total_obs_t)
    (``embedding_dim`` each) are concatenated and read by a one-layer LSTM encoder (hidden 64). Its last
    hidden state goes through a ReLU layer to ``decoder_hidden - noise_dim`` units and is concatenated with
    Gaussian noise (32 per pedestrian and sample): the initial state of a one-layer LSTM decoder (hidden 128,
    cell state zero, as Social GAN). At every predicted step the decoder emits a displacement ``rel`` (m per
    step) and a force ``force`` (m per step²); the next decoder input is the embedding of both. Two
    trajectories follow:

    * ``traj``: cumulative sum of ``rel`` from the last observed position (SoFGAN). With ``rel_residual``
      (default) the displacement head predicts the change from the last observed displacement,
      ``rel_t = X_rel[T-1] + head_t``, so an untrained generator starts at constant velocity as fSoFGAN's
      integration does (on zara1, validation mADE 0.35 m instead of 0.88 m after 100 steps); the decoder
      reads back its raw head outputs either way;
    * ``ftraj``: ``force`` integrated twice from the last observed position and velocity
      ``v_0 = X_rel[T-1]`` with semi-implicit Euler, Δt = 1 step, unit mass: ``v_t = v_{t-1} + F_t``,
      ``x_t = x_{t-1} + v_t`` (fSoFGAN; the same rule that turns ``F_total_obs`` back into the observed track).

Latent sharing (``latent_sharing``)
    ``"pedestrian"``: every pedestrian draws its own noise (and CVAE latent) per sample. ``"window"``: one
    draw per window and sample, shared by the window's pedestrians (Social GAN's ``noise_mix_type="global"``;
    the generator still maps it through each pedestrian's own inputs). The benchmark's scene mode (SPEC 5)
    scores sample j of a window by the error summed over all its pedestrians; with independent draws, sample j
    of two neighbours is two unrelated guesses and a window of n people almost never has a sample that suits
    all of them. Shared draws give sample j one meaning for the whole window, which the scene-mode variety
    loss of training can then shape.

Goal input φ2 (``goal_input``)
    * ``"force"``: the goal force ``f_goal`` of the features (goal = last observed position), M(w/o1).
    * ``"cvae"``: the CVAE goal ``g`` (m, relative to the first observed position, like ``X_r`` and
      ``g_r_GT``) replaces ``f_goal``. With ``goal_encoding = "offset"`` (default) φ2 reads, per observed
      step, the vector from the pedestrian to the predicted goal, ``g - X_r[t]`` (m): it keeps the distance to
      the goal, which a goal force (a unit direction times a speed) throws away. ``goal_encoding = "force"``
      recomputes the SPEC 2.1 goal force toward ``g`` instead, ``k (s ê_t - v_t)`` with the pedestrian's
      observed mean speed ``s`` and backward velocity ``v_t`` (m/s²), the exact slot ``f_goal`` had.
      Each of the k samples carries its own goal, so the encoder runs on k·P sequences.
    * ``"none"``: no goal input.

Force inputs (``force_transform``, applied to ``R_p`` bins and ``f_goal``, both m/s²)
    Obstacle bins reach 1e11 m/s² for positions inside mask polygons (docs/features.md). The default
    ``"vlog"`` rescales each 2-vector to the length ``c · log1p(|f| / c)`` (``c = force_scale``, 1 m/s²),
    keeping its direction: identity for small forces, 25 for 1e11 m/s², and it commutes with rotations and
    mirrors, so the augmentation of `learned.model.augment` acts on transformed bins exactly as on raw ones.
    ``"symlog"`` is the per-component ``sign(x) log1p(|x| / c) · c``, ``"clip"`` clips each vector's length to
    ``force_clip``, ``"none"`` feeds the raw values.

Discriminator (`Discriminator`)
    Embedding (64) of the 20 relative displacements (observed ``X_rel`` then predicted), one-layer LSTM
    (hidden 64), MLP ψ (64, 1024, 1) with ReLU; returns a logit per pedestrian.

CVAE (`GoalCVAE`)
    θ_g (2, 8, 16, 16) embeds ``g_r_GT``; θ_e (32, 8, 50, 32) maps [flattened X_r (2T = 16), θ_g] to
    (μ, log σ²) of a 16-d latent; θ_d (32, 1024, 512, 1024, 2) maps [flattened X_r, z] to the goal. ReLU and
    batch norm after every layer but the last of θ_e (μ, log σ² must be signed: a ReLU there would force
    μ ≥ 0 and σ ≥ 1, which is certainly not meant) and the last of θ_d (as the paper says). Training draws
    z = μ + σ ε from the posterior; testing draws z ~ N(0, α I), α = ``test_variance`` = 3 (a variance: the
    standard deviation is √3).

Configs are frozen dataclasses; a module is built with ``Model(**asdict(config))`` and keeps its config in
``.config`` (`learned.model.checkpoint` saves it as JSON next to the weights).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Literal

import torch
from torch import Tensor, nn

import sfm
from learned.features.inputs import N_BINS
from learned.protocol.data import OBS_LEN, PRED_LEN

GOAL_INPUTS = ("cvae", "force", "none")
GOAL_ENCODINGS = ("offset", "force")
FORCE_TRANSFORMS = ("vlog", "symlog", "clip", "none")
LATENT_SHARINGS = ("pedestrian", "window")
CVAE_FRAMES = ("first", "heading")
GOAL_PATHS = ("free", "pinned")
K_PERSON: float = sfm.DEFAULT_PARAMS.k_person  # 1/s (SPEC 2.4): the goal force of goal_encoding="force"


def _tuple(value) -> tuple[int, ...]:
    return tuple(int(v) for v in value)


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")


# ----------------------------------------------------------------------------------------------- configs
@dataclass(frozen=True)
class CVAEConfig:
    """The CVAE goal module. Layer sizes exclude the input width, which follows from ``obs_len``."""

    obs_len: int = OBS_LEN
    goal_dims: tuple[int, ...] = (8, 16, 16)  # θ_g (2, 8, 16, 16), paper
    encoder_dims: tuple[int, ...] = (8, 50)  # θ_e (32, 8, 50, 32): hidden layers; output 2 * latent_dim
    decoder_dims: tuple[int, ...] = (1024, 512, 1024)  # θ_d (32, 1024, 512, 1024, 2), paper
    latent_dim: int = 16  # paper: "μ has 16 components"
    test_variance: float = 3.0  # α of z ~ N(0, α I) at test time, paper
    batch_norm: bool = True  # paper: "ReLU ... and batch normalization"
    frame: Literal["first", "heading"] = "first"  # input/output frame, see the module docstring
    pred_len: int = PRED_LEN  # steps to the goal: the constant-velocity end point of frame="heading"

    def __post_init__(self) -> None:
        for name in ("goal_dims", "encoder_dims", "decoder_dims"):
            object.__setattr__(self, name, _tuple(getattr(self, name)))
        if self.frame not in CVAE_FRAMES:
            raise ValueError(f"CVAE frame must be one of {CVAE_FRAMES}, got {self.frame!r}")
        if self.obs_len < 1 or self.latent_dim < 1 or not self.goal_dims or self.pred_len < 1:
            raise ValueError(f"bad CVAE sizes: obs_len {self.obs_len}, latent {self.latent_dim}, "
                             f"goal_dims {self.goal_dims}")
        _positive("test_variance", self.test_variance)


@dataclass(frozen=True)
class GeneratorConfig:
    """The generator (and, with ``goal_input="cvae"``, its CVAE)."""

    obs_len: int = OBS_LEN
    pred_len: int = PRED_LEN
    n_bins: int = N_BINS  # M of R_p (SPEC 6)
    embedding_dim: int = 64  # paper
    encoder_hidden: int = 64  # paper
    decoder_hidden: int = 128  # paper
    noise_dim: int = 32  # paper
    goal_input: Literal["cvae", "force", "none"] = "cvae"  # see the module docstring
    goal_encoding: Literal["offset", "force"] = "offset"  # how a CVAE goal enters φ2
    use_bins: bool = True  # φ3(R_p); off (with goal_input='none', use_total_force=False): no forces at all
    use_total_force: bool = True  # φ4(F_total_obs)
    rel_residual: bool = True  # rel = last observed displacement + head output (starts at constant velocity)
    latent_sharing: Literal["pedestrian", "window"] = "pedestrian"  # one noise/latent draw per ... and sample
    goal_path: Literal["free", "pinned"] = "free"  # "pinned": a correction to the path that reaches the goal
    force_transform: Literal["vlog", "symlog", "clip", "none"] = "vlog"
    force_scale: float = 1.0  # m/s², c of the vlog/symlog transforms
    force_clip: float = 100.0  # m/s², for force_transform="clip"
    cvae: CVAEConfig = field(default_factory=CVAEConfig)  # used only when goal_input == "cvae"

    def __post_init__(self) -> None:
        if isinstance(self.cvae, dict):
            object.__setattr__(self, "cvae", CVAEConfig(**self.cvae))
        if self.goal_input not in GOAL_INPUTS:
            raise ValueError(f"goal_input must be one of {GOAL_INPUTS}, got {self.goal_input!r}")
        if self.goal_encoding not in GOAL_ENCODINGS:
            raise ValueError(f"goal_encoding must be one of {GOAL_ENCODINGS}, got {self.goal_encoding!r}")
        if self.latent_sharing not in LATENT_SHARINGS:
            raise ValueError(f"latent_sharing must be one of {LATENT_SHARINGS}, got {self.latent_sharing!r}")
        if self.goal_path not in GOAL_PATHS:
            raise ValueError(f"goal_path must be one of {GOAL_PATHS}, got {self.goal_path!r}")
        if self.goal_path == "pinned" and self.goal_input != "cvae":
            raise ValueError("goal_path='pinned' needs goals: goal_input='cvae'")
        if self.force_transform not in FORCE_TRANSFORMS:
            raise ValueError(f"force_transform must be one of {FORCE_TRANSFORMS}, got {self.force_transform!r}")
        _positive("force_scale", self.force_scale)
        _positive("force_clip", self.force_clip)
        for name in ("obs_len", "pred_len", "n_bins", "embedding_dim", "encoder_hidden", "decoder_hidden"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.noise_dim < self.decoder_hidden:
            raise ValueError(f"noise_dim must be in [0, decoder_hidden), got {self.noise_dim}")
        if self.goal_input == "cvae" and self.cvae.obs_len != self.obs_len:
            raise ValueError(f"cvae.obs_len {self.cvae.obs_len} != obs_len {self.obs_len}")

    @property
    def uses_cvae(self) -> bool:
        return self.goal_input == "cvae"


@dataclass(frozen=True)
class DiscriminatorConfig:
    obs_len: int = OBS_LEN
    pred_len: int = PRED_LEN
    embedding_dim: int = 64  # paper
    hidden: int = 64  # paper: encoders have hidden 64
    mlp_dims: tuple[int, ...] = (1024,)  # ψ (64, 1024, 1), paper
    batch_norm: bool = False  # batch norm over mixed real/fake batches leaks batch statistics; off

    def __post_init__(self) -> None:
        object.__setattr__(self, "mlp_dims", _tuple(self.mlp_dims))


def config_dict(config) -> dict:
    """A config as plain JSON-able data (nested configs become dicts, tuples lists)."""
    return asdict(config)


def shared_randn(k: int, P: int, d: int, generator: torch.Generator | None, like: Tensor,
                 window_of: Tensor | None = None) -> Tensor:
    """``[k, P, d]`` standard normal draws: independent per pedestrian, or, given ``window_of [P]``, one draw
    per window and sample shared by the window's pedestrians (rows ``window_of`` of a ``[k, W, d]`` draw)."""
    if window_of is None:
        return torch.randn(k, P, d, generator=generator, device=like.device, dtype=like.dtype)
    if window_of.shape != (P,):
        raise ValueError(f"window_of has shape {tuple(window_of.shape)}, expected ({P},)")
    W = int(window_of.max()) + 1 if P else 0
    return torch.randn(k, W, d, generator=generator, device=like.device, dtype=like.dtype)[:, window_of]


def _check_kwargs(cls, kwargs: dict) -> None:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(kwargs) - known)
    if unknown:
        raise TypeError(f"unknown {cls.__name__} field(s) {unknown}; known: {sorted(known)}")


# ------------------------------------------------------------------------------------------- helpers
def make_mlp(dims: tuple[int, ...] | list[int], *, batch_norm: bool, last_activation: bool) -> nn.Sequential:
    """Linear layers ``dims[0] -> dims[1] -> ...``, each followed by batch norm (optional) and ReLU, the last
    one only when ``last_activation``."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2 or last_activation:
            if batch_norm:
                layers.append(nn.BatchNorm1d(b))
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def _flat_mlp(mlp: nn.Module, x: Tensor) -> Tensor:
    """Apply an MLP with batch norm to ``[..., d]`` by flattening the leading dimensions."""
    lead = x.shape[:-1]
    return mlp(x.reshape(-1, x.shape[-1])).reshape(*lead, -1)


def transform_forces(f: Tensor, kind: str, scale: float, clip: float) -> Tensor:
    """Robust transform of force 2-vectors ``[..., 2]`` (m/s²); see the module docstring."""
    if kind == "none":
        return f
    if kind == "symlog":
        return torch.sign(f) * torch.log1p(f.abs() / scale) * scale
    norm = torch.linalg.vector_norm(f, dim=-1, keepdim=True)
    if kind == "clip":
        return f * torch.clamp(clip / norm.clamp_min(1e-30), max=1.0)
    if kind == "vlog":
        # log1p(n/c) c / n -> 1 as n -> 0; the where() keeps a zero vector zero without 0/0.
        ratio = torch.where(norm > 1e-12, torch.log1p(norm / scale) * scale / norm.clamp_min(1e-12),
                            torch.ones_like(norm))
        return f * ratio
    raise ValueError(f"unknown force transform {kind!r}")


def integrate_forces(force: Tensor, v0: Tensor) -> Tensor:
    """Positions from forces by semi-implicit Euler with Δt = 1 step and unit mass.

    ``v_t = v_{t-1} + F_t``, ``x_t = x_{t-1} + v_t`` for t = 1..L, from ``x_0 = 0`` and ``v_0``.

    Args:
        force: ``[..., L, 2]`` m per step².
        v0: ``[..., 2]`` m per step, the last observed displacement.

    Returns:
        ``[..., L, 2]`` positions relative to the start, m.
    """
    v = v0.unsqueeze(-2) + torch.cumsum(force, dim=-2)
    return torch.cumsum(v, dim=-2)


def goal_path_baseline(v0: Tensor, goal: Tensor, L: int) -> tuple[Tensor, Tensor]:
    """The constant-acceleration path from the last observed state to a goal, and its shape.

    With semi-implicit Euler (Δt = 1 step, unit mass) and a constant force ``a``, ``x_t = v0 t + a t(t+1)/2``;
    ``x_L = goal`` gives ``a = 2 (goal - v0 L) / (L (L + 1))``, so ``x_t = v0 t + (goal - v0 L) w_t`` with
    ``w_t = t (t + 1) / (L (L + 1))``. The same path is the cumulative sum of displacements ``v0 + a t``, so
    it is a SoFGAN and an fSoFGAN trajectory at once.

    Args:
        v0: ``[P, 2]`` last observed displacement, m per step.
        goal: ``[k, P, 2]`` goal relative to the last observed position, m.
        L: predicted steps.

    Returns:
        ``[k, P, L, 2]`` positions relative to the last observed position (m) and ``w [L, 1]``.
    """
    t = torch.arange(1, L + 1, dtype=goal.dtype, device=goal.device).unsqueeze(-1)  # [L, 1]
    w = t * (t + 1) / (L * (L + 1))
    return v0[None, :, None] * t + (goal - v0 * L).unsqueeze(2) * w, w


def _lstm_gates(gates: Tensor, cell: Tensor) -> tuple[Tensor, Tensor]:
    """One LSTM update from pre-activations ``[N, 4H]`` (PyTorch's gate order i, f, g, o).

    One sigmoid over the whole contiguous ``[N, 4H]`` block (the g quarter is wasted) and a tanh on a
    contiguous copy of g: element-wise kernels on the strided quarters of ``gates`` are about twice as slow.
    """
    H = cell.shape[1]
    s = torch.sigmoid(gates)
    i, f, _, o = s.chunk(4, dim=1)
    g = torch.tanh(gates[:, 2 * H: 3 * H].contiguous())
    cell = torch.addcmul(f * cell, i, g)
    return o * torch.tanh(cell), cell


def lstm_scan(gates0: Tensor, x_rest: Tensor, w: Tensor) -> Tensor:
    """Hidden states of a one-layer LSTM whose cell state starts at zero.

    Step 0 takes the pre-activations ``gates0 [N, 4H]`` as given (input and initial-state terms included);
    step t >= 1 has pre-activations ``x_rest[:, t-1] + h_{t-1} w^T``.

    Args:
        gates0: ``[N, 4H]``.
        x_rest: ``[N, T-1, 4H]``, or ``[1, T-1, 4H]`` shared by all N (e.g. a bias).
        w: ``[4H, H]`` recurrent weights.

    Returns:
        ``[N, T, H]`` hidden states, gate order i, f, g, o as ``nn.LSTM``.
    """
    h, cell = _lstm_gates(gates0, gates0.new_zeros(gates0.shape[0], w.shape[1]))
    hs = [h]
    # unbind, not x_rest[:, t]: the backward of T selects would zero-fill T full-size gradients.
    for x_t in x_rest.unbind(1):
        h, cell = _lstm_gates(torch.addmm(x_t, h, w.T), cell)  # x_t [N or 1, 4H] broadcasts
        hs.append(h)
    return torch.stack(hs, dim=1)


def _lstm_final(input_gates: Tensor, w_hh: Tensor) -> Tensor:
    """Last hidden state ``[N, H]`` of a one-layer LSTM from zero state, given the input gates
    ``W_ih x_t + b_ih + b_hh`` ``[N, T, 4H]`` (same function as ``nn.LSTM``; the tests check it)."""
    x = input_gates.unbind(1)
    h, cell = _lstm_gates(x[0], input_gates.new_zeros(input_gates.shape[0], w_hh.shape[1]))
    for x_t in x[1:]:
        h, cell = _lstm_gates(torch.addmm(x_t, h, w_hh.T), cell)
    return h


# ------------------------------------------------------------------------------------------------ CVAE
class GoalCVAE(nn.Module):
    """CVAE over the goal ``g_r`` (m, relative to the first observed position). See the module docstring."""

    def __init__(self, **config) -> None:
        super().__init__()
        _check_kwargs(CVAEConfig, config)
        c = self.config = CVAEConfig(**config)
        obs_dim = 2 * c.obs_len
        bn = c.batch_norm
        self.theta_g = make_mlp((2, *c.goal_dims), batch_norm=bn, last_activation=True)
        self.theta_e = make_mlp((obs_dim + c.goal_dims[-1], *c.encoder_dims, 2 * c.latent_dim),
                                batch_norm=bn, last_activation=False)
        self.theta_d = make_mlp((obs_dim + c.latent_dim, *c.decoder_dims, 2), batch_norm=bn,
                                last_activation=False)
        # θ_d′, a narrower decoder fitted to θ_d (`learned.model.goal_distill`), as folded layers: when set, the
        # eval-mode prior (`sample_prior`) decodes with it. Not a parameter: training and the posterior use θ_d.
        self.distilled: list[tuple[Tensor, Tensor, bool]] | None = None

    # -- frames: what θ_e and θ_d read and what θ_d's output means
    def _heading_frame(self, X_r: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Origin (last observed position) ``[P, 2]``, unit heading ``e [P, 2]`` and the constant-velocity
        end point ``[P, 2]`` (relative to the first observed position, like ``X_r``)."""
        last = X_r[:, -1]
        v = last - X_r[:, -2] if X_r.shape[1] > 1 else torch.zeros_like(last)
        whole = last - X_r[:, 0]
        # The last displacement; for a pedestrian standing still at the end, the whole observed track; for
        # one that never moved, +x. Below 1 mm a direction is noise.
        d = torch.where(torch.linalg.vector_norm(v, dim=-1, keepdim=True) > 1e-3, v, whole)
        n = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
        e = torch.where(n > 1e-3, d / n.clamp_min(1e-3), torch.tensor([1.0, 0.0], dtype=X_r.dtype))
        return last, e, last + self.config.pred_len * v

    @staticmethod
    def _to_local(x: Tensor, e: Tensor) -> Tensor:
        """World vectors ``x [..., P, 2]`` in the frame (heading ``e [P, 2]``, left ``(-e_y, e_x)``)."""
        return torch.stack([x[..., 0] * e[:, 0] + x[..., 1] * e[:, 1],
                            x[..., 1] * e[:, 0] - x[..., 0] * e[:, 1]], dim=-1)

    def observation(self, X_r: Tensor) -> Tensor:
        """What θ_e and θ_d read of the observed track: ``[P, 2T]``. ``frame="first"`` (paper): ``X_r``
        flattened; ``"heading"``: the observed positions relative to the last one, in its heading frame."""
        if self.config.frame == "first":
            return X_r.flatten(1)
        last, e, _ = self._heading_frame(X_r)
        return self._to_local((X_r - last.unsqueeze(1)).transpose(0, 1), e).transpose(0, 1).flatten(1)

    def goal_target(self, X_r: Tensor, g_r: Tensor) -> Tensor:
        """A goal ``g_r [P, 2]`` (relative to the first observed position) as θ_g reads it and θ_d writes it:
        itself (``"first"``), or its offset from the constant-velocity end point in the heading frame."""
        if self.config.frame == "first":
            return g_r
        _, e, cv_end = self._heading_frame(X_r)
        return self._to_local(g_r - cv_end, e)

    def goal_from_output(self, X_r: Tensor, out: Tensor) -> Tensor:
        """The inverse of `goal_target` for θ_d's outputs ``out [k, P, 2]``: goals ``[k, P, 2]``."""
        if self.config.frame == "first":
            return out
        _, e, cv_end = self._heading_frame(X_r)
        out = out.to(X_r.dtype)
        world = torch.stack([out[..., 0] * e[:, 0] - out[..., 1] * e[:, 1],
                             out[..., 0] * e[:, 1] + out[..., 1] * e[:, 0]], dim=-1)
        return cv_end + world

    def encode(self, X_r: Tensor, g_r_GT: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior q(z | X_r, g): ``X_r [P, T, 2]``, ``g_r_GT [P, 2]`` -> ``mu, logvar [P, latent]``."""
        h = self.theta_e(torch.cat([self.observation(X_r), self.theta_g(self.goal_target(X_r, g_r_GT))], dim=1))
        mu, logvar = h.chunk(2, dim=1)
        return mu, logvar

    def decode(self, X_r: Tensor, z: Tensor) -> Tensor:
        """Goals ``[k, P, 2]`` from ``X_r [P, T, 2]`` and latents ``z [k, P, latent]``."""
        obs = self.observation(X_r).unsqueeze(0).expand(z.shape[0], -1, -1)
        return self.goal_from_output(X_r, _flat_mlp(self.theta_d, torch.cat([obs, z], dim=2)))

    def sample_prior(self, X_r: Tensor, k: int, generator: torch.Generator | None, *,
                     dtype: torch.dtype | None = None, rows_per_chunk: int = 4096,
                     window_of: Tensor | None = None, scale: float | None = None) -> Tensor:
        """Test-time goals ``[k, P, 2]``: z ~ N(0, α I) (one z per window and sample given ``window_of``;
        ``scale``: another standard deviation than √α, as the choice of α on validation tries).

        In eval mode θ_d runs with its batch norms folded into the linear layers (same function, less
        memory traffic), ``rows_per_chunk`` rows at a time (about 16 MB of activations: cache-friendly), and
        optionally in ``dtype`` (``torch.bfloat16`` uses the CPU's AMX/AVX-512 units, ~2.5x faster; goals
        then carry ~0.4 % relative rounding). The latents are drawn at once, so the result does not depend
        on the chunking.
        """
        z = shared_randn(k, X_r.shape[0], self.config.latent_dim, generator, X_r, window_of) \
            * (math.sqrt(self.config.test_variance) if scale is None else scale)
        if self.training:
            return self.decode(X_r, z)
        layers = self._folded_decoder(dtype or X_r.dtype)
        obs = self.observation(X_r).unsqueeze(0).expand(k, -1, -1)
        x = torch.cat([obs, z], dim=2).reshape(k * X_r.shape[0], -1)
        out = torch.empty(x.shape[0], 2, dtype=X_r.dtype, device=X_r.device)
        for start in range(0, x.shape[0], rows_per_chunk):
            h = x[start: start + rows_per_chunk].to(layers[0][0].dtype)
            for w, b, relu in layers:
                h = torch.addmm(b, h, w)
                if relu:
                    h.relu_()
            out[start: start + rows_per_chunk] = h
        return self.goal_from_output(X_r, out.reshape(k, X_r.shape[0], 2))

    def _folded_decoder(self, dtype: torch.dtype, full: bool = False) -> list[tuple[Tensor, Tensor, bool]]:
        """θ_d in eval mode as ``(W^T, b, relu)`` per layer, batch norm folded in; θ_d′ instead where it is set
        (`distilled`), unless ``full``."""
        if self.distilled is not None and not full:
            return [(w.to(dtype), b.to(dtype), relu) for w, b, relu in self.distilled]
        mods = list(self.theta_d)
        layers = []
        i = 0
        while i < len(mods):
            lin = mods[i]
            w, b = lin.weight.detach(), lin.bias.detach()
            i += 1
            if i < len(mods) and isinstance(mods[i], nn.BatchNorm1d):
                bn = mods[i]
                s = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
                w, b = w * s[:, None], (b - bn.running_mean) * s + bn.bias.detach()
                i += 1
            relu = i < len(mods) and isinstance(mods[i], nn.ReLU)
            i += int(relu)
            layers.append((w.T.contiguous().to(dtype), b.to(dtype), relu))
        return layers

    def sample_posterior(self, X_r: Tensor, g_r_GT: Tensor, k: int, generator: torch.Generator | None,
                         window_of: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """Training goals ``[k, P, 2]`` with z = μ + σ ε (ε shared per window given ``window_of``), and
        ``mu, logvar [P, latent]``."""
        mu, logvar = self.encode(X_r, g_r_GT)
        eps = shared_randn(k, mu.shape[0], mu.shape[1], generator, mu, window_of)
        z = mu.unsqueeze(0) + torch.exp(0.5 * logvar).unsqueeze(0) * eps
        return self.decode(X_r, z), mu, logvar


# ------------------------------------------------------------------------------------------- generator
@dataclass
class GeneratorOutput:
    """What the generator returns for k samples of P pedestrians.

    Attributes:
        rel: ``[k, P, L, 2]`` predicted displacements, m per step.
        force: ``[k, P, L, 2]`` predicted forces, m per step².
        traj: ``[k, P, L, 2]`` SoFGAN positions relative to the last observed position, m (cumsum of rel).
        ftraj: ``[k, P, L, 2]`` fSoFGAN positions relative to the last observed position, m.
        goals: ``[k, P, 2]`` the CVAE goals fed to φ2 (relative to the first observed position), or None.
        mu, logvar: ``[P, latent]`` the CVAE posterior when it was used (training), else None.
    """

    rel: Tensor
    force: Tensor
    traj: Tensor
    ftraj: Tensor
    goals: Tensor | None = None
    mu: Tensor | None = None
    logvar: Tensor | None = None


class Generator(nn.Module):
    """SoFGAN generator (with its CVAE when ``goal_input == "cvae"``). Build with ``Generator(**cfg)``."""

    def __init__(self, **config) -> None:
        super().__init__()
        _check_kwargs(GeneratorConfig, config)
        c = self.config = GeneratorConfig(**config)
        e = c.embedding_dim
        self.phi1 = nn.Linear(2, e)  # X_rel
        n_inputs = 1
        if c.goal_input != "none":
            self.phi2 = nn.Linear(2, e)  # f_goal or the CVAE goal
            n_inputs += 1
        if c.use_bins:
            self.phi3 = nn.Linear(2 * c.n_bins * 2, e)  # R_p, both bin sets
            n_inputs += 1
        if c.use_total_force:
            self.phi4 = nn.Linear(2, e)  # F_total_obs
            n_inputs += 1
        self.encoder = nn.LSTM(n_inputs * e, c.encoder_hidden, num_layers=1, batch_first=True)
        self.context = nn.Sequential(nn.Linear(c.encoder_hidden, c.decoder_hidden - c.noise_dim), nn.ReLU())
        self.dec_embedding = nn.Linear(4, e)  # [rel, force] of the previous step
        self.decoder = nn.LSTMCell(e, c.decoder_hidden)
        self.hidden2rel = nn.Linear(c.decoder_hidden, 2)
        self.hidden2force = nn.Linear(c.decoder_hidden, 2)
        self.cvae = GoalCVAE(**asdict(c.cvae)) if c.uses_cvae else None
        if c.goal_path == "pinned":
            # An untrained generator is exactly the constant-acceleration path to its goal (see _outputs).
            for head in (self.hidden2rel, self.hidden2force):
                nn.init.zeros_(head.weight)
                nn.init.zeros_(head.bias)

    # -- inputs
    def _tf(self, f: Tensor) -> Tensor:
        c = self.config
        return transform_forces(f, c.force_transform, c.force_scale, c.force_clip)

    def _goal_force_toward(self, goals: Tensor, batch) -> Tensor:
        """SPEC 2.1 goal force ``k (s ê - v)`` toward ``goals [k, P, 2]`` at every observed step:
        ``[k, P, T, 2]`` m/s²."""
        d = goals.unsqueeze(2) - batch.X_r.unsqueeze(0)  # [k, P, T, 2]
        n = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
        e_hat = torch.where(n >= 1e-9, d / n.clamp_min(1e-9), torch.zeros_like(d))
        s = batch.desired_speed.view(1, -1, 1, 1)
        return K_PERSON * (s * e_hat - batch.velocity.unsqueeze(0))

    def _input_gates(self, batch) -> tuple[Tensor, Tensor | None]:
        """Encoder input gates ``W_ih x_t + b_ih + b_hh`` split into the part shared by the samples
        ``[P, T, 4 H_enc]`` and, for CVAE goals with ``goal_encoding="offset"``, the matrix ``[2, 4 H_enc]``
        that maps a goal to its (time-constant) contribution.

        The encoder input is linear in each embedding, so ``W_ih [φ1; φ2; φ3; φ4]`` splits into one block
        per input; an offset goal ``φ2(g - X_r[t])`` contributes ``W_2 φ2.W g - W_2 φ2.W X_r[t]`` (+ bias).
        The k-dependent part is then one ``[kP, 2] x [2, 4H]`` product instead of an LSTM input pass over
        k·P sequences: the exact same function, computed for much less.
        """
        c = self.config
        e = c.embedding_dim
        w_ih = self.encoder.weight_ih_l0  # [4H, n E], blocks in the order of the parts below
        blocks = iter(w_ih.split(e, dim=1))
        gates = self.encoder.bias_ih_l0 + self.encoder.bias_hh_l0  # [4H]
        P, T = batch.X_rel.shape[:2]

        def add(w_block: Tensor, layer: nn.Linear, x: Tensor) -> Tensor:
            return x @ (w_block @ layer.weight).T + w_block @ layer.bias

        gates = gates + add(next(blocks), self.phi1, batch.X_rel)
        goal_matrix = None
        if c.goal_input == "force":
            gates = gates + add(next(blocks), self.phi2, self._tf(batch.f_goal))
        elif c.goal_input == "cvae":
            w2 = next(blocks)
            if c.goal_encoding == "offset":
                goal_matrix = (w2 @ self.phi2.weight).T  # [2, 4H]
                gates = gates - batch.X_r @ goal_matrix + w2 @ self.phi2.bias
        if c.use_bins:
            gates = gates + add(next(blocks), self.phi3, self._tf(batch.R_p).reshape(P, T, -1))
        if c.use_total_force:
            gates = gates + add(next(blocks), self.phi4, batch.F_total_obs)
        return gates, goal_matrix

    def encode(self, batch, goals: Tensor | None) -> Tensor:
        """Final encoder state: ``[P, H_enc]`` without CVAE goals, ``[k, P, H_enc]`` with ``goals [k, P, 2]``."""
        c = self.config
        gates, goal_matrix = self._input_gates(batch)  # [P, T, 4H]
        if c.goal_input != "cvae":
            return _lstm_final(gates, self.encoder.weight_hh_l0)
        if goals is None:
            raise ValueError("goal_input='cvae' needs goals [k, P, 2]")
        k, P = goals.shape[:2]
        T = gates.shape[1]
        if c.goal_encoding == "offset":
            per_sample = (goals @ goal_matrix).unsqueeze(2)  # [k, P, 1, 4H]: constant over t
        else:
            w2 = self.encoder.weight_ih_l0.split(c.embedding_dim, dim=1)[1]
            per_sample = self._tf(self._goal_force_toward(goals, batch)) @ (w2 @ self.phi2.weight).T \
                + w2 @ self.phi2.bias  # [k, P, T, 4H]
        x = (gates.unsqueeze(0) + per_sample).reshape(k * P, T, -1)
        return _lstm_final(x, self.encoder.weight_hh_l0).reshape(k, P, -1)

    # -- decoding
    def decode(self, batch, h_enc: Tensor, noise: Tensor, goals: Tensor | None = None) -> GeneratorOutput:
        """Decode ``h_enc [k, P, H_enc]`` (or ``[P, H_enc]``, shared by the samples) with ``noise
        [k, P, noise_dim]`` (``goals [k, P, 2]``: the end points of ``goal_path="pinned"``).

        The decoder feeds back the embedding of its own outputs, ``emb([rel, force])`` with ``[rel, force] =
        W_out h + b_out``: all linear. So from the second step on the LSTM gates are ``W_eff h + b_eff`` with
        ``W_eff = W_hh + W_ih W_emb W_out``, and the outputs are read from all hidden states at once after the
        loop. The tests hold this equal to the step-by-step form (``tests/network_reference.py``).
        """
        c = self.config
        k, P = noise.shape[:2]
        h, _, prev = self._decoder_start(batch, h_enc, noise)
        w_ih, w_hh = self.decoder.weight_ih, self.decoder.weight_hh
        w_out = torch.cat([self.hidden2rel.weight, self.hidden2force.weight], dim=0)  # [4, Hd]
        b_out = torch.cat([self.hidden2rel.bias, self.hidden2force.bias], dim=0)
        w_emb, b_emb = self.dec_embedding.weight, self.dec_embedding.bias
        b = self.decoder.bias_ih + self.decoder.bias_hh
        w_eff = w_hh + w_ih @ w_emb @ w_out  # [4Hd, Hd]
        b_eff = b + w_ih @ (w_emb @ b_out + b_emb)
        gates0 = self.dec_embedding(prev) @ w_ih.T + h @ w_hh.T + b
        hs = lstm_scan(gates0, b_eff.expand(1, c.pred_len - 1, -1), w_eff)  # [kP, L, Hd]
        out = hs @ w_out.T + b_out  # [kP, L, 4]
        return self._outputs(batch, out.reshape(k, P, c.pred_len, 4), goals)

    def _decoder_start(self, batch, h_enc: Tensor, noise: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        c = self.config
        k, P = noise.shape[:2]
        ctx = self.context(h_enc)
        if ctx.dim() == 2:
            ctx = ctx.unsqueeze(0).expand(k, -1, -1)
        h = torch.cat([ctx, noise], dim=-1).reshape(k * P, c.decoder_hidden)
        prev = torch.cat([batch.X_rel[:, -1], batch.F_total_obs[:, -1]], dim=-1)  # [P, 4]
        prev = prev.unsqueeze(0).expand(k, -1, -1).reshape(k * P, 4)
        return h, torch.zeros_like(h), prev

    def _outputs(self, batch, out: Tensor, goals: Tensor | None = None) -> GeneratorOutput:
        k = out.shape[0]
        rel, force = out[..., :2], out[..., 2:]
        v0 = batch.X_rel[:, -1]
        if self.config.goal_path == "pinned":
            if goals is None:
                raise ValueError("goal_path='pinned' needs goals [k, P, 2]")
            base, shape = goal_path_baseline(v0, goals - batch.X_r[None, :, -1], self.config.pred_len)
            d_traj = torch.cumsum(rel, dim=2)
            d_ftraj = integrate_forces(force, torch.zeros_like(v0).expand(k, -1, -1))
            # Corrections bent so that they vanish at the last step: both paths end on the goal.
            traj = base + d_traj - shape * d_traj[:, :, -1:]
            ftraj = base + d_ftraj - shape * d_ftraj[:, :, -1:]
            rel = torch.diff(traj, dim=2, prepend=torch.zeros_like(traj[:, :, :1]))
            return GeneratorOutput(rel=rel, force=force, traj=traj, ftraj=ftraj)
        if self.config.rel_residual:
            rel = rel + batch.X_rel[None, :, -1:]
        traj = torch.cumsum(rel, dim=2)
        ftraj = integrate_forces(force, v0.unsqueeze(0).expand(k, -1, -1))
        return GeneratorOutput(rel=rel, force=force, traj=traj, ftraj=ftraj)

    def noise(self, k: int, P: int, generator: torch.Generator | None, like: Tensor,
              window_of: Tensor | None = None) -> Tensor:
        """``[k, P, noise_dim]`` standard normal noise, one draw per pedestrian and sample, or per window and
        sample with ``latent_sharing="window"`` when ``window_of [P]`` is given."""
        share = window_of if self.config.latent_sharing == "window" else None
        return shared_randn(k, P, self.config.noise_dim, generator, like, share)

    def shared_windows(self, batch) -> Tensor | None:
        """``batch.window_of`` when latents are shared per window (``latent_sharing="window"``), else None."""
        return batch.window_of if self.config.latent_sharing == "window" else None

    def sample_goals(self, batch, k: int, generator: torch.Generator | None, *, posterior: bool
                     ) -> tuple[Tensor | None, Tensor | None, Tensor | None]:
        """CVAE goals ``[k, P, 2]`` (None without a CVAE) and, from the posterior, ``mu, logvar [P, latent]``."""
        if self.cvae is None:
            return None, None, None
        share = self.shared_windows(batch)
        if posterior:
            return self.cvae.sample_posterior(batch.X_r, batch.g_r_GT, k, generator, share)
        return self.cvae.sample_prior(batch.X_r, k, generator, window_of=share), None, None

    def run(self, batch, goals: Tensor | None, noise: Tensor) -> GeneratorOutput:
        """The deterministic part: trajectories for given goals ``[k, P, 2]`` (None without a CVAE) and
        ``noise [k, P, noise_dim]``."""
        k, P = noise.shape[:2]
        if noise.shape != (k, P, self.config.noise_dim) or P != batch.X_rel.shape[0]:
            raise ValueError(f"noise has shape {tuple(noise.shape)}, expected (k, {batch.X_rel.shape[0]}, "
                             f"{self.config.noise_dim})")
        if self.cvae is not None:
            if goals is None or goals.shape != (k, P, 2):
                raise ValueError(f"goals must have shape {(k, P, 2)}, got "
                                 f"{None if goals is None else tuple(goals.shape)}")
        elif goals is not None:
            raise ValueError("this generator has no CVAE (goal_input != 'cvae'); goals must be None")
        out = self.decode(batch, self.encode(batch, goals), noise, goals)
        out.goals = goals
        return out

    def forward(self, batch, k: int, generator: torch.Generator | None = None, *, goals: Tensor | None = None,
                posterior: bool | None = None) -> GeneratorOutput:
        """k samples for every pedestrian of ``batch`` (a `learned.model.batching.Batch`).

        Args:
            batch: the observed inputs (``g_r_GT`` is read only when the CVAE posterior is used).
            k: samples per pedestrian.
            generator: the source of latents (drawn first) and noise.
            goals: ``[k, P, 2]`` CVAE goals to use instead of sampling them (k-means centres).
            posterior: draw CVAE goals from the posterior (needs ``g_r_GT``); default: in training mode.
        """
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        P = batch.X_rel.shape[0]
        mu = logvar = None
        if goals is None and self.cvae is not None:
            goals, mu, logvar = self.sample_goals(batch, k, generator,
                                                  posterior=self.training if posterior is None else posterior)
        out = self.run(batch, goals, self.noise(k, P, generator, batch.X_rel, batch.window_of))
        out.mu, out.logvar = mu, logvar
        return out


# --------------------------------------------------------------------------------------- discriminator
class Discriminator(nn.Module):
    """Scores a 20-step relative trajectory. Build with ``Discriminator(**cfg)``."""

    def __init__(self, **config) -> None:
        super().__init__()
        _check_kwargs(DiscriminatorConfig, config)
        c = self.config = DiscriminatorConfig(**config)
        self.embedding = nn.Linear(2, c.embedding_dim)
        self.encoder = nn.LSTM(c.embedding_dim, c.hidden, num_layers=1, batch_first=True)
        self.psi = make_mlp((c.hidden, *c.mlp_dims, 1), batch_norm=c.batch_norm, last_activation=False)

    def forward(self, obs_rel: Tensor, pred_rel: Tensor) -> Tensor:
        """Logits ``[P]`` of ``obs_rel [P, T, 2]`` followed by ``pred_rel [P, L, 2]`` (m per step)."""
        traj = torch.cat([obs_rel, pred_rel], dim=1)
        _, (h, _) = self.encoder(self.embedding(traj))
        return self.psi(h[0]).squeeze(-1)
