"""``threads=`` of the engine: results do not depend on it, the caller's Numba setting is restored, small
scenes run on the calling thread by default, bad counts are refused."""
import numba
import numpy as np
import pytest

import sfm
from sfm import _threads
from sfm.benchmark_room import counterflow_scene


def _room(n):
    sc = counterflow_scene(n, obstacles=True, seed=0)
    obstacles = sfm.Obstacles.from_geometries([*sc.pillars, *sc.walls], merge=True)
    params = sfm.Params.crowd()
    return sfm.State.create(np.array(sc.positions), np.array(sc.goals), desired_speed=sc.desired_speed,
                            params=params), obstacles, params


@pytest.mark.parametrize("n", [20, 1500])
def test_the_thread_count_changes_nothing_in_the_results(n):
    state, obstacles, params = _room(n)
    runs = [sfm.rollout(state, 5, 0.05, obstacles=obstacles, params=params, threads=t)[1] for t in (1, 2, None)]
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])
    f = [sfm.compute_forces(state.positions, state.velocities, state.goals, obstacles=obstacles, threads=t).total
         for t in (1, 2)]
    assert np.array_equal(f[0], f[1])


def test_the_callers_numba_setting_is_restored_even_on_error():
    before = numba.get_num_threads()
    state, obstacles, params = _room(20)
    sfm.step(state, obstacles=obstacles, params=params, threads=1)
    assert numba.get_num_threads() == before
    with pytest.raises(ValueError):
        sfm.step(state, float("nan"), obstacles=obstacles, params=params, threads=1)
    assert numba.get_num_threads() == before


def test_small_scenes_run_on_the_calling_thread_by_default():
    assert _threads.resolve(_threads.PARALLEL_MIN - 1, None) == 1
    assert _threads.resolve(_threads.PARALLEL_MIN, None) == numba.get_num_threads()
    assert _threads.resolve(10, 99) == numba.config.NUMBA_NUM_THREADS  # capped at the pool


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_thread_counts_are_refused(bad):
    state, obstacles, params = _room(5)
    with pytest.raises(ValueError, match="threads must be a positive int"):
        sfm.step(state, params=params, threads=bad)


def test_one_thread_calls_the_serial_twin_and_more_call_the_parallel_kernel():
    from sfm._agents import agent_forces

    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        twin = _threads.serial(agent_forces)
        assert twin is not agent_forces and twin.py_func.__qualname__ == "agent_forces_serial"
        assert not twin.targetoptions.get("parallel") and agent_forces.targetoptions.get("parallel")
        if numba.config.NUMBA_NUM_THREADS > 1:
            numba.set_num_threads(2)
            assert _threads.serial(agent_forces) is agent_forces
    finally:
        numba.set_num_threads(before)


def test_recording_calls_lists_each_kernel_a_step_runs_and_stops_after_the_block() -> None:
    from sfm._threads import recording_calls

    rng = np.random.default_rng(1)
    state = sfm.State.create(rng.uniform(0, 4, (30, 2)), rng.uniform(0, 4, (30, 2)), params=sfm.Params.crowd())
    with recording_calls() as calls:
        ref = sfm.step(state, 0.05, params=sfm.Params.crowd())
    names = [name for name, _, _ in calls]
    assert {"agent_forces", "near_scan", "hard_substeps"} <= set(names)  # the preset's bodies are hard
    with recording_calls() as again:
        pass
    sfm.step(state, 0.05, params=sfm.Params.crowd())
    assert again == [] and len(calls) == len(names)  # nothing recorded outside a block
    np.testing.assert_array_equal(sfm.step(state, 0.05, params=sfm.Params.crowd()).positions, ref.positions)


def test_one_thread_leaves_numbas_setting_alone_and_more_set_it_for_the_call_only():
    from sfm._agents import agent_forces

    before = numba.get_num_threads()
    with _threads.kernel_threads(10, 1) as n:  # every kernel is its serial twin: no setting to change
        assert n == 1 and numba.get_num_threads() == before
        assert _threads.serial(agent_forces) is _threads.twin(agent_forces)
    if numba.config.NUMBA_NUM_THREADS > 1:
        numba.set_num_threads(1)
        try:
            with _threads.kernel_threads(10, 2) as n:
                assert n == 2 and numba.get_num_threads() == 2
                assert _threads.serial(agent_forces) is agent_forces
            assert numba.get_num_threads() == 1
        finally:
            numba.set_num_threads(before)
