"""Fitting the scene rollout's dynamics to people (`learned.model.rollout.RolloutParams`), one split at a time.

The rollout is fitted where its goals are known: every training pedestrian is rolled out toward its own true
end point (k = 1, all pedestrians of a window together, among the scene map of its file), and the parameters
minimise the mean displacement error against the true path, plus the collision rate (%c, 0.1 m) weighted by
`COLLISION_WEIGHT`, plus the share of close approaches (within `CLOSE`, 0.3 m) beyond the true paths' own,
weighted by `CLOSE_WEIGHT`: the true tracks barely collide and come that close only so often, and a rollout
that explains the paths by walking through people is not what we want. A coordinate search over
multiplicative grids, in rounds, from the defaults.

The person <- robot interaction cannot be fitted: no recorded robot. It keeps Ferrer et al.'s range and
contact distance (SPEC 2.4), and its strength is Ferrer's scaled by the fitted velocity tracking over Ferrer's
relaxation (``A = 2.66 k_v / 2.3``, `robot_interaction`): a person reacts to a robot as firmly, relative to
how firmly it holds its own path, as in Ferrer's model. `sensitivity` reports how much each parameter matters
(the objective at half and at twice its value). No torch here; no test set is read.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable, Final, Sequence

import numpy as np
from tqdm import tqdm

import sfm
from learned.model.rollout import RolloutParams, Surroundings, roll_out, window_surroundings
from learned.protocol.data import Windows, load_split, select_windows
from learned.protocol.metrics import ade_fde, collision_pct

# The fitted parameters: the tracking gains and the person and obstacle interactions. The body radius stays
# the crowd preset's 0.2 m (`FIXED`): fitted, it shrinks to 0.15 m, because tracked centres of people walking
# together come closer than two bodies, and strangers meeting head-on then end pressed 0.27 m apart;
# `sensitivity` reports what it costs.
FITTED: Final = ("k_v", "k_p", "person.A", "person.B", "obstacle.A", "obstacle.B")
FIXED: Final = ("radius",)
FACTORS: Final = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 4.0)
FINE: Final = (0.85, 0.93, 1.07, 1.15)  # the last round's factors
COLLISION_WEIGHT: Final = 0.5  # m per percentage point of %c
CLOSE: Final = 0.3  # m: a close approach (a body's width: 2 x 0.15 m)
CLOSE_WEIGHT: Final = 0.1  # m per percentage point of close approaches beyond the true paths' share
# The bodies' (stiffness s⁻², longest contact sub-step s) tried on validation after the fit, stiffest first; each
# keeps sqrt(2 k) h near 1.1-1.3 (stable below 2). Softer bodies need fewer sub-steps: (500, 0.04) runs half of
# the default's (1500, 0.02), and the contact sub-steps are most of a rollout's time.
CONTACT_CHOICES: Final = ((1500.0, 0.02), (1000.0, 0.03), (500.0, 0.04))
CONTACT_TIE: Final = 1e-3  # m of objective within which the cheaper bodies win
# How far a person feels other people (m), tried on validation after the bodies, longest first: SPEC 2.3's 6 m
# and shorter ones, the shortest within `CONTACT_TIE` of the best winning (the agent forces' cost goes with the
# cut-off's area; robots keep acting from 6 m, `sfm.Params.person_cutoff`).
CUTOFF_CHOICES: Final = (6.0, 4.0, 3.0, 2.0)


def robot_interaction(k_v: float) -> sfm.Interaction:
    """The person <- robot interaction for velocity tracking ``k_v`` (1/s): SPEC 2.4's row (Ferrer et al. 2013:
    A = 2.66 m/s², B = 0.79 m, d = 0.4 m, with relaxation k = 2.3 1/s), its strength scaled by ``k_v / 2.3``."""
    ferrer = sfm.Params()
    return replace(ferrer.person_from_robot, A=ferrer.person_from_robot.A * k_v / ferrer.k_robot)


def get(params: RolloutParams, name: str) -> float:
    """The value of a fitted parameter (``"k_v"``, ``"person.A"``, ...)."""
    head, _, tail = name.partition(".")
    value = getattr(params, head)
    return float(getattr(value, tail) if tail else value)


def set_(params: RolloutParams, name: str, value: float) -> RolloutParams:
    """``params`` with one fitted parameter changed."""
    head, _, tail = name.partition(".")
    if tail:
        return replace(params, **{head: replace(getattr(params, head), **{tail: value})})
    return replace(params, **{head: value})


@dataclass(frozen=True)
class FitData:
    """Windows to fit on, with what the rollout needs of them."""

    windows: Windows
    surroundings: Surroundings
    true_close_pct: float
    goals: np.ndarray  # [P, 2] m, where each pedestrian heads: its true end point

    @classmethod
    def of(cls, windows: Windows, goals: np.ndarray | None = None) -> "FitData":
        """The windows, heading for their true end points (or ``goals [P, 2]``)."""
        return cls(windows, window_surroundings(windows),
                   collision_pct(windows.pred[None], windows.seq_start_end, threshold=CLOSE),
                   windows.pred[:, -1] if goals is None else np.asarray(goals, dtype=np.float64))

    def score(self, params: RolloutParams) -> dict[str, float]:
        """ADE/FDE (m), %c and close approaches (%) of the rollout toward the true goals, and the objective."""
        w = self.windows
        obs = w.obs
        pred = roll_out(obs[:, -1], obs[:, -1] - obs[:, -2], self.goals[None], w.window_of, params,
                        self.surroundings, pred_len=w.pred_len)
        ade, fde = ade_fde(pred, w.pred, w.seq_start_end, mode="agent")
        pct = collision_pct(pred, w.seq_start_end)
        close = collision_pct(pred, w.seq_start_end, threshold=CLOSE)
        objective = ade + COLLISION_WEIGHT * pct + CLOSE_WEIGHT * max(0.0, close - self.true_close_pct)
        return {"ade": ade, "fde": fde, "collision_pct": pct, "close_pct": close,
                "true_close_pct": self.true_close_pct, "objective": objective}


def choose_contact(data: FitData, params: RolloutParams,
                   choices: Sequence[tuple[float, float]] = CONTACT_CHOICES) -> tuple[RolloutParams, list[dict]]:
    """The bodies of ``choices`` (stiffness, sub-step) that score best on ``data`` (validation windows), the
    one with fewer sub-steps where the objectives are within `CONTACT_TIE`; and every choice's score."""
    scores = []
    for k, h in choices:
        trial = replace(params, body_stiffness=k, contact_dt=h)
        scores.append({"body_stiffness": k, "contact_dt": h, "substeps": round(trial.dt / trial.integrator_step),
                       **data.score(trial)})
    best = _cheapest(scores, key=lambda s: (s["substeps"], s["objective"]))
    return replace(params, body_stiffness=best["body_stiffness"], contact_dt=best["contact_dt"]), scores


