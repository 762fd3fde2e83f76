r"""Force laws of foot-ground contact: Hunt-Crossley normal force and regularised
Coulomb friction, and the ground (slope plane plus an optional step block).

References: K. H. Hunt and F. R. E. Crossley, "Coefficient of restitution
interpreted as damping in vibroimpact", J. Appl. Mech. 42 (1975); the friction curve
and its use for walkers follow Q. He and G. Ren, "A multibody dynamics approach to
limit cycle walking", Robotica 37 (2019).
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._smooth import smooth_relu, smooth_step01

HC_EXPONENT = 1.5


class ContactLaw(eqx.Module):
    """Parameters of the contact force laws (all traced).

    **Fields:**

    - `k_c`: Hunt-Crossley stiffness, N m^-1.5.
    - `c_c`: Hunt-Crossley damping, N s m^-2.5.
    - `mu_s`, `mu_d`: static and dynamic friction coefficients (`mu_d <= mu_s`).
    - `v_s`, `v_d`: slip speeds (m/s) at which `mu_s` and `mu_d` are reached
      (`0 < v_s < v_d`).
    - `smooth_depth`: smoothing width of the onset of penetration, m (0 = exact law).
    - `smooth_rate`: smoothing width, in m/s, of the clip of the normal force at zero
      (0 = exact law).
    """

    k_c: Float[Array, ""]
    c_c: Float[Array, ""]
    mu_s: Float[Array, ""]
    mu_d: Float[Array, ""]
    v_s: Float[Array, ""]
    v_d: Float[Array, ""]
    smooth_depth: Float[Array, ""]
    smooth_rate: Float[Array, ""]


class Ground(eqx.Module):
    """The ground: the slope plane `y = 0` of the slope frame plus a block.

    The block raises (`step_height > 0`) or lowers (`< 0`) the ground by
    `step_height` for `step_x0 <= x <= step_x1`; its edges are smoothed over
    `edge_width` metres (0 = sharp).
    """

    slope: Float[Array, ""]
    gravity: Float[Array, ""]
    step_height: Float[Array, ""]
    step_x0: Float[Array, ""]
    step_x1: Float[Array, ""]
    edge_width: Float[Array, ""]

    def height(self, x):
        """Ground height (m) above the slope plane at slope coordinate `x`."""
        inside = smooth_step01(x - self.step_x0, self.edge_width) * smooth_step01(
            self.step_x1 - x, self.edge_width
        )
        return self.step_height * inside

    def gravity_vector(self):
        """Gravity acceleration in the slope frame: g (sin gamma, -cos gamma)."""
        return self.gravity * jnp.stack([jnp.sin(self.slope), -jnp.cos(self.slope)])


def smoothstep(x, x0, y0, x1, y1):
    r"""The cubic step of the friction curve,
    $y_0 + (y_1 - y_0) D^2 (3 - 2D)$ with $D = \mathrm{clip}((x - x_0)/(x_1 - x_0), 0, 1)$.
    """
    d = jnp.clip((x - x0) / (x1 - x0), 0.0, 1.0)
    return y0 + (y1 - y0) * d * d * (3.0 - 2.0 * d)


def friction_coefficient(v, law: ContactLaw):
    r"""Regularised Coulomb coefficient $\mu(v)$ for slip velocity $v$ (signed).

    Odd and continuous: $\mu(0) = 0$, $\mu(\pm v_s) = \pm\mu_s$, $\mu = \pm\mu_d$ for
    $|v| \ge v_d$, a cubic step in between. The friction force is
    $F_t = -\mu(v_t) F_n$.
    """
    inner = smoothstep(v, -law.v_s, -law.mu_s, law.v_s, law.mu_s)
    outer = jnp.sign(v) * smoothstep(jnp.abs(v), law.v_s, law.mu_s, law.v_d, law.mu_d)
    return jnp.where(jnp.abs(v) < law.v_s, inner, outer)


def normal_force(delta, delta_dot, law: ContactLaw):
    r"""Hunt-Crossley normal force
    $F_n = \max(k_c \delta^n + c_c \delta^n \dot\delta, 0)$, $n = 1.5$,
    zero for $\delta \le 0$.

    With smoothing, $\max(\delta, 0)$ is replaced by a C1 smooth ramp of width
    `smooth_depth` and the clip by one of width `smooth_rate` on
    $k_c/c_c + \dot\delta$ (in m/s); see `jaxwalk._physics._smooth`.
    """
    return hunt_crossley(delta, delta_dot, law.k_c, law.c_c, law.smooth_depth,
                         law.smooth_rate)


def safe_sqrt(d):
    """sqrt(d) for d >= 0 whose derivative is finite (zero) at d = 0, so that
    forward-mode derivatives through a contact that is not touching stay finite."""
    pos = d > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, d, 1.0)), 0.0)


def hunt_crossley(delta, delta_dot, k, c, smooth_depth, smooth_rate):
    """The Hunt-Crossley force of [`normal_force`][] for stiffness `k` and damping
    `c` (also used by the joint stops, which have their own k and c)."""
    d = smooth_relu(delta, smooth_depth)
    dn = d * safe_sqrt(d)  # d ** 1.5, without a pow
    # max(k + c*dd, 0) = c * max(k/c + dd, 0) for c > 0; exact max when c == 0.
    has_c = c > 0
    c_safe = jnp.where(has_c, c, 1.0)
    clipped = c_safe * smooth_relu(k / c_safe + delta_dot, smooth_rate)
    factor = jnp.where(has_c, clipped, jnp.maximum(k, 0.0))
    return dn * factor


def elastic_energy(delta, k):
    r"""$\int_0^\delta k s^n ds = k \delta^{n+1}/(n+1)$ for $\delta > 0$."""
    d = jnp.maximum(delta, 0.0)
    return k * d ** (HC_EXPONENT + 1.0) / (HC_EXPONENT + 1.0)


def contact_elastic_energy(delta, law: ContactLaw):
    r"""Potential of the elastic part, $\int_0^\delta k_c s^n ds = k_c \delta^{n+1}/(n+1)$."""
    return elastic_energy(delta, law.k_c)
