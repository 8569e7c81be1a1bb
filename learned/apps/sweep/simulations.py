"""Engine scenarios a simulation grid runs: each takes its options and a seed, simulates with the scenario
kit (`sfm.scenes`) and returns a flat mapping of measured numbers, the columns of the sweep's simulation
table.

Every scenario runs the crowd preset (`sfm.Params.crowd`: bodies, contact, walls that hold) unless its
option ``preset = "paper"`` asks for the paper's parameters (`sfm.Params()`); the resolved preset is part of
a job's key. The scenes' walls are merged obstacles (`sfm.scenes.wall_obstacles`), so ``"paper"`` does not
give the numbers of tables made before the kit, whose walls were separate pieces. Options whose name starts with
``params.`` set engine parameters over that preset: ``params.desired_speed``, or an interaction's field,
``params.person_from_person.A``. The rest are the scenario's own (documented per scenario, defaults in
``Scenario.defaults``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from sfm import Params, State
from sfm.scenes import closest_approach, lattice, simulate, wall_obstacles


@dataclass(frozen=True)
class Scenario:
    """A named engine experiment: its own options with defaults, and the function that runs it."""

    run_fn: Callable[[dict[str, Any], Params, int], dict[str, float]]
    defaults: Mapping[str, Any]
    doc: str

    def check(self, options: Mapping[str, Any], where: str) -> None:
        """ValueError naming an unknown option or engine parameter (before anything runs)."""
        own, _ = self._split(options)
        unknown = sorted(set(own) - set(self.defaults))
        if unknown:
            raise ValueError(f"{where}: unknown option(s) {unknown}; known: {sorted(self.defaults)}, preset "
                             "and params.*")

    def run(self, options: Mapping[str, Any], seed: int) -> dict[str, float]:
        own, params = self._split(options)
        return self.run_fn({**self.defaults, **own}, params, seed)

    @staticmethod
    def _split(options: Mapping[str, Any]) -> tuple[dict[str, Any], Params]:
        """The scenario's own options, and the engine parameters (``preset`` and ``params.*``, checked)."""
        own = {k: v for k, v in options.items() if not k.startswith("params.") and k != "preset"}
        params = engine_params({k: v for k, v in options.items() if k.startswith("params.")},
                               options.get("preset", DEFAULT_PRESET))
        return own, params


PRESETS = {"crowd": Params.crowd, "paper": Params}
"""The engine parameters a scenario starts from (option ``preset``)."""
DEFAULT_PRESET = "crowd"


def engine_params(overrides: Mapping[str, Any], preset: str = DEFAULT_PRESET) -> Params:
    """The preset's parameters (``"crowd"``: `sfm.Params.crowd`, ``"paper"``: `sfm.Params()`) with
    ``params.<field>`` or ``params.<interaction>.<A|B|d>`` replaced."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    params = PRESETS[preset]()
    for name, value in overrides.items():
        parts = name.split(".")[1:]
        if len(parts) == 1 and parts[0] in {f.name for f in dataclasses.fields(Params)}:
            params = dataclasses.replace(params, **{parts[0]: value})
        elif len(parts) == 2 and dataclasses.is_dataclass(getattr(params, parts[0], None)):
            inner = dataclasses.replace(getattr(params, parts[0]), **{parts[1]: float(value)})
            params = dataclasses.replace(params, **{parts[0]: inner})
        else:
            raise ValueError(f"{name!r} names no engine parameter (params.<field> or params.<interaction>.<A|B|d>)")
    return params


def _bottleneck(o: dict[str, Any], params: Params, seed: int) -> dict[str, float]:
    """A 10 m x 10 m room, ``agents`` people placed at random in it, all heading for a door of width
    ``door`` m in its right wall (x = 10) and a goal 3 m beyond. Measured: how many passed the door in
    ``seconds``, the specific flow (people per second and metre of door, from the first to the last passage)
    and the closest approach of two walking people."""
    rng = np.random.default_rng(seed)
    size, door, n = 10.0, float(o["door"]), int(o["agents"])
    if not 0 < door < size:
        raise ValueError(f"door must be in (0, {size}) m, got {door}")
    lo, hi = size / 2 - door / 2, size / 2 + door / 2
    walls = wall_obstacles([(size, 0.0), (0.0, 0.0), (0.0, size), (size, size)], [(size, size), (size, hi)],
                           [(size, lo), (size, 0.0)])
    positions = lattice(rng, n, (0.5, 0.5, size - 1.5, size - 0.5), spacing=0.5)
    goals = np.tile([size + 3.0, size / 2], (n, 1))
    state = State.create(positions, goals, params=params)
    _, traj = simulate(state, float(o["seconds"]), params.dt, walls, params)
    crossed = traj[:, :, 0] > size
    passed = crossed[-1]
    first = np.argmax(crossed, axis=0)[passed] * params.dt
    flow = (passed.sum() - 1) / (first.max() - first.min()) / door if passed.sum() > 1 and np.ptp(first) > 0 else 0.0
    return {"passed": float(passed.sum()), "specific_flow": float(flow),
            "closest_m": closest_approach(traj, params.dt, min_speed=0.3)}


def _counterflow(o: dict[str, Any], params: Params, seed: int) -> dict[str, float]:
    """Two groups of ``agents_per_side`` people enter a corridor ``length`` m long and ``width`` m wide
    from its two ends and walk to the far end. Measured: the share that arrived (within 0.5 m) in
    ``seconds``, the mean speed along the walking direction (over all people and steps), and the closest
    approach."""
    rng = np.random.default_rng(seed)
    length, width, n = float(o["length"]), float(o["width"]), int(o["agents_per_side"])
    walls = wall_obstacles([(-1.0, 0.0), (length + 1.0, 0.0)], [(-1.0, width), (length + 1.0, width)])
    left = lattice(rng, n, (0.3, 0.3, length * 0.2, width - 0.3), spacing=0.45)
    right = lattice(rng, n, (length * 0.8, 0.3, length - 0.3, width - 0.3), spacing=0.45)
    goals = np.concatenate([np.column_stack([np.full(n, length), left[:, 1]]),
                            np.column_stack([np.zeros(n), right[:, 1]])])
    state = State.create(np.concatenate([left, right]), goals, params=params)
    final, traj = simulate(state, float(o["seconds"]), params.dt, walls, params)
    arrived = np.linalg.norm(final.positions - goals, axis=1) < 0.5
    direction = np.where(np.arange(2 * n) < n, 1.0, -1.0)
    along = np.diff(traj[:, :, 0], axis=0) / params.dt * direction
    return {"arrived": float(arrived.mean()), "mean_speed": float(along.mean()),
            "closest_m": closest_approach(traj, params.dt, min_speed=0.3)}


SCENARIOS: dict[str, Scenario] = {
    "bottleneck": Scenario(_bottleneck, {"agents": 60, "door": 1.0, "seconds": 30.0}, _bottleneck.__doc__ or ""),
    "counterflow": Scenario(_counterflow, {"agents_per_side": 20, "length": 20.0, "width": 4.0, "seconds": 30.0},
                            _counterflow.__doc__ or ""),
}
"""The scenarios a ``[[simulate]]`` table can name."""
