"""The combined predictor as a library: social forces from `sfm`, then the SoFGAN head.

>>> from learned import Predictor
>>> predictor = Predictor.from_pretrained("zara1")               # the shipped weights, 2 threads
>>> result = predictor.predict({7: [[1.0, 2.0], [1.4, 2.0], [1.8, 2.1]], 9: [[5.0, 1.0], [4.6, 1.0]]},
...                            samples=20, seed=0)
>>> result[7].shape                                               # 20 samples of 12 steps of 0.4 s
(20, 12, 2)

`Predictor.predict` takes the recent positions of everybody in the scene on the dataset's 0.4 s grid (an
array with a validity mask, or a mapping of track id to positions), optional robots (agents that exert
forces but are not predicted) and static obstacles, and returns a `PredictionResult`: k samples of the next
12 positions of every track, their time stamps, and the force-integrated (fSoFGAN) samples. How the inputs
become features: `learned.features.tracks`; how the network runs fast on a CPU: `learned.runtime.inference`;
the choices and the measured latency: docs/predictor.md. For a tracker that delivers one frame at a time at
any rate, see `learned.runtime.online.OnlinePredictor`.
"""
from __future__ import annotations

import dataclasses
import math
import os
import threading
from collections.abc import Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from time import perf_counter
from typing import Any

import numpy as np
import torch

import sfm
from learned.features.tracks import PADDINGS, Padding, StepForces, scene_features
from learned.model.batching import Batch, WindowSet
from learned.model.checkpoint import GENERATOR_FILE, WEIGHTS_ROOT, load_generator
from learned.model.networks import Generator
from learned.model.options import N_CANDIDATES, SamplingOptions
from learned.model.rollout import ROLLOUT_FILE, RolloutParams, Robots, Surroundings
from learned.model.sampling import sample
from learned.protocol.data import DT
from learned.runtime.inference import FastGenerator, Precision, resolve_precision, sample_fast

TrackId = int | str
PARALLEL_FEATURES = 5000  # agents in a scene from which the engine runs on several threads (see Predictor._threads)
# Agents of a scene rollout (k samples x (people + robots)) from which it runs on the predictor's threads: its
# steps are heavier than a feature step's (contact sub-steps); quiet, 2 threads against 1 in the counter-flow
# room of bench.pipeline: 48 against 56 ms at 400 agents, 199 against 279 ms at 2 000. Below 1 000 one
# thread: beside a busy process each of a rollout's ~200 parallel steps can wait a time slice for its second
# thread (bench/shared_cpu.py), which costs far more than the quiet machine's 8 ms at 400 agents.
PARALLEL_ROLLOUT = 1000
ObstaclesLike = Any  # sfm.Obstacles, shapely geometries, a ROS map .yaml or a .wkt file, or None


