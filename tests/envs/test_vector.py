"""The native vector environment is Gymnasium's SyncVectorEnv of the single one, in one engine call."""
import gymnasium
import numpy as np
import pytest

import learned.envs  # noqa: F401  (registers the ids)
from learned.envs.vector import CrowdNavVectorEnv


@pytest.mark.parametrize("env_id, kwargs", [("sofgan/CircleCrossing-v0", {}),
                                            ("sofgan/Corridor-v0", {"humans": 6, "time_limit": 5.0})])
def test_the_native_vector_env_equals_a_sync_vector_env_of_single_ones(env_id, kwargs):
    native = gymnasium.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point", **kwargs)
    sync = gymnasium.make_vec(env_id, num_envs=4, vectorization_mode="sync", **kwargs)
    assert isinstance(native.unwrapped, CrowdNavVectorEnv)
    assert native.single_observation_space == sync.single_observation_space
    assert native.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"]
    o1, _ = native.reset(seed=11)
    o2, _ = sync.reset(seed=11)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(120):  # long enough for episodes to end and autoreset (time limits, collisions)
        a = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        o1, r1, te1, tr1, i1 = native.step(a)
        o2, r2, te2, tr2, i2 = sync.step(a)
        for k in o1:
            assert np.allclose(o1[k], o2[k], rtol=0, atol=1e-5), k
        assert np.allclose(r1, r2, atol=1e-9) and np.array_equal(te1, te2) and np.array_equal(tr1, tr2)
        assert np.array_equal(i1["success"], i2["success"]) and np.allclose(i1["path_length"], i2["path_length"])
        ended += int((te1 | tr1).sum())
    assert ended >= 4


def test_vector_actions_are_checked():
    vec = CrowdNavVectorEnv(3)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3, 2\)"):
        vec.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="NaN"):
        vec.step(np.full((3, 2), np.nan))
    with pytest.raises(ValueError, match="3 environments"):
        vec.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="num_envs"):
        CrowdNavVectorEnv(0)


def test_vector_render_gives_one_frame_per_environment():
    vec = CrowdNavVectorEnv(2, render_mode="rgb_array")
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 2 and frames[0].shape == frames[1].shape and frames[0].dtype == np.uint8


def test_the_engine_thread_count_changes_nothing():
    runs = []
    for threads in (1, 2):
        vec = CrowdNavVectorEnv(60, humans=10, threads=threads)  # 660 agents: parallel by default
        obs, _ = vec.reset(seed=4)
        for _ in range(10):
            obs, *_ = vec.step(np.full((60, 2), 0.5, np.float32))
        runs.append(obs["humans"])
    assert np.array_equal(runs[0], runs[1])
    with pytest.raises(ValueError, match="threads"):
        CrowdNavVectorEnv(2, threads=0)


def test_reset_mask_resets_only_the_chosen_environments():
    vec = CrowdNavVectorEnv(3)
    vec.reset(seed=0)
    for _ in range(3):
        vec.step(np.zeros((3, 2), np.float32))
    before = vec.episodes.crowds.human_pos.copy()
    vec.reset(options={"reset_mask": np.array([True, False, False])})
    assert vec.episodes.steps.tolist() == [0, 3, 3]
    c = vec.episodes.crowds
    for w in (1, 2):  # the others keep their humans where they were
        rows = c.padded[w][c.present[w]]
        assert np.array_equal(c.human_pos[rows], before[5 * w:5 * w + 5])
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": np.array([1, 0, 0])})
