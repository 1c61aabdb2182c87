"""`inverse-games demo`: the main job, growing with every capability.

Now: (1) solve the intersection game for a left-turning and a straight-going opponent and
draw both equilibria; (2) simulate a small receding-horizon dataset, write it in the
dataset format, and animate one episode with both agents' plans; (3) the belief: the
pretrained structured VAE's posterior along a left-turn episode of that dataset and its
learned prior; (4) a short training of a fresh VAE on the demo dataset; (5) planning with
the belief: a short Monte Carlo study of the six planners (GT, B-PinE, B-MAP, R-MLE,
BP-MLE, St-BP) with the pretrained VAE, and a picture of B-PinE's hypotheses and
contingency branches along one left-turn trial; (6) the camera: the pretrained colour
model reads new opponents' intents from their first frame, before any trajectory
(`--no-camera` skips it; it needs the `vision` extra).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from .._io import atomic_path
from ._stages import FAILED_SOLVES, announce

MIN_TRAIN_EPISODES = 4  # the prior's two components from at least two episodes each

_COLLISION = {
    "soft": "soft (the paper's penalty; the cars may come closer than d_min = 2 radii)",
    "hard": "hard (shared constraint: distance >= d_min at every step, variational equilibrium)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    parser.add_argument(
        "--ego-y",
        type=float,
        default=None,
        help="initial ego position along its lane (default: middle of the paper's range)",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=8,
        help="episodes in the demo dataset (default 8; 0 skips the dataset part)",
    )
    parser.add_argument(
        "--train-epochs",
        type=int,
        default=1,
        help="the short training of a fresh VAE on the demo dataset, by the default method "
        "(episodes: a single pass, so any number >= 1 trains once; default 1; 0 skips it)",
    )
    parser.add_argument(
        "--study-trials",
        type=int,
        default=6,
        help="trials of the short planning study (default 6; 0 skips the planning part)",
    )
    parser.add_argument(
        "--no-camera",
        action="store_true",
        help="skip the camera part (frames, visual features, the belief from a frame alone)",
    )
    parser.add_argument(
        "--collision",
        choices=("soft", "hard"),
        default="soft",
        help="collision avoidance: 'soft' (default, the paper's penalty: the cars may come "
        "closer than d_min) or 'hard' (shared constraint distance >= d_min)",
    )


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from ..games import solve_game
    from ..scenarios import Intersection
    from ..viz import plot_equilibria

    for flag, value in (
        ("--episodes", args.episodes),
        ("--train-epochs", args.train_epochs),
        ("--study-trials", args.study_trials),
    ):
        if value < 0:  # before any work
            raise ValueError(f"{flag} must be >= 0, got {value}")
    out = Path(args.out)
    config = Intersection(collision=args.collision)
    lo, hi = config.ego_start_range
    ego_y = 0.5 * (lo + hi) if args.ego_y is None else args.ego_y
    if not lo - 0.5 <= ego_y <= hi + 0.5:
        raise ValueError(f"--ego-y {ego_y} is far outside the ego lane's range {lo:.3f}..{hi:.3f}")
    game = config.game()
    x0 = config.initial_state(ego_y)
    solve = jax.jit(lambda x, goal: solve_game(game, x, config.params(goal)))

    print(
        f"inverse-games demo: intersection game, horizon {config.horizon}, "
        f"{game.n_controls} controls, jax {jax.__version__} on {jax.default_backend()}"
    )
    print(f"  collision avoidance: {_COLLISION[config.collision]}")
    announce("solving the game for both intents", compiling="the solver", seconds=10)
    t0 = time.perf_counter()
    solve(x0, jnp.asarray(config.goal_prior.means[0])).mcp.z.block_until_ready()
    print(f"  compiled the solver in {time.perf_counter() - t0:.1f} s")

    rows, summary = [], []
    starts = (("episode start", x0), ("approach", config.approach_state()))
    for start_name, x in starts:
        row = []
        for name, goal in zip(config.goal_prior.names, config.goal_prior.means, strict=True):
            goal = jnp.asarray(goal)
            t0 = time.perf_counter()
            sol = solve(x, goal)
            sol.mcp.z.block_until_ready()
            ms = 1e3 * (time.perf_counter() - t0)
            ok = bool(sol.converged)
            print(
                f"  {start_name:13s} opponent {name:9s}: converged={ok} "
                f"residual={float(sol.residual):.1e} iterations={int(sol.iterations)} "
                f"time={ms:.1f} ms"
            )
            if not ok:
                raise ValueError(f"the {name} game did not converge ({sol.mcp.result})")
            row.append(
                dict(
                    ego=sol.states[0],
                    opponent=sol.states[1],
                    goal=goal,
                    title=f"{start_name}: opponent {name}",
                )
            )
            summary.append(
                dict(
                    start=start_name,
                    intent=name,
                    goal=[float(g) for g in goal],
                    converged=ok,
                    residual=float(sol.residual),
                    iterations=int(sol.iterations),
                    solve_ms=ms,
                )
            )
        rows.append(row)
    png = plot_equilibria(
        config,
        rows,
        out / "intersection_equilibria.png",
        title=(
            f"Open-loop Nash equilibria of the intersection game (horizon {config.horizon}, "
            f"{config.collision} collision avoidance)"
        ),
    )
    with atomic_path(out / "summary.json") as tmp:
        tmp.write_text(
            json.dumps(dict(ego_y=ego_y, collision=config.collision, solves=summary), indent=2)
        )
    print(f"  wrote {png} and {out / 'summary.json'}")
    if args.episodes > 0:
        _dataset_part(config, out, args.episodes)
        if config.collision == "soft":  # the pretrained model knows the paper's game
            _belief_part(config, out)
        if args.train_epochs > 0:
            _training_part(out, args.train_epochs)
    if args.study_trials > 0 and config.collision == "soft":
        from ._demo_planning import planning_part

        planning_part(out, args.study_trials)
    if not args.no_camera and config.collision == "soft":
        from ._demo_camera import camera_part

        camera_part(out)
    return 0


def _dataset_part(config, out: Path, episodes: int) -> None:
    import numpy as np

    from ..data import episode_keys, generate_dataset, load_dataset
    from ..simulation import simulate
    from ..viz import animate_episode, plot_episode, plot_goal_prior

    folder = out / "dataset"
    announce(
        f"simulating {episodes} receding-horizon episodes ({config.episode_steps} steps "
        f"each) into {folder}",
        compiling="the batched solver",
        seconds=30,
    )
    t0 = time.perf_counter()
    generate_dataset(config, folder, episodes=episodes, chunk=episodes, seed=0)
    data = load_dataset(folder)
    s = data.summary()
    print(
        f"  dataset: {s['episodes']} episodes, {s['windows']} windows, "
        f"{s['solve_failures']} failed solves, {time.perf_counter() - t0:.1f} s\n"
        f"    ({FAILED_SOLVES})"
    )
    eps = data.episodes("all")
    # Animate the first left-turn episode (the interesting one), replayed with its plans.
    left = [i for i in range(len(eps["truth"])) if eps["truth"][i][0] > 0]
    e = left[0] if left else 0
    announce(
        f"replaying episode {e} with both cars' plans and drawing it",
        compiling="the replay",
        seconds=20,
    )
    x0, p = config.sample_episodes(episode_keys(0, 0, episodes))
    replay = simulate(config, x0, p, record_plans=True)
    gif = animate_episode(config, replay.states[e], replay.plans[e], p[e], out / "episode.gif")
    png = plot_episode(
        config,
        eps["states"][e],
        np.asarray(p[e]),
        out / "episode.png",
        title=(
            f"episode {e}: opponent goal {np.round(eps['truth'][e], 2)}, "
            f"{config.collision} collision avoidance"
        ),
    )
    prior = plot_goal_prior(config, eps["truth"], out / "dataset_goals.png")
    print(f"  wrote {gif}, {png} and {prior}")


def _belief_part(config, out: Path) -> None:
    import jax
    import numpy as np

    from ..data import load_dataset
    from ..inference import load_windows, mode_mass, pretrained
    from ..viz import plot_learned_prior, plot_posterior_snapshots

    announce("the pretrained belief's posterior along a left-turn episode")
    run = pretrained("intersection")
    data = load_dataset(out / "dataset")
    windows = load_windows(data, "all", skip_failed=False)
    prior = config.goal_prior
    left = [e for e in np.unique(windows.episode) if windows.truth[windows.episode == e][0][0] > 0]
    e = int(left[0]) if left else int(windows.episode[0])
    mine = np.nonzero(windows.episode == e)[0]
    by_start = {int(windows.start[i]): i for i in mine}
    steps = [k for k in (0, 15, 30, 45) if k in by_start]
    sample = jax.jit(lambda y, k: run.model.sample_posterior(y, 1000, key=k))
    key = jax.random.PRNGKey(0)
    sample(windows.observations[mine[0]], key).block_until_ready()
    t0 = time.perf_counter()
    samples = [np.asarray(sample(windows.observations[by_start[k]], key)) for k in steps]
    ms = 1e3 * (time.perf_counter() - t0) / len(steps)
    states = data.episodes("all")
    row = int(np.nonzero(states["episode"] == e)[0][0])
    png = plot_posterior_snapshots(
        config,
        states["states"][row],
        [k + config.horizon for k in steps],
        samples,
        windows.truth[mine[0]],
        out / "posterior.png",
        window=config.horizon,
    )
    keys = jax.random.split(jax.random.PRNGKey(1), 4000)
    true = jax.vmap(lambda k: prior.sample(key=k))(keys)
    learned = run.model.sample_prior(4000, key=jax.random.PRNGKey(2))
    prior_png = plot_learned_prior(config, learned, true, out / "learned_prior.png")
    left_mass = [mode_mass(s, prior, "left turn") for s in samples]
    print(
        f"  belief (pretrained VAE, {run.train_config.method} training): 1000 posterior "
        f"samples in "
        f"{ms:.2f} ms (no game solve); episode {e} (true goal "
        f"{np.round(windows.truth[mine[0]], 2)}): posterior mass on the left turn "
        + ", ".join(f"{m:.2f}" for m in left_mass)
        + f" at steps {[k + config.horizon for k in steps]}"
    )
    print(f"  wrote {png} and {prior_png}")


def _training_part(out: Path, epochs: int) -> None:
    import jax

    from ..data import load_dataset
    from ..inference import TrainConfig, load_run, train
    from ._train import plot_prior

    data = load_dataset(out / "dataset")
    # The default training (`[train] method = "episodes"`) at demo sizes: the prior from
    # the demo's training episodes, the encoder fitted on 40 episodes simulated from it
    # for 300 steps (the defaults: 1000 and 6000); about a minute, half of it compiling.
    # `epochs` is the ELBO's setting: the episodes method is one pass.
    config = TrainConfig(epochs=epochs, simulated_episodes=40, encoder_steps=300)
    n_train = data.n_episodes - len(data.manifest["val_episodes"])
    if n_train < MIN_TRAIN_EPISODES:
        print(
            f"  (training skipped: {n_train} training episodes; the prior's fit needs at "
            f"least {MIN_TRAIN_EPISODES})"
        )
        return
    folder = out / "vae-run"
    if (folder / "run.json").is_file():  # a previous demo's run: start afresh
        import shutil

        shutil.rmtree(folder)
    announce(
        f"training a fresh structured VAE by the default method (episodes) into {folder}: "
        f"each of the {n_train} training episodes' goals fitted to its closed-loop replay, "
        f"the prior from them, then the encoder on {config.simulated_episodes} episodes "
        f"simulated from that prior",
        compiling="the replay's fit",
        seconds=30,
    )
    t0 = time.perf_counter()
    # One device: at these sizes the work is mostly compilation, and a program sharded
    # over the cores compiles longer; `train` shards longer runs.
    train(data, folder, train_config=config, devices=jax.local_devices()[:1])
    run = load_run(folder)
    png = folder / "prior.png"
    plot_prior(run, png)
    last = run.history[-1]
    print(
        f"  trained in {time.perf_counter() - t0:.1f} s (with compilation): prior from "
        f"{last['episodes_used']} of {last['episodes_fitted']} training episodes, encoder "
        f"fitted on {last['simulated_windows']} simulated windows (held-out -log q "
        f"{last['val_loss']:.2f}); {100 * last['simulated_converged']:.1f}% of the "
        f"simulated windows' solves converged (the others are left out of the fit); "
        f"wrote {png}"
    )
