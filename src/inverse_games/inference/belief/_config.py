"""Configuration of a structured VAE and of its training, validated on construction.

A run's configuration is two tables, `[model]` (`VAEConfig`) and `[train]`
(`TrainConfig`), in a TOML or JSON file (`load_config`). Every key is checked: an unknown
key (with the closest known one suggested), a value of the wrong type and an
out-of-range value each raise a `ConfigError` naming the table and key.
"""

from __future__ import annotations

import equinox as eqx


class ConfigError(ValueError):
    """An invalid configuration file or value."""


LIKELIHOODS = ("noise", "learned", "authors")


class VAEConfig(eqx.Module):
    """Sizes and likelihood of a structured VAE (the authors' intersection sizes,
    ../shared/reference/experiment_settings.md).

    Attributes:
        latent_dim: dimension of the latent `z`; `None` (default, absent from a file)
            is the hidden parameters' dimension `d`, with which a linear decoder starts
            as the box map (`z` in `-1 .. 1` per axis spans the box), so that the latent
            prior is the prior over `theta` up to that map (the `"episodes"` training
            method needs it). The authors used 16.
        components: `K`, components of the latent prior (`StructuredVAE`): a discrete
            `c` with learned weights and a Gaussian `z` per component, so that the
            learned prior can have `K` separate modes. `2` (the intersection's left
            turn and straight on); `1` is the paper's single Gaussian. Each training
            window is solved once per component.
        learned_prior: each component's Gaussian `p(z | c)` has a learned mean and
            scale (the paper's: `N(0, I)`).
        decoder_output: how the decoder's output becomes `theta`: `"tanh"` (the
            paper's: squashed into the hidden box, whose edges it approaches with a
            vanishing gradient), `"affine"` (the box's centre plus its half-width
            times the output: not bounded, no saturation) or `"clip"` (affine, clipped
            to the box, with the gradient of the unclipped map: bounded, and a goal
            pressed against an edge still feels the likelihood's pull back inside).
        encoder_widths: hidden widths of the encoder MLP (ReLU), `(128, 128)`; its output
            layer gives the mean and the standard deviation (softplus + `min_scale`) of
            `q(z | y)`.
        decoder_widths: hidden widths of the decoder MLP (ReLU); `()` (default) is a
            linear decoder; the authors' `(80, 80)`.
        min_scale: floor added to the encoder's standard deviation.
        likelihood: the Gaussian likelihood's observation noise.
            `"noise"` (default): standard deviation `likelihood_noise` in the
            observation's units, the same for every dimension; `None` takes the
            dataset's recorded observation noise (`generate --noise`), so the likelihood
            is the data's own noise model.
            `"learned"`: one standard deviation per observation dimension, trained with
            the networks (it maximises the ELBO, i.e. it is estimated from the data),
            starting from `likelihood_noise` (or the dataset's noise, or a tenth of the
            data's spread) and floored at `min_noise`. Needs noisy data: with
            noise-free data and an exact prediction it falls to the floor.
            `"authors"`: variance `likelihood_variance` times each dimension's variance
            over the training windows (the authors' plain sum of squared z-normalised
            errors, `0.5`): a broad likelihood, the spread of the whole dataset.
        likelihood_variance: see `"authors"`.
        likelihood_noise: see `"noise"` and `"learned"`.
        min_noise: the learned noise's floor (observation units).
        prediction_segment: steps per open-loop segment of the predicted window
            (`GameObservationModel.segment`): every `prediction_segment` steps the
            prediction restarts from the true state, as receding-horizon play does. `5`
            by default; `None` is the paper's single open-loop solve per window, `1` the
            one-step-ahead model (exact for receding-horizon data, 3 times the solves
            of `5`).

    `VAEConfig.preset("authors")` is the paper's model: one Gaussian latent, the
    authors' likelihood and one open-loop solve per window.
    """

    latent_dim: int | None = None
    components: int = 2
    learned_prior: bool = True
    decoder_output: str = "clip"
    encoder_widths: tuple[int, ...] = (128, 128)
    decoder_widths: tuple[int, ...] = ()
    min_scale: float = 1e-6
    likelihood: str = "noise"
    likelihood_variance: float = 0.5
    likelihood_noise: float | None = None
    min_noise: float = 1e-3
    prediction_segment: int | None = 5

    @classmethod
    def preset(cls, name: str, **changes) -> VAEConfig:
        """A named configuration: `"default"` (`VAEConfig()`) or `"authors"` (the paper's
        likelihood, variance `0.5 std_train^2`, and one open-loop solve per window);
        `changes` override its fields."""
        presets = {
            "default": {},
            "authors": {
                "latent_dim": 16,
                "decoder_output": "tanh",
                "decoder_widths": (80, 80),
                "likelihood": "authors",
                "prediction_segment": None,
                "components": 1,
                "learned_prior": False,
            },
        }
        if name not in presets:
            raise ConfigError(f"[model] preset: unknown {name!r}; known: {sorted(presets)}")
        return cls(**{**presets[name], **changes})

    def __check_init__(self):
        if self.latent_dim is not None:
            _positive_int("model", "latent_dim", self.latent_dim)
        _positive_int("model", "components", self.components)
        for name in ("encoder_widths", "decoder_widths"):
            widths = getattr(self, name)
            # The decoder may be linear (no hidden layer); the encoder must not be.
            if not isinstance(widths, tuple) or (not widths and name == "encoder_widths"):
                raise ConfigError(f"[model] {name}: must be a non-empty list of widths")
            for w in widths:
                _positive_int("model", name, w)
        _positive("model", "min_scale", self.min_scale)
        if self.decoder_output not in ("tanh", "affine", "clip"):
            raise ConfigError(
                f"[model] decoder_output: 'tanh', 'affine' or 'clip', got {self.decoder_output!r}"
            )
        if self.likelihood not in LIKELIHOODS:
            raise ConfigError(
                f"[model] likelihood: must be one of {list(LIKELIHOODS)}, got {self.likelihood!r}"
            )
        _positive("model", "likelihood_variance", self.likelihood_variance)
        _positive("model", "min_noise", self.min_noise)
        if self.likelihood_noise is not None:
            _positive("model", "likelihood_noise", self.likelihood_noise)
            if self.likelihood == "learned" and not self.likelihood_noise > self.min_noise:
                raise ConfigError(
                    f"[model] likelihood_noise: the learned noise starts there, so it must "
                    f"exceed min_noise = {self.min_noise}, got {self.likelihood_noise}"
                )
        if self.prediction_segment is not None:
            _positive_int("model", "prediction_segment", self.prediction_segment)


