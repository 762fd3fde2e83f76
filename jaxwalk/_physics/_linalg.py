"""Small dense solves written out element by element.

Batched `jnp.linalg.solve` on the CPU calls LAPACK once per matrix, which for
thousands of 4x4 to 12x12 systems costs far more than the arithmetic. Written as
scalar operations at trace time, the solve becomes a handful of fused vector
operations under `jax.vmap`. The mass matrix is symmetric positive definite, so a
Cholesky factorisation without pivoting is stable.
"""

import jax
import jax.numpy as jnp


def cholesky_solve(a, b):
    """Solve `a @ x = b` for a symmetric positive definite `a` of static size n.

    `a` may be an array or a list of lists of scalars (only its lower triangle,
    `a[i][j]` for j <= i, is read), `b` an array or a list.

    From `BACK_SUBSTITUTION_KEPT_FROM` unknowns on, each unknown of the back
    substitution is computed once and kept ([`materialize`][]): left to XLA, the
    back substitution and the stacking of its results become one fusion that
    evaluates every result's whole chain again, element by element."""
    n = len(b)
    el = [[None] * n for _ in range(n)]
    inv = [None] * n  # 1 / L[j][j]: one division per row, multiplications elsewhere
    for j in range(n):
        s = a[j][j]
        for k in range(j):
            s = s - el[j][k] * el[j][k]
        inv[j] = 1.0 / jnp.sqrt(s)
        for i in range(j + 1, n):
            s = a[i][j]
            for k in range(j):
                s = s - el[i][k] * el[j][k]
            el[i][j] = s * inv[j]
    z = [None] * n
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - el[i][k] * z[k]
        z[i] = s * inv[i]
    x = [None] * n
    for i in reversed(range(n)):
        s = z[i]
        for k in range(i + 1, n):
            s = s - el[k][i] * x[k]
        x[i] = s * inv[i]
        if n >= BACK_SUBSTITUTION_KEPT_FROM:
            x[i] = materialize(x[i], group=2)
    return jnp.stack(x)


# Unknowns from which `cholesky_solve` keeps each result of its back substitution.
# Measured on the cell maps' rollout program (256 cells, one device, the variants
# compiled side by side in one process and timed in turn): the kneed walker's
# (8 unknowns) chunk 0.72x to 0.90x the time in five runs, the flat-foot
# walker's (6) 0.96x and 0.97x, the compass walker's (4) 1.12x, hence not kept
# there. Bit for bit the same rollouts.
BACK_SUBSTITUTION_KEPT_FROM = 6


def materialize(tree, group=None):
    """The scalars of `tree`, each computed once and kept.

    XLA's CPU fusion duplicates a producer into every fused consumer, so that a
    sine read by twenty expressions is evaluated twenty times per call (and the
    entries of a mass matrix once per use in the solve). A product with an
    identity matrix is not fused into its consumers, so its inputs are computed
    once. The product is exact: every output is one input times 1 plus zeros
    (non-finite values stay within the cell they belong to). The scalars go
    through it `GROUP` at a time, a product with a `GROUP`-square identity per
    group: n * GROUP multiply-adds per cell instead of the n^2 of one n-square
    identity (`group`: another group size; 2 is the smallest that XLA keeps, a
    product with a 1-square identity being folded away).
    """
    leaves, treedef = jax.tree.flatten(tree)
    n = len(leaves)
    if n == 0:
        return tree
    flat = [jnp.asarray(x, dtype=float) for x in leaves]
    group = group or GROUP
    flat = jnp.stack(flat + [jnp.zeros_like(flat[0])] * (-n % group)).reshape(-1, group)
    out = jnp.einsum("kj,ij->ki", flat, jnp.eye(group, dtype=flat.dtype)).reshape(-1)
    return jax.tree.unflatten(treedef, [out[i] for i in range(n)])


# Scalars per identity product in `materialize`. Measured on the vector fields
# alone at 256 cells (one device, the variants compiled side by side in one process
# and timed in turn): with groups of 8 and the mass matrix's lower triangle only,
# the flat-foot walker's evaluation took 385 ns against 535 ns with one identity
# over its 42 scalars, the kneed walker's 873 against 1348 ns (72 scalars), the
# compass walker's 150 against 171 ns; groups of 4 and 16 measured within 3 % of
# 8. Bit for bit the same results (every bundled walker's rollouts compared).
GROUP = 8