def choose_cutoff(data: FitData, params: RolloutParams,
                  choices: Sequence[float] = CUTOFF_CHOICES) -> tuple[RolloutParams, list[dict]]:
    """The person cut-off of ``choices`` (m) that scores best on ``data`` (validation windows), the shortest one
    where the objectives are within `CONTACT_TIE`; and every choice's score."""
    scores = [{"person_cutoff": c, **data.score(replace(params, person_cutoff=c))} for c in choices]
    best = _cheapest(scores, key=lambda s: s["person_cutoff"])
    return replace(params, person_cutoff=best["person_cutoff"]), scores


def _cheapest(scores: list[dict], key: Callable[[dict], object]) -> dict:
    """The score, of those whose objective is within `CONTACT_TIE` of the best, that ``key`` ranks first."""
    best_objective = min(s["objective"] for s in scores)
    return min((s for s in scores if s["objective"] <= best_objective + CONTACT_TIE), key=key)


def subset(windows: Windows, max_windows: int, rng: np.random.Generator) -> Windows:
    """At most ``max_windows`` windows drawn at random (in their order), with their pedestrians."""
    if windows.num_windows <= max_windows:
        return windows
    keep = np.sort(rng.choice(windows.num_windows, max_windows, replace=False))
    return select_windows(windows, keep)


