"""The CLI's persistent compilation cache: where it goes, that a fresh process keeps its
compiled programs there, and that it can be turned off or moved."""

import os
import subprocess
import sys

import pytest

from inverse_games._compile_cache import ENV, cache_folder
from inverse_games.cli._main import _parser

# A fresh process: enable the cache as the CLI does, compile one program (of more than
# the threshold's compile time: the threshold is lowered to 0 by the environment).
SCRIPT = """
import jax, jax.numpy as jnp
from inverse_games._compile_cache import enable_compile_cache, disable_compile_cache
import sys
folder = disable_compile_cache() if sys.argv[1] == "off" else enable_compile_cache()
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
print(jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.ones((8, 8))).sum())
print("folder", folder, jax.config.jax_compilation_cache_dir)
"""


def _run(env_value, tmp_path, mode="on"):
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["HOME"] = str(tmp_path / "home")
    env.pop("XDG_CACHE_HOME", None)
    if env_value is None:
        env.pop(ENV, None)
    else:
        env[ENV] = env_value
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, mode], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def _files(folder):
    return [p for p in folder.rglob("*") if p.is_file()] if folder.exists() else []


def test_the_default_folder_is_in_the_users_cache(tmp_path):
    _run(None, tmp_path)
    assert _files(tmp_path / "home" / ".cache" / "inverse-games" / "jax")


def test_the_environment_variable_moves_the_cache(tmp_path):
    stdout = _run(str(tmp_path / "elsewhere"), tmp_path)
    assert _files(tmp_path / "elsewhere"), stdout
    assert not _files(tmp_path / "home")


@pytest.mark.parametrize("value", ["off", "0", ""])
def test_the_environment_variable_turns_it_off(tmp_path, value):
    stdout = _run(value, tmp_path)
    assert "folder None None" in stdout
    assert not _files(tmp_path / "home")


def test_disable_turns_it_off_for_the_process(tmp_path):
    stdout = _run(str(tmp_path / "c"), tmp_path, mode="off")
    assert "None" in stdout.splitlines()[-1]
    assert not _files(tmp_path / "c")


def test_cache_folder_reads_the_variables(monkeypatch, tmp_path):
    monkeypatch.delenv(ENV, raising=False)
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax-own"))
    assert cache_folder() == tmp_path / "jax-own"
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_folder() == tmp_path / "xdg" / "inverse-games" / "jax"
    monkeypatch.setenv(ENV, "off")
    assert cache_folder() is None


@pytest.mark.parametrize(
    "command", ["demo", "generate", "show", "train", "refit", "posterior", "evaluate"]
)
def test_every_command_takes_no_compile_cache(command):
    parser = _parser()
    with pytest.raises(SystemExit) as info:  # the required arguments are missing, not it
        parser.parse_args([command, "--no-compile-cache", "--definitely-unknown"])
    assert info.value.code == 2
    actions = parser._subparsers._group_actions[0].choices[command]._option_string_actions
    assert "--no-compile-cache" in actions


def test_importing_the_package_changes_no_jax_setting(tmp_path):
    code = (
        "import os, jax, inverse_games, inverse_games.cli, inverse_games.evaluation\n"
        "print(jax.config.jax_compilation_cache_dir, os.environ.get('XLA_FLAGS'),"
        " os.environ.get('JAX_COMPILATION_CACHE_DIR'))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", ENV)}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["None", "None", "None"]