# ------------------------------------------------------------------------------------------------ inputs
def check_track_id(value, what: str = "track id") -> TrackId:
    """``value`` as a track id (int or str; numpy integers become int), else TypeError naming it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer, str)):
        raise TypeError(f"{what} {value!r} has type {type(value).__name__}; track ids must be int or str")
    return int(value) if isinstance(value, np.integer) else value


def as_obstacles(obstacles: ObstaclesLike) -> sfm.Obstacles | None:
    """Obstacles from what a user has at hand.

    Args:
        obstacles: None; an `sfm.Obstacles`; a shapely geometry or an iterable of them (Polygon,
            MultiPolygon, LineString: world metres); or a path to a ROS ``map_server`` YAML (occupancy grid,
            `sfm.Obstacles.from_occupancy_grid`) or to a ``.wkt`` file (one geometry per line, as
            ``learned/protocol/assets/scenes/*/obstacles_*.wkt``).
    """
    if obstacles is None or isinstance(obstacles, sfm.Obstacles):
        return obstacles
    if isinstance(obstacles, (str, os.PathLike)):
        path = Path(obstacles)
        if path.suffix.lower() in (".yaml", ".yml"):
            return sfm.Obstacles.from_occupancy_grid(path)
        if path.suffix.lower() == ".wkt":
            from learned.protocol.scenes import read_wkt

            return sfm.Obstacles.from_geometries(read_wkt(path))
        raise ValueError(f"obstacle file {path} must be a ROS map .yaml or a .wkt file")
    if hasattr(obstacles, "geom_type"):  # one shapely geometry
        return sfm.Obstacles.from_geometries([obstacles])
    if isinstance(obstacles, Iterable):
        return sfm.Obstacles.from_geometries(list(obstacles))
    raise ValueError(f"cannot make obstacles from a {type(obstacles).__name__}: pass sfm.Obstacles, shapely "
                     "geometries, a ROS map .yaml or a .wkt file")


def _track_array(name: str, values, track) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} {track!r}: positions must be numbers of shape (T, 2): {exc}") from exc
    if a.ndim == 1 and a.shape == (2,):
        a = a[None]
    if a.ndim != 2 or a.shape[1] != 2 or len(a) == 0:
        raise ValueError(f"{name} {track!r}: positions must have shape (T, 2) with T >= 1, got {a.shape}")
    if not np.isfinite(a).all():
        step = int(np.flatnonzero(~np.isfinite(a).all(1))[0])
        raise ValueError(f"{name} {track!r} has NaN or inf at step {step} of {len(a)} (the mapping form takes "
                         "only observations; use the array form with a mask for missed detections)")
    return a


def _from_mapping(name: str, tracks: Mapping, steps: int | None = None
                  ) -> tuple[list[TrackId], np.ndarray, np.ndarray]:
    """Right-aligned ``[N, S, 2]`` positions and ``[N, S]`` mask from ``{id: (T_i, 2)}`` (last row = now)."""
    ids = [check_track_id(i, name) for i in tracks]
    arrays = [_track_array(name, v, i) for i, v in zip(ids, tracks.values())]
    lengths = np.array([len(a) for a in arrays], dtype=np.int64)
    S = steps if steps is not None else (int(lengths.max()) if len(arrays) else 1)
    lengths_c = np.minimum(lengths, S)
    pos = np.zeros((len(arrays), S, 2))
    mask = np.zeros((len(arrays), S), dtype=bool)
    if arrays:
        flat = np.concatenate([a[len(a) - n:] for a, n in zip(arrays, lengths_c)])
        row = np.repeat(np.arange(len(arrays)), lengths_c)
        col = S - lengths_c[row] + (np.arange(len(flat)) - np.repeat(np.cumsum(lengths_c) - lengths_c, lengths_c))
        pos[row, col] = flat
        mask[row, col] = True
    return ids, pos, mask


def _robots(robots, robot_mask, S: int) -> tuple[np.ndarray, np.ndarray]:
    """Robot positions ``[R, S, 2]`` and mask ``[R, S]`` on the history's grid (see `Predictor.predict`)."""
    if robots is None:
        return np.zeros((0, S, 2)), np.zeros((0, S), bool)
    if isinstance(robots, Mapping):
        _, pos, mask = _from_mapping("robot", robots, S)
        return pos, mask
    try:
        a = np.asarray(robots, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"robots must be numbers: {exc}") from exc
    if a.ndim == 1 and a.shape == (2,):
        a = a[None]
    if a.ndim == 2 and a.shape[1] == 2:  # current positions only: present at the last step
        if not np.isfinite(a).all():
            raise ValueError(f"robots has NaN or inf at row {int(np.flatnonzero(~np.isfinite(a).all(1))[0])}")
        pos = np.zeros((len(a), S, 2))
        pos[:, -1] = a
        mask = np.zeros((len(a), S), bool)
        mask[:, -1] = True
        return pos, mask
    if a.ndim == 3 and a.shape[2] == 2:
        if a.shape[1] != S:
            raise ValueError(f"robots has {a.shape[1]} steps but the history has {S}")
        mask = np.ones(a.shape[:2], bool) if robot_mask is None else np.asarray(robot_mask)
        return a, mask
    raise ValueError(f"robots must have shape (R, 2), (R, S, 2) or be a mapping of robot id to (T, 2); "
                     f"got {a.shape}")


# ------------------------------------------------------------------------------------------------ result
@dataclass(frozen=True, eq=False)
class PredictionResult:
    """Predictions of N tracks at one instant.

    Attributes:
        ids: the N predicted track ids (mapping keys, or row indices of an array history), in input order.
        samples: ``[k, N, L, 2]`` m, SoFGAN samples of the next L = 12 positions (world frame).
        force_samples: ``[k, N, L, 2]`` m, the fSoFGAN samples: the predicted forces integrated twice from
            the last observed position and velocity.
        times: ``[L]`` s, the time of each predicted position: ``time + 0.4 * (1 .. L)``.
        time: s, the time of the last observation.
        last_positions: ``[N, 2]`` m, where each track is now.
        observed: ``[N]`` observed steps each prediction read (out of 8; fewer were padded).
        skipped: ids observed now but not predicted: fewer than 2 observations (or not a target).
        sampling: ``"direct"`` or ``"kmeans"``.
        seed: the seed the samples were drawn with (pass it back to `Predictor.predict` to repeat them).
        precision: ``"bf16"``, ``"fp32"`` or ``"exact"``.
        timings: seconds spent in ``features``, ``network``, ``kmeans``, ``rollout``, ``other`` and ``total``.
        path: how the samples reach their goals: ``"rollout"`` (the scene rollout) or ``"generator"``.
    """

    ids: tuple
    samples: np.ndarray
    force_samples: np.ndarray
    times: np.ndarray
    time: float
    last_positions: np.ndarray
    observed: np.ndarray
    skipped: tuple = ()
    sampling: str = "direct"
    seed: int = 0
    precision: str = "fp32"
    timings: dict = field(default_factory=dict)
    path: str = "generator"

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {i: n for n, i in enumerate(self.ids)})
        for a in (self.samples, self.force_samples, self.times, self.last_positions, self.observed):
            a.flags.writeable = False

    def __len__(self) -> int:
        return len(self.ids)

    def __contains__(self, track_id) -> bool:
        return track_id in self._index

    def index(self, track_id) -> int:
        """The position of ``track_id`` in ``ids``; KeyError if it was not predicted."""
        try:
            return self._index[track_id]
        except KeyError:
            raise KeyError(f"track {track_id!r} was not predicted (predicted: {len(self.ids)} tracks"
                           + (f"; skipped: {list(self.skipped)[:10]}" if self.skipped else "") + ")") from None

    def __getitem__(self, track_id) -> np.ndarray:
        """``[k, L, 2]`` samples of one track."""
        return self.samples[:, self.index(track_id)]

    @property
    def k(self) -> int:
        return self.samples.shape[0]

    def best(self, ground_truth=None, *, force: bool = False) -> np.ndarray:
        """One trajectory per track, ``[N, L, 2]``.

        Args:
            ground_truth: ``[N, L, 2]`` (or a mapping id -> ``[L, 2]``): then the sample closest to it (smallest
                mean displacement: the best-of-k of mADE, agent mode). Without it, the medoid sample: the one
                with the smallest mean displacement to the other samples, a point estimate that no outlier
                sample can drag.
            force: choose among the fSoFGAN samples instead.
        """
        s = self.force_samples if force else self.samples
        k, N = s.shape[:2]
        if N == 0:
            return s[0].copy()
        if ground_truth is not None:
            if isinstance(ground_truth, Mapping):
                ground_truth = np.stack([np.asarray(ground_truth[i], dtype=np.float64) for i in self.ids])
            gt = np.asarray(ground_truth, dtype=np.float64)
            if gt.shape != s.shape[1:]:
                raise ValueError(f"ground_truth has shape {gt.shape}, expected {s.shape[1:]}")
            score = np.linalg.norm(s - gt[None], axis=-1).mean(-1)  # [k, N]
        else:
            d = np.linalg.norm(s[:, None] - s[None], axis=-1).mean(-1)  # [k, k, N]
            score = d.sum(1)
        return s[score.argmin(0), np.arange(N)]

    def to_dict(self, *, force: bool = True) -> dict:
        """Plain Python data (JSON-serialisable: ``json.dumps`` turns int ids into strings)."""
        tracks = {}
        for n, i in enumerate(self.ids):
            entry = {"last_position": self.last_positions[n].tolist(), "observed": int(self.observed[n]),
                     "samples": self.samples[:, n].tolist()}
            if force:
                entry["force_samples"] = self.force_samples[:, n].tolist()
            tracks[i] = entry
        return {"time": float(self.time), "times": self.times.tolist(), "sampling": self.sampling,
                "seed": int(self.seed), "precision": self.precision, "samples": int(self.k),
                "skipped": list(self.skipped), "tracks": tracks}


# --------------------------------------------------------------------------------------------- predictor
class Predictor:
    """SoFGAN on tracked people: features by `sfm`, samples by the network (see the module docstring).

    Args:
        model: a trained `learned.model.networks.Generator` (put in eval mode).
        threads: CPU threads for the engine and the network (None: leave torch's and Numba's settings).
            ``predict`` sets torch's and Numba's thread counts of the calling thread to this, and runs the
            network's pedestrian blocks on a pool of this many threads.
        precision: ``"auto"`` (bfloat16 where the CPU has AMX or AVX512-BF16, else float32), ``"bf16"``,
            ``"fp32"``, or ``"exact"`` (the model's own code: `learned.model.sampling.sample`, bit for bit).
        obstacles: the static obstacles used when ``predict`` gets none (see `as_obstacles`).
        params: engine parameters of the features (``sfm.Params()``, those the network was trained with).
        padding: ``"cv"`` or ``"still"``: how tracks shorter than 8 observations are padded (`learned.features.tracks`).
    """

    def __init__(self, model: Generator, *, threads: int | None = 2, precision: Precision = "auto",
                 obstacles: ObstaclesLike = None, params: sfm.Params | None = None, padding: Padding = "cv",
                 rollout: RolloutParams | None = None) -> None:
        if not isinstance(model, Generator):
            raise ValueError(f"model must be a learned.model.Generator, got {type(model).__name__}")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
        if padding not in PADDINGS:
            raise ValueError(f"padding must be one of {PADDINGS}, got {padding!r}")
        if params is not None and not isinstance(params, sfm.Params):
            raise ValueError(f"params must be an sfm.Params, got {type(params).__name__}")
        if rollout is not None and not isinstance(rollout, RolloutParams):
            raise ValueError(f"rollout must be a learned.model.rollout.RolloutParams, got {type(rollout).__name__}")
        if rollout is not None and model.cvae is None:
            raise ValueError("the scene rollout needs a model with a CVAE goal module")
        self.model = model.eval()
        self.rollout = rollout
        self.precision = resolve_precision(precision)
        self.threads = threads
        self.obstacles = as_obstacles(obstacles)
        self.params = sfm.DEFAULT_PARAMS if params is None else params
        self.padding = padding
        self.obs_len = model.config.obs_len
        self.pred_len = model.config.pred_len
        self.n_bins = model.config.n_bins
        self._fast = None if self.precision == "exact" else FastGenerator(self.model, self.precision)
        self._pool: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()  # one prediction at a time: calls from several threads queue up

    # -- construction
    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, **kwargs) -> Predictor:
        """A predictor from a generator file (or a folder holding ``generator.safetensors``); ``kwargs``
        are the constructor's, and ``goal_decoder``: ``"distilled"`` (default: the narrower CVAE goal decoder
        fitted beside the weights, ``goal_decoder.safetensors``, where there is one) or ``"full"``
        (`learned.model.checkpoint.load_generator`). The scene rollout fitted beside the weights
        (``rollout.json``) is its decoder unless ``rollout`` is passed (``rollout=None`` keeps the generator)."""
        folder = Path(path) if Path(path).is_dir() else Path(path).parent
        if "rollout" not in kwargs and (folder / ROLLOUT_FILE).is_file():
            kwargs["rollout"] = RolloutParams.load(folder)
        goal_decoder = kwargs.pop("goal_decoder", "distilled")
        return cls(load_generator(path, goal_decoder=goal_decoder), **kwargs)

    @property
    def path(self) -> str:
        """How predictions reach their goals by default: ``"rollout"`` (with fitted rollout dynamics, a social
        force simulation of each sample's scene: people, robots, obstacles) or ``"generator"``."""
        return "rollout" if self.rollout is not None else "generator"

    @classmethod
    def from_pretrained(cls, name: str = "zara1", **kwargs) -> Predictor:
        """A predictor with the weights shipped in ``learned/weights/<name>`` (e.g. ``"zara1"``)."""
        path = WEIGHTS_ROOT / name / GENERATOR_FILE
        if not path.is_file():
            known = sorted(p.parent.name for p in WEIGHTS_ROOT.glob(f"*/{GENERATOR_FILE}"))
            raise ValueError(f"no shipped weights named {name!r} (shipped: {known})")
        return cls.from_checkpoint(path, **kwargs)

    def close(self) -> None:
        """Stop the worker threads (a later ``predict`` starts them again)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __enter__(self) -> Predictor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @contextmanager
    def _threads(self, n_agents: int):
        """The thread settings of one prediction, restored afterwards; yields the worker pool (or None).

        The network's parallelism is coarse: blocks of pedestrians on ``threads`` workers, each running
        torch single-threaded. torch's own (OpenMP) parallelism is off in the calling thread, and the
        engine's is used only for scenes of `PARALLEL_FEATURES` agents or more: the barrier of every small
        OpenMP region waits for a descheduled thread, and on a CPU shared with other processes that made a
        2-thread replay of ZARA1 15x slower than a 1-thread one (docs/predictor.md).
        """
        if self.threads is None:
            yield None
            return
        import numba

        torch_before, numba_before = torch.get_num_threads(), numba.get_num_threads()
        torch.set_num_threads(self.threads if self._fast is None else 1)  # "exact": torch's own parallelism
        numba.set_num_threads(min(self.threads if n_agents >= PARALLEL_FEATURES else 1,
                                  numba.config.NUMBA_NUM_THREADS))
        if self.threads > 1 and self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="sofgan")
        try:
            yield self._pool if self.threads > 1 and self._fast is not None else None
        finally:
            torch.set_num_threads(torch_before)
            numba.set_num_threads(numba_before)

    @contextmanager
    def _rollout_threads(self, n_agents: int):
        """The engine on the predictor's threads for a rollout of `PARALLEL_ROLLOUT` agents or more (inside
        `_threads`, which restores the setting)."""
        if self.threads is not None and n_agents >= PARALLEL_ROLLOUT:
            import numba

            before = numba.get_num_threads()
            numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))
            try:
                yield
            finally:
                numba.set_num_threads(before)
        else:
            yield

    def warmup(self, *, large_scenes: bool = False, samplings: tuple[str, ...] = ("direct", "kmeans")) -> None:
        """Prepare for real time: compile the kernels (seconds, once per machine: Numba caches them), build
        every bfloat16 product shape (`learned.runtime.inference.FastGenerator.warmup`, 1-3 s per process) and run
        one small prediction of each sampling method, so that no later frame pays for any of it.

        The engine runs scenes below its thresholds on one thread, with kernels compiled without
        ``parallel`` (`sfm._threads.serial`; they compile 2-3x faster). A frame whose rollout has
        `PARALLEL_ROLLOUT` agents or more (50 people with 20 samples) runs the parallel kernels, which compile
        on their first use, once per machine; ``large_scenes=True`` compiles them here too (with more than
        one thread). ``samplings``: the sampling methods to prepare (the k-means kernels take about 10 s to
        compile the first time; a caller that only samples directly passes ``("direct",)``)."""
        if not samplings or any(s not in ("direct", "kmeans") for s in samplings):
            raise ValueError(f"samplings must name 'direct' and/or 'kmeans', got {samplings!r}")
        # The engine's kernels first, compiled in as many processes as this predictor has threads where the
        # Numba cache lacks them (a first run after installation; `sfm.precompile`).
        threads = self.threads or 1
        sfm.precompile(min(threads, os.cpu_count() or 1), parallel_kernels=large_scenes and threads > 1)
        if self._fast is not None:
            with self._threads(0):
                self._fast.warmup()
        from shapely.geometry import box

        # 60 people (above the engine's all-pairs threshold: its cell-grid kernels load too), a robot and an
        # obstacle, so that every kernel a real scene needs is compiled or loaded here.
        lanes = np.arange(60) % 6
        start = np.column_stack([np.arange(60) // 6 * 1.0, lanes * 1.2])
        walk = start[:, None] + np.arange(8)[None, :, None] * np.array([0.5, 0.02])
        obstacles = self.obstacles if self.obstacles is not None else as_obstacles([box(3.0, -3.0, 4.0, -2.0)])
        for sampling in samplings:
            self.predict(walk, samples=2, sampling=sampling, seed=0, n_candidates=20, robots=[[4.0, 3.0]],
                         obstacles=obstacles)
        if large_scenes and self.threads is not None and self.threads > 1:
            many = np.tile(walk, (PARALLEL_ROLLOUT // 60 + 1, 1, 1)) + np.repeat(
                np.arange(PARALLEL_ROLLOUT // 60 + 1), 60)[:, None, None] * np.array([0.0, 10.0])
            self.predict(many, samples=2, sampling="direct", seed=0, robots=[[4.0, 3.0]], obstacles=obstacles)

    # -- prediction
    def predict(
        self,
        history,
        *,
        mask: np.ndarray | None = None,
        obstacles: ObstaclesLike = None,
        robots=None,
        robot_mask: np.ndarray | None = None,
        samples: int | None = None,
        sampling: str | None = None,
        seed: int | None = None,
        time: float = 0.0,
        targets=None,
        n_candidates: int | None = None,
        step_cache: StepForces | None = None,
        options: SamplingOptions | None = None,
        robot_plans=None,
    ) -> PredictionResult:
        """k samples of the next 12 positions (0.4 s apart) of every track observed now.

        Args:
            history: the scene's tracks on the 0.4 s grid, the last step being now. Either an array
                ``[N, T, 2]`` (m; rows are tracks, ids are row indices) with ``mask``, or a mapping
                ``{track_id: [T_i, 2]}`` of each track's recent positions, oldest first, the last one now
                (ids int or str). Tracks with fewer than 8 observations are padded (``padding``), those with
                fewer than 2 or not observed now are not predicted but still exert forces where observed;
                longer histories are cut to the last 8 steps (the step before them gives the first velocity).
            mask: ``[N, T]`` bool for an array history: which entries are observations (None: all; entries
                outside the mask may be NaN). A gap between two observations is interpolated.
            obstacles: static obstacles for this call (see `as_obstacles`; default: the predictor's). Pass an
                `sfm.Obstacles` to avoid converting geometries at every call.
            robots: agents that exert the person <- robot forces (SPEC 2.4) and are not predicted:
                ``[R, 2]`` (present now only, at rest), ``[R, T, 2]`` on the history's grid (with
                ``robot_mask``), or a mapping ``{robot_id: [T_r, 2]}`` aligned like a mapping history.
            robot_mask: ``[R, T]`` bool for ``[R, T, 2]`` robots.
            samples: k (default 20).
            sampling: ``"direct"`` (k generator samples; the default) or ``"kmeans"`` (``n_candidates`` CVAE
                goals clustered into k, SPEC 6).
            seed: seeds the samples; None draws a fresh seed (reported in the result).
            time: s, the time of the last step (only for the result's time stamps).
            targets: the ids to predict (default: every track that can be); the others are context.
            n_candidates: for ``"kmeans"`` (default 1000).
            options: the three above as one `learned.model.options.SamplingOptions` (what `OnlinePredictor`
                passes), instead of them.
            step_cache: a `learned.features.tracks.StepForces` kept between calls on a sliding history:
                the engine's forces of a step seen before are taken from it (the same result; what
                `OnlinePredictor` does).
            robot_plans: ``[R, L, 2]`` m, where each robot of ``robots`` (in their order) will be at the next
                L = 12 steps: the scene rollout moves the people among the robots along these paths ("what do
                the people do if I take this path?"). None: each robot keeps its last observed velocity (at
                rest with one observation). A plan shorter than 12 steps holds its last point.

        Raises:
            ValueError: bad shapes or values (NaN, an unknown option); TypeError: a track id that is not
                an int or a str.
        """
        opts = self.sampling_options(options, samples, sampling, n_candidates)
        with self._lock:
            return self._predict(history, mask, obstacles, robots, robot_mask, opts, seed, time, targets,
                                 step_cache, robot_plans)

    def sampling_options(self, options: SamplingOptions | None = None, samples: int | None = None,
                         sampling: str | None = None, n_candidates: int | None = None) -> SamplingOptions:
        """`sampling_options` with this predictor's decoder (`path`) and rollout dynamics when the caller
        gives keywords rather than whole options."""
        opts = sampling_options(options, samples, sampling, n_candidates)
        if options is None and self.rollout is not None:
            opts = dataclasses.replace(opts, path="rollout", rollout=self.rollout)
        elif opts.path == "rollout" and opts.rollout is None:
            opts = dataclasses.replace(opts, rollout=self.rollout or RolloutParams())
        return opts

    def _predict(self, history, mask, obstacles, robots, robot_mask, opts: SamplingOptions, seed, time, targets,
                 step_cache: StepForces | None = None, robot_plans=None) -> PredictionResult:
        t0 = perf_counter()
        seed = _check_time_and_seed(time, seed)
        ids, pos, valid = _history(history, mask)
        rpos, rmask = _robots(robots, robot_mask, pos.shape[1])
        target_mask = _target_mask(targets, ids)
        obst = self.obstacles if obstacles is None else as_obstacles(obstacles)
        with self._threads(len(pos) + len(rpos)) as pool:
            sf = scene_features(pos, valid, targets=target_mask, robots=rpos, robot_valid=rmask, obstacles=obst,
                                params=self.params, padding=self.padding, obs_len=self.obs_len, n_bins=self.n_bins,
                                cache=step_cache)
            timings = {"features": perf_counter() - t0, "network": 0.0, "kmeans": 0.0, "rollout": 0.0, "other": 0.0}
            surroundings = None
            if opts.path == "rollout":
                surroundings = Surroundings(obst, _robot_paths(rpos, rmask, robot_plans, self.pred_len))
            traj, ftraj = self._sample(sf, opts, seed, pool, timings, surroundings)
        t3 = perf_counter()
        last = sf.last_pos
        predicted = np.zeros(len(ids), bool)
        predicted[sf.rows] = True
        samples, force_samples = (np.asarray(t, dtype=np.float64) for t in (traj, ftraj))
        samples += last[None, :, None]  # in place: at N = 2000 a fresh [20, P, 12, 2] costs 4.5 ms
        force_samples += last[None, :, None]
        result = PredictionResult(
            ids=tuple(ids[i] for i in sf.rows),
            samples=samples,
            force_samples=force_samples,
            times=float(time) + DT * np.arange(1, self.pred_len + 1),
            time=float(time),
            last_positions=last,
            observed=sf.observed,
            skipped=tuple(ids[i] for i in np.flatnonzero(_visible(pos, valid) & ~predicted)),
            sampling=opts.method,
            seed=seed,
            precision=self.precision,
            timings=timings,
            path=opts.path,
        )
        timings["other"] += perf_counter() - t3
        timings["total"] = perf_counter() - t0
        return result

    def _sample(self, sf, opts: SamplingOptions, seed: int, pool: ThreadPoolExecutor | None, timings: dict,
                surroundings: Surroundings | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``[k, P, L, 2]`` SoFGAN and fSoFGAN samples relative to the last positions of the P tracks of
        ``sf`` (`learned.features.tracks.SceneFeatures`), adding the seconds spent to ``timings``."""
        P, L = len(sf.rows), self.pred_len
        if P == 0:
            return np.zeros((opts.k, 0, L, 2)), np.zeros((opts.k, 0, L, 2))
        batch = Batch.from_features(sf.features, sf.last_pos, pred_len=L)
        gen = torch.Generator().manual_seed(seed)
        robots = 0 if surroundings is None or surroundings.robots is None else len(surroundings.robots.path)
        with self._rollout_threads(opts.k * (P + robots) if opts.path == "rollout" else 0):
            if self._fast is None:
                t2 = perf_counter()
                s = sample(self.model, WindowSet.from_batch(batch), opts, generator=gen, surroundings=surroundings)
                timings["network"] = perf_counter() - t2
                return s.traj, s.ftraj
            s = sample_fast(self._fast, batch, opts, generator=gen, pool=pool, surroundings=surroundings)
        timings.update(network=s.timings.network, kmeans=s.timings.kmeans, rollout=s.timings.rollout,
                       other=s.timings.other)
        return s.traj, s.ftraj


