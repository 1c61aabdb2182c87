"""Stage-wise linearisation of a trajectory game's KKT conditions.

The generic linearisation (`_GNEPStructure`) forms each row of the KKT Jacobian with a
Hessian-vector product through the whole rollout: `n` (60 for the intersection) passes
of forward-over-reverse autodiff through every cost, constraint and dynamics step. A
trajectory game has more structure than that, and this module uses it:

- every cost and constraint is a sum of stage terms `l_t(s_t)` of the stage vector
  `s_t = (x^k_{t+1}, u^k_t)_k` (all players' states after step `t` and their controls);
- player `k`'s states depend only on its own controls, through the sensitivities
  `S^k_t = dx^k_t / du^k` (causal: zero for controls after `t`).

With `P^k_t = [S^k_{t+1}; E^k_t]` (`E^k_t` selects `u^k_t`) the Hessian of player `i`'s
Lagrangian `L_i = sum_t l_{i,t}(s_t)` is, in the rows of `u^i` that its stationarity
conditions need (Gauss-Newton part plus the second-order term of the dynamics),

    d/du^i grad_u L_i = sum_t (P^i_t)^T  hess(l_{i,t})[i, :]  P_t
                        + hess_{u^i} ( sum_t w^i_t . x^i_{t+1}(u^i) ),
    w^i_t = d l_{i,t} / d x^i_{t+1},

where the second term only touches the block `(u^i, u^i)` because other players'
dynamics do not depend on `u^i`. It is computed with the costates of player `i`'s own
dynamics, `p_t = w_t + A_t^T p_{t+1}`, as
`sum_t [S_t; E_t]^T hess_{(x,u)}(p_{t+1} . f)(x_t, u_t) [S_t; E_t]`. Only `12 x 12`
stage Hessians (intersection), the sensitivities `S_{t+1} = A_t S_t + B_t E_t` and a few
batched matrix products remain: the same numbers as the generic linearisation (tested to
rounding), about 3 times faster on a 2-core CPU (140 vs 384 us per game in a batch of 32).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..solver import KKTStructure
from ..solver._structure import _KKTJac


def _hessian_block(h_x, h_u, own, sens_i, sens_before_i, sens_k, nx, spread):
    """Player i's stationarity rows' block for player k's controls, `(T nu_i, T nu_k)`:
    the stage Hessian rows `hrow` split by k's state `h_x` `(T, nx_i + nu_i, nx_k)` and
    control `h_u` `(T, nx_i + nu_i, nu_k)` columns, chained through the sensitivities;
    `own` (k == i only) adds i's dynamics' second-order blocks `(K_xx, K_xu, K_ux, K_uu)`."""
    horizon = sens_i.shape[0]
    hxx, hux = h_x[:, :nx], h_x[:, nx:]
    hxu, huu = h_u[:, :nx], h_u[:, nx:]
    nu = hux.shape[1]
    if own is not None:
        kxx, _, _, kuu = own
        # K_xx,t pairs with S_t = S_{(t-1)+1}: shift it onto the S_{t+1} index.
        hxx = hxx + jnp.concatenate([kxx[1:], jnp.zeros_like(kxx[:1])], axis=0)
        huu = huu + kuu
    # xx: one matrix product over all steps
    y = jnp.einsum("tab,tbj->taj", hxx, sens_k).reshape(horizon * nx, -1)
    block = sens_i.reshape(horizon * nx, -1).T @ y
    # xu and ux: step t's control block
    cxu = jnp.einsum("txi,txu->tiu", sens_i, hxu)
    cux = jnp.einsum("tux,txj->tuj", hux, sens_k)
    if own is not None:
        _, kxu, kux, _ = own
        cxu = cxu + jnp.einsum("txi,txu->tiu", sens_before_i, kxu)
        cux = cux + jnp.einsum("tux,txj->tuj", kux, sens_before_i)
    block = block + cxu.transpose(1, 0, 2).reshape(horizon * nu, -1)
    return block + cux.reshape(horizon * nu, -1) + spread(huu)


def _sensitivities(game, x0, u_flat, controls):
    """Per player `k`: states `x_1 .. x_T`, states `x_0 .. x_{T-1}`, dynamics Jacobians
    `A_t = df/dx`, and the sensitivities `S_t = dx_t/du` `(nx, T nu)` for `t = 1 .. T`
    and `0 .. T-1`, by `S_{t+1} = A_t S_t + B_t E_t` with `S_0 = 0`."""
    horizon, dtype = game.horizon, u_flat.dtype
    eye_t = jnp.eye(horizon, dtype=dtype)
    trajectory = game.rollout(x0, u_flat)
    states, before, jac_x, sens, sens_before = [], [], [], [], []
    for k, player in enumerate(game.players):
        dyn, nx, nu = player.dynamics, game.state_dims[k], game.control_dims[k]
        xs = trajectory.states[k][1:]  # x_1 .. x_T
        xb = trajectory.states[k][:-1]  # x_0 .. x_{T-1}
        a, b = jax.vmap(jax.jacfwd(dyn, argnums=(0, 1)))(xb, controls[k])

        def sens_body(s, abe, nx=nx, nu=nu):
            a_t, b_t, e_t = abe
            s_next = a_t @ s + jnp.einsum("xu,s->xsu", b_t, e_t).reshape(nx, horizon * nu)
            return s_next, s_next

        s0 = jnp.zeros((nx, horizon * nu), dtype)
        sk = jax.lax.scan(sens_body, s0, (a, b, eye_t))[1]  # S_1 .. S_T
        states.append(xs)
        before.append(xb)
        jac_x.append(a)
        sens.append(sk)
        sens_before.append(jnp.concatenate([s0[None], sk[:-1]], axis=0))  # S_0 .. S_{T-1}
    return states, before, jac_x, sens, sens_before


class StagewiseStructure(KKTStructure):
    """`KKTStructure` of a `TrajectoryGame` that linearises stage by stage (see module).

    Built by `TrajectoryGame.gnep`; the solver and implicit differentiation use it like
    any other `KKTStructure`. `fns`, `block_owner` and `block_width` describe the
    constraint groups in the game's constraint layout (multipliers `(T, width)` each).
    Requires what `TrajectoryGame` guarantees: costs and constraints are sums of stage
    terms of `(states_{t+1}, controls_t)`, and each player's dynamics see only its own
    state and controls.
    """

    game: eqx.Module  # TrajectoryGame (typed loosely: the game module imports this one)
    fns: tuple
    block_owner: tuple[int, ...] = eqx.field(static=True)
    block_width: tuple[int, ...] = eqx.field(static=True)

    def linearise(self, fn, z, theta):
        del fn  # the stage functions give the same numbers, cheaper
        game = self.game
        horizon = game.horizon
        nxs, nus = game.state_dims, game.control_dims
        n_players = len(nxs)
        n = game.n_controls
        u_flat, lam = z[:n], z[n:]
        x0, params = theta
        dtype = z.dtype
        controls = game.split_controls(u_flat)
        eye_t = jnp.eye(horizon, dtype=dtype)

        # ---- per player: rollout, dynamics Jacobians, sensitivities ---------------------
        states, before, jac_x, sens, sens_before = _sensitivities(game, x0, u_flat, controls)

        # ---- stage vectors s_t = (x^k_{t+1}, u^k_t)_k ----------------------------------
        widths = [nx + nu for nx, nu in zip(nxs, nus, strict=True)]
        off = np.concatenate([[0], np.cumsum(widths)]).astype(int)
        xpart = [slice(off[k], off[k] + nxs[k]) for k in range(n_players)]
        upart = [slice(off[k] + nxs[k], off[k + 1]) for k in range(n_players)]
        stage = jnp.concatenate(
            [jnp.concatenate([states[k], controls[k]], axis=1) for k in range(n_players)], axis=1
        )
        dim = stage.shape[1]

        def unpack(s):
            return (
                tuple(s[xpart[k]] for k in range(n_players)),
                tuple(s[upart[k]] for k in range(n_players)),
            )

        lam_blocks, start = [], 0  # multipliers per constraint group, (T, width)
        for w in self.block_width:
            lam_blocks.append(lam[start : start + horizon * w].reshape(horizon, w))
            start += horizon * w

        def constraints(b, s):
            xs_t, us_t = unpack(s)
            return self.fns[b](xs_t, us_t, params)

        def lagrangian(i, s, lam_t):
            xs_t, us_t = unpack(s)
            value = game.players[i].cost(xs_t, us_t, params)
            for b, owner in enumerate(self.block_owner):
                if owner in (i, -1):
                    value = value - jnp.dot(lam_t[b], constraints(b, s))
            return value

        def spread(u_blocks):
            """(T, r, c) per-step blocks -> block-diagonal (T r, T c)."""
            t_, r, c = u_blocks.shape
            return jnp.einsum("trc,ts->trsc", u_blocks, eye_t).reshape(t_ * r, t_ * c)

        def columns(j_x, j_u, k):
            """Rows with stage Jacobian blocks `j_x (T, r, nx_k)`, `j_u (T, r, nu_k)` ->
            their Jacobian with respect to u^k, `(T, r, T nu_k)`."""
            t_, r, _ = j_u.shape
            return jnp.einsum("trx,txj->trj", j_x, sens[k]) + jnp.einsum(
                "tru,ts->trsu", j_u, eye_t
            ).reshape(t_, r, t_ * nus[k])

        # ---- constraint Jacobian G (m, n) -------------------------------------------------
        g_rows = []
        for b in range(len(self.fns)):
            j = jax.vmap(jax.jacfwd(lambda s, b=b: constraints(b, s)))(stage)
            cols = [columns(j[:, :, xpart[k]], j[:, :, upart[k]], k) for k in range(n_players)]
            g_rows.append(jnp.concatenate(cols, axis=2).reshape(-1, n))
        g = jnp.concatenate(g_rows, axis=0) if g_rows else jnp.zeros((0, n), dtype)

        # ---- stationarity Jacobian, player by player --------------------------------------
        rows = []
        for i in range(n_players):
            nx = nxs[i]
            grad = jax.grad(lambda s, lam_t, i=i: lagrangian(i, s, lam_t))
            own = jnp.eye(dim, dtype=dtype)[off[i] : off[i + 1]]

            def own_rows(s, lam_t, grad=grad, own=own):
                # hess(l)[own, :] = hess(l)[:, own]^T: Hessian-vector products along
                # player i's own stage directions only.
                g_s, hvp = jax.linearize(lambda s_: grad(s_, lam_t), s)
                return g_s, jax.vmap(hvp)(own)

            grads, hrow = jax.vmap(own_rows)(stage, lam_blocks)  # (T, dim), (T, nx+nu, dim)

            # Costates of player i's own dynamics: p_t = w_t + A_t^T p_{t+1}, p_T = w_T,
            # w_t = dl_{t-1}/dx^i_t; the dynamics' second-order term is
            # sum_t [S_t; E_t]^T hess_{(x,u)}(p_{t+1} . f)(x_t, u_t) [S_t; E_t].
            w = grads[:, xpart[i]]
            a_next = jnp.concatenate([jac_x[i][1:], jnp.zeros_like(jac_x[i][:1])], axis=0)

            def costate(p_next, wa):
                w_t, a_t = wa
                p = w_t + a_t.T @ p_next
                return p, p

            p = jax.lax.scan(costate, jnp.zeros((nx,), dtype), (w, a_next), reverse=True)[1]
            dyn = game.players[i].dynamics
            kk = jax.vmap(
                jax.hessian(lambda xu, p_t, dyn=dyn, nx=nx: jnp.dot(p_t, dyn(xu[:nx], xu[nx:])))
            )(jnp.concatenate([before[i], controls[i]], axis=1), p)
            kxx, kxu, kux, kuu = kk[:, :nx, :nx], kk[:, :nx, nx:], kk[:, nx:, :nx], kk[:, nx:, nx:]

            blocks = [
                _hessian_block(
                    hrow[:, :, xpart[k]], hrow[:, :, upart[k]], (kxx, kxu, kux, kuu) if k == i
                    else None, sens[i], sens_before[i], sens[k], nx, spread,
                )
                for k in range(n_players)
            ]  # fmt: skip
            rows.append(jnp.concatenate(blocks, axis=1))
        return _KKTJac(jxx=jnp.concatenate(rows, axis=0), g=g)
