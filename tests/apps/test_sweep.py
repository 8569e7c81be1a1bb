"""`sofgan sweep`: the grid file, the table, and real sweeps on a local Ray (loopback only), resumed after a
kill, rerun without recomputing anything, and joined to a Ray head started here with ``--address``."""
from __future__ import annotations

import importlib.util
import inspect
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from learned.apps.sweep.grid import RESULT_FILE, evaluation_of, parse_grid
from learned.apps.sweep.simulations import SCENARIOS, engine_params
from learned.apps.sweep.table import build_table, to_markdown

ROOT = Path(__file__).resolve().parents[2]
if importlib.util.find_spec("ray") is None:  # the 'sweep' extra, which `make test` installs; not imported
    pytest.skip("needs Ray (pip install -e '.[sweep]')", allow_module_level=True)  # here: see runner.init_ray


@pytest.fixture(autouse=True)
def _empty_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test here, and every process it starts, gets an empty HOME of its own: Ray keeps its token in
    ``~/.ray/auth_token`` (a local ``ray.init()`` writes it), so no test may lean on what an earlier one left."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))


def _grid(**tables) -> dict:
    return {"name": "t", **tables}


def test_grid_expands_in_order_with_keys_that_follow_the_spec(tmp_path: Path) -> None:
    data = _grid(evaluations={"d": {"model": "sofgan", "sampling": "direct"}},
                 train=[{"variants": ["sofgan"], "scenes": ["eth", "hotel"], "seeds": [1, 2], "evaluate": ["d"]}])
    jobs = parse_grid(data, tmp_path).jobs
    assert [j.name for j in jobs] == ["sofgan-eth-s1", "sofgan-eth-s1-d", "sofgan-eth-s2", "sofgan-eth-s2-d",
                                      "sofgan-hotel-s1", "sofgan-hotel-s1-d", "sofgan-hotel-s2", "sofgan-hotel-s2-d"]
    assert jobs[1].depends == (jobs[0].key,) and jobs[1].spec["weights"] == {"train": jobs[0].key}
    assert [j.key for j in parse_grid(data, tmp_path).jobs] == [j.key for j in jobs]  # stable
    data["train"][0]["config"] = {"epochs": 3}
    changed = parse_grid(data, tmp_path).jobs
    assert all(a.key != b.key for a, b in zip(changed, jobs))  # the config is part of every key downstream
    assert len({j.key for j in jobs}) == len(jobs)


def test_weights_are_keyed_by_content(tmp_path: Path) -> None:
    (tmp_path / "eth.safetensors").write_bytes(b"one")
    data = _grid(evaluations={"d": {"model": "sofgan"}},
                 weights=[{"label": "M", "path": "{scene}.safetensors", "scenes": ["eth"], "evaluate": ["d"]}])
    first = parse_grid(data, tmp_path).jobs[0]
    assert first.name == "m-eth-s0-d" and first.weights_path == str(tmp_path / "eth.safetensors")
    (tmp_path / "eth.safetensors").write_bytes(b"two")
    assert parse_grid(data, tmp_path).jobs[0].key != first.key


