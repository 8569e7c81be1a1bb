"""A built wheel works without the checkout: installed into a fresh virtual environment (not editable) and
run from an empty folder, it finds its shipped weights, scene files and ETH/UCY data."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOT_SOURCE = ("*.egg-info", ".git", ".venv", ".cache", "build", "dist", "runs", "demo_output", "__pycache__",
              ".pytest_cache", ".hypothesis")


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(python of a fresh venv with the wheel installed, an empty working folder)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"  # a clean copy: setuptools' build/ folder must not carry stale files into the wheel
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*NOT_SOURCE))
    run = dict(capture_output=True, text=True, timeout=900)
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet",
                          str(src), "-w", str(tmp / "dist")], **run)
    assert out.returncode == 0, out.stderr[-3000:]
    (wheel,) = (tmp / "dist").glob("sofgan-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for scene in ("eth", "hotel", "zara1", "zara2", "univ"):
        assert f"learned/weights/{scene}/generator.safetensors" in names
        assert f"learned/protocol/assets/scenes/{scene}/obstacles_mask.wkt" in names
        assert f"learned/protocol/assets/scenes/{scene}/obstacles_scene.wkt" in names  # the rollout's maps
        assert f"learned/weights/{scene}/rollout.json" in names  # the fitted rollout: the default decoder
        # θ_d′, the default goal decoder (not ZARA2's: it failed a probe, docs/training.md)
        assert (f"learned/weights/{scene}/goal_decoder.safetensors" in names) == (scene != "zara2")
    assert sum(n.startswith("learned/protocol/assets/eth_ucy/") for n in names) == 74
    assert "learned/protocol/assets/README.md" in names  # the data's provenance and credits travel with it
    assert {"learned/apps/ros/msg/People.msg", "learned/apps/ros/msg/Person.msg"} <= set(names)  # sofgan ros

    venv = tmp / "venv"
    out = subprocess.run([sys.executable, "-m", "venv", str(venv)], **run)
    assert out.returncode == 0, out.stderr
    py = venv / "bin" / "python"
    out = subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", str(wheel)], **run)
    assert out.returncode == 0, out.stderr[-3000:]
    # The dependencies (torch, numba, ...) come from this test's environment, after the venv's own packages:
    # a path line, so that environment's editable install of the checkout (a .pth hook there) stays inactive.
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               **run).stdout.strip())
    (site / "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp / "work"
    work.mkdir()
    return py, work


def test_the_wheel_predicts_from_its_shipped_weights(installed: tuple[Path, Path]) -> None:
    py, work = installed
    script = textwrap.dedent("""
        import json, numpy as np, learned, sfm
        from learned import Predictor
        from learned.protocol.scenes import scene_obstacles
        predictor = Predictor.from_pretrained("zara1")
        history = {7: [[0.0, 0.0], [0.5, 0.0], [1.0, 0.1]], 9: [[6.0, 0.4], [5.5, 0.4]]}
        r = predictor.predict(history, obstacles=scene_obstacles("zara1", "scene"), samples=5, seed=0)
        print(json.dumps({"learned": learned.__file__, "sfm": sfm.__file__, "shape": list(r.samples.shape),
                          "finite": bool(np.isfinite(r.samples).all()), "path": r.path,
                          "distilled": predictor.model.cvae.distilled is not None}))
    """)
    out = subprocess.run([str(py), "-c", script], cwd=work, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    info = json.loads(out.stdout.strip().splitlines()[-1])
    venv = str(py.parents[1])
    assert info["learned"].startswith(venv) and info["sfm"].startswith(venv), info  # not the checkout
    assert info["shape"] == [5, 2, 12, 2] and info["finite"] and info["path"] == "rollout" and info["distilled"]


def test_the_wheel_evaluates_with_its_own_data(installed: tuple[Path, Path]) -> None:
    py, work = installed
    sofgan = py.with_name("sofgan")
    out = subprocess.run([str(sofgan), "evaluate", "--model", "cvm-s", "--scenes", "zara1", "--no-progress",
                          "--json", "cvms.json"], cwd=work, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    installed_result = json.loads((work / "cvms.json").read_text())["results"]["zara1"]

    from learned.protocol.evaluate import cvm_s_forecast, evaluate

    here = evaluate(cvm_s_forecast, scenes=("zara1",), progress=False)["results"]["zara1"]
    assert installed_result == json.loads(json.dumps(here))  # same data, same numbers, to the last digit

    # A data folder that does not exist is named, not replaced by the shipped copy.
    out = subprocess.run([str(sofgan), "evaluate", "--model", "cvm-s", "--scenes", "zara1", "--no-progress",
                          "--data", "nowhere"], cwd=work, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "no ETH/UCY data folder nowhere (given by --data)" in out.stderr


def test_the_wheel_runs_the_demo(installed: tuple[Path, Path]) -> None:
    py, work = installed
    out = subprocess.run([str(py.with_name("sofgan")), "demo", "--frames", "30", "--gif-frames", "0", "--out", "demo"],
                         cwd=work, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads((work / "demo" / "summary.json").read_text())
    assert (work / "demo" / "zara1_predictions.png").stat().st_size > 10_000  # drawn on the shipped reference.png
    assert summary["frames"] == 30 and summary["file"] == "crowds_zara01.txt"  # the installed ZARA1 test data
    assert summary["people_per_frame"]["max"] >= 1


def test_the_wheel_registers_and_runs_the_environments(installed: tuple[Path, Path]) -> None:
    """An ETH/UCY environment from the wheel alone: its scene map and recorded tracks are package data."""
    pytest.importorskip("gymnasium")
    py, work = installed
    script = textwrap.dedent("""
        import json, gymnasium, numpy as np
        env = gymnasium.make("learned.envs:sofgan/Zara1-v0")
        obs, info = env.reset(seed=0)
        obs, reward, term, trunc, info = env.step(np.zeros(2, np.float32))
        import learned.envs
        print(json.dumps({"envs": learned.envs.__file__, "humans": int(obs["humans_mask"].sum()),
                          "scan": int(obs["scan"].shape[0]), "time": info["time"]}))
    """)
    out = subprocess.run([str(py), "-c", script], cwd=work, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info["envs"].startswith(str(py.parents[1])), info  # not the checkout
    assert info["humans"] == 10 and info["scan"] == 36 and info["time"] == 0.25
