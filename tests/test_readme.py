"""The README's library example runs as written and gives the shapes it promises."""
from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_starts_with_the_two_commands():
    first_block = README.read_text().split("```")[1]
    commands = [line.split("#")[0].strip() for line in first_block.strip().splitlines()]
    assert commands == ["make demo", "make test"]


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_readme_library_example_runs():
    code = _python_blocks()[0]
    assert len(code.strip().splitlines()) <= 12
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    assert namespace["forces"].total.shape == (3, 2)
    assert namespace["forces"].agent_bins.shape == (3, 4, 2)
    assert namespace["trajectories"].shape == (201, 3, 2)


def test_readme_predictor_example_runs(monkeypatch):
    import pytest

    pytest.importorskip("torch")
    code = _python_blocks()[1]
    assert len(code.strip().splitlines()) <= 12
    monkeypatch.chdir(README.parent)  # the example names a file of the repository by its relative path
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    result, latest = namespace["result"], namespace["latest"]
    assert result.ids == (7, 9) and result.samples.shape == (20, 2, 12, 2)
    assert abs(result.times[-1] - 4.8) < 1e-9
    assert abs(latest.time - 0.8) < 1e-9 and latest[7].shape == (20, 12, 2)


def test_readme_environment_example_runs():
    import pytest

    pytest.importorskip("gymnasium")
    code = _python_blocks()[2]
    assert len(code.strip().splitlines()) <= 12
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    info = namespace["info"]
    assert info["success"] + info["collision"] + info["timeout"] == 1 and info["time"] > 0
    assert namespace["vec"].num_envs == 64 and namespace["obs"]["humans"].shape == (5, 7)