def sampling_options(options: SamplingOptions | None, samples: int | None = None, sampling: str | None = None,
                     n_candidates: int | None = None) -> SamplingOptions:
    """The options of a prediction: ``options`` whole, or made (and checked) from a caller's three
    keywords, with the predictor's defaults (20 samples, direct, 1000 candidates) for those left out."""
    loose = {"samples": samples, "sampling": sampling, "n_candidates": n_candidates}
    if options is not None:
        given = [name for name, value in loose.items() if value is not None]
        if given:
            raise ValueError(f"pass either options or {', '.join(given)}, not both")
        if not isinstance(options, SamplingOptions):
            raise ValueError(f"options must be a learned.model.options.SamplingOptions, got {type(options).__name__}")
        return options
    return SamplingOptions(20 if samples is None else samples, "direct" if sampling is None else sampling,
                           N_CANDIDATES if n_candidates is None else n_candidates)


def _robot_paths(rpos: np.ndarray, rmask: np.ndarray, plans, pred_len: int) -> Robots | None:
    """The robots present now (``rpos [R, S, 2]``, ``rmask [R, S]``) along their plans ``[R, L, 2]``, or, without
    plans, at their last observed velocity (`learned.model.rollout.Robots`); None without robots."""
    R = len(rpos)
    if plans is not None:
        try:
            plans = np.asarray(plans, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"robot_plans must be numbers of shape (R, L, 2): {exc}") from exc
        if plans.ndim != 3 or plans.shape[0] != R or plans.shape[2] != 2 or plans.shape[1] < 1:
            raise ValueError(f"robot_plans must have shape ({R}, L, 2) for {R} robots, got {plans.shape}")
        if not np.all(np.isfinite(plans)):
            raise ValueError("robot_plans hold NaN or inf")
    if R == 0:
        return None
    present = np.asarray(rmask, dtype=bool)[:, -1]
    now = rpos[:, -1]
    if plans is not None:
        path = np.concatenate([now[:, None], plans[:, :pred_len]], axis=1)[present]
        return Robots(path, np.zeros(len(path), np.int64))
    valid = np.asarray(rmask, dtype=bool)
    velocity = np.zeros((R, 2))
    for r in np.flatnonzero(present):  # robots are few: a loop over them, not over people
        seen = np.flatnonzero(valid[r])
        if len(seen) >= 2:
            velocity[r] = (rpos[r, seen[-1]] - rpos[r, seen[-2]]) / (DT * (seen[-1] - seen[-2]))
    return Robots.constant_velocity(now[present], velocity[present], pred_len)


