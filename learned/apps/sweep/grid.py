"""The grid file and the jobs it expands into.

A grid is a TOML file (Python's own ``tomllib`` reads it: no dependency, comments allowed) of four kinds of
tables; relative paths in it are relative to the file::

    name = "accuracy"            # the sweep's folder: <root>/<name> (default root: runs/)
    threads = 1                  # CPUs per job (Ray num_cpus, torch and Numba threads); default 1

    [evaluations.kmeans]         # named `sofgan evaluate` settings (any of its options, underscores)
    model = "sofgan"
    sampling = "kmeans"

    [[train]]                    # scenes x variants x seeds trainings, each evaluated as listed
    label = "SoFGAN"             # the results row (default: the variant)
    variants = ["sofgan"]
    scenes = ["eth", "hotel"]    # default: all five
    seeds = [1, 2]
    config = { epochs = 10 }     # TrainConfig fields over the variant's defaults
    evaluate = ["kmeans"]

    [[weights]]                  # trained weights already on disk, evaluated as one more seed of a row
    label = "SoFGAN"
    path = "../learned/weights/{scene}/generator.safetensors"
    seed = 0
    evaluate = ["kmeans"]

    [[simulate]]                 # an engine scenario (`simulations.SCENARIOS`) over a parameter grid
    label = "door"
    scenario = "bottleneck"
    seeds = [0, 1]
    fixed = { seconds = 20.0 }
    grid = { door = [0.8, 1.2], "params.person_from_person.A" = [1.13, 2.0] }

Every job has a folder ``<root>/<name>/<kind>/<readable name>-<key>``, the key being a hash of the job's
specification as the grid gives it (kind, scene, variant name, seed, config overrides, thread budget,
evaluation options, the weights it reads): a job that changes gets a new folder, an unchanged one finds its
finished result and is skipped. The variant's defaults in the code are not part of it: after changing them,
give the grid a new ``name`` (a training resumed with another config refuses to run).

Each results cell (row label, evaluation, scene, seed) is filled by one job only: two variants, configs or
scenarios under one label are an error here, not a silent mix in the table.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from learned.model.models import Evaluation
from learned.protocol.data import SCENES

KINDS = ("train", "evaluate", "simulate")
SPEC_FILE = "job.json"
RESULT_FILE = "result.json"
LOG_FILE = "log.txt"
VARIANTS = ("sofgan", "paper", "wo1", "wo2", "noforce")  # learned.model.train_config.VARIANTS (no torch import here)
_TOP_KEYS = {"name", "threads", "evaluations", "train", "weights", "simulate"}


@dataclass(frozen=True)
class Job:
    """One task of a sweep.

    Attributes:
        kind: ``train``, ``evaluate`` or ``simulate``.
        name: readable part of the folder name, e.g. ``sofgan-eth-s1``.
        spec: everything the job depends on (JSON-able); its hash is the key.
        label: the results row the job belongs to.
        seed: the seed the row's mean and std are taken over.
        depends: keys of jobs that must finish first (an evaluation depends on its training).
        threads: CPUs it may use.
    """

    kind: str
    name: str
    spec: dict[str, Any]
    label: str
    seed: int
    depends: tuple[str, ...] = ()
    threads: int = 1
    weights_path: str | None = None  # an evaluation of weights on disk: the file (not part of the key)

    @property
    def key(self) -> str:
        return spec_key(self.spec)

    def folder(self, sweep_dir: Path) -> Path:
        return Path(sweep_dir) / self.kind / f"{self.name}-{self.key}"


@dataclass(frozen=True)
class Grid:
    """A parsed grid file: its name and its jobs in the order they are submitted."""

    name: str
    jobs: tuple[Job, ...]
    source: Path | None = None
    evaluations: dict[str, dict[str, Any]] = field(default_factory=dict)

    def job(self, key: str) -> Job:
        for j in self.jobs:
            if j.key == key:
                return j
        raise KeyError(key)


def spec_key(spec: Mapping[str, Any]) -> str:
    """12 hex digits of the SHA-256 of the canonical JSON of ``spec``."""
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def load_grid(path: str | Path) -> Grid:
    """Parse and expand a grid file (ValueError naming the table and key that is wrong)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"no grid file {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    return parse_grid(data, base=path.resolve().parent, source=path)


