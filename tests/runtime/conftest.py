"""Fixtures shared by the runtime tests."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def reads_forces():
    """A predictor whose generator's output depends on the force inputs: the shipped HOTEL generator (kept
    epoch 5) corrects its goal path from them. ZARA1's kept epoch 0, the bare path to the goal, which reads no
    forces (docs/training.md), so robots and walls cannot change its samples. The generator's paths here
    (``rollout=None``), not the scene rollout, which reads the scene whatever the generator does."""
    pytest.importorskip("torch")
    from learned.runtime.predictor import Predictor

    return Predictor.from_pretrained("hotel", threads=1, precision="fp32", rollout=None)
