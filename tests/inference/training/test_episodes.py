"""Episode-level estimates (`fit_episodes`) on the toy line: its closed loop is linear in
the goal, so Gauss-Newton on the replays must land on the data's goal (noise-free data)
or within the Laplace covariance's reach of it (noisy data)."""

import numpy as np
import pytest
from _toy import ToyLine

from inverse_games.data import generate_dataset, load_dataset
from inverse_games.inference import episode_tiles, fit_episodes, load_windows


@pytest.fixture(scope="module")
def tiles_by_noise(tmp_path_factory):
    out = {}
    for noise in (0.0, 0.05):
        folder = tmp_path_factory.mktemp("episodes") / f"data-{noise}"
        generate_dataset(
            ToyLine(), folder, episodes=12, seed=4, observation_noise=noise, progress=False
        )
        w = load_windows(load_dataset(folder), "train")
        out[noise] = episode_tiles(w, ToyLine().horizon)
    return out


def test_tiles_cover_each_step_once(tiles_by_noise):
    tiles = tiles_by_noise[0.0]
    np.testing.assert_array_equal(tiles.starts, [0, 4])  # 10 steps, windows of 4
    assert tiles.observations.shape == (len(tiles.episodes), 2, 8)


def test_noise_free_episodes_give_their_goals_back(tiles_by_noise):
    tiles = tiles_by_noise[0.0]
    est = fit_episodes(ToyLine(), tiles, 0.05, iterations=3)
    assert est.used.all() and est.fitted.all()
    np.testing.assert_allclose(est.estimates, tiles.truth, atol=1e-5)
    assert est.history[-1] < 1e-6  # the replay fits the data exactly


def test_noisy_estimates_lie_within_their_laplace_covariance(tiles_by_noise):
    tiles = tiles_by_noise[0.05]
    est = fit_episodes(ToyLine(), tiles, 0.05, iterations=3)
    z = (est.estimates - tiles.truth)[:, 0] / np.sqrt(est.covariances[:, 0, 0])
    assert np.all(np.abs(z) < 4)
    assert 0.3 < np.sqrt(np.mean(z**2)) < 2.0  # the covariance is neither far too wide nor narrow


def test_bad_settings_are_named(tiles_by_noise):
    with pytest.raises(ValueError, match="grid"):
        fit_episodes(ToyLine(), tiles_by_noise[0.0], 0.05, grid=0)
    with pytest.raises(ValueError, match="noise"):
        fit_episodes(ToyLine(), tiles_by_noise[0.0], -1.0)
    tiles = tiles_by_noise[0.0]
    cut = type(tiles)(
        tiles.episodes,
        tiles.initial_states,
        tiles.known,
        tiles.observations[:, :, :-1],  # a window one number short
        tiles.starts,
        tiles.truth,
    )
    with pytest.raises(ValueError, match="do not split"):
        fit_episodes(ToyLine(), cut, 0.05)
