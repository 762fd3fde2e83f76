r"""Newton's method, written once: every Newton solve of jaxwalk goes through
[`newton_pass`][], one update and one stop rule for a batch of rows (the
switches' times are located by a bracketed iteration of their own,
`jaxwalk._sim._events.locate`).

Two drivers run it: [`newton`][] loops in the trace (a `jax.lax.while_loop`: the
walkers' reduced initial states, the section's depth root and the knee lock's
equilibrium, solved inside the programs that use them, every cell its own
root), and the step-map studies (refine, continuation, design) call a compiled
pass from the host, one pass at a time, so that they can report progress
between passes (a program with a host callback inside is not kept in JAX's
persistent compilation cache, and those programs take the longest to compile).

**The stop rule**, per row, at the iterate y with residual f = f(y), Jacobian J
and update dy = J^-1 f (r = |f|, the 2-norm):

- `NOT_FINITE` where y, f or dy has a non-finite entry; the update is applied,
  so the row ends non-finite (a host driver that wants the last finite iterate
  keeps the state from before the pass);
- else `CONVERGED` where r < `tol` and every |dy_i| < `step_tol` (1 + |y_i|)
  (`step_tol` = inf: the residual alone decides); the update is applied, so the
  result is y - dy;
- else `STALLED` where r < `stall` and r > r_prev / 2: the residual has stopped
  halving below the level where that means the map's own noise (`stall` = 0:
  never);
- else `MAX_STEPS` where `max_steps` updates have been made;
- else y - dy (clipped to [`lower`, `upper`] where given) and on.

A row that stops keeps its iterate, residual and aux from then on: the result's
`y` is the last iterate evaluated (with its update where `CONVERGED` or
`NOT_FINITE`), `aux` what the linearisation returned there.
"""

from __future__ import annotations

import enum
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp


class NewtonCode(enum.IntEnum):
    """How a row of [`newton_pass`][] ended (module doc); `RUNNING` until then."""

    CONVERGED = 0
    MAX_STEPS = 1
    STALLED = 2
    NOT_FINITE = 3
    RUNNING = 4


class Newton(eqx.Module):
    """The state of Newton's method on k rows (arrays with a leading axis k):
    `y (k, n)` the iterate, `residual (k,)` |f| at the last iterate evaluated
    (inf before the first), `previous (k,)` |f| at the one before, `best (k,)`
    the smallest |f| seen, `steps (k,)` the updates applied (a `CONVERGED` row's
    last one included: it evaluated `steps` times, any other row `steps` + 1),
    `code (k,)` a [`NewtonCode`][], `aux` the linearisation's aux at the last
    iterate evaluated (a pytree of arrays with leading axis k, or None)."""

    y: jax.Array
    residual: jax.Array
    previous: jax.Array
    best: jax.Array
    steps: jax.Array
    code: jax.Array
    aux: Any = None

    @property
    def running(self):
        return self.code == NewtonCode.RUNNING


def newton_start(y0, aux=None) -> Newton:
    """The state before the first pass from the rows `y0 (k, n)`; `aux`: zeros of
    the linearisation's aux for each row (leading axis k), where it has one (a
    fixed shape for a program that passes the state on)."""
    y0 = jnp.asarray(y0, dtype=float)
    k = y0.shape[0]
    inf = jnp.full((k,), jnp.inf, dtype=y0.dtype)
    return Newton(y=y0, residual=inf, previous=inf, best=inf,
                  steps=jnp.zeros((k,), jnp.int32),
                  code=jnp.full((k,), NewtonCode.RUNNING, jnp.int32), aux=aux)


def _update(f, jac):
    """J^-1 f for one row: a division for a 1 x 1 system, LU otherwise."""
    if f.shape[0] == 1 and jac.shape[1] == 1:
        return f / jac[:, 0]
    return jax.scipy.linalg.lu_solve(jax.scipy.linalg.lu_factor(jac), f)