def parse_grid(data: Mapping[str, Any], base: Path, source: Path | None = None) -> Grid:
    """The jobs of a grid given as a mapping (what `load_grid` reads); ``base`` anchors relative paths."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ValueError(f"unknown top-level key(s) {unknown}; known: {sorted(_TOP_KEYS)}")
    name = data.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise ValueError(f"'name' must be a non-empty folder name, got {name!r}")
    threads = _positive_int(data.get("threads", 1), "threads")
    evaluations = dict(data.get("evaluations", {}))
    for ev_name, options in evaluations.items():
        if not isinstance(options, Mapping):
            raise ValueError(f"[evaluations.{ev_name}] must be a table of `sofgan evaluate` options")
        try:
            evaluation_of(SCENES[0], dict(options), "weights", 1)  # checked now, not when its job runs
        except ValueError as exc:
            raise ValueError(f"[evaluations.{ev_name}]: {exc}") from None
    jobs: list[Job] = []
    # Evaluations of weights on disk first (minutes, no training), then the trainings, each followed by its
    # evaluations, then the simulations; within a kind, the file's order.
    for i, table in enumerate(data.get("weights", [])):
        jobs += _weights_jobs(table, f"weights[{i}]", evaluations, threads, base)
    for i, table in enumerate(data.get("train", [])):
        jobs += _train_jobs(table, f"train[{i}]", evaluations, threads)
    for i, table in enumerate(data.get("simulate", [])):
        jobs += _simulate_jobs(table, f"simulate[{i}]", threads)
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        dup = sorted({j.name for j in jobs if keys.count(j.key) > 1})
        raise ValueError(f"the grid lists the same job twice: {dup}")
    _check_cells(jobs)
    return Grid(name=name, jobs=tuple(jobs), source=source, evaluations=evaluations)


def _check_cells(jobs: list[Job]) -> None:
    """ValueError if two jobs would fill one cell of the table (see the module docstring)."""
    seen: dict[tuple, str] = {}
    for j in jobs:
        if j.kind == "simulate":
            what = (j.spec["scenario"], json.dumps(j.spec["fixed"], sort_keys=True))
            cell = ("simulate", j.label, json.dumps(j.spec["point"], sort_keys=True), j.seed)
            owner = seen.setdefault(("simulate-label", j.label), json.dumps(what))
            if owner != json.dumps(what):
                raise ValueError(f"label {j.label!r} names two simulations (scenario or fixed options differ): "
                                 "give each [[simulate]] table its own label")
        elif j.kind == "train":
            cell = ("train", j.label, j.spec["scene"], j.seed)
        else:
            cell = ("evaluate", j.label, j.spec["evaluation"], j.spec["scene"], j.seed)
        if cell in seen:
            raise ValueError(f"{j.name} and {seen[cell]} fill the same table cell {cell[1:]}: give the "
                             "[[train]]/[[weights]] tables that differ their own labels")
        seen[cell] = j.name


SET_BY_THE_SWEEP = ("scenes", "weights", "threads")


def evaluation_of(scene: str, options: dict[str, Any], weights: str, threads: int) -> Evaluation:
    """The `learned.model.models.Evaluation` of an evaluation job: the grid's options (``sofgan evaluate``'s
    names, underscores) on the job's scene, weights and threads."""
    for key in SET_BY_THE_SWEEP:
        if key in options:
            raise ValueError(f"evaluation option {key!r} is set by the sweep")
    return Evaluation.from_options({**options, "scenes": [scene], "weights": weights, "threads": threads})


def _train_jobs(t: Mapping, where: str, evaluations: Mapping, threads: int) -> list[Job]:
    _known_keys(t, where, {"label", "variants", "scenes", "seeds", "config", "evaluate", "threads"})
    variants = _list(t.get("variants", ["sofgan"]), f"{where}.variants")
    for v in variants:
        if v not in VARIANTS:
            raise ValueError(f"{where}.variants: unknown variant {v!r}; known: {VARIANTS}")
    scenes = _scenes(t.get("scenes", list(SCENES)), where)
    seeds = [int(s) for s in _list(t.get("seeds", [0]), f"{where}.seeds")]
    config = t.get("config", {})
    if not isinstance(config, Mapping):
        raise ValueError(f"{where}.config must be a table of TrainConfig fields")
    _check_config(config, variants, where)
    threads = _positive_int(t.get("threads", threads), f"{where}.threads")
    jobs = []
    for variant, scene, seed in itertools.product(variants, scenes, seeds):
        label = t.get("label", variant)
        spec = {"kind": "train", "scene": scene, "variant": variant, "seed": seed, "config": dict(config),
                "threads": threads}
        train = Job("train", f"{variant}-{scene}-s{seed}", spec, label, seed, (), threads)
        jobs.append(train)
        weights = {"train": train.key}
        jobs += _evaluation_jobs(t, where, evaluations, scene, seed, label, weights, train.name, (train.key,),
                                 threads)
    return jobs


