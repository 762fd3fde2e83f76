r"""diffrax's explicit Runge-Kutta solvers with their stages unrolled.

diffrax evaluates the stages of a Runge-Kutta step in a loop (so that one traced
vector field serves every stage, and a first-same-as-last stage can be skipped per
step). For a walker the vector field is small and the loop's bookkeeping costs as
much as the physics: every stage reads and writes the whole stack of stage
derivatives, and on the CPU every stage is a round of separately dispatched
kernels. [`Unrolled`][] takes a diffrax solver and performs the same step with
the stages written out at trace time from the solver's own Butcher tableau, so
that XLA fuses each stage's combination into its vector field evaluation. The
result is the same method (tableau, error estimate, dense output by the solver's
own interpolation class, first-same-as-last reuse), checked against diffrax's
step in the tests.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import numpy as np


class Unrolled(eqx.Module):
    """A diffrax first-same-as-last explicit RK solver (`Dopri5`, `Tsit5`,
    `Bosh3`) with its stages unrolled. Implements the part of diffrax's solver
    interface that jaxwalk's rollouts use: `init`, `step`, `func`, `error_order`,
    `interpolation_cls`.

    The solver state is the vector field at the start of the step; a step with
    `made_jump` re-evaluates it (only when some cell of the batch needs it).
    """

    base: diffrax.AbstractERK

    def __check_init__(self):
        tab = self.base.tableau
        if not (isinstance(tab, diffrax.ButcherTableau) and tab.fsal):
            raise ValueError(f"{type(self.base).__name__}: only first-same-as-last "
                             "explicit tableaus can be unrolled")

    @property
    def interpolation_cls(self):
        return self.base.interpolation_cls

    def error_order(self, terms):
        return self.base.error_order(terms)

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def init(self, terms, t0, t1, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        tab = self.base.tableau
        f0 = solver_state
        if made_jump is not False:
            f0 = jax.lax.cond(
                eqxi.unvmap_any(made_jump),
                lambda: terms.vf(t0, y0, args),
                lambda: f0,
            )
        h = t1 - t0
        ks = [f0 * h]  # stage increments k_i = h f_i, as diffrax stores them
        f_i = f0
        y_i = y0
        for a_row, c in zip(tab.a_lower, tab.c):
            y_i = _combine(y0, np.asarray(a_row), ks)
            f_i = terms.vf(t0 + c * h, y_i, args)
            ks.append(f_i * h)
        # First same as last: the last stage is evaluated at (t1, y1), and its
        # vector field starts the next step.
        y_err = _combine(None, np.asarray(tab.b_error), ks)
        dense = dict(y0=y0, y1=y_i, k=jnp.stack(ks))
        return y_i, y_err, dense, f_i, diffrax.RESULTS.successful


def _combine(y0, coeffs, ks):
    """y0 + sum_j coeffs[j] k_j over the nonzero coefficients (y0 None: 0)."""
    acc = y0
    for a, k in zip(coeffs, ks):
        if a != 0:
            acc = a * k if acc is None else acc + a * k
    return acc
