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
            x[i] = materialize(x[i])
    return jnp.stack(x)


# Unknowns from which `cholesky_solve` keeps each result of its back substitution
# (`materialize`): it pays on the kneed (8 unknowns) and flat-foot (6) walkers'
# rollouts and not on the compass walker's (4); the rollouts are the same bit for
# bit either way (benchmarks/README.md, "Design measurements").
BACK_SUBSTITUTION_KEPT_FROM = 6


def materialize(tree):
    """The scalars of `tree`, each computed once and kept.

    XLA's CPU fusion duplicates a producer into every fused consumer, so that a
    sine read by twenty expressions is evaluated twenty times per call (and the
    entries of a mass matrix once per use in the solve). Fusion does not cross an
    optimisation barrier: the scalars, stacked into one array that goes through
    `jax.lax.optimization_barrier`, are computed once, and their consumers read
    them. The values are unchanged (non-finite ones included, each in its cell).
    """
    leaves, treedef = jax.tree.flatten(tree)
    if not leaves:
        return tree
    flat = jax.lax.optimization_barrier(
        jnp.stack([jnp.asarray(x, dtype=float) for x in leaves]))
    return jax.tree.unflatten(treedef, [flat[i] for i in range(len(leaves))])


# The barrier, rather than products with an identity (exact for finite values),
# makes the vector fields faster on all three walkers (benchmarks/README.md,
# "Design measurements"). The evaluations give the same bits; XLA fuses the rest
# of a rollout step differently around them, so rollouts round differently from
# the identity version in the last bits.
