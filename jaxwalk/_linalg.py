"""Small dense solves written out element by element.

Batched `jnp.linalg.solve` on the CPU calls LAPACK once per matrix, which for
thousands of 4x4 to 12x12 systems costs far more than the arithmetic. Written as
scalar operations at trace time, the solve becomes a handful of fused vector
operations under `jax.vmap`. The mass matrix is symmetric positive definite, so a
Cholesky factorisation without pivoting is stable.
"""

import jax.numpy as jnp


def cholesky_solve(a, b):
    """Solve `a @ x = b` for a symmetric positive definite `a` of static size n.

    `a` may be an array or a list of lists of scalars, `b` an array or a list."""
    n = len(b)
    el = [[None] * n for _ in range(n)]
    for j in range(n):
        s = a[j][j]
        for k in range(j):
            s = s - el[j][k] * el[j][k]
        d = jnp.sqrt(s)
        el[j][j] = d
        for i in range(j + 1, n):
            s = a[i][j]
            for k in range(j):
                s = s - el[i][k] * el[j][k]
            el[i][j] = s / d
    z = [None] * n
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - el[i][k] * z[k]
        z[i] = s / el[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        s = z[i]
        for k in range(i + 1, n):
            s = s - el[k][i] * x[k]
        x[i] = s / el[i][i]
    return jnp.stack(x)
