"""learned: ETH/UCY data protocol, metrics, baselines and the SoFGAN head (SPEC sections 4-7).

``learned.Predictor`` and ``learned.OnlinePredictor`` (docs/predictor.md) are loaded on first
use, so that ``import learned`` stays light: neither torch nor the engine is imported until then.
"""
from __future__ import annotations

_LAZY = {
    "Predictor": "learned.runtime.predictor",
    "PredictionResult": "learned.runtime.predictor",
    "OnlinePredictor": "learned.runtime.online",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module 'learned' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
