"""The simulator's per-step random streams: numpy's SFC64 normals and uniforms, made in compiled code."""

import numpy as np
import pytest

from swarm_env import rng as R
from swarm_env import vec_env


def _reference(seed: int):
    """numpy's own step generators of an env seeded with ``seed`` (as RandomStreams.seed spawns them)."""
    _, sn, su = np.random.SeedSequence(seed).spawn(3)
    return np.random.Generator(np.random.SFC64(sn)), np.random.Generator(np.random.SFC64(su))


def test_the_compiled_streams_are_numpys_sfc64_normals_and_uniforms_bit_for_bit():
    # 4 M normals: about 0.3 % of draws take the ziggurat's wedge branch and 1 in 4000 its tail (|x| > 3.65)
    state = np.zeros((1, 4), dtype=np.uint64)
    state[0] = np.random.SFC64(123).state["state"]["state"]
    out = np.empty((1, 4000, 1000))
    R._fill_normals(state, np.array([0]), out)
    ref = np.random.Generator(np.random.SFC64(123)).standard_normal((4000, 1000))
    assert (np.abs(ref) > R._ZIG_R).sum() > 500
    np.testing.assert_array_equal(out[0], ref)
    state[0] = np.random.SFC64(7).state["state"]["state"]
    R._fill_uniforms(state, np.array([0]), out)
    np.testing.assert_array_equal(out[0], np.random.Generator(np.random.SFC64(7)).random((4000, 1000)))


@pytest.mark.parametrize("num_envs", [3, 200])  # serial fill, and the threaded fill (>= 64 envs)
@pytest.mark.parametrize("parallel", [False, True])
def test_refilled_blocks_continue_each_envs_own_stream(num_envs, parallel):
    st = R.RandomStreams(num_envs, 7, 5)
    st.seed(np.arange(num_envs), [np.random.SeedSequence(s) for s in range(num_envs)])
    refs = [_reference(s) for s in range(num_envs)]
    for _ in range(3):  # three blocks in a row: each env's generator state is carried over
        st.refill(parallel=parallel)
        assert (st.pos == 0).all()
        for e in (0, num_envs - 1):
            np.testing.assert_array_equal(st.normals[e], refs[e][0].standard_normal((st.block, 7)))
            np.testing.assert_array_equal(st.uniforms[e], refs[e][1].random((st.block, 5)))
        for e in range(num_envs):
            if e not in (0, num_envs - 1):
                refs[e][0].standard_normal((st.block, 7))
                refs[e][1].random((st.block, 5))
        st.pos[:] = st.block
    st.pos[:] = 0
    st.pos[1] = st.block  # only an exhausted block is drawn again
    before = st.normals.copy()
    st.refill(parallel=parallel)
    np.testing.assert_array_equal(st.normals[0], before[0])
    np.testing.assert_array_equal(st.normals[1], refs[1][0].standard_normal((st.block, 7)))


def test_episodes_do_not_depend_on_the_batch_size_that_sets_the_block_size():
    big, small = vec_env("random_faults", num_envs=96), vec_env("random_faults", num_envs=2)
    assert big.sim._streams.block != small.sim._streams.block
    big.seed(5)
    small.seed(5)
    ob, os_ = big.reset(), small.reset()
    hover = np.full((4, 4), 2 * big.params.hover_thrust / big.params.max_thrust - 1, np.float32)
    for _ in range(150):
        ob, *_ = big.step(np.tile(hover, (48, 1)))
        os_, *_ = small.step(hover)
        np.testing.assert_array_equal(ob[:4], os_)


def test_the_episode_draws_are_numpys_pcg64_uniforms_then_normals_bit_for_bit():
    st = R.RandomStreams(3, 0, 0)
    st.seed(np.arange(3), [np.random.SeedSequence(s) for s in (4, 5, 6)])
    refs = [np.random.Generator(np.random.PCG64(np.random.SeedSequence(s).spawn(3)[0])) for s in (4, 5, 6)]
    for _ in range(2):  # the state carries over to the next reset
        ids = np.array([2, 0])
        u, z = np.empty((2, 5, 38)), np.empty((2, 5, 8))
        st.episode_draws(ids, u, z)
        for k, e in enumerate(ids):
            np.testing.assert_array_equal(u[k], refs[e].random((5, 38)))
            np.testing.assert_array_equal(z[k], refs[e].standard_normal((5, 8)))
    u = np.empty((1, 2000, 1000))
    st.episode_draws(np.array([1]), u, None)  # 2 M uniforms, no normals
    np.testing.assert_array_equal(u[0], refs[1].random((2000, 1000)))
    z = np.empty((1, 2000, 1000))
    st.episode_draws(np.array([1]), np.empty((1, 0, 0)), z)  # 2 M normals: tails and wedges
    np.testing.assert_array_equal(z[0], refs[1].standard_normal((2000, 1000)))
