"""`sfm.precompile`: from an empty Numba cache it compiles every listed kernel (in two processes), after which a
crowd step, `compute_forces` and a prediction compile none of them; from a full cache it compiles nothing; and
`sfm._signatures` lists the types the engine really calls its kernels with."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

import sfm
from sfm import _precompile, _threads
from sfm._signatures import SIGNATURES

ROOT = Path(__file__).resolve().parents[2]

_SCRIPT = r'''
import json, sys
import numpy as np
from numba.core import event
import sfm
from shapely.geometry import box

compiled = []
class Seen(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass

first = sfm.precompile(2)
event.register("numba:compile", Seen())
obstacles = sfm.Obstacles.from_geometries([box(2, -1, 3, 1), box(-5, 3, 5, 3.5)])
rng = np.random.default_rng(0)
state = sfm.State.create(rng.uniform(-4, 0, (60, 2)), np.tile([6.0, 0.0], (60, 1)))
sfm.step(state, 0.05, obstacles=obstacles, params=sfm.Params.crowd())
sfm.compute_forces(state.positions, rng.normal(0, 1, (60, 2)), state.goals, obstacles=obstacles)
print(json.dumps({"first": first, "again": sfm.precompile(2), "compiled": compiled}))
'''


def test_an_empty_cache_is_compiled_once_and_then_only_loaded(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True, text=True, check=True)
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["first"] == len(SIGNATURES)  # every listed kernel was missing
    assert out["again"] == 0  # and is now in the cache
    listed = {t.split(":")[1].replace("[serial]", "_serial") for t, _, _ in SIGNATURES}
    assert not listed & set(out["compiled"]), out["compiled"]  # the steps loaded them all


def test_the_listed_types_are_those_the_engine_calls_with():
    """A listed kernel called with other types would compile again on its first call: the list is stale
    (rerun ``python -m bench.kernel_signatures``)."""
    from shapely.geometry import box

    obstacles = sfm.Obstacles.from_geometries([box(2, -1, 3, 1), box(-5, 3, 5, 3.5)])
    rng = np.random.default_rng(0)
    state = sfm.State.create(rng.uniform(-4, 0, (60, 2)), np.tile([6.0, 0.0], (60, 1)), groups=np.arange(60) // 3)
    sfm.step(state, 0.05, obstacles=obstacles, params=sfm.Params.crowd(), threads=1)
    sfm.compute_forces(state.positions, rng.normal(0, 1, (60, 2)), state.goals, obstacles=obstacles, threads=1)
    in_worlds = sfm.State.create(state.positions, state.goals, worlds=np.arange(60) % 2)  # as a prediction's samples
    sfm.step(in_worlds, 0.05, obstacles=obstacles, params=sfm.Params.crowd(), threads=1)
    listed = {(t, s) for t, s, _ in SIGNATURES}
    names = {t for t, _ in listed}
    for target in names:
        d = _precompile.dispatcher(target)
        assert d.signatures, f"{target} was not called"
        for sig in d.signatures:
            assert (target, str(sig)) in listed, f"{target} called with unlisted types {sig}"
    # and every serial twin the engine made is listed
    for kernel in _threads._TWINS:
        assert f"{kernel.py_func.__module__}:{kernel.py_func.__name__}[serial]" in names


def test_the_signatures_read_back_and_the_shares_balance():
    for target, sig, _ in SIGNATURES:
        d = _precompile.dispatcher(target)
        assert isinstance(d, CPUDispatcher)
        assert str(_precompile.signature(sig)) == sig
    shares = _precompile._shares(list(SIGNATURES), 2)
    seconds = {(t, s): sec for t, s, sec in SIGNATURES}
    loads = sorted(sum(seconds[it] for it in share) for share in shares)
    assert len(shares) == 2 and loads[0] >= 0.6 * loads[1]  # neither process does most of the work
    assert _precompile._shares([], 2) == []


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_a_bad_process_count_is_refused(bad):
    with pytest.raises(ValueError, match="processes"):
        sfm.precompile(bad)


def test_a_signature_that_no_longer_fits_its_kernel_is_skipped():
    # After a kernel gains arguments and before bench.kernel_signatures rewrites the list: no error, and the
    # kernel still compiles on first use.
    from sfm._precompile import compile_targets, dispatcher

    before = len(dispatcher("sfm.neighbors:_bounds").signatures)
    compile_targets([("sfm.neighbors:_bounds", "(float64, float64, float64)")])
    assert len(dispatcher("sfm.neighbors:_bounds").signatures) == before
