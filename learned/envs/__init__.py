"""Crowd-navigation environments on the engine's crowd: Gymnasium, a native vector env, PettingZoo.

``pip install 'sofgan[gym]'``, then::

    import gymnasium
    env = gymnasium.make("learned.envs:sofgan/CircleCrossing-v0")   # imports this module, which registers
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    vec = gymnasium.make_vec("learned.envs:sofgan/CircleCrossing-v0", num_envs=64,
                             vectorization_mode="vector_entry_point")   # one engine call for all 64

Gymnasium 1.x has no plugin entry point any more (it loads no third-party registrations on import), so the
environments register when this module is imported: ``import learned.envs`` once, or the ``module:`` prefix
of the ids as above. The ids (`ENV_IDS`) are the scenarios of `learned.envs.scenarios`; every `EnvConfig`
field is a keyword argument of ``make``. `CrowdNavParallelEnv` is the PettingZoo environment with several
robots. docs/envs.md has the spaces, the reward, the metrics and the speeds.
"""
from __future__ import annotations

from typing import Final

from learned.envs.episodes import EnvConfig, Reward
from learned.envs.scenarios import SCENARIOS

NAMESPACE: Final = "sofgan"
_NAMES: Final = {
    "circle_crossing": "CircleCrossing", "square_crossing": "SquareCrossing", "corridor": "Corridor",
    "counterflow": "CounterFlow", "bottleneck": "Bottleneck", "pillar_room": "PillarRoom", "eth": "ETH",
    "hotel": "Hotel", "univ": "Univ", "zara1": "Zara1", "zara2": "Zara2",
}
ENV_IDS: Final = {f"{NAMESPACE}/{_NAMES[s]}-v0": s for s in SCENARIOS}  # id -> scenario


def register_envs() -> None:
    """Register every `ENV_IDS` id with Gymnasium (single and vector entry points); idempotent."""
    import gymnasium

    for env_id, scenario in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(id=env_id, entry_point="learned.envs.env:CrowdNavEnv",
                           vector_entry_point="learned.envs.vector:CrowdNavVectorEnv",
                           kwargs={"scenario": scenario}, disable_env_checker=False)


def __getattr__(name: str):
    if name == "CrowdNavEnv":
        from learned.envs.env import CrowdNavEnv

        return CrowdNavEnv
    if name == "CrowdNavVectorEnv":
        from learned.envs.vector import CrowdNavVectorEnv

        return CrowdNavVectorEnv
    if name == "CrowdNavParallelEnv":
        from learned.envs.parallel import CrowdNavParallelEnv

        return CrowdNavParallelEnv
    raise AttributeError(f"module 'learned.envs' has no attribute {name!r}")


__all__ = ["ENV_IDS", "CrowdNavEnv", "CrowdNavParallelEnv", "CrowdNavVectorEnv", "EnvConfig", "Reward",
           "register_envs"]

try:  # registering needs gymnasium (the `gym` extra); without it the configs and scenarios still import
    register_envs()
except ImportError:  # pragma: no cover - exercised only without the extra
    pass
