"""The demo's planning part: a short study of the six planners and B-PinE's branches."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from ._stages import announce

DEMO_STEPS = 60  # enough for the cars to meet and part (they cross around step 35-45)
SNAPSHOT_STEPS = (16, 26, 36, 46)


def planning_part(
    out: Path, trials: int, steps: int = DEMO_STEPS, planners: tuple[str, ...] | None = None
) -> None:
    """The demo's study: `trials` trials of `steps` steps, of the paper's six planners (or
    `planners`), then B-PinE's branches along a left-turn trial."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ..data import episode_keys
    from ..evaluation import StudyConfig, make_planners, run_study, trial_inputs, turns_left
    from ..games import solve_games
    from ..inference import pretrained
    from ..planning import flat_params
    from ..simulation import simulate
    from ..viz._planning import plot_contingency_snapshots

    run = pretrained("intersection")
    scenario = run.scenario
    config = StudyConfig(trials=trials, chunk=trials, steps=steps)
    if planners is not None:
        config = dataclasses.replace(config, planners=tuple(planners))
    folder = out / "study"
    announce(
        f"planning study: {trials} trials x {len(config.run_planners)} planners "
        f"({steps} steps each) with the pretrained VAE into {folder}; the bar counts "
        "simulation steps, planner after planner, and each planner compiles its solver on "
        "its first step, so the bar's rate and time left settle only after the last "
        "planner's first step",
    )
    t0 = time.perf_counter()
    summary = run_study(run, folder, config, progress=True).summary
    head, table = (folder / "table.md").read_text().split("\n\n")[:2]
    print(f"  {head}\n{table}")  # the header names the threshold and where it comes from
    if "S1" not in summary:  # the rare group the belief matters most in: say it is absent
        print(
            f"  no S1 trial (opponent turns left and passes first) among these {trials}; "
            "S1 is about 5% of trials: `inverse-games evaluate --group S1` studies it"
        )
    print(f"  study done in {time.perf_counter() - t0:.0f} s; wrote {folder}/table.md, figures/")

    # B-PinE along a left-turn trial, and its branches at a few steps.
    x0, params = trial_inputs(scenario, config.seed, 0, trials)
    left = np.nonzero(np.asarray(turns_left(scenario, params)))[0]
    e = int(left[0]) if left.size else 0
    announce(
        f"B-PinE along trial {e} again, with its hypotheses and branches at steps "
        f"{[t for t in SNAPSHOT_STEPS if t < steps]}",
        compiling="its recording",
        seconds=20,
    )
    planner = make_planners(scenario, run.model, config)["B-PinE"]
    keys = episode_keys(config.seed + 1, 0, trials)  # the study's own draws
    batch = simulate(
        scenario, x0, params, steps=steps, planner=planner, key=keys[0], planner_keys=keys
    )
    shots = [t for t in SNAPSHOT_STEPS if t < steps] or [steps - 1]
    hyps = jnp.asarray(batch.beliefs.hypotheses[e, jnp.asarray(shots)])
    weights = jnp.asarray(batch.beliefs.weights[e, jnp.asarray(shots)])
    known = jnp.repeat(flat_params(params)[e : e + 1], len(shots), axis=0)
    cparams = planner._params(known, hyps, weights)
    cgame = planner.contingency
    x = jax.vmap(cgame.initial_state)(batch.states[e, jnp.asarray(shots)])
    sol = solve_games(cgame.game, x, cparams, accept=cgame.accept(scenario.admissible))
    branches = jax.vmap(cgame.branches)(sol.trajectory)
    snapshots = [
        dict(
            t=t,
            hypotheses=np.asarray(hyps[i]),
            weights=np.asarray(cparams.weights[i]),
            ego=np.asarray(branches.states[0][i]),
            opponent=np.asarray(branches.states[1][i]),
        )
        for i, t in enumerate(shots)
    ]
    png = plot_contingency_snapshots(
        scenario,
        np.asarray(batch.states[e]),
        snapshots,
        out / "bpine_episode.png",
        truth=np.asarray(scenario.truth(jax.tree_util.tree_map(lambda a: a[e], params))),
        title=f"B-PinE, trial {e} (left turn): two hypotheses, one shared ego plan",
    )
    print(f"  wrote {png}")