@pytest.mark.parametrize("data, match", [
    (_grid(bogus=1), "unknown top-level"),
    (_grid(train=[{"variants": ["nope"]}]), "unknown variant"),
    (_grid(train=[{"scenes": ["mars"]}]), "unknown scene"),
    (_grid(train=[{"evaluate": ["missing"]}]), r"no \[evaluations.missing\]"),
    (_grid(train=[{"seed": [1]}]), "unknown key"),
    (_grid(simulate=[{"scenario": "nope"}]), "unknown scenario"),
    (_grid(simulate=[{"scenario": "counterflow", "grid": {"speed": [1.0]}}]), "unknown option"),
    (_grid(simulate=[{"scenario": "counterflow", "grid": {"params.nope": [1.0]}}]), "names no engine parameter"),
    (_grid(train=[{"seeds": [1]}, {"seeds": [1]}]), "same job twice"),
    (_grid(train=[{"label": "X", "variants": ["sofgan", "noforce"], "scenes": ["eth"]}]), "same table cell"),
    (_grid(simulate=[{"label": "S", "scenario": "counterflow"}, {"label": "S", "scenario": "bottleneck"}]),
     "names two simulations"),
    (_grid(train=[{"scenes": ["eth"], "config": {"epochz": 1}}]), "unknown TrainConfig field"),
    ({"name": "a/b"}, "folder name"),
])
def test_bad_grids_are_named(tmp_path: Path, data: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_grid(data, tmp_path)


def test_evaluate_options_become_the_evaluation() -> None:
    from learned.model.options import SamplingOptions

    ev = evaluation_of("eth", {"model": "sofgan", "bf16_candidates": True, "kmeans_mode": "pedestrian",
                               "sampling": "direct"}, "w.st", 1)
    assert (ev.model, ev.scenes, ev.weights, ev.threads, ev.bf16_candidates) == ("sofgan", ("eth",), "w.st", 1, True)
    assert ev.sampling == SamplingOptions(20, "direct", kmeans_mode="pedestrian")
    assert not evaluation_of("eth", {"bf16_candidates": False}, "w", 1).bf16_candidates
    with pytest.raises(ValueError, match="set by the sweep"):
        evaluation_of("eth", {"scenes": "hotel"}, "w", 1)
    with pytest.raises(ValueError, match="unknown evaluation option"):
        evaluation_of("eth", {"kmeans": "joint"}, "w", 1)


def test_non_finite_values_are_left_out_and_counted() -> None:
    runs = [{"kind": "simulate", "label": "s", "point": {"a": 1}, "metrics": {"m": v}} for v in (1.0, 3.0, float("inf"))]
    (row,) = build_table(runs)["simulation"]
    assert row["metrics"]["m"] == {"mean": 2.0, "std": pytest.approx(np.std([1.0, 3.0], ddof=1)), "n": 2,
                                   "nonfinite": 1}
    one = build_table(runs[:1])["simulation"][0]["metrics"]["m"]
    assert one["std"] is None and one["n"] == 1  # one seed has no spread, not a spread of 0
    assert "(1 not finite)" in to_markdown(build_table(runs))


def test_engine_params_of_a_grid_point() -> None:
    """Over the crowd preset by default, over the paper's parameters on request."""
    import dataclasses

    import sfm

    crowd, paper = sfm.Params.crowd(), sfm.Params()
    p = engine_params({"params.person_from_person.A": 2.0, "params.desired_speed": 1.1})
    assert p.person_from_person.A == 2.0 and p.person_from_person.B == crowd.person_from_person.B
    assert p.desired_speed == 1.1 and p == dataclasses.replace(
        crowd, desired_speed=1.1, person_from_person=dataclasses.replace(crowd.person_from_person, A=2.0))
    q = engine_params({"params.person_from_person.A": 2.0}, "paper")
    assert q == dataclasses.replace(paper, person_from_person=dataclasses.replace(paper.person_from_person, A=2.0))
    with pytest.raises(ValueError, match="preset"):
        engine_params({}, "fast")


def test_table_is_the_mean_and_sample_std_over_seeds() -> None:
    rng = np.random.default_rng(0)
    scenes = ("eth", "hotel", "zara1", "zara2", "univ")
    values = {(s, seed): rng.uniform(0.1, 1.0, 5) for s in scenes for seed in (0, 1, 2)}
    results = [{"kind": "evaluate", "label": "A", "evaluation": "k", "scene": s, "seed": seed,
                "metrics": {"agent_mode": {"ade": v[0], "fde": v[1]}, "scene_mode": {"ade": v[2], "fde": v[3]},
                            "collision_pct": v[4]}}
               for (s, seed), v in values.items() if not (s == "univ" and seed == 2)]  # seed 2 lacks UNIV
    row = build_table(results)["prediction"][0]["cells"]
    eth = np.array([values[("eth", s)][0] for s in (0, 1, 2)])
    assert row["eth"]["agent_mode_ade"]["mean"] == pytest.approx(eth.mean())
    assert row["eth"]["agent_mode_ade"]["std"] == pytest.approx(eth.std(ddof=1))
    assert row["avg"]["seeds"] == [0, 1]  # AVG only over seeds with all five scenes
    avg = [np.mean([values[(s, seed)][3] for s in scenes]) for seed in (0, 1)]
    assert row["avg"]["scene_mode_fde"]["mean"] == pytest.approx(np.mean(avg))
    assert row["avg"]["scene_mode_fde"]["std"] == pytest.approx(np.std(avg, ddof=1))
    md = to_markdown(build_table(results))
    assert f"{eth.mean():.2f}±{eth.std(ddof=1):.2f}" in md


def _listening() -> set[tuple[str, str]]:
    """(local address, inode) of every listening TCP socket of the machine (/proc/net/tcp and tcp6)."""
    out = set()
    for name in ("tcp", "tcp6"):
        path = Path("/proc/net") / name
        if path.exists():
            for line in path.read_text().splitlines()[1:]:
                f = line.split()
                if f[3] == "0A":  # LISTEN
                    out.add((f[1].split(":")[0], f[9]))
    return out


LOOPBACK = {"0100007F", "0000000000000000FFFF00000100007F", "00000000000000000000000001000000"}


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads Linux's socket tables")
def test_local_ray_listens_on_loopback_only() -> None:
    script = "from pathlib import Path\n" + inspect.getsource(_listening) + textwrap.dedent("""
        import json
        before = _listening()
        from learned.apps.sweep.runner import init_ray
        assert init_ray(None, 2)
        import ray
        @ray.remote(num_cpus=1)
        def f():
            return 1
        assert ray.get([f.remote(), f.remote()]) == [1, 1]  # workers up, with their own servers
        print(json.dumps(sorted(_listening() - before)))
        ray.shutdown()
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    opened = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(opened) >= 3  # GCS, raylet, workers
    assert {addr for addr, _ in opened} <= LOOPBACK, opened


TINY_TRAIN = {"epochs": 1, "goal_train": {"epochs": 1, "scales": [1.0], "scale_peds": 50, "n_candidates": 100}}


def _write_grid(tmp_path: Path) -> Path:
    grid = tmp_path / "tiny.toml"
    grid.write_text(textwrap.dedent(f"""
        name = "tiny"
        [evaluations.direct]
        model = "sofgan"
        sampling = "direct"
        [[train]]
        label = "tiny"
        variants = ["sofgan"]
        scenes = ["univ"]
        seeds = [0, 1]
        config = {json.dumps(TINY_TRAIN).replace('":', '" =')}
        evaluate = ["direct"]
        [[simulate]]
        scenario = "counterflow"
        seeds = [0]
        fixed = {{ seconds = 2.0, agents_per_side = 4 }}
        grid = {{ width = [3.0, 4.0] }}
    """), encoding="utf-8")
    return grid


def _sweep(grid: Path, root: Path, *extra: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "learned.cli", "sweep", str(grid), "--root", str(root),
                             "--no-progress", *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True, **kw)


def test_sweep_runs_resumes_after_a_kill_and_skips_what_is_done(tmp_path: Path) -> None:
    grid = _write_grid(tmp_path)
    root = tmp_path / "runs"
    # Run 1, killed once a training has saved its first checkpoint (after stage 1 and epoch 0's validation).
    proc = _sweep(grid, root)
    deadline = time.monotonic() + 900
    states = []
    while time.monotonic() < deadline and not states and proc.poll() is None:
        time.sleep(1)
        states = list(root.glob("tiny/train/*/weights/state.safetensors"))
    assert states, f"no checkpoint appeared; sweep output:\n{proc.communicate()[0] if proc.poll() is not None else ''}"
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(60)
    time.sleep(3)  # the job processes get SIGTERM with their parent (PR_SET_PDEATHSIG)
    leftover = subprocess.run(["pgrep", "-f", f"learned.apps.sweep.job {root}"], capture_output=True, text=True)
    assert leftover.stdout.strip() == "", "a killed sweep left a job running"
    killed_job = states[0].parent.parent
    assert not (killed_job / RESULT_FILE).exists()

    # Run 2 finishes the grid; the interrupted training resumes from its checkpoint.
    out = _sweep(grid, root).communicate(timeout=1500)[0]
    assert " 0 failed, 0 skipped" in out, out
    assert "resuming" in (killed_job / "log.txt").read_text(), (killed_job / "log.txt").read_text()
    table = json.loads((root / "tiny" / "table.json").read_text())
    (row,) = table["prediction"]
    seeds = [r for r in table["results"] if r["kind"] == "evaluate"]
    assert sorted(r["seed"] for r in seeds) == [0, 1] and row["cells"]["univ"]["seeds"] == [0, 1]
    ade = [r["metrics"]["agent_mode"]["ade"] for r in seeds]
    assert row["cells"]["univ"]["agent_mode_ade"]["mean"] == pytest.approx(np.mean(ade))
    assert row["cells"]["univ"]["agent_mode_ade"]["std"] == pytest.approx(np.std(ade, ddof=1))
    assert all(0.05 < a < 3.0 for a in ade)  # a one-epoch model on UNIV: sane, not NaN
    assert [r["point"]["width"] for r in table["simulation"]] == [3.0, 4.0]
    for r in table["results"]:
        if r["kind"] == "train":
            assert r["epochs_done"] == 1 and r["train_seconds"] > 0
    # The simulation rows are the scenario itself, run here.
    direct = SCENARIOS["counterflow"].run({"seconds": 2.0, "agents_per_side": 4, "width": 3.0}, 0)
    assert table["simulation"][0]["metrics"]["mean_speed"]["mean"] == pytest.approx(direct["mean_speed"])

    # Run 3 recomputes nothing.
    stamps = {p: p.stat().st_mtime_ns for p in root.glob("tiny/*/*/" + RESULT_FILE)}
    assert len(stamps) == 6
    out = _sweep(grid, root).communicate(timeout=300)[0]
    assert "6 jobs, 6 already done, 0 to run" in out, out
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_a_failed_job_is_reported_and_the_others_finish(tmp_path: Path) -> None:
    grid = tmp_path / "bad.toml"
    grid.write_text('name = "bad"\n[[simulate]]\nscenario = "bottleneck"\nfixed = { agents = 5, seconds = 1.0 }\n'
                    'grid = { door = [1.0, 20.0] }\n', encoding="utf-8")  # a 20 m door in a 10 m wall: an error
    proc = _sweep(grid, tmp_path / "runs", "--num-cpus", "2")
    out = proc.communicate(timeout=600)[0]
    assert proc.returncode == 1, out
    assert "FAILED   simulate bottleneck-door20.0" in out and "door must be in (0, 10.0) m" in out, out
    assert "1 done, 0 cached, 1 failed" in out
    table = json.loads((tmp_path / "runs" / "bad" / "table.json").read_text())
    assert [r["point"] for r in table["simulation"]] == [{"door": 1.0}]  # the finished job is in the table


def _doc_commands(block: str) -> str:
    """The shell commands of a fenced block of docs/sweep.md: continuation lines joined, comments dropped."""
    lines = block.replace("\\\n", " ").splitlines()
    return "\n".join(line.split("  #")[0].strip() for line in lines if line.strip() and not line.startswith("#"))


def test_sweep_joins_a_ray_head_by_address(tmp_path: Path) -> None:
    """docs/sweep.md's loopback head and the sweep that joins it, run as written from an empty HOME (no Ray
    token yet), with only the temp folder and the grid file replaced."""
    doc = (ROOT / "docs" / "sweep.md").read_text(encoding="utf-8")
    section = doc[doc.index("**A head on one machine**"):doc.index("The head writes its address")]
    head_block, sweep_block = re.findall(r"```\n(.*?)```", section, re.S)
    grid = tmp_path / "sim.toml"
    grid.write_text('name = "sim"\n[[simulate]]\nscenario = "counterflow"\nseeds = [0, 1]\n'
                    'fixed = { seconds = 2.0, agents_per_side = 4 }\n', encoding="utf-8")
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    def script(block: str) -> str:
        return _doc_commands(block).replace("/tmp/sofgan-ray", temp).replace("GRID.toml", str(grid))
    assert "ray get-auth-token --generate" in script(head_block) and "--block" in script(head_block)
    assert not (Path.home() / ".ray").exists()  # the test's own empty HOME
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}  # ray, sofgan
    head_log = tmp_path / "head.log"  # a file, not a pipe: nobody reads the head's output while it runs
    with open(head_log, "w") as log:
        head = subprocess.Popen(["bash", "-euc", script(head_block)], env=env, cwd=tmp_path, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    try:
        address_file = Path(temp) / "ray_current_cluster"
        deadline = time.monotonic() + 120
        while not address_file.is_file() and time.monotonic() < deadline and head.poll() is None:
            time.sleep(0.5)
        assert address_file.is_file(), head_log.read_text()[-3000:]
        assert address_file.read_text().strip().startswith("127.0.0.1:")
        sweep, stop = script(sweep_block).splitlines()
        assert stop.startswith("pkill -f ")
        out = subprocess.run(["bash", "-euc", sweep + " --root runs --no-progress"], env=env,
                             cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert out.returncode == 0 and "2 done" in out.stdout, out.stdout[-3000:] + out.stderr[-3000:]
        table = json.loads((tmp_path / "runs" / "sim" / "table.json").read_text())
        assert table["simulation"][0]["metrics"]["closest_m"]["n"] == 2
        subprocess.run(["bash", "-euc", stop], env=env, check=True, timeout=60)  # the page's way to stop it
        head.wait(60)
        time.sleep(2)
        left = subprocess.run(["pgrep", "-f", temp], capture_output=True, text=True).stdout.split()
        assert left == [], f"processes of the head are still running: {left}"
    finally:
        if head.poll() is None:
            os.killpg(head.pid, signal.SIGKILL)
        subprocess.run(["pkill", "-9", "-f", temp], capture_output=True)
    assert (Path.home() / ".ray" / "auth_token").is_file()


def test_an_archived_table_stands_in_for_lost_job_folders(tmp_path: Path) -> None:
    """The committed table of a sweep whose folder is gone (another machine, a wiped disk): its jobs are
    not run again and their numbers go into the new table unchanged; only the grid's new point runs."""
    def write(widths: list[float]) -> Path:
        grid = tmp_path / "sim.toml"
        grid.write_text('name = "sim"\n[[simulate]]\nscenario = "counterflow"\n'
                        f'fixed = {{ seconds = 2.0, agents_per_side = 4 }}\ngrid = {{ width = {widths} }}\n',
                        encoding="utf-8")
        return grid

    out = _sweep(write([3.0]), tmp_path / "first").communicate(timeout=600)[0]
    assert "1 done" in out, out
    kept = tmp_path / "kept.json"
    (tmp_path / "first" / "sim" / "table.json").rename(kept)  # the folder itself is "lost": not used below
    first = json.loads(kept.read_text())
    assert [r["key"] for r in first["results"]] and all("name" in r for r in first["results"])

    grid = write([3.0, 4.0])
    listing = subprocess.run([sys.executable, "-m", "learned.cli", "sweep", str(grid), "--root", str(tmp_path / "new"),
                              "--archive", str(kept), "--dry-run"], cwd=ROOT, capture_output=True, text=True, check=True)
    assert [line.split()[2] for line in listing.stdout.splitlines()] == ["archived", "to"]
    out = _sweep(grid, tmp_path / "new", "--archive", str(kept)).communicate(timeout=600)[0]
    assert "2 jobs, 0 already done, 1 in the archive, 1 to run" in out and "1 done, 0 cached, 1 archived" in out, out
    table = json.loads((tmp_path / "new" / "sim" / "table.json").read_text())
    assert [r["point"]["width"] for r in table["simulation"]] == [3.0, 4.0]
    assert table["results"][0] == first["results"][0]
    assert len(list((tmp_path / "new" / "sim").glob("simulate/*/" + RESULT_FILE))) == 1  # only the new point ran

    (tmp_path / "bad.json").write_text("{", encoding="utf-8")
    bad = subprocess.run([sys.executable, "-m", "learned.cli", "sweep", str(grid), "--archive",
                          str(tmp_path / "bad.json"), "--table-only"], cwd=ROOT, capture_output=True, text=True)
    assert bad.returncode == 2 and "bad.json: not a readable table.json" in bad.stderr, bad.stderr