def newton_pass(linearize, state: Newton, *, tol, max_steps, step_tol=jnp.inf,
                stall=0.0, lower=None, upper=None, with_aux=False) -> Newton:
    """One Newton pass on every running row of `state` (module doc: the update
    and the stop rule). `linearize(y (n,)) -> (f (m,), J (m, n), aux)` for one
    row, m = n (aux a pytree, or None); it is evaluated for every row (vmapped)
    and its results kept where the row runs. With `with_aux`, `linearize(y,
    aux)` also reads the row's aux from the state (a Jacobian kept from an
    earlier pass, for the chord method). `tol`, `step_tol`, `stall` (floats)
    and `max_steps` (an integer) may be traced; `lower`, `upper` (broadcast to
    y) bound the iterates."""
    y = state.y
    f, jac, aux = (jax.vmap(linearize)(y, state.aux) if with_aux
                   else jax.vmap(linearize)(y))
    dy = jax.vmap(_update)(f, jac)
    r = jnp.linalg.norm(f, axis=-1)
    finite = (jnp.all(jnp.isfinite(y), -1) & jnp.all(jnp.isfinite(f), -1)
              & jnp.all(jnp.isfinite(dy), -1))
    small = jnp.all(jnp.abs(dy) < step_tol * (1.0 + jnp.abs(y)), -1)
    converged = finite & (r < tol) & small
    stalled = finite & ~converged & (r < stall) & (r > 0.5 * state.residual)
    at_max = finite & ~converged & ~stalled & (state.steps >= max_steps)
    code = jnp.select([~finite, converged, stalled, at_max],
                      [NewtonCode.NOT_FINITE, NewtonCode.CONVERGED,
                       NewtonCode.STALLED, NewtonCode.MAX_STEPS],
                      NewtonCode.RUNNING).astype(jnp.int32)
    y_new = y - dy
    if lower is not None or upper is not None:
        y_new = jnp.clip(y_new, lower, upper)
    moves = ((code == NewtonCode.RUNNING) | (code == NewtonCode.CONVERGED)
             | (code == NewtonCode.NOT_FINITE))
    run = state.running

    def keep(new, old):
        sel = run.reshape(run.shape + (1,) * (new.ndim - 1))
        return jnp.where(sel, new, old)

    return Newton(
        y=keep(jnp.where(moves[:, None], y_new, y), y),
        residual=keep(r, state.residual),
        previous=keep(state.residual, state.previous),
        best=keep(jnp.minimum(state.best, jnp.where(finite, r, jnp.inf)), state.best),
        steps=keep(state.steps + moves, state.steps),
        code=keep(code, state.code),
        aux=None if aux is None else jax.tree.map(keep, aux, state.aux),
    )


def newton(linearize, y0, *, tol, max_steps, step_tol=jnp.inf, stall=0.0,
           lower=None, upper=None, aux=None) -> Newton:
    """Newton's method in the trace: [`newton_pass`][] in a `jax.lax.while_loop`
    from the rows `y0 (k, n)` until no row runs (at most `max_steps` + 1
    evaluations of `linearize`). Pure and batchable (vmap it over cells); forward-
    mode derivatives pass through (those of the last iterate). `aux`: zeros of the
    linearisation's aux per row, where it has one. Returns the final
    [`Newton`][]."""

    def body(state):
        return newton_pass(linearize, state, tol=tol, max_steps=max_steps,
                           step_tol=step_tol, stall=stall, lower=lower, upper=upper)

    return jax.lax.while_loop(lambda s: jnp.any(s.running), body,
                              newton_start(y0, aux))


def newton_jacobian(fun):
    """`linearize` for [`newton_pass`][] from a function `fun(y (n,)) -> f (n,)`: f
    and its Jacobian by forward-mode autodiff (one `jax.linearize`, its tangents
    vmapped over the unit vectors), no aux."""

    def linearize(y):
        fy, lin = jax.linearize(fun, y)
        if y.size == 1:  # one tangent: no vmap (its batched arithmetic rounds apart)
            return fy, lin(jnp.ones_like(y))[:, None], None
        jac = jax.vmap(lin, out_axes=-1)(jnp.eye(y.size, dtype=y.dtype))
        return fy, jac, None

    return linearize