class TrainConfig(eqx.Module):
    """How a structured VAE is trained (`train`).

    Attributes:
        method: `"episodes"` (default): empirical Bayes over whole episodes, then neural
            posterior estimation (`train_by_episodes`): each training episode's hidden
            parameters by maximum likelihood under its closed-loop replay (the game
            solved at every step, as the data were made), the prior deconvolved from
            those estimates, and the encoder fitted to windows of episodes simulated
            from that prior. Needs the latent to be the box map of the hidden
            parameters (the `[model]` defaults) and noisy data (or
            `[model] likelihood_noise`). `"elbo"`: the paper's training by the negative
            ELBO through the solver (`epochs`, `batch_size` and what follows).
        episode_grid, episode_iterations: starts per hidden dimension and
            Levenberg-Marquardt iterations of the episode fit (`fit_episodes`).
        simulated_episodes: episodes simulated from the fitted prior to train the
            encoder on (`simulate_episode_pairs`); a tenth of them validate.
        encoder_steps, encoder_batch, encoder_learning_rate: Adam steps, batch size and
            learning rate of the encoder fit (`fit_encoder`).
        epochs: passes over the training windows (24: on the 700-episode intersection
            dataset the validation loss reaches its plateau at epoch 18 with the default
            schedule, about 50 minutes on 2 cores; bench/vae.py).
        batch_size: windows per step (128, the authors'); the last incomplete batch of an
            epoch is left out (each epoch shuffles anew, so every window is used).
        learning_rate: Adam's step size. The authors used 2e-4 (constant) for 1000
            epochs; our default 1e-3 with a cosine decay to `final_lr_fraction` reaches
            a validation plateau in 18 epochs (bench/vae.py; the authors' setting was not
            run here). Before the decay settles it, the validation loss moves by up to
            15% between epochs at this rate.
        schedule: `"cosine"` (decay over `epochs`) or `"constant"`.
        final_lr_fraction: learning rate at the end of a cosine schedule, as a fraction.
        clip_value: gradients are clipped element-wise to `[-clip_value, clip_value]` (50,
            the authors').
        kl_weight: weight of the KL term (1 for the ELBO).
        kl_warmup_epochs: the KL weight rises linearly from 0 to `kl_weight` over this
            many epochs (0: no warm-up); validation always uses `kl_weight`.
        noise_anneal_epochs, noise_anneal_factor: a tempered likelihood early in
            training: the noise is `noise_anneal_factor` times the model's at the start
            and falls geometrically to it over `noise_anneal_epochs` epochs (0: off).
            Validation always uses the model's own noise.
        prior_rate: with `[model] learned_prior`, the prior moves this fraction of the
            way to each batch's moment-matched prior after every step (a running
            average over about `1 / prior_rate` batches; `moment_matched_prior`).
        sleep_weight, sleep_spread: the encoder also learns to recover latents from
            windows the model simulates near its own estimates (`sleep_loss`: neural
            posterior estimation with a local proposal whose smallest standard deviation
            is `sleep_spread` prior standard deviations), weighted by `sleep_weight`
            against the negative ELBO (0: off). It costs one more forward solve per
            window and segment. Why: with a sharp likelihood the ELBO's gradient barely
            moves the encoder along weakly identified directions (the intersection's
            along-track goal); see `inverse_games.inference.training._sleep`.
        seed: seeds initialisation, shuffling and the reparameterisation noise.
        warm_start: keep each window's last equilibrium and start its next solve there.
        skip_failed_windows: leave out windows with a failed simulation step.
        val_windows: validation windows evaluated each epoch, with fixed noise so that
            epochs compare; `0` (default) means all, a positive number a fixed random
            subset. All: a subset of 2048 intersection windows made the validation loss
            wander by about 2% from epoch to epoch, too much to see a plateau.
        solver_max_iterations: Newton iterations per training solve.
        solver_atol: the training solves' tolerance on the natural residual (1e-6,
            PATH's default and the planners'): a warm-started solve then stops an
            iteration earlier than at 1e-8, and the predicted observation moves by
            about 1e-6, four orders below the likelihood's noise.
        keep_models: also keep every epoch's model (`models/model-EEEEE.eqx`, loadable
            with `load_run(folder, epoch=E)`), e.g. to evaluate the model where the
            validation loss reached its plateau.
    """

    method: str = "episodes"
    episode_grid: int = 3
    episode_iterations: int = 4
    simulated_episodes: int = 1000
    encoder_steps: int = 6000
    encoder_batch: int = 256
    encoder_learning_rate: float = 1e-3
    epochs: int = 24
    batch_size: int = 128
    learning_rate: float = 1e-3
    schedule: str = "cosine"
    final_lr_fraction: float = 0.05
    clip_value: float = 50.0
    kl_weight: float = 1.0
    kl_warmup_epochs: float = 0.0
    prior_rate: float = 0.05
    noise_anneal_epochs: float = 0.0
    noise_anneal_factor: float = 10.0
    sleep_weight: float = 0.0
    sleep_spread: float = 0.5
    seed: int = 0
    warm_start: bool = True
    skip_failed_windows: bool = True
    val_windows: int = 0
    solver_max_iterations: int = 100
    solver_atol: float = 1e-6
    keep_models: bool = False

    def __check_init__(self):
        if self.method not in ("episodes", "elbo"):
            raise ConfigError(f"[train] method: 'episodes' or 'elbo', got {self.method!r}")
        for name in (
            "epochs",
            "batch_size",
            "solver_max_iterations",
            "episode_grid",
            "episode_iterations",
            "simulated_episodes",
            "encoder_steps",
            "encoder_batch",
        ):
            _positive_int("train", name, getattr(self, name))
        _positive("train", "encoder_learning_rate", self.encoder_learning_rate)
        _positive("train", "learning_rate", self.learning_rate)
        _positive("train", "clip_value", self.clip_value)
        _positive("train", "solver_atol", self.solver_atol)
        if not isinstance(self.noise_anneal_epochs, int | float) or self.noise_anneal_epochs < 0:
            raise ConfigError(
                f"[train] noise_anneal_epochs: must be >= 0, got {self.noise_anneal_epochs!r}"
            )
        f = self.noise_anneal_factor
        if isinstance(f, bool) or not isinstance(f, int | float) or not f >= 1:
            raise ConfigError(f"[train] noise_anneal_factor: must be >= 1, got {f!r}")
        if not isinstance(self.prior_rate, int | float) or not 0 < self.prior_rate <= 1:
            raise ConfigError(f"[train] prior_rate: must be in (0, 1], got {self.prior_rate!r}")
        for name in ("sleep_weight", "sleep_spread"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0:
                raise ConfigError(f"[train] {name}: must be a number >= 0, got {v!r}")
        if not isinstance(self.kl_weight, int | float) or self.kl_weight < 0:
            raise ConfigError(f"[train] kl_weight: must be >= 0, got {self.kl_weight!r}")
        if not isinstance(self.kl_warmup_epochs, int | float) or self.kl_warmup_epochs < 0:
            raise ConfigError(
                f"[train] kl_warmup_epochs: must be >= 0, got {self.kl_warmup_epochs!r}"
            )
        if self.schedule not in ("cosine", "constant"):
            raise ConfigError(
                f"[train] schedule: must be 'cosine' or 'constant', got {self.schedule!r}"
            )
        if not 0 < self.final_lr_fraction <= 1:
            raise ConfigError(
                f"[train] final_lr_fraction: must be in (0, 1], got {self.final_lr_fraction}"
            )
        if not isinstance(self.val_windows, int) or self.val_windows < 0:
            raise ConfigError(
                f"[train] val_windows: must be an integer >= 0, got {self.val_windows!r}"
            )
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ConfigError(f"[train] seed: must be an integer, got {self.seed!r}")


def _positive_int(table: str, name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ConfigError(f"[{table}] {name}: must be a positive integer, got {value!r}")


def _positive(table: str, name: str, value) -> None:
    if not isinstance(value, int | float) or isinstance(value, bool) or not value > 0:
        raise ConfigError(f"[{table}] {name}: must be a positive number, got {value!r}")
