"""Leave-one-out evaluation on the five ETH/UCY test sets (SPEC 4, 5, 7) and the paper's table layout.

A model enters as a *forecast function* (`ForecastFn`): ``forecast(windows, samples, rng) -> (k, P,
pred_len, 2)`` absolute positions in metres. `evaluate` and `evaluate_windows` take the function itself;
the baselines are `cvm_s_forecast`, `cvm_forecast` and `ground_truth_forecast`, and a trained SoFGAN becomes
one through `learned.model.forecast.make_forecast`. Which name means which function is the command line's
business (``sofgan evaluate --model``), not a registry here.
"""
from __future__ import annotations

import zlib
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from learned.protocol.baselines import cvm, cvm_s
from learned.protocol.data import SCENES, Windows, load_split
from learned.protocol.formats import write_jmm
from learned.protocol.metrics import ade_fde, collision_pct, crossing_pct
from learned.protocol.scenes import obstacle_file, obstacle_scene, read_wkt

ForecastFn = Callable[[Windows, int, np.random.Generator], np.ndarray]
"""(windows, samples, rng) -> (k, P, pred_len, 2) absolute positions (m). A deterministic one may return k = 1."""


def cvm_s_forecast(windows: Windows, samples: int, rng: np.random.Generator) -> np.ndarray:
    """CVM-S (`learned.protocol.baselines.cvm_s`): ``samples`` noisy constant-velocity forecasts."""
    return cvm_s(windows.obs, samples, rng, pred_len=windows.pred_len)


def cvm_forecast(windows: Windows, samples: int, rng: np.random.Generator) -> np.ndarray:
    """CVM (`learned.protocol.baselines.cvm`): one deterministic forecast (k = 1)."""
    return cvm(windows.obs, pred_len=windows.pred_len)[None]


def ground_truth_forecast(windows: Windows, samples: int, rng: np.random.Generator) -> np.ndarray:
    """The ground truth itself (k = 1): mADE = mFDE = 0, and %c is the data's own collision rate."""
    return np.asarray(windows.pred)[None]


def _name(forecast: ForecastFn, name: str | None) -> str:
    if not callable(forecast):
        raise ValueError(f"forecast must be a function (windows, samples, rng) -> (k, P, L, 2), got "
                         f"{type(forecast).__name__}")
    return name if name is not None else getattr(forecast, "__name__", "forecast")


def _scene_rng(seed: int, scene: str) -> np.random.Generator:
    # Keyed by scene name, so a scene's numbers do not depend on which other scenes are evaluated.
    return np.random.default_rng([seed, zlib.crc32(scene.encode())])


def evaluate_windows(
    windows: Windows, forecast: ForecastFn, samples: int = 20, rng: np.random.Generator | None = None,
    *, save_to: str | Path | None = None, scene: str = "scene", name: str | None = None,
) -> dict:
    """Evaluate one forecast function on one set of windows (``save_to``: also write the forecasts there in
    the Joint-Metrics-Matter layout, under ``scene``, `learned.protocol.formats.write_jmm`; ``name``: the
    model's name in error messages, default the function's).

    Returns:
        ``{"scene_mode": {"ade", "fde"}, "agent_mode": {"ade", "fde"}, "collision_pct", "crossing_pct":
        {"predicted", "true"}, "num_pedestrians", "num_windows", "samples"}`` (metres, percent; ``samples`` is
        the k the forecast returned; `scene_crossings` for the crossings).
    """
    name = _name(forecast, name)
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    if windows.num_peds == 0:
        raise ValueError("no windows to evaluate")
    rng = rng if rng is not None else np.random.default_rng(0)
    pred = np.asarray(forecast(windows, samples, rng), dtype=np.float64)
    expected = (windows.num_peds, windows.pred_len, 2)
    if pred.ndim != 4 or pred.shape[1:] != expected:
        raise ValueError(f"forecast {name!r} returned shape {pred.shape}, expected (k, *{expected})")
    if save_to is not None:
        write_jmm(save_to, scene, windows, pred)
    gt, sse = windows.pred, windows.seq_start_end
    s_ade, s_fde = ade_fde(pred, gt, sse, mode="scene")
    a_ade, a_fde = ade_fde(pred, gt, sse, mode="agent")
    return {
        "scene_mode": {"ade": s_ade, "fde": s_fde},
        "agent_mode": {"ade": a_ade, "fde": a_fde},
        "collision_pct": collision_pct(pred, sse),
        "crossing_pct": scene_crossings(windows, pred),
        "num_pedestrians": windows.num_peds,
        "num_windows": windows.num_windows,
        "samples": int(pred.shape[0]),
    }


def scene_crossings(windows: Windows, pred: np.ndarray, source: str = "scene") -> dict[str, float]:
    """``{"predicted", "true"}``: percent of the predicted paths (every sample) and of the true ones that
    cross a static obstacle of the scene map of their file (`learned.protocol.metrics.crossing_pct`; the
    ``source`` obstacles of `learned.protocol.scenes`), over the pedestrians of files filmed in a scene
    (0 when there are none)."""
    window_of = windows.window_of
    start = windows.obs[:, -1]
    totals = {"predicted": [0.0, 0], "true": [0.0, 0]}
    for f, path in enumerate(windows.files):
        scene = obstacle_scene(path)
        people = np.flatnonzero(windows.source[window_of] == f)
        if scene is None or not len(people):
            continue
        geoms = read_wkt(obstacle_file(scene, source))
        for key, paths in (("predicted", pred[:, people]), ("true", windows.pred[people][None])):
            n = paths.shape[0] * len(people)
            totals[key][0] += crossing_pct(paths, start[people], geoms) * n
            totals[key][1] += n
    return {key: (total / n if n else 0.0) for key, (total, n) in totals.items()}