def _weights_jobs(t: Mapping, where: str, evaluations: Mapping, threads: int, base: Path) -> list[Job]:
    _known_keys(t, where, {"label", "path", "scenes", "seed", "evaluate", "threads"})
    if "label" not in t or "path" not in t:
        raise ValueError(f"{where} needs a 'label' and a 'path' (with '{{scene}}' in it)")
    scenes = _scenes(t.get("scenes", list(SCENES)), where)
    threads = _positive_int(t.get("threads", threads), f"{where}.threads")
    jobs = []
    for scene in scenes:
        path = (base / str(t["path"]).format(scene=scene)).resolve()
        if not path.is_file():
            raise ValueError(f"{where}.path: no weights file {path}")
        # The key follows the file's content, not where the checkout is: a moved clone finds its results,
        # retrained weights are evaluated again.
        weights = {"sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "path": str(path)}
        name = f"{_label_slug(t['label'])}-{scene}-s{int(t.get('seed', 0))}"
        jobs += _evaluation_jobs(t, where, evaluations, scene, int(t.get("seed", 0)), t["label"], weights, name,
                                 (), threads)
    return jobs


def _evaluation_jobs(t: Mapping, where: str, evaluations: Mapping, scene: str, seed: int, label: str,
                     weights: dict, name: str, depends: tuple[str, ...], threads: int) -> list[Job]:
    jobs = []
    names = t.get("evaluate", [])
    if not isinstance(names, list):
        raise ValueError(f"{where}.evaluate must be a list of [evaluations.*] names, got {names!r}")
    for ev_name in names:
        if ev_name not in evaluations:
            raise ValueError(f"{where}.evaluate: no [evaluations.{ev_name}] table")
        keyed = {k: v for k, v in weights.items() if k != "path"}  # `path` is where, not what
        spec = {"kind": "evaluate", "scene": scene, "weights": keyed, "evaluation": ev_name,
                "options": dict(evaluations[ev_name]), "threads": threads}
        jobs.append(Job("evaluate", f"{name}-{ev_name}", spec, label, seed, depends, threads,
                        weights.get("path")))
    return jobs


def _simulate_jobs(t: Mapping, where: str, threads: int) -> list[Job]:
    from learned.apps.sweep.simulations import DEFAULT_PRESET, SCENARIOS  # NumPy and sfm only

    _known_keys(t, where, {"label", "scenario", "seeds", "fixed", "grid", "threads"})
    scenario = t.get("scenario")
    if scenario not in SCENARIOS:
        raise ValueError(f"{where}.scenario: unknown scenario {scenario!r}; known: {sorted(SCENARIOS)}")
    fixed = dict(t.get("fixed", {}))
    grid = dict(t.get("grid", {}))
    for k, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{where}.grid.{k} must be a non-empty list of values")
    seeds = [int(s) for s in _list(t.get("seeds", [0]), f"{where}.seeds")]
    threads = _positive_int(t.get("threads", threads), f"{where}.threads")
    label = t.get("label", scenario)
    jobs = []
    names = sorted(grid)
    for values in itertools.product(*(grid[k] for k in names)):
        point = dict(zip(names, values))
        SCENARIOS[scenario].check({**fixed, **point}, f"{where}")
        for seed in seeds:
            # The preset resolved (its default included): a default that changes changes the key.
            preset = {**fixed, **point}.get("preset", DEFAULT_PRESET)
            spec = {"kind": "simulate", "scenario": scenario, "fixed": fixed, "point": point, "seed": seed,
                    "threads": threads, "preset": preset}
            tag = "-".join(f"{_slug(k)}{v}" for k, v in point.items())
            jobs.append(Job("simulate", f"{scenario}-{tag}-s{seed}" if tag else f"{scenario}-s{seed}", spec,
                            label, seed, (), threads))
    return jobs


def _check_config(config: Mapping, variants: list[str], where: str) -> None:
    """The overrides must make a valid TrainConfig for every variant (before anything runs). Needs torch;
    without it the training jobs would fail anyway, and the check is left to them."""
    try:
        from learned.model.train_config import TrainConfig, variant_config
    except ImportError:
        return
    for v in variants:
        try:
            TrainConfig.from_dict(config, variant_config(v))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}.config with variant {v!r}: {exc}") from None


def _known_keys(t: Mapping, where: str, known: set[str]) -> None:
    if not isinstance(t, Mapping):
        raise ValueError(f"{where} must be a table")
    unknown = sorted(set(t) - known)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")


def _list(value: Any, where: str) -> list:
    if not isinstance(value, list) or not value:
        raise ValueError(f"{where} must be a non-empty list, got {value!r}")
    return value


def _scenes(value: Any, where: str) -> list[str]:
    scenes = _list(value, f"{where}.scenes")
    for s in scenes:
        if s not in SCENES:
            raise ValueError(f"{where}.scenes: unknown scene {s!r}; known: {SCENES}")
    return scenes


def _positive_int(value: Any, where: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{where} must be a positive integer, got {value!r}")
    return value


def _label_slug(label: str) -> str:
    """``"M(w/o1)"`` -> ``"mwo1"``: a folder-name part from a row label."""
    return "".join(c for c in str(label).lower() if c.isalnum()) or "weights"


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(text).lower().replace("params.", ""))
