"""Pedestrian-windows packed into torch batches with ``seq_start_end`` (Social GAN style).

A `WindowSet` holds one split as float32 tensors (built once from the cached features of
`learned.features.dataset.split_features` and the ground truth of `learned.protocol.data.load_split`);
`WindowSet.batches` packs whole windows into batches of about ``batch_size`` pedestrians, in file order or
shuffled by a `torch.Generator`. Nothing here computes features: an epoch is a gather of rows.
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields, replace
from typing import Final

import numpy as np
import torch
from torch import Tensor

from learned.protocol.data import PRED_LEN


@dataclass(frozen=True, eq=False)
class Batch:
    """Inputs and targets of P pedestrian-windows in W windows (float32 unless stated).

    Attributes:
        X_rel: ``[P, T, 2]`` m per step.
        f_goal: ``[P, T, 2]`` m/s².
        R_p: ``[P, T, 2, M, 2]`` m/s², heading frame (agent bins, obstacle bins).
        F_total_obs: ``[P, T, 2]`` m per step².
        X_r: ``[P, T, 2]`` m, relative to the first observed position.
        velocity: ``[P, T, 2]`` m/s.
        desired_speed: ``[P]`` m/s.
        g_r_GT: ``[P, 2]`` m, final ground truth relative to the first observed position.
        future: ``[P, L, 2]`` m, ground truth relative to the last observed position.
        last_pos: ``[P, 2]`` m, absolute last observed position (float64: world coordinates).
        seq_start_end: ``[W, 2]`` int64 ranges into P, contiguous.
        window_of: ``[P]`` int64, the window (0..W-1) of each pedestrian.
    """

    X_rel: Tensor
    f_goal: Tensor
    R_p: Tensor
    F_total_obs: Tensor
    X_r: Tensor
    velocity: Tensor
    desired_speed: Tensor
    g_r_GT: Tensor
    future: Tensor
    last_pos: Tensor
    seq_start_end: Tensor
    window_of: Tensor

    @property
    def num_peds(self) -> int:
        return int(self.X_rel.shape[0])

    @property
    def num_windows(self) -> int:
        return int(self.seq_start_end.shape[0])

    @property
    def future_rel(self) -> Tensor:
        """``[P, L, 2]`` ground-truth displacements per predicted step, m per step."""
        return torch.diff(self.future, dim=1, prepend=torch.zeros_like(self.future[:, :1]))

    @classmethod
    def from_rows(cls, tensors: Mapping[str, Tensor], seq_start_end: np.ndarray) -> Batch:
        """A batch of the per-pedestrian tensors ``tensors`` (one for each of `PED_FIELDS`, by name) in the
        windows ``seq_start_end [W, 2]`` (contiguous ranges into their rows)."""
        sse = np.array(seq_start_end, dtype=np.int64).reshape(-1, 2)  # a copy: the caller's may be read-only
        return cls(**{name: tensors[name] for name in PED_FIELDS}, seq_start_end=torch.from_numpy(sse),
                   window_of=torch.from_numpy(_window_of(sse)))

    @classmethod
    def from_features(cls, features, last_pos: np.ndarray, future: np.ndarray | None = None,
                      pred_len: int = PRED_LEN) -> Batch:
        """The one conversion of `learned.features.inputs.Features` to a batch (dataset windows through
        `WindowSet.from_arrays`, live tracks through `learned.runtime.predictor`).

        Args:
            features: the P pedestrian-windows' inputs (their ``seq_start_end`` gives the windows).
            last_pos: ``[P, 2]`` m, each one's last observed position (kept in float64).
            future: ``[P, L, 2]`` m, the ground truth relative to ``last_pos``; None: unknown (zeros of
                ``pred_len`` steps).
        """
        P = features.num_peds
        arrays = {name: getattr(features, name) for name in FEATURE_FIELDS}
        arrays["future"] = np.zeros((P, pred_len, 2)) if future is None else future
        tensors = {k: torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32)) for k, v in arrays.items()}
        tensors["last_pos"] = torch.from_numpy(np.ascontiguousarray(last_pos, dtype=np.float64))
        return cls.from_rows(tensors, features.seq_start_end)

    def rows(self, start: int, stop: int) -> Batch:
        """Pedestrians ``start:stop``, with the window ranges clipped to them (a window partly outside keeps
        its pedestrians inside). For inference, where the generator treats pedestrians independently given
        their draws."""
        sse = np.clip(self.seq_start_end.cpu().numpy(), start, stop) - start
        sse = sse[sse[:, 1] > sse[:, 0]]
        return Batch.from_rows({name: getattr(self, name)[start:stop] for name in PED_FIELDS}, sse
                               ).to(self.seq_start_end.device)

    def to(self, device: torch.device | str) -> Batch:
        return Batch(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def replace(self, **changes) -> Batch:
        return replace(self, **changes)


WINDOW_FIELDS: Final = ("seq_start_end", "window_of")
PED_FIELDS: Final = tuple(f.name for f in fields(Batch) if f.name not in WINDOW_FIELDS)
"""The per-pedestrian fields of `Batch` (rows = pedestrians), in its order."""
FEATURE_FIELDS: Final = tuple(name for name in PED_FIELDS if name not in ("future", "last_pos"))
"""The fields a batch takes by name from `learned.features.inputs.Features` (the rest come from the track)."""


def _window_of(seq_start_end: np.ndarray) -> np.ndarray:
    return np.repeat(np.arange(len(seq_start_end)), np.diff(seq_start_end, axis=1)[:, 0])


@dataclass(frozen=True, eq=False)
class WindowSet:
    """One split as tensors: ``tensors`` holds each of `PED_FIELDS` for all P pedestrians (what a `Batch` of
    them holds), ``seq_start_end [W, 2]`` (numpy int64) their windows."""

    tensors: dict
    seq_start_end: np.ndarray

    def __post_init__(self) -> None:
        if set(self.tensors) != set(PED_FIELDS):
            raise ValueError(f"WindowSet tensors must be {PED_FIELDS}, got {tuple(self.tensors)}")

    @classmethod
    def from_batch(cls, batch: Batch) -> WindowSet:
        """The pedestrians and windows of ``batch``."""
        return cls(tensors={name: getattr(batch, name) for name in PED_FIELDS},
                   seq_start_end=batch.seq_start_end.cpu().numpy().astype(np.int64))

    def batch(self) -> Batch:
        """All pedestrians as one `Batch` (no copy)."""
        return Batch.from_rows(self.tensors, self.seq_start_end)

    @property
    def num_peds(self) -> int:
        return int(self.tensors["X_rel"].shape[0])

    @property
    def num_windows(self) -> int:
        return len(self.seq_start_end)

    @property
    def window_of(self) -> np.ndarray:
        """``[P]`` int64, the window of each pedestrian."""
        return np.repeat(np.arange(self.num_windows), np.diff(self.seq_start_end, axis=1)[:, 0])

    @classmethod
    def from_arrays(cls, features, traj: np.ndarray) -> WindowSet:
        """From a `learned.features.inputs.Features` and the matching ``traj [P, T + L, 2]`` (absolute, m).

        Raises:
            ValueError: a field with NaN or inf (named, with the first pedestrian that has it).
        """
        traj = np.asarray(traj, dtype=np.float64)
        T = features.X_rel.shape[1]
        if traj.shape[0] != features.num_peds or traj.ndim != 3 or traj.shape[1] <= T:
            raise ValueError(f"traj has shape {traj.shape}, expected ({features.num_peds}, > {T}, 2)")
        last = traj[:, T - 1]
        future = traj[:, T:] - last[:, None]
        # Files can hold anything; live tracks' features come from checked inputs, so the predictor's
        # per-frame conversion skips this pass.
        for name, a in [*((n, getattr(features, n)) for n in FEATURE_FIELDS), ("future", future)]:
            bad = ~np.isfinite(np.asarray(a).reshape(len(a), -1)).all(axis=1)
            if bad.any():
                raise ValueError(f"{name} has NaN or inf at pedestrian {int(np.flatnonzero(bad)[0])}")
        return cls.from_batch(Batch.from_features(features, last, future))

    @classmethod
    def from_split(cls, scene: str, split: str, *, min_peds: int = 1, obstacles: str = "mask",
                   n_bins: int = 4, **feature_kwargs) -> WindowSet:
        """Cached features (`learned.features.dataset.split_features`) and ground truth of ``scene``/``split``."""
        from learned.features.dataset import split_features
        from learned.protocol.data import load_split

        f = split_features(scene, split, min_peds=min_peds, obstacles=obstacles, n_bins=n_bins, **feature_kwargs)
        w = load_split(scene, split, min_peds=min_peds, root=feature_kwargs.get("data_root"))
        if not (np.array_equal(f.ped_ids, w.ped_ids) and np.array_equal(f.frames, w.frames)):
            raise ValueError(f"features and windows of {scene}/{split} disagree; rebuild the feature cache")
        return cls.from_arrays(f, w.traj)

    def select_windows(self, windows: np.ndarray) -> Batch:
        """A batch of the given windows (indices into ``seq_start_end``), in that order."""
        windows = np.asarray(windows, dtype=np.int64)
        sse = self.seq_start_end[windows]
        counts = sse[:, 1] - sse[:, 0]
        ends = np.cumsum(counts)
        # Row indices of each window's pedestrians, concatenated without a Python loop.
        rows = np.repeat(sse[:, 0] - (ends - counts), counts) + np.arange(int(ends[-1]) if len(ends) else 0)
        idx = torch.from_numpy(rows)
        new_sse = np.column_stack([ends - counts, ends]).astype(np.int64)
        return Batch.from_rows({k: v.index_select(0, idx) for k, v in self.tensors.items()}, new_sse)

    def pack(self, order: np.ndarray, batch_size: int) -> list[np.ndarray]:
        """Group windows (in ``order``) greedily into batches of at most ``batch_size`` pedestrians (a
        window larger than that is a batch of its own). A last batch with fewer than ``batch_size // 4``
        pedestrians joins the one before it, so no batch is tiny (batch norm wants several rows)."""
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        counts = np.diff(self.seq_start_end, axis=1)[:, 0][order]
        groups: list[list[int]] = []
        current: list[int] = []
        n = 0
        for w, c in zip(order.tolist(), counts.tolist()):
            if current and n + c > batch_size:
                groups.append(current)
                current, n = [], 0
            current.append(w)
            n += c
        if current:
            if groups and n < batch_size // 4:
                groups[-1].extend(current)
            else:
                groups.append(current)
        return [np.asarray(g, dtype=np.int64) for g in groups]

    def batches(self, batch_size: int = 256, *, shuffle: bool = False, generator: torch.Generator | None = None,
                order: np.ndarray | None = None) -> Iterator[Batch]:
        """Batches of whole windows, about ``batch_size`` pedestrians each.

        Args:
            batch_size: target pedestrians per batch.
            shuffle: windows in a random order drawn from ``generator`` (else file order).
            generator: the source of the order when shuffling.
            order: an explicit window order (overrides ``shuffle``); see `epoch_order`.
        """
        if order is None:
            order = self.epoch_order(generator) if shuffle else np.arange(self.num_windows)
        for g in self.pack(np.asarray(order), batch_size):
            yield self.select_windows(g)

    def epoch_order(self, generator: torch.Generator | None) -> np.ndarray:
        """A random permutation of the windows ``[W]`` int64."""
        return torch.randperm(self.num_windows, generator=generator).numpy().astype(np.int64)

    def peds(self, start: int, stop: int) -> Batch:
        """Pedestrians ``start:stop`` as a batch (`Batch.rows`)."""
        return self.batch().rows(start, stop)
