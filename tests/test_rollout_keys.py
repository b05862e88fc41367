"""Run keys made on the host (``formation.rollout.keys_of``): the same words
as JAX's ``fold_in(PRNGKey(seed), i)``, so a sweep's runs (and their rows)
are the ones JAX's keys gave. The quick check compares with words JAX gave
(recorded; nothing compiles); the slow one asks JAX itself."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation.rollout import keys_of, run_keys

#: ``fold_in(PRNGKey(seed), i)`` as JAX 0.10.2 gives it (threefry keys, x64 off and on alike).
JAX_WORDS = {
    (0, 0): (1797259609, 2579123966),
    (0, 1): (928981903, 3453687069),
    (0, 9999): (2785492556, 56552696),
    (7, 3): (276534068, 1641862660),
    (2**31 - 1, 2**32 - 1): (1805861212, 36751972),
}


def test_host_keys_are_jax_words():
    for (seed, i), words in JAX_WORDS.items():
        k = keys_of(seed, [i])
        assert isinstance(k, np.ndarray) and k.dtype == np.uint32 and k.shape == (1, 2)
        assert tuple(int(w) for w in k[0]) == words
    # run_keys is keys_of over a range, and chunking does not change a run's key
    assert np.array_equal(run_keys(0, 0, 10000)[[0, 1, 9999]], np.array([JAX_WORDS[(0, i)] for i in (0, 1, 9999)], np.uint32))
    assert np.array_equal(keys_of(0, [9999, 1]), np.array([JAX_WORDS[(0, 9999)], JAX_WORDS[(0, 1)]], np.uint32))


@pytest.mark.slow
def test_host_keys_equal_jax_fold_in():
    ids = np.concatenate([np.arange(3000), [2**31 - 1, 2**32 - 1, 123456789]]).astype(np.int64)
    for seed in (0, 1, 7, 12345, 2**30 + 17, 2**31 - 1):
        base = jax.random.PRNGKey(seed)
        want = np.asarray(jax.vmap(lambda i, base=base: jax.random.fold_in(base, i))(jnp.asarray(ids.astype(np.uint32))))
        got = keys_of(seed, ids)
        assert got.dtype == want.dtype and np.array_equal(got, want), seed
