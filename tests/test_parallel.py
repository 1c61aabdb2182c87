"""`run_tasks` and the work that runs on it: the same results inline, in spawned worker
processes and on a local Ray with two workers (JAX's float64 kept in the workers); a
task's exception names the task; Ctrl-C stops the running tasks at once; datasets and
the planning study written through Ray are the same files as written inline (the study
only with INVERSE_GAMES_SLOW_TESTS=1: it needs two compilations of the intersection).

One local Ray (2 CPUs) serves the module; `run_tasks` uses it as it is. Its workers get
this folder on their path (for this module's task functions and the toy scenario). The
spawned worker processes import this module: it imports little at the top (the rest
inside the tests), so that they start quickly.
"""

import importlib.util
import multiprocessing
import operator
import os
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from inverse_games._parallel import TaskError, report_progress, run_tasks  # noqa: E402

NO_RAY = "Ray is not installed (pip install 'inverse-games[ray]'; the test extra has it)"
TESTS = Path(__file__).parent
BACKENDS = {
    "inline": dict(workers=1),
    "processes": dict(workers=2),
    "ray": dict(workers=2, ray_address="local"),
}


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray", reason=NO_RAY)
    path = os.pathsep.join(p for p in (str(TESTS), os.environ.get("PYTHONPATH")) if p)
    with warnings.catch_warnings():
        # JAX's warning at fork: Ray starts its services by fork-and-exec (harmless).
        warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
        ray.init(
            num_cpus=2,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": {"PYTHONPATH": path}},
        )
    yield ray
    ray.shutdown()


@pytest.fixture(params=list(BACKENDS))
def backend(request) -> dict:
    if request.param == "ray":
        request.getfixturevalue("local_ray")
    return BACKENDS[request.param]


def collect(fn, tasks, **kwargs) -> dict:
    """The results of `run_tasks` by the tasks' first argument (distinct)."""
    results = {}

    def record(task, result):
        assert task[0] not in results  # every task's result arrives once
        results[task[0]] = result

    run_tasks(fn, tasks, on_result=record, **kwargs)
    return results


# Task functions: module level, so that the workers find them by name.
def wave(n: int, x: jax.Array) -> tuple[np.ndarray, str, str]:
    """Arithmetic on a JAX argument, and the dtypes the worker sees."""
    return np.asarray(jnp.cumsum(jnp.sin(n * x) / n)), str(x.dtype), str(jnp.zeros(()).dtype)


def fail_on_two(i: int) -> int:
    if i == 2:
        raise ValueError(f"no good: {i}")
    return i


def nap(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def steps(n: int) -> int:
    """Reports its `n` steps one by one, as the study's chunks report simulation steps."""
    for _ in range(n):
        report_progress(1)
    return n


# ---- run_tasks ---------------------------------------------------------------------------
def test_a_local_ray_started_for_the_call_is_shut_down_after_it():
    ray = pytest.importorskip("ray", reason=NO_RAY)
    if ray.is_initialized():  # pragma: no cover - only out of file order
        pytest.skip("a Ray is running already")
    tic = time.perf_counter()
    results = collect(operator.mul, [(3, 4), (5, 6)], workers=2, ray_address="local")
    assert results == {3: 12, 5: 30}
    assert not ray.is_initialized()
    print(f"local Ray: started, ran two tasks and stopped in {time.perf_counter() - tic:.1f} s")


def test_the_backends_give_the_same_results_in_float64(backend):
    x = jnp.linspace(0.0, 1.0, 7)
    tasks = [(n, x) for n in range(1, 6)]
    inline = collect(wave, tasks)
    results = collect(wave, tasks, **backend)
    assert list(results) != [] and set(results) == set(inline)
    for n, (values, x_dtype, default_dtype) in results.items():
        # The workers use the caller's precision, for the arguments too.
        assert (x_dtype, default_dtype) == ("float64", "float64")
        assert values.dtype == np.float64
        assert values.tobytes() == inline[n][0].tobytes()  # bit for bit


def test_an_already_initialised_ray_is_used_and_left_running(local_ray):
    # ray_address is then not used to connect: the caller's Ray (2 CPUs) runs the tasks.
    assert collect(operator.mul, [(2, 3)], ray_address="ray://nowhere:1") == {2: 6}
    assert local_ray.is_initialized()


def test_a_task_exception_names_the_task(backend):
    with pytest.raises(TaskError) as info:
        collect(fail_on_two, [(i,) for i in range(4)], **backend)
    assert str(info.value) == "task 3 of 4 (2,) failed: ValueError: no good: 2"
    assert info.value.task == (2,)
    assert isinstance(info.value.__cause__, ValueError)  # the task's own, traceback and all


def test_describe_names_the_tasks_in_errors():
    with pytest.raises(TaskError, match=r"^item 2 failed: ValueError: no good: 2$"):
        collect(fail_on_two, [(2,)], describe=lambda task: f"item {task[0]}")


def bound_cpus(seconds: float) -> tuple[int, tuple[int, ...]]:
    time.sleep(seconds)  # long enough that every worker takes a task
    return os.getpid(), tuple(sorted(os.sched_getaffinity(0)))


@pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) > 4,
    reason="needs CPU affinity, and at most 4 CPUs (one spawned worker per CPU)",
)
def test_workers_that_fill_the_machine_get_one_cpu_each():
    cpus = sorted(os.sched_getaffinity(0))
    results = {}
    run_tasks(
        bound_cpus,
        [(1.5,)] * (2 * len(cpus)),
        on_result=lambda task, r: results.setdefault(r[0], r[1]),
        workers=len(cpus),
    )
    bound = list(results.values())
    assert all(len(b) == 1 and b[0] in cpus for b in bound), bound
    assert len(set(bound)) == len(bound)  # a CPU of its own per worker
    assert tuple(sorted(os.sched_getaffinity(0))) == tuple(cpus)  # this process unbound


