"""Test configuration shared by all test modules: float64 JAX, and the toy-line fixtures
of the inference and CLI tests (a small dataset and a short training run on it)."""

import atexit
import os
import shutil
import signal
import tempfile

import jax

jax.config.update("jax_enable_x64", True)
# Start JAX's CPU backend now, with its one device: the CLI's `use_all_cores()` then
# leaves the tests' process as it is when a test calls `main()` in it, whatever the
# order of the tests (commands started as processes get one device per core).
jax.devices()
from inverse_games._compile_cache import enable_compile_cache  # noqa: E402

# A test runner started in the background of a non-interactive shell (`cmd &`) inherits
# an ignored SIGINT, which its subprocesses keep across exec: the Ctrl-C tests would then
# test nothing and fail. Restore Python's own handler (children then get the default).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# The CLI keeps compiled programs in the user's cache folder; the tests (this process and
# the commands it starts) must not read or fill it. They share one cache of their own
# instead, fresh for every session: after each folder's `jax.clear_caches()` below, and
# in every command started as a process, a program compiled earlier in the session is
# loaded rather than compiled again. A cache holds compiled programs only: every test
# computes what it would alone.
_SESSION_CACHE = tempfile.mkdtemp(prefix="inverse-games-tests-jax-")
atexit.register(shutil.rmtree, _SESSION_CACHE, ignore_errors=True)
os.environ["INVERSE_GAMES_COMPILE_CACHE"] = _SESSION_CACHE
enable_compile_cache(_SESSION_CACHE)

import pytest  # noqa: E402
from _toy import ToyLine  # noqa: E402

from inverse_games.data import generate_dataset  # noqa: E402
from inverse_games.inference import TrainConfig, VAEConfig, train  # noqa: E402

# The dataset's observation noise is the likelihood's: the observation identifies the goal.
NOISE = 0.05
SMALL = VAEConfig(latent_dim=2, encoder_widths=(32,), decoder_widths=(32,), likelihood_noise=NOISE)
FAST = TrainConfig(
    method="elbo",
    epochs=6,
    batch_size=16,
    learning_rate=1e-2,
    val_windows=0,
    seed=3,
    keep_models=True,
)


@pytest.fixture(scope="session")
def toy_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("toy") / "data"
    generate_dataset(ToyLine(), out, episodes=80, seed=1, observation_noise=NOISE, progress=False)
    return out


@pytest.fixture(scope="session")
def toy_run(toy_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("toy") / "run"
    train(toy_dataset, out, model_config=SMALL, train_config=FAST, progress=False)
    return out


# Hand-built episode batches for tests/evaluation (one conftest for the whole suite:
# test folders have no __init__, so a second conftest.py would shadow this module for
# `from conftest import ...`).
@pytest.fixture
def make_batch():
    from _eval_batches import build_batch

    return build_batch


@pytest.fixture
def make_states():
    from _eval_batches import car_states

    return car_states


_LAST_FOLDER = []


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_code_between_folders(request):
    """Drop JAX's compiled executables whenever the tests move to another folder. Why:
    every XLA:CPU executable keeps memory mappings, and one process compiling the whole
    suite's solvers reached the kernel's limit of 65530 maps (vm.max_map_count): XLA
    then crashed with a segmentation fault while compiling, deep into the suite. Modules
    of one folder share compilations, so clearing per folder costs little."""
    folder = request.path.parent
    if _LAST_FOLDER and _LAST_FOLDER[-1] != folder:
        jax.clear_caches()
    _LAST_FOLDER[:] = [folder]
    yield


@pytest.fixture(scope="session")
def docs_jax_cache():
    """The JAX compilation cache of every documentation block the tests run: the
    session's (the README's and the tutorials' blocks solve the games the other tests
    solve: they load the compiled steps)."""
    from pathlib import Path

    return Path(_SESSION_CACHE)
