"""`refit_run`: amortised EM (`refit`) applied to a run folder, resumable round by round."""

from __future__ import annotations

import time
from pathlib import Path

import jax

from ...data import load_dataset
from ..belief._checkpoint import RunError, write_leaves, write_run
from ..belief._data import check_dataset, dataset_fingerprint, load_windows
from ..belief._run import load_run
from ._refit import refit
from ._result import TrainResult

REFIT_DIR = "refit"


def refit_run(
    folder: str | Path,
    data: str | Path,
    *,
    rounds: int = 4,
    steps: int = 3000,
    spread: float = 3.0,
    seed: int = 0,
    progress: bool = True,
) -> TrainResult:
    """Refit a trained run's prior and encoder by amortised EM on a dataset's training
    windows (`refit`; the decoder and the likelihood stay as trained), in place.

    After every round the model is written to `refit/model-RRR.eqx` and `run.json`
    points at it (its `"model"` entry; `"refit"` records the rounds, the dataset and the
    settings), so `load_run` returns the refitted model and the same call resumes after
    an interruption; asking for more rounds continues from the last. If the run's model
    has changed since (training resumed and found a better epoch), refitting starts
    again from that model. The dataset must be of the run's scenario; it need not be the
    training set (any unlabelled windows of the same game). Returns the run's record
    (`TrainResult`; its `info["refit"]["rounds"]` the rounds' records).
    """
    for name, v, low in (("rounds", rounds, 1), ("steps", steps, 1), ("seed", seed, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"refit_run: {name} must be an integer >= {low}, got {v!r}")
    folder = Path(folder)
    run = load_run(folder)
    info = run.info  # run.json as load_run read it
    if run.train_config.method == "episodes":
        raise RunError(
            f"{folder}: its prior was deconvolved from whole episodes ([train] method = "
            "'episodes'); refit (EM over single windows) would replace it with one the "
            "windows pin less well"
        )
    dataset = load_dataset(data)
    check_dataset(dataset, run.scenario)
    settings = {
        "dataset": dataset_fingerprint(dataset),
        "steps": steps,
        "spread": float(spread),
        "seed": seed,
    }
    state = info.get("refit")
    if state is not None and state.get("model_sha256") == info["model"]["sha256"]:
        if any(state[k] != v for k, v in settings.items()):
            raise RunError(
                f"{folder}: refitted with other settings or another dataset "
                f"({ {k: state[k] for k in settings} }); start from a copy of the trained run"
            )
        done = list(state["rounds"])
        base = state["base"]
    else:  # never refitted, or the trained model changed since
        done, base = [], dict(info["model"])
    windows = load_windows(dataset, "train", skip_failed=run.train_config.skip_failed_windows)
    if len(windows.observations) == 0:
        raise ValueError(f"refit_run: {data} has no training windows")
    obs_model = run.observation_model()
    anchors = windows.anchors(obs_model.segment, run.scenario.horizon)
    model = run.model
    for r in range(len(done), rounds):
        t0 = time.perf_counter()
        result = refit(
            model,
            obs_model,
            windows.observations,
            anchors,
            windows.known,
            key=jax.random.fold_in(jax.random.PRNGKey(seed), r),
            rounds=1,
            steps=steps,
            spread=spread,
        )
        model = result.model
        record = {**result.rounds[0], "round": r + 1, "wall_s": time.perf_counter() - t0}
        name = f"{REFIT_DIR}/model-{r + 1:03d}.eqx"
        (folder / REFIT_DIR).mkdir(exist_ok=True)
        digest = write_leaves(folder / name, model)
        done.append(record)
        info["model"] = {"file": name, "sha256": digest, "epoch": base["epoch"]}
        info["refit"] = {**settings, "rounds": done, "base": base, "model_sha256": digest}
        write_run(folder, info)  # atomic: run.json always names a file whose digest it holds
        if progress:
            w = ", ".join(f"{x:.3f}" for x in record["prior_weights"])
            print(
                f"refit round {r + 1}/{rounds}: fitting loss {record['fit_loss']:.3f}, "
                f"simulations converged {100 * record['converged']:.1f}%, prior weights "
                f"[{w}], {record['wall_s']:.0f} s",
                flush=True,
            )
    return TrainResult(folder, info)
