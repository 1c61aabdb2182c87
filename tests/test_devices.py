"""Two CPU host devices (`use_all_cores`): sharded batch solves and training steps equal
the one-device ones, and the dense factorisations do not deadlock (tests/_two_devices.py,
in a fresh process because the device count is fixed when JAX starts)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import inverse_games

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def two_devices():
    env = {
        k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "INVERSE_GAMES_CPU_DEVICES")
    }
    try:
        done = subprocess.run(
            [sys.executable, str(HERE / "_two_devices.py")],
            capture_output=True, text=True, timeout=300, env=env,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        pytest.fail("two-device checks timed out: a sharded solve hangs (batched LAPACK?)")
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_two_host_devices(two_devices):
    assert two_devices["devices"] == 2


def test_sharded_batch_solve_equals_unsharded(two_devices):
    # 80 unknowns, 7 members (padded to 8), a quarter of the bounds active.
    assert two_devices["lcp_converged"] and two_devices["lcp_active"] > 50
    assert two_devices["lcp_z"] <= 1e-12
    assert two_devices["lcp_iterations_equal"]
    # Derivatives, including those of an array the residual closes over (summed over the
    # devices' shares of the batch).
    assert two_devices["lcp_grad_q"] <= 1e-12
    assert two_devices["lcp_grad_m"] <= 1e-12 * two_devices["lcp_grad_scale"] * 100


def test_two_device_training_step_equals_one_device(two_devices):
    assert two_devices["train_moved"] > 1e-3  # the step changed the model
    assert two_devices["train_params"] <= 1e-10
    assert two_devices["train_loss"] <= 1e-10


def test_two_device_simulation_equals_one_device(two_devices):
    assert two_devices["simulate_moved"] > 1e-3
    assert two_devices["simulate_states"] <= 1e-12


def test_two_device_reference_grid_equals_one_device(two_devices):
    # 14 grid points in columns of 7 (each padded to 8 over the two devices).
    assert two_devices["grid_failed"] == 0 and two_devices["grid_ll_spread"] > 1.0
    assert two_devices["grid_ll"] <= 1e-9


def test_two_device_planner_step_equals_one_device(two_devices):
    assert two_devices["plan_ok"] and two_devices["plan_controls"] <= 1e-12


def test_belief_settings_take_a_tuple_of_devices():
    import jax

    from inverse_games.planning import BeliefSettings

    assert BeliefSettings(devices=tuple(jax.devices())).devices == tuple(jax.devices())
    with pytest.raises(TypeError, match=r"tuple\(jax.devices\(\)\)"):
        BeliefSettings(devices=list(jax.devices()))


def test_device_count_is_refused_once_jax_has_started(two_devices):
    assert "before the first JAX computation" in two_devices["late_call"]


def test_device_count_from_the_environment_and_bad_values(monkeypatch):
    monkeypatch.setenv("INVERSE_GAMES_CPU_DEVICES", "two")
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    with pytest.raises(ValueError, match="INVERSE_GAMES_CPU_DEVICES"):
        inverse_games.use_all_cores()
    with pytest.raises(ValueError, match=">= 1"):
        inverse_games.use_all_cores(0)
    # An XLA flag of the user's own decides; nothing is changed.
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
    assert inverse_games.use_all_cores(3) == -1


def test_sharded_solve_refuses_bad_devices():
    import jax.numpy as jnp

    from inverse_games.solver import solve_mcp_batch

    kw = dict(lower=jnp.zeros(2), upper=jnp.full(2, jnp.inf), theta=jnp.ones((3, 2)),
              z0=jnp.zeros((3, 2)))  # fmt: skip
    with pytest.raises(TypeError, match="jax.Device"):
        solve_mcp_batch(lambda z, q: z + q, devices=["cpu"], **kw)
    import jax

    d = jax.devices()[0]
    with pytest.raises(ValueError, match="twice"):
        solve_mcp_batch(lambda z, q: z + q, devices=[d, d], **kw)
    # One device: the plain path.
    sol = solve_mcp_batch(lambda z, q: z + q, devices=[d], **kw)
    assert bool(jnp.all(sol.converged))


def test_one_meaning_of_devices_everywhere():
    """`check_devices`: None and a single device mean the default device (no sharding);
    anything else is refused naming the caller, before any work starts."""
    import jax

    from inverse_games._devices import check_devices
    from inverse_games.inference.training._train_steps import training_devices
    from inverse_games.solver._shard import batch_mesh

    (device,) = jax.devices()[:1]
    assert check_devices(None, "x") is None
    assert check_devices(device, "x") is None and check_devices([device], "x") is None
    assert training_devices(None) is None and batch_mesh(None) is None
    for bad, error in (([], TypeError), ("cpu", TypeError), ([device, device], ValueError)):
        with pytest.raises(error, match="train: devices"):
            training_devices(bad)
        with pytest.raises(error, match="devices"):
            batch_mesh(bad)