def test_workers_must_be_positive():
    with pytest.raises(ValueError, match="^workers must be >= 1, got 0$"):
        run_tasks(operator.mul, [(1, 2)], on_result=print, workers=0)


# ---- datasets ------------------------------------------------------------------------------
TOY = dict(episodes=6, chunk=2, seed=0, observation_noise=0.05, val_fraction=0.2)


def contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def toy_inline(tmp_path_factory) -> Path:
    from _toy import ToyLine

    from inverse_games.data import generate_dataset

    out = tmp_path_factory.mktemp("inline") / "toy"
    return generate_dataset(ToyLine(), out, progress=False, **TOY)


def test_a_dataset_generated_on_ray_is_the_same_bit_for_bit(local_ray, toy_inline, tmp_path):
    from _toy import ToyLine

    from inverse_games.data import generate_dataset

    out = generate_dataset(
        ToyLine(), tmp_path / "ray", progress=False, workers=2, ray_address="local", **TOY
    )
    files = contents(out)
    assert sorted(files) == ["manifest.json", *(f"shard-0000{i}.npz" for i in range(3))]
    assert files == contents(toy_inline)


def test_generate_command_with_ray_address(local_ray, toy_inline, tmp_path, capsys):
    from inverse_games.cli import main

    out = tmp_path / "cli"
    args = ["generate", "--scenario", "toy-line", "--episodes", "6", "--chunk", "2"]
    args += ["--noise", "0.05", "--quiet", "--ray-address", "local", "--out", str(out)]
    assert main(args) == 0
    assert contents(out) == contents(toy_inline)
    assert "episodes=6" in capsys.readouterr().out


