"""`flat_params`: the flat layout that `with_hidden` reads and the datasets store."""

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from inverse_games.scenarios import Highway, Intersection, flat_params  # noqa: E402


@pytest.mark.parametrize("scenario", [Intersection(), Highway()], ids=lambda s: s.name)
def test_with_hidden_of_the_flat_layout_rebuilds_the_params(scenario):
    _, params = scenario.sample_episodes(jax.random.split(jax.random.PRNGKey(0), 3))
    flat = flat_params(params)
    leaves = jax.tree_util.tree_leaves(params)
    assert flat.shape == (3, sum(int(np.prod(a.shape[1:])) for a in leaves))
    assert flat.dtype == leaves[0].dtype
    for e in range(3):
        one = jax.tree_util.tree_map(lambda a, e=e: a[e], params)
        rebuilt = scenario.with_hidden(flat[e], scenario.truth(one))
        pairs = zip(jax.tree_util.tree_leaves(rebuilt), jax.tree_util.tree_leaves(one), strict=True)
        for got, want in pairs:
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    # Another hidden value changes only what `truth` reads back.
    one = jax.tree_util.tree_map(lambda a: a[0], params)
    other = scenario.truth(one) + 0.01
    moved = scenario.with_hidden(flat[0], other)
    np.testing.assert_allclose(np.asarray(scenario.truth(moved)), np.asarray(other))
    assert jnp.shape(flat_params({"a": jnp.ones((2, 3, 2)), "b": jnp.zeros(2)})) == (2, 7)