def evaluate(
    forecast: ForecastFn,
    samples: int = 20,
    scenes: Sequence[str] = SCENES,
    min_peds: int = 1,
    seed: int = 0,
    progress: bool = True,
    root: str | None = None,
    save_trajectories: str | Path | None = None,
    *,
    name: str | None = None,
) -> dict:
    """Evaluate a forecast function on the test split of each scene.

    Args:
        forecast: the model (`ForecastFn`), e.g. `cvm_s_forecast`.
        samples: k, samples asked of the forecast (deterministic ones return 1).
        scenes: scene names; results keep this order, followed by ``avg``.
        min_peds: minimum complete pedestrians per window (1 = default; 2 = Social GAN's loader).
        seed: seeds one generator per scene (keyed by scene name).
        progress: show a tqdm bar over scenes (on stderr).
        root: data folder; default: `learned.protocol.data.data_root`.
        save_trajectories: a folder: every test window's observation, ground truth and samples are written
            there in the Joint-Metrics-Matter layout (`learned.protocol.formats.write_jmm`), one subfolder per
            scene.
        name: the model's name in the result (``"model"``) and the progress bar; default the function's
            ``__name__``.

    Returns:
        ``{"model", "samples", "min_peds", "results": {scene: {"scene_mode": {"ade", "fde"},
        "agent_mode": {"ade", "fde"}, "collision_pct", "crossing_pct": {"predicted", "true"}, "num_pedestrians",
        "num_windows"}, ..., "avg": ...}}``.
        ``samples`` is the k actually evaluated (1 for ``cvm`` and ``gt``). ``avg`` is the plain mean of
        the scenes' errors and ``%c`` (as the paper's tables), with ``num_pedestrians`` and ``num_windows``
        summed.
    """
    scenes = list(scenes)
    if not scenes:
        raise ValueError("no scenes given")
    if len(set(scenes)) != len(scenes):
        raise ValueError(f"scenes repeat: {scenes}")
    name = _name(forecast, name)
    results: dict[str, dict] = {}
    ks: set[int] = set()
    bar = tqdm(scenes, desc=f"evaluate {name}", unit="scene", disable=not progress)
    for scene in bar:
        bar.set_postfix_str(scene)
        w = load_split(scene, "test", min_peds=min_peds, root=root)
        r = evaluate_windows(w, forecast, samples, _scene_rng(seed, scene), save_to=save_trajectories, scene=scene,
                             name=name)
        ks.add(r.pop("samples"))
        results[scene] = r
    results["avg"] = _average([results[s] for s in scenes])
    return {"model": name, "samples": max(ks), "min_peds": min_peds, "results": results}


def _average(rows: Sequence[Mapping]) -> dict:
    def mean(get: Callable[[Mapping], float]) -> float:
        return float(np.mean([get(r) for r in rows]))

    return {
        "scene_mode": {m: mean(lambda r: r["scene_mode"][m]) for m in ("ade", "fde")},
        "agent_mode": {m: mean(lambda r: r["agent_mode"][m]) for m in ("ade", "fde")},
        "collision_pct": mean(lambda r: r["collision_pct"]),
        **({"crossing_pct": {m: mean(lambda r: r["crossing_pct"][m]) for m in ("predicted", "true")}}
           if all("crossing_pct" in r for r in rows) else {}),
        "num_pedestrians": int(sum(r["num_pedestrians"] for r in rows)),
        "num_windows": int(sum(r["num_windows"] for r in rows)),
    }


def _label(result: Mapping) -> str:
    name = str(result["model"]).upper()
    return f"{name}-{result['samples']}" if result["samples"] > 1 else name


def format_tables(results: Mapping | Iterable[Mapping]) -> str:
    """The paper's layout as Markdown tables: rows = models, columns = scenes then AVG.

    Four tables: ``scene`` mode and ``agent`` mode (cells ``mADE/mFDE``, metres, 2 decimals), ``%c`` (3
    decimals) and, when every result has them, the paths crossing a static obstacle (``predicted/true``, %,
    1 decimal).

    Args:
        results: one `evaluate` result or several (one row each); columns are the scenes of the first.
    """
    rows = [results] if isinstance(results, Mapping) else list(results)
    if not rows:
        raise ValueError("no results to format")
    cols = list(rows[0]["results"])  # scenes in order, then "avg"
    for r in rows[1:]:
        if set(r["results"]) != set(cols):
            raise ValueError(f"results of {r['model']!r} cover {list(r['results'])}, the first covers {cols}")
    header = "| model | " + " | ".join(c.upper() for c in cols) + " |"
    rule = "|---" * (len(cols) + 1) + "|"

    def table(title: str, cell: Callable[[Mapping], str]) -> str:
        body = [
            f"| {_label(r)} | " + " | ".join(cell(r["results"][c]) for c in cols) + " |" for r in rows
        ]
        return "\n".join([title, "", header, rule, *body])

    def errors(mode: str) -> Callable[[Mapping], str]:
        return lambda c: f"{c[mode]['ade']:.2f}/{c[mode]['fde']:.2f}"

    return "\n\n".join(
        [
            table("mADE/mFDE (m), scene mode (best sample per window, Social GAN)", errors("scene_mode")),
            table("mADE/mFDE (m), agent mode (best sample per pedestrian)", errors("agent_mode")),
            table("%c (colliding pedestrians per frame, %)", lambda c: f"{c['collision_pct']:.3f}"),
            *([table("paths crossing a static obstacle of the scene map (%), predicted/true",
                     lambda c: f"{c['crossing_pct']['predicted']:.1f}/{c['crossing_pct']['true']:.1f}")]
              if all("crossing_pct" in r["results"][c] for r in rows for c in cols) else []),
        ]
    ) + "\n"
