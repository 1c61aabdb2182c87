"""The default training (`[train] method = "episodes"`) on the toy line: the learned
prior must sit where the data's goals are (location and spread, not only mode mass),
and the encoder's posterior means must be as close to the true goals as the exact
posterior's under that prior (the toy's observation is affine in the goal)."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _toy import ToyLine

from inverse_games.data import load_dataset
from inverse_games.inference import (
    ConfigError,
    TrainConfig,
    VAEConfig,
    load_run,
    load_windows,
    mixture_modes,
    train,
)

CONFIG = VAEConfig(encoder_widths=(32,), likelihood_noise=0.05)
SETTINGS = TrainConfig(simulated_episodes=200, encoder_steps=800, seed=2)


@pytest.fixture(scope="module")
def episodes_run(toy_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("episodes") / "run"
    train(toy_dataset, out, model_config=CONFIG, train_config=SETTINGS, progress=False)
    return out


def test_the_prior_sits_on_the_data_goals(episodes_run, toy_dataset):
    run = load_run(episodes_run)
    truth = load_dataset(toy_dataset).episodes("train")["truth"]  # (E, 1) the data's goals
    mixture = ToyLine().hidden_prior
    learned = np.asarray(run.model.sample_prior(8000, key=jax.random.PRNGKey(0)))
    got, data = mixture_modes(learned, mixture), mixture_modes(truth, mixture)
    n = np.bincount((truth[:, 0] > 0).astype(int), minlength=2)
    # The prior is fitted to the estimates of these goals: its modes must agree with
    # the goals' own moments to within their sampling error (and the estimates' noise).
    se = data.stds[:, 0] / np.sqrt(n)
    np.testing.assert_array_less(np.abs(got.means[:, 0] - data.means[:, 0]), 3 * se + 0.01)
    np.testing.assert_allclose(got.stds[:, 0], data.stds[:, 0], rtol=0.3)
    np.testing.assert_allclose(got.weights, data.weights, atol=0.05)


def test_the_posterior_is_as_close_to_the_truth_as_the_data_allow(episodes_run, toy_dataset):
    run = load_run(episodes_run)
    val = load_windows(load_dataset(toy_dataset), "val")
    keys = jax.random.split(jax.random.PRNGKey(1), len(val))
    means = np.stack(
        [
            np.asarray(run.model.sample_posterior(y, 400, key=k)).mean(0)
            for y, k in zip(val.observations, keys, strict=True)
        ]
    )
    rmse = float(np.sqrt(np.mean((means - val.truth) ** 2)))
    # Every toy window pins its goal (noise 0.05 on 8 numbers): the posterior mean must
    # be far closer to the truth than the prior's spread (0.5 between modes, 0.15 within).
    assert rmse < 0.06
    history = run.history[0]
    assert history["method"] == "episodes" and history["episodes_used"] >= 55


def test_a_model_that_is_not_the_box_map_is_refused(toy_dataset, tmp_path):
    with pytest.raises(ConfigError, match="box map"):
        train(
            toy_dataset,
            tmp_path / "run",
            model_config=VAEConfig(latent_dim=3, encoder_widths=(8,)),
            train_config=SETTINGS,
            progress=False,
        )


def test_refit_refuses_an_episodes_run(episodes_run, toy_dataset):
    from inverse_games.inference import RunError, refit_run

    with pytest.raises(RunError, match="whole episodes"):
        refit_run(episodes_run, toy_dataset, rounds=1, steps=1, progress=False)


# ---- the image modality on top (train_multimodal) ---------------------------------------------
def _look_features(truth, n_states, rng):
    """`3 e_m + noise` with `m` the mode of the episode's goal (the colour cue's stand-in),
    one per state: `(E, S, 6)`."""
    feats = 0.3 * rng.standard_normal((len(truth), n_states, 6)).astype(np.float32)
    feats[np.arange(len(truth)), :, (truth[:, 0] > 0).astype(int)] += 3.0
    return feats


def _with_looks(dataset_folder, out, make=_look_features, name="look"):
    """A copy of the toy dataset with cached "features" `make(truth, n_states, rng)` under
    the backbone name `name` (default: a look, `_look_features`)."""
    import json
    import shutil

    from inverse_games.data._format import sha256, write_manifest

    folder = Path(shutil.copytree(dataset_folder, out))
    manifest = json.loads((folder / "manifest.json").read_text())
    files = {}
    rng = np.random.default_rng(0)
    for shard in manifest["shards"]:
        with np.load(folder / shard["file"]) as a:
            truth, n_states = a["truth"], a["states"].shape[1]
        feats = make(truth, n_states, rng)
        file = f"features-{name}-" + shard["file"].removeprefix("shard-")
        np.savez(folder / file, features=feats, episode=np.arange(*shard["episodes"]))
        files[shard["file"]] = {"file": file, "sha256": sha256(folder / file)}
    manifest["features"] = {name: {"dim": int(feats.shape[-1]), "frames": {}, "files": files}}
    write_manifest(folder, manifest)
    return folder


def test_the_image_modality_adds_the_look_and_works_alone(
    episodes_run, toy_dataset, toy_run, tmp_path
):
    import shutil

    from inverse_games.inference import FusionConfig, MultiModalVAE, RunError, train_multimodal

    data = load_dataset(_with_looks(toy_dataset, tmp_path / "data"))
    run_folder = Path(shutil.copytree(episodes_run, tmp_path / "run"))
    config = FusionConfig(widths=(64,), steps=500, seed=1, decoder_widths=(32,), decoder_steps=600)
    entry = train_multimodal(
        data, run_folder, backbone="look", config=config, progress=False
    ).multimodal
    assert entry["feature_dim"] == 6 and entry["train_windows"] > entry["held_out_windows"] > 0
    run = load_run(run_folder)
    assert isinstance(run.model, MultiModalVAE)
    # The image decoder is kept with the run: the look depends on the mode only, so
    # knowing it explains the two cue features (1.42 nats per feature for a Gaussian that
    # ignores the latent; the cue features' noise is a tenth of their spread).
    decoder = entry["image_decoder"]
    assert decoder["baseline_nll_per_feature"] > 1.2
    assert decoder["val_nll_per_feature"] < decoder["baseline_nll_per_feature"] - 0.4
    val = data.windows("val")
    feats = data.window_features("look", "val")
    truth = val["window_truth"][:, 0]
    keys = jax.random.split(jax.random.PRNGKey(3), len(truth))
    frame_only = np.stack(
        [np.asarray(run.model.sample_posterior(None, 400, key=k, features=f))[:, 0]
         for f, k in zip(feats, keys, strict=True)]
    )  # fmt: skip
    # The frame alone: the look gives the mode on episodes the fit never saw.
    right = np.where(truth > 0, (frame_only > 0).mean(1), (frame_only < 0).mean(1))
    assert right.mean() > 0.95
    # Bayes' rule over the image decoder (no classifier) reads the same mode.
    from inverse_games.inference.fusion._train_multimodal import latent_targets

    model = run.model
    mode, _ = latent_targets(model.base, val["window_truth"])  # the truth's component
    post = jax.vmap(lambda f, k: model.frame_log_posterior(f, key=k, n=64))(
        jnp.asarray(feats), keys
    )
    assert np.exp(np.take_along_axis(np.asarray(post), mode[:, None], 1)).mean() > 0.95
    both = np.stack(
        [np.asarray(run.model.sample_posterior(y, 400, key=k, features=f)).mean(0)[0]
         for y, f, k in zip(val["observations"], feats, keys, strict=True)]
    )  # fmt: skip
    traj = np.stack(
        [np.asarray(run.model.sample_posterior(y, 400, key=k)).mean(0)[0]
         for y, k in zip(val["observations"], keys, strict=True)]
    )  # fmt: skip
    # With the window as well: the trajectory model's posterior, within the frame's mode
    # (the toy's windows pin the goal, so the look adds little there).
    rmse = [float(np.sqrt(np.mean((m - truth) ** 2))) for m in (both, traj)]
    assert rmse[0] < 0.05 and rmse[0] < rmse[1] + 0.005
    # The trajectory model it extends is kept; a run trained by the ELBO is refused.
    assert run.info["multimodal"]["trajectory_model"]["file"] == "model-00001.eqx"
    with pytest.raises(RunError, match="trained by episodes"):
        train_multimodal(data, toy_run, backbone="look", config=config, progress=False)


def _patch_pixels(truth, n_states, rng):
    """8 x 8 RGB squares (`RawPixels` layout, flattened): grey noise with a 3 x 3 patch at
    a random place, red where the goal is in the right mode and blue otherwise, its
    brightness varied per frame. Why the place varies: a classifier must find the patch
    (what convolutions are for), not read a fixed pixel."""
    e, side = len(truth), 8
    img = 0.5 + 0.05 * rng.standard_normal((e, n_states, side, side, 3))
    red = truth[:, 0] > 0
    colour = np.where(red[:, None], [0.9, 0.1, 0.1], [0.1, 0.1, 0.9])  # (E, 3)
    for i in range(e):
        for t in range(n_states):
            r, c = rng.integers(0, side - 2, size=2)
            img[i, t, r : r + 3, c : c + 3] = colour[i] * rng.uniform(0.7, 1.0)
    return img.reshape(e, n_states, -1).astype(np.float32)


def test_a_cnn_learns_the_look_from_raw_pixels(episodes_run, toy_dataset, tmp_path):
    """`FusionConfig(expert="cnn")`: the frame expert is a CNN on the pixels, trained end
    to end by the image path's loss; it must read the mode from new episodes' frames,
    survive the save and load bit for bit, and refuse features that are not an image."""
    import shutil

    from inverse_games.inference import FusionConfig, train_multimodal
    from inverse_games.inference.belief._pixel_cnn import PixelCNN

    data = load_dataset(_with_looks(toy_dataset, tmp_path / "data", _patch_pixels, "pixels@8"))
    run_folder = Path(shutil.copytree(episodes_run, tmp_path / "run"))
    config = FusionConfig(widths=(32,), steps=300, seed=1, decoder_widths=None, expert="cnn")
    entry = train_multimodal(
        data, run_folder, backbone="pixels@8", config=config, progress=False
    ).multimodal
    assert entry["feature_dim"] == 192 and entry["config"]["expert"] == "cnn"
    model = load_run(run_folder).model
    assert isinstance(model.encoder.cnn, PixelCNN) and model.encoder.cnn.side == 8
    val = data.windows("val")
    feats = data.window_features("pixels@8", "val")
    truth = val["window_truth"][:, 0]
    log_q = np.asarray(jax.vmap(model.encoder)(jnp.asarray(feats)))  # (N, K) log q(c | f)
    from inverse_games.inference.fusion._train_multimodal import latent_targets

    mode, _ = latent_targets(model.base, val["window_truth"])
    right = np.exp(np.take_along_axis(log_q, mode[:, None], 1))[:, 0]
    assert right.mean() > 0.95, right.mean()
    key = jax.random.PRNGKey(3)
    frame_only = np.asarray(model.sample_posterior(None, 400, key=key, features=feats[0]))
    assert ((frame_only[:, 0] > 0) == (truth[0] > 0)).mean() > 0.9
    # Loaded again, the same network: the same log q bit for bit.
    again = load_run(run_folder).model
    np.testing.assert_array_equal(np.asarray(jax.vmap(again.encoder)(jnp.asarray(feats))), log_q)
    # A CNN needs an image: six look features are none.
    looks = load_dataset(_with_looks(toy_dataset, tmp_path / "looks"))
    other = Path(shutil.copytree(episodes_run, tmp_path / "run2"))
    with pytest.raises(ValueError, match="not a square RGB image"):
        train_multimodal(looks, other, backbone="look", config=config, progress=False)
    with pytest.raises(ValueError, match="product fusion only"):
        FusionConfig(fusion="joint", expert="cnn")
    with pytest.raises(ValueError, match="patience must be an integer >= 1 or None"):
        FusionConfig(patience=0)
