"""Training through the solver on the toy-line game: recovery of the hidden goal,
exact resume, checkpoints and run folders, clear errors."""

import json
import shutil

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _toy import ToyLine
from conftest import FAST, SMALL

from inverse_games.data import DatasetError, load_dataset, scenario_config
from inverse_games.inference import (
    ConfigError,
    RunError,
    TrainConfig,
    VAEConfig,
    check_dataset,
    config_from_dict,
    config_to_dict,
    load_config,
    load_run,
    load_windows,
    train,
)
from inverse_games.inference.belief._checkpoint import read_leaves, write_leaves
from inverse_games.inference.reference._metrics import energy_distance
from inverse_games.scenarios import Highway


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(eqx.filter(tree, eqx.is_array))]


def test_short_training_recovers_the_hidden_goal(toy_run, toy_dataset):
    """The toy's observation identifies the goal: after a short training the posterior
    mean is close to the truth on held-out windows, far closer than the prior's spread,
    and the posterior is narrow there."""
    run = load_run(toy_run)
    assert [h["epoch"] for h in run.history] == [1, 2, 3, 4, 5, 6]
    assert run.history[-1]["val_loss"] < run.history[0]["val_loss"]
    val = load_windows(load_dataset(toy_dataset), "val")
    keys = jax.random.split(jax.random.PRNGKey(0), len(val))
    samples = jax.vmap(lambda y, k: run.model.sample_posterior(y, 200, key=k))(
        jnp.asarray(val.observations), keys
    )
    error = np.abs(np.asarray(samples.mean(axis=1)) - val.truth)
    prior_spread = np.std(val.truth)  # about 0.5: two modes at -0.5 and 0.5
    assert np.median(error) < 0.15 * prior_spread, np.median(error)
    assert np.median(np.asarray(samples.std(axis=1))) < 0.15 * prior_spread
    # The learned prior recovers the true prior's location, not only its mode mass: a
    # mode mean within one of its standard deviations (0.15) of the truth (+-0.5), the
    # weights those of the 80 episodes' goals to within 0.1 (they hold 47% left turns),
    # and an energy distance to the true prior's samples a third of that of a prior
    # whose modes sit 1.5 standard deviations inwards.
    from inverse_games.inference import prior_report

    mixture = ToyLine().hidden_prior
    keys = jax.random.split(jax.random.PRNGKey(3), 4000)
    true = np.asarray(jax.vmap(lambda k: mixture.sample(key=k))(keys))
    learned = np.asarray(run.model.sample_prior(4000, key=jax.random.PRNGKey(4)))
    report = prior_report(learned, true, mixture)
    assert np.all(report.mode_mean_error_std < 1.0), report
    assert np.all(np.abs(report.mode_weights - 0.5) < 0.1), report
    shrunk = true * (1 - 1.5 * 0.15 / 0.5)
    assert report.energy_distance < energy_distance(shrunk, true) / 3, report
    # Every sample lies in the hidden box.
    assert np.all(np.abs(np.asarray(samples)) <= 1.0)
    # Every epoch's model was kept; the best one is the one load_run gives by default.
    best = load_run(toy_run, epoch=run.best_epoch).model
    assert all(np.array_equal(x, y) for x, y in zip(_leaves(best), _leaves(run.model), strict=True))
    first = load_run(toy_run, epoch=1).model
    assert not np.array_equal(_leaves(first)[0], _leaves(run.model)[0])
    with pytest.raises(RunError, match="no model kept for epoch 9"):
        load_run(toy_run, epoch=9)


def test_resume_reproduces_the_uninterrupted_run(toy_run, toy_dataset, tmp_path):
    out = tmp_path / "run"
    # Stop 5 steps into epoch 2, then resume to the end.
    per_epoch = json.loads((toy_run / "run.json").read_text())["sizes"]["train_windows"] // 16
    train(
        toy_dataset,
        out,
        model_config=SMALL,
        train_config=FAST,
        max_steps=per_epoch + 5,
        progress=False,
    )
    info = json.loads((out / "run.json").read_text())
    assert (info["epoch"], info["step"]) == (1, 5)
    result = train(toy_dataset, out, progress=False)
    # The result is the run's record: run.json as written, and the model it names.
    assert result.folder == out and result.info == json.loads((out / "run.json").read_text())
    assert result.finished and [h["epoch"] for h in result.history] == list(range(1, 7))
    assert result.best_epoch == result.info["model"]["epoch"]
    assert result.failed_fraction == result.history[-1]["train_failed_fraction"]
    assert result.multimodal is None
    a = load_run(toy_run)
    b = result.load()
    assert all(
        np.array_equal(x, y) for x, y in zip(_leaves(a.model), _leaves(b.model), strict=True)
    )
    assert a.history[-1]["val_loss"] == b.history[-1]["val_loss"]
    # The metrics file has one line per epoch, and matches run.json.
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["epoch"] for line in lines] == [1, 2, 3, 4, 5, 6]


