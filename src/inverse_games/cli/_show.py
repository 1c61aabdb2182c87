"""`inverse-games show DIR`: print a dataset's manifest and draw it (an episode, the
prior's samples, a strip of the episode's camera frames if it has frames, and an
animation)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", help="dataset folder written by `inverse-games generate`")
    parser.add_argument("--plots", default=None, help="where to write plots (default DIR/plots)")
    parser.add_argument("--episode", type=int, default=0, help="episode to draw and animate")
    parser.add_argument(
        "--no-animation",
        action="store_true",
        help="skip the animation (a GIF of the episode with both agents' plans; it "
        "re-simulates the episode)",
    )


FRAME_STRIP = 5  # camera frames drawn of the episode, evenly spaced from first to last


def _frame_strip(data, e: int, plots: Path) -> Path:
    """The strip of a few camera frames of episode `e` (a dataset with frames)."""
    import numpy as np

    from ..data import load_frames
    from ..viz import plot_frames

    entry = next(s for s in data.manifest["shards"] if s["episodes"][0] <= e < s["episodes"][1])
    # Only the episode's shard is read: a shard's frames file holds every state's frame.
    frames = load_frames(data.folder, entry, data.manifest)["frames"][e - entry["episodes"][0]]
    steps = np.unique(np.linspace(0, len(frames) - 1, FRAME_STRIP).round().astype(int))
    info = data.manifest["frames"]
    return plot_frames(
        frames[steps],
        steps,
        plots / f"frames_{e}.png",
        dt=data.scenario.dt,
        title=f"{data.scenario.name}: episode {e}, camera frames "
        f"({info['size']} px, cue {info['cue']})",
    )


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from ..data import DatasetError, episode_keys, load_dataset
    from ..simulation import simulate
    from ..viz import animate_episode, plot_episode, plot_goal_prior

    data = load_dataset(args.folder)
    for key, value in data.summary().items():
        print(f"{key:18s} {value}")
    scenario = data.scenario
    plots = Path(args.plots) if args.plots else Path(args.folder) / "plots"
    episodes = data.episodes("all")
    e = args.episode
    if not 0 <= e < data.n_episodes:
        raise ValueError(f"--episode {e} out of range (the dataset has {data.n_episodes})")
    params = episodes["params"][e].reshape(
        np.shape(scenario.sample_episode(key=jax.random.PRNGKey(0))[1])
    )
    written = [
        plot_episode(
            scenario,
            episodes["states"][e],
            params,
            plots / f"episode_{e}.png",
            title=f"{scenario.name}: episode {e}",
        ),
        plot_goal_prior(scenario, episodes["truth"], plots / "prior_samples.png"),
    ]
    if data.manifest.get("frames"):
        try:
            written.append(_frame_strip(data, e, plots))
        except DatasetError as err:  # a missing or damaged frames file: say so, draw the rest
            print(f"  note: no frames drawn: {err}")
    if not args.no_animation:
        m = data.manifest
        x0, p = scenario.sample_episodes(episode_keys(m["seed"], e, e + 1))
        replay = simulate(scenario, x0, p, steps=m["steps"], record_plans=True)
        if not np.allclose(np.asarray(replay.states[0]), episodes["states"][e], atol=1e-6):
            print(
                "  note: the replayed episode differs from the stored one "
                "(other machine or library version)"
            )
        written.append(
            animate_episode(
                scenario, replay.states[0], replay.plans[0], p[0], plots / f"episode_{e}.gif"
            )
        )
    for path in written:
        print(f"wrote {path}")
    return 0