def _check_time_and_seed(time, seed) -> int:
    """``seed`` as an int (None: fresh entropy), after checking it and ``time`` (see `Predictor.predict`)."""
    if not (isinstance(time, (int, float, np.floating, np.integer)) and math.isfinite(time)):
        raise ValueError(f"time must be a finite number, got {time!r}")
    if seed is None:
        return int(np.random.SeedSequence().entropy % (2**63))
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
    return int(seed)


def _history(history, mask) -> tuple[list[TrackId], np.ndarray, np.ndarray | None]:
    """Track ids, positions ``[N, S, 2]`` and validity (``[N, S]``, None: all) of a mapping or array history."""
    if isinstance(history, Mapping):
        if mask is not None:
            raise ValueError("mask is for an array history; a mapping history holds observations only")
        return _from_mapping("track", history)
    try:
        pos = np.asarray(history, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"history must be a mapping of track id to positions, or an array (N, T, 2): "
                         f"{exc}") from exc
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise ValueError(f"history must have shape (N, T, 2), got {pos.shape}")
    return list(range(len(pos))), pos, mask


def _target_mask(targets, ids: list[TrackId]) -> np.ndarray | None:
    """``[N]`` whether each track is to be predicted (None: all that can be), checking that every target exists."""
    if targets is None:
        return None
    wanted = {check_track_id(i, "target") for i in targets}
    unknown = wanted - set(ids)
    if unknown:
        raise ValueError(f"targets {sorted(map(str, unknown))[:5]} are not in the history")
    return np.array([i in wanted for i in ids], dtype=bool)


def _visible(pos: np.ndarray, valid) -> np.ndarray:
    """``[N]`` whether each track is observed at the last step."""
    if valid is None:
        return np.ones(len(pos), bool)
    return np.asarray(valid, dtype=bool)[:, -1]