def test_ray_address_without_ray_is_a_clear_error(monkeypatch, tmp_path, capsys):
    from _toy import ToyLine

    from inverse_games.cli import main
    from inverse_games.data import generate_dataset

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a)
    )
    args = ["generate", "--scenario", "toy-line", "--ray-address", "local"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 2
    message = capsys.readouterr().err
    assert message.startswith("inverse-games generate: error: --ray-address needs Ray")
    assert "pip install 'inverse-games[ray]'" in message
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails
    with pytest.raises(RuntimeError, match=r"^Ray is not installed here: pip install"):
        generate_dataset(ToyLine(), tmp_path / "b", episodes=2, ray_address="local")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# ---- the planning study --------------------------------------------------------------------
@pytest.mark.skipif(
    os.environ.get("INVERSE_GAMES_SLOW_TESTS") != "1",
    reason="40-80 s on 2 cores (two compilations of the intersection simulation); "
    "INVERSE_GAMES_SLOW_TESTS=1 runs it",
)
def test_the_study_on_ray_writes_the_same_trials(local_ray, tmp_path):
    from inverse_games.evaluation import StudyConfig, run_study
    from inverse_games.inference import pretrained

    # One chunk of two trials of the ground-truth planner, 3 steps: the study's table
    # (trial sampling, simulation, metrics, merging) at the least cost, which is one
    # compilation of the intersection simulation here and one in a Ray worker (17-40 s
    # each on 2 cores; a second chunk would cost a compilation in the second worker).
    # (One Ray CPU: two would split the two trials into two chunks, one for each.)
    run, config = pretrained(), StudyConfig(trials=2, chunk=2, steps=3, planners=("GT",))
    run_study(run, tmp_path / "inline", config, progress=False)
    run_study(run, tmp_path / "ray", config, workers=1, ray_address="local", progress=False)
    for name in ("trials.csv", "chunks/chunk-00000.csv"):
        assert (tmp_path / "ray" / name).read_bytes() == (tmp_path / "inline" / name).read_bytes()
    assert len((tmp_path / "ray" / "trials.csv").read_text().splitlines()) == 1 + 2
    # The Ray worker kept its compilations in the study's cache (the inline run, in this
    # process, does not touch its JAX settings).
    assert any((tmp_path / "ray" / "jax-cache").iterdir())
    assert not (tmp_path / "inline" / "jax-cache").exists() or not any(
        (tmp_path / "inline" / "jax-cache").iterdir()
    )


@pytest.mark.parametrize("kind", ["inline", "processes"])
def test_progress_reports_of_the_tasks_arrive_here(kind):
    reports = []
    results = collect(steps, [(3,), (4,), (5,)], on_progress=reports.append, **BACKENDS[kind])
    assert results == {3: 3, 4: 4, 5: 5}
    assert reports == [1] * 12  # every step of every task, none lost
    report_progress(1)  # outside a task: nobody listens, nothing happens
    assert len(reports) == 12


def test_ray_tasks_report_no_progress_but_their_results(local_ray):
    reports = []
    results = collect(steps, [(2,), (3,)], on_progress=reports.append, **BACKENDS["ray"])
    assert results == {2: 2, 3: 3} and reports == []


# ---- interruption (last: it kills the Ray workers) ---------------------------------------
@pytest.mark.parametrize("kind", ["processes", "ray"])
def test_ctrl_c_stops_the_running_tasks_at_once(kind, request):
    if kind == "ray":
        ray = request.getfixturevalue("local_ray")
    # SIGINT to this process after 1 s, as a terminal's Ctrl-C, while tasks nap for 60 s.
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    tic = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_tasks(nap, [(60.0,)] * 3, on_result=print, **BACKENDS[kind])
    finally:
        timer.cancel()
        timer.join()
    assert time.monotonic() - tic < 10
    if kind == "processes":
        assert multiprocessing.active_children() == []  # terminated and reaped
    else:
        # The napping tasks were killed: both CPUs are free again within seconds.
        deadline = time.monotonic() + 20
        while ray.available_resources().get("CPU", 0) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert ray.available_resources().get("CPU", 0) == 2


@pytest.mark.skipif(
    os.environ.get("INVERSE_GAMES_SLOW_TESTS") != "1",
    reason="1-2 min on 2 cores (worker processes compile the intersection simulation); "
    "INVERSE_GAMES_SLOW_TESTS=1 runs it",
)
def test_a_study_resumed_from_the_compilation_cache_writes_the_same_trials(tmp_path):
    from inverse_games.evaluation import StudyConfig, run_study
    from inverse_games.inference import pretrained

    # Two chunks on two worker processes: they fill the cache. The chunks are then
    # deleted and recomputed by fresh workers that load the cached programs; the trials
    # equal those of an inline run byte for byte.
    run = pretrained()
    config = StudyConfig(trials=4, chunk=2, steps=3, planners=("GT", "St-BP"))
    run_study(run, tmp_path / "inline", config, progress=False)
    out = tmp_path / "workers"
    run_study(run, out, config, workers=2, progress=False)
    entries = sorted(p.name for p in (out / "jax-cache").iterdir())
    assert entries
    for chunk in (out / "chunks").iterdir():
        chunk.unlink()
    run_study(run, out, config, workers=2, progress=False)
    assert sorted(p.name for p in (out / "jax-cache").iterdir()) == entries  # all hits
    assert (out / "trials.csv").read_bytes() == (tmp_path / "inline" / "trials.csv").read_bytes()