def fit(data: FitData, start: RolloutParams = RolloutParams(), *, names: Sequence[str] = FITTED,
        factors: Sequence[float] = FACTORS, rounds: int = 2, progress: bool = True,
        log: Callable[[str], None] | None = None) -> RolloutParams:
    """Coordinate search: each parameter in turn takes the best of ``factors`` times its current value, in
    ``rounds`` rounds, then once more over the `FINE` factors; ``k_v`` stays at most ``1 / dt`` (a step
    never overshoots the tracked velocity)."""
    t0 = time.perf_counter()
    best = start
    best_score = data.score(best)
    first = dict(best_score)
    trials = 1
    bar = tqdm(total=(rounds + 1) * len(names), desc="fit rollout", unit="param", disable=not progress)
    for grid in [factors] * rounds + [FINE]:
        for name in names:
            value = get(best, name)
            for f in grid:
                if f == 1.0 or (name == "k_v" and value * f * best.dt > 1.0):
                    continue
                trial = set_(best, name, value * f)
                score = data.score(trial)
                trials += 1
                if score["objective"] < best_score["objective"]:
                    best, best_score = trial, score
            bar.update(1)
            bar.set_postfix_str(f"{best_score['ade']:.4f} m, {best_score['collision_pct']:.3f} %c")
            if log is not None:
                log(f"{name} = {get(best, name):.4g}: ADE {best_score['ade']:.4f} m, %c "
                    f"{best_score['collision_pct']:.3f}, within {CLOSE} m {best_score['close_pct']:.2f} % "
                    f"(true {data.true_close_pct:.2f} %)")
    bar.close()
    best = replace(best, robot=robot_interaction(best.k_v))
    record = {"start": first, "fitted": best_score, "trials": trials, "seconds": time.perf_counter() - t0,
              "windows": data.windows.num_windows, "pedestrians": data.windows.num_peds,
              "collision_weight": COLLISION_WEIGHT, "close": CLOSE, "close_weight": CLOSE_WEIGHT,
              "sensitivity": sensitivity(data, best, tuple(names) + tuple(n for n in FIXED if n not in names))}
    return replace(best, fit=record)


def sensitivity(data: FitData, params: RolloutParams, names: Sequence[str] = FITTED) -> dict[str, dict]:
    """The objective's terms with each parameter at half and at twice its value (the others fixed)."""
    out = {}
    for name in names:
        value = get(params, name)
        out[name] = {"value": value,
                     **{f"x{f:g}": data.score(set_(params, name, value * f)) for f in (0.5, 2.0)}}
    return out


def fit_split(scene: str, *, data_root=None, max_windows: int = 1500, seed: int = 0, rounds: int = 2,
              progress: bool = True, log: Callable[[str], None] | None = None) -> RolloutParams:
    """Fit on ``max_windows`` training windows of the leave-one-out split ``scene``, then choose the bodies
    (`choose_contact`) and the person cut-off (`choose_cutoff`) on (as many) validation windows; the record
    also holds the fitted and the default dynamics scored there."""
    train, val = fit_data(scene, data_root=data_root, max_windows=max_windows, seed=seed)
    fitted = fit(train, names=FITTED, rounds=rounds, progress=progress, log=log)
    chosen, contact = choose_contact(val, fitted)
    chosen, cutoff = choose_cutoff(val, chosen)
    record = dict(fitted.fit, scene=scene, seed=seed, contact=contact, cutoff=cutoff,
                  validation={"fitted": val.score(chosen), "default": val.score(RolloutParams())})
    return replace(chosen, fit=record)


def fit_data(scene: str, *, data_root=None, max_windows: int = 1500, seed: int = 0) -> tuple[FitData, FitData]:
    """The training and the validation windows `fit_split` draws for ``scene`` and ``seed``."""
    rng = np.random.default_rng(seed)
    train = FitData.of(subset(load_split(scene, "train", root=data_root), max_windows, rng))
    val = FitData.of(subset(load_split(scene, "val", root=data_root), max_windows, rng))
    return train, val


__all__ = ["CONTACT_CHOICES", "CUTOFF_CHOICES", "FITTED", "FIXED", "FitData", "choose_contact", "choose_cutoff", "fit",
           "fit_data", "fit_split", "get", "robot_interaction", "sensitivity", "set_"]
