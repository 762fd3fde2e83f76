"""Smooth stand-ins for the kinks of the contact laws.

Each function takes a width `w`. For `w > 0` it is a continuously differentiable
piecewise polynomial that equals the exact law outside a band of width `w` around
the kink; for `w == 0` it is the exact law. Polynomials, not exponentials: they cost
a few multiply-adds per contact and step, and they leave the law untouched away
from the kink. The widths are traced, so one compiled program serves both. Both
branches are kept finite ("double where"), so a NaN never leaks from the branch not
taken, in values or gradients.
"""

import jax.numpy as jnp


def smooth_relu(x, w):
    r"""$\max(x, 0)$; for $w > 0$, $(x + w/2)^2 / (2w)$ on $|x| < w/2$.

    C1, exact for $|x| \ge w/2$, at most $w/8$ above $\max(x, 0)$ (at $x = 0$).
    """
    pos = w > 0
    w_safe = jnp.where(pos, w, 1.0)
    h = 0.5 * w_safe
    xc = jnp.clip(x, -h, h)
    band = (xc + h) ** 2 / (2.0 * w_safe)
    soft = jnp.where(x >= h, x, jnp.where(x <= -h, 0.0, band))
    return jnp.where(pos, soft, jnp.maximum(x, 0.0))


def smooth_step01(x, w):
    r"""Heaviside step $H(x)$; for $w > 0$ the cubic $D^2(3 - 2D)$,
    $D = \mathrm{clip}(x/w + 1/2, 0, 1)$ (C1, exact for $|x| \ge w/2$)."""
    pos = w > 0
    w_safe = jnp.where(pos, w, 1.0)
    d = jnp.clip(x / w_safe + 0.5, 0.0, 1.0)
    soft = d * d * (3.0 - 2.0 * d)
    return jnp.where(pos, soft, jnp.where(x > 0, 1.0, 0.0))
