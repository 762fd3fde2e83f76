r"""diffrax's explicit Runge-Kutta solvers with their stages written out
([`Unrolled`][]) or looped over ([`StageLoop`][]).

diffrax evaluates the stages of a Runge-Kutta step in a loop (so that one traced
vector field serves every stage, and a first-same-as-last stage can be skipped per
step), under a custom derivative rule that forward-mode autodiff cannot pass.
jaxwalk's rollouts need forward mode (the step maps' Jacobians), and their vector
field is small, so that how the stages are laid out decides what a step costs:

- [`Unrolled`][] writes the stages out at trace time from the solver's own
  Butcher tableau, so that XLA fuses each stage's combination into its vector
  field evaluation: the cheapest steps for large batches (the cell map's), at
  the price of one copy of the vector field per stage in the compiled program;
- [`StageLoop`][] evaluates the stages in a `lax.fori_loop` over one vector field
  evaluation: a program with one copy of it, which compiles in about half the
  time, and whose steps cost less at small batches, where each of a step's many
  small kernels costs its launch more than its arithmetic (the step maps', one
  candidate and its tangents at a time), and more at large ones.

Both perform the same method (tableau, error estimate, dense output by the
solver's own interpolation class, first-same-as-last reuse), checked against
diffrax's step in the tests. The loop sums each stage's combination in the
unrolled order, so the states agree bit for bit where XLA rounds the products
alike; the stages and the error estimate may round apart in their last bits
where it fuses them differently. `RolloutOptions.stages` chooses.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import numpy as np


class _FirstSameAsLast(eqx.Module):
    """What [`Unrolled`][] and [`StageLoop`][] share: the part of diffrax's solver
    interface that jaxwalk's rollouts use (`init`, `step`, `func`, `error_order`,
    `interpolation_cls`) for a first-same-as-last explicit tableau; the stages
    themselves are the subclass's `_stages`.

    The solver state is the vector field at the start of the step; a step with
    `made_jump` re-evaluates it (only when some cell of the batch needs it).
    """

    base: diffrax.AbstractERK

    def __check_init__(self):
        tab = self.base.tableau
        if not (isinstance(tab, diffrax.ButcherTableau) and tab.fsal):
            raise ValueError(f"{type(self.base).__name__}: only first-same-as-last "
                             "explicit tableaus can be unrolled or looped over")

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
        f0 = solver_state
        if made_jump is not False:
            f0 = jax.lax.cond(
                eqxi.unvmap_any(made_jump),
                lambda: terms.vf(t0, y0, args),
                lambda: f0,
            )
        h = t1 - t0
        # ks: the stage increments k_i = h f_i (ny,) each, as diffrax stores them.
        # First same as last: the last stage is evaluated at (t1, y1), and its
        # vector field starts the next step.
        y1, f1, ks = self._stages(terms, t0, h, y0, f0, args)
        y_err = _combine(None, np.asarray(self.base.tableau.b_error), ks)
        dense = dict(y0=y0, y1=y1, k=jnp.stack(ks))
        return y1, y_err, dense, f1, diffrax.RESULTS.successful

    def _stages(self, terms, t0, h, y0, f0, args):
        """(y1, f(t1, y1), [k_0, ..., k_last]) of the step of size `h` from
        `(t0, y0)`, whose vector field there is `f0`."""
        raise NotImplementedError


class Unrolled(_FirstSameAsLast):
    """A diffrax first-same-as-last explicit RK solver (`Dopri5`, `Tsit5`,
    `Bosh3`) with its stages written out: each stage's combination uses the
    tableau's nonzero coefficients only, fused by XLA into its vector field
    evaluation (see the module doc for when this is the cheaper layout)."""

    def _stages(self, terms, t0, h, y0, f0, args):
        tab = self.base.tableau
        ks = [f0 * h]
        f_i = f0
        y_i = y0
        for a_row, c in zip(tab.a_lower, tab.c):
            y_i = _combine(y0, np.asarray(a_row), ks)
            f_i = terms.vf(t0 + c * h, y_i, args)
            ks.append(f_i * h)
        return y_i, f_i, ks


class StageLoop(_FirstSameAsLast):
    """A diffrax first-same-as-last explicit RK solver (`Dopri5`, `Tsit5`,
    `Bosh3`) with its stages evaluated in a `lax.fori_loop` (forward-mode
    differentiable): stage i combines every row of the stage stack with row i of
    the tableau, in the unrolled order (the rows not yet computed are 0), then
    evaluates the one vector field of the loop's body (see the module doc for
    when this is the cheaper layout)."""

    def _stages(self, terms, t0, h, y0, f0, args):
        tab = self.base.tableau
        n = len(tab.c) + 1
        a = np.zeros((n, n))
        c = np.zeros(n)
        for i, (a_row, c_i) in enumerate(zip(tab.a_lower, tab.c), start=1):
            a[i, : len(a_row)] = a_row
            c[i] = c_i
        a, c = jnp.asarray(a), jnp.asarray(c)
        k0 = jnp.zeros((n, *jnp.shape(y0)), dtype=jnp.result_type(y0, f0))
        k0 = k0.at[0].set(f0 * h)

        def stage(i, carry):
            k, _, _ = carry
            # y0 + a_i0 k_0 + a_i1 k_1 + ..., summed in [`Unrolled`][]'s order:
            # the zero coefficients add exact zeros (to a finite stage), so that
            # both layouts form the same sums
            y_i = y0
            for j in range(n - 1):
                y_i = y_i + a[i, j] * k[j]
            f_i = terms.vf(t0 + c[i] * h, y_i, args)
            return k.at[i].set(f_i * h), y_i, f_i

        k, y1, f1 = jax.lax.fori_loop(1, n, stage, (k0, y0, f0))
        return y1, f1, [k[i] for i in range(n)]


def _combine(y0, coeffs, ks):
    """y0 + sum_j coeffs[j] k_j over the nonzero coefficients (y0 None: 0)."""
    acc = y0
    for a, k in zip(coeffs, ks):
        if a != 0:
            acc = a * k if acc is None else acc + a * k
    return acc
