"""Smooth stand-ins for the kinks of the contact laws.

Each function takes a width `w`. For `w > 0` it is a C-infinity approximation that
differs from the exact law by at most about `w` (times the function's slope); for
`w == 0` it is the exact law. The widths are traced, so one compiled program serves
both. Both branches are kept finite ("double where"), so a NaN never leaks from the
branch not taken, in values or gradients.
"""

import jax
import jax.numpy as jnp


def smooth_relu(x, w):
    r"""$\max(x, 0)$, or $w \log(1 + e^{x/w})$ for a width $w > 0$.

    The smooth form exceeds the exact one by at most $w \log 2$ (at $x = 0$) and
    by less than $w e^{-|x|/w}$ away from it.
    """
    pos = w > 0
    w_safe = jnp.where(pos, w, 1.0)
    soft = w_safe * jax.nn.softplus(x / w_safe)
    return jnp.where(pos, soft, jnp.maximum(x, 0.0))


def smooth_step01(x, w):
    r"""Heaviside step $H(x)$, or the logistic $\sigma(x / w)$ for $w > 0$."""
    pos = w > 0
    w_safe = jnp.where(pos, w, 1.0)
    soft = jax.nn.sigmoid(x / w_safe)
    return jnp.where(pos, soft, jnp.where(x > 0, 1.0, 0.0))