def test_checkpoint_round_trips_exactly(toy_run, tmp_path):
    run = load_run(toy_run)
    path = tmp_path / "m.eqx"
    digest = write_leaves(path, run.model)
    back = read_leaves(path, run.model, digest=digest, what="model")
    assert all(np.array_equal(x, y) for x, y in zip(_leaves(run.model), _leaves(back), strict=True))
    key = jax.random.PRNGKey(3)
    y = jnp.zeros(run.model.obs_dim)
    assert np.array_equal(
        run.model.sample_posterior(y, 5, key=key), back.sample_posterior(y, 5, key=key)
    )


def test_a_model_of_another_architecture_is_refused(toy_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(toy_run, out)
    info = json.loads((out / "run.json").read_text())
    info["config"]["model"]["decoder_widths"] = [64]
    (out / "run.json").write_text(json.dumps(info))
    with pytest.raises(RunError, match="another architecture"):
        load_run(out)


def test_a_corrupt_model_file_is_refused(toy_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(toy_run, out)
    info = json.loads((out / "run.json").read_text())
    model = out / info["model"]["file"]
    model.write_bytes(model.read_bytes()[:-10])
    with pytest.raises(RunError, match="checksum mismatch"):
        load_run(out)
    (out / "run.json").write_text("{not json")
    with pytest.raises(RunError, match="corrupt run file"):
        load_run(out)
    with pytest.raises(RunError, match="no such run folder"):
        load_run(tmp_path / "nowhere")


def test_a_dataset_of_another_scenario_is_refused(toy_run, toy_dataset, tmp_path):
    # The toy dataset relabelled as a highway dataset (same shards, other scenario).
    other = tmp_path / "highway"
    shutil.copytree(toy_dataset, other)
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["scenario"] = scenario_config(Highway())
    (other / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(RunError, match="another dataset"):
        train(other, toy_run, progress=False)
    with pytest.raises(DatasetError, match="dataset of scenario 'highway'"):
        check_dataset(load_dataset(other), load_run(toy_run).scenario)


def test_resuming_with_another_configuration_is_refused(toy_run, toy_dataset):
    other = eqx.tree_at(lambda c: c.learning_rate, FAST, 3e-3)
    with pytest.raises(RunError, match="learning_rate"):
        train(toy_dataset, toy_run, model_config=SMALL, train_config=other, progress=False)


def test_config_errors_name_the_key(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[train]\nlearnig_rate = 1e-3\n")
    with pytest.raises(
        ConfigError, match="unknown key 'learnig_rate'.*did you mean 'learning_rate'"
    ):
        load_config(path)
    path.write_text("[train]\nbatch_size = 'many'\n")
    with pytest.raises(ConfigError, match=r"\[train\] batch_size: must be an integer"):
        load_config(path)
    path.write_text("[model]\nlikelihood_variance = -1\n")
    with pytest.raises(ConfigError, match="likelihood_variance: must be a positive number"):
        load_config(path)
    path.write_text("[modle]\n")
    with pytest.raises(ConfigError, match="unknown table"):
        load_config(path)
    path.write_text("[train\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(path)
    path.write_text("[model]\nencoder_widths = [64, 64]\nlatent_dim = 4\n[train]\nepochs = 2\n")
    model, train_cfg = load_config(path)
    assert model == VAEConfig(encoder_widths=(64, 64), latent_dim=4)
    assert train_cfg == TrainConfig(epochs=2)
    json_path = tmp_path / "c.json"
    json_path.write_text(json.dumps({"train": {"schedule": "linear"}}))
    with pytest.raises(ConfigError, match="schedule: must be 'cosine' or 'constant'"):
        load_config(json_path)
    assert config_from_dict({}) == (VAEConfig(), TrainConfig())


def test_optimizer_equals_optax_adam_with_the_schedule():
    """Our step (clip, Adam scaling, host-evaluated learning rate) is optax's
    `chain(clip, adam(cosine_decay_schedule))`, step by step."""
    import optax

    from inverse_games.inference.training._train import build_optimizer, learning_rate

    config = TrainConfig(epochs=2, learning_rate=1e-2, final_lr_fraction=0.1, clip_value=0.5)
    spe = 5
    reference = optax.chain(
        optax.clip(0.5), optax.adam(optax.cosine_decay_schedule(1e-2, 10, alpha=0.1))
    )
    ours = build_optimizer(0.5)
    x_ref = x_ours = jnp.array([1.0, -2.0, 3.0])
    s_ref, s_ours = reference.init(x_ref), ours.init(x_ours)
    for step in range(12):
        g_ref, g_ours = 2 * x_ref, 2 * x_ours
        u, s_ref = reference.update(g_ref, s_ref)
        x_ref = x_ref + u
        u, s_ours = ours.update(g_ours, s_ours)
        x_ours = x_ours - learning_rate(config, spe, step) * u
        assert np.allclose(x_ref, x_ours, rtol=1e-12, atol=1e-14), step
    assert learning_rate(eqx.tree_at(lambda c: c.schedule, config, "constant"), spe, 7) == 1e-2


def test_float32_sampler_agrees_with_float64(toy_run):
    model = load_run(toy_run).model
    m32 = model.astype(jnp.float32)
    y = jnp.asarray(np.linspace(-0.5, 0.5, model.obs_dim))
    z = jax.random.normal(jax.random.PRNGKey(4), (50, model.latent_dim))
    # Encoder and decoder agree to float32 precision.
    for a, b in zip(model.encode(y), m32.encode(y.astype(jnp.float32)), strict=True):
        assert b.dtype == jnp.float32 and np.allclose(a, b, rtol=1e-5, atol=1e-5)
    d64 = jax.vmap(model.decode)(z)
    d32 = jax.vmap(m32.decode)(z.astype(jnp.float32))
    assert np.allclose(d64, d32, atol=1e-5)
    s32 = m32.sample_posterior(y.astype(jnp.float32), 10, key=jax.random.PRNGKey(0))
    assert s32.dtype == jnp.float32 and s32.shape == (10, 1)


def test_presets_and_the_likelihood_settings(tmp_path):
    """The authors' preset is the paper's model; a [model] preset key starts from it;
    the new keys are checked by name; a run whose file lacks the keys whose defaults
    changed (an earlier release's) is refused, naming them."""
    from inverse_games.inference.belief._run import run_config

    authors = VAEConfig.preset("authors")
    assert (authors.likelihood, authors.prediction_segment, authors.components) == (
        "authors",
        None,
        1,
    )
    assert not authors.learned_prior and VAEConfig.preset("default") == VAEConfig()
    path = tmp_path / "a.toml"
    path.write_text('[model]\npreset = "authors"\nlatent_dim = 4\n')
    model, _ = load_config(path)
    assert model == VAEConfig.preset("authors", latent_dim=4)
    path.write_text('[model]\npreset = "paper"\n')
    with pytest.raises(ConfigError, match="preset: unknown 'paper'"):
        load_config(path)
    for text, words in [
        ('likelihood = "gaussian"', "likelihood: must be one of"),
        ("prediction_segment = 0", "prediction_segment: must be a positive integer"),
        ("prediction_segment = 2.5", "prediction_segment: must be an integer"),
        ("components = 0", "components: must be a positive integer"),
        ('likelihood = "learned"\nlikelihood_noise = 1e-4', "must exceed min_noise"),
    ]:
        path.write_text(f"[model]\n{text}\n")
        with pytest.raises(ConfigError, match=words):
            load_config(path)
    for text, words in [
        ("kl_warmup_epochs = -1", "kl_warmup_epochs: must be >= 0"),
        ("sleep_weight = -0.5", "sleep_weight: must be a number >= 0"),
        ("sleep_spread = true", "sleep_spread: must be a number"),
    ]:
        path.write_text(f"[train]\n{text}\n")
        with pytest.raises(ConfigError, match=words):
            load_config(path)
    full = config_to_dict(VAEConfig.preset("authors"), TrainConfig(method="elbo"))
    assert run_config({"config": full}, "run.json") == (
        VAEConfig.preset("authors"),
        TrainConfig(method="elbo"),
    )
    del full["train"]["method"], full["model"]["components"]
    with pytest.raises(RunError, match=r"run.json: .*lacks \[model\] components, \[train\] method"):
        run_config({"config": full}, "run.json")


def test_the_noise_comes_from_the_dataset_or_the_configuration():
    from inverse_games.inference.belief._model import initial_noise

    std = np.array([0.5, 2.0])
    assert np.allclose(initial_noise(VAEConfig(), 0.03, std), 0.03)
    assert np.allclose(initial_noise(VAEConfig(likelihood_noise=0.2), 0.03, std), 0.2)
    assert np.allclose(initial_noise(VAEConfig.preset("authors"), 0.03, std), std * np.sqrt(0.5))
    learned = VAEConfig(likelihood="learned")
    assert np.allclose(initial_noise(learned, 0.0, std), 0.1 * std)
    with pytest.raises(ValueError, match="this dataset has none"):
        initial_noise(VAEConfig(), 0.0, std)
