"""Shared pieces of the tests: parameter dicts, the compass walker's coarser step
cap and a plain diffrax solve of the vector field with fixed gates."""

import diffrax
import equinox as eqx
import jax.numpy as jnp

import jaxwalk as jw
from jaxwalk.internal import CONTACT_PARAMS, GROUND_PARAMS
from jaxwalk.walkers import COMPASS as compass

# The study's largest step (1e-4 s) is what sets the compass walker's step count:
# its config's walk into the gait takes 39 118 steps at 1e-4 s and 13 293 at
# 3e-4 s, on the same gait to 2e-9 m/s (measured). The tests of a mechanism (maps,
# continuation, robustness brackets, multi-process runs, sweeps) set this larger
# cap; the physics oracles keep the config's.
COMPASS_COARSE = "integrate.dt_max=3e-4"


def compass_params(**kw):
    p = {k: v.default for k, v in {**compass.params, **CONTACT_PARAMS, **GROUND_PARAMS}.items()}
    p.update(k_c=9.392e5, c_c=1.6879e7, slope_deg=2.05)
    p.update(kw)
    return p


def gates(model, contact=1.0):
    st = model.structure
    return jw.Gates(
        contact=jnp.full(st.n_feet, float(contact)),
        actuator=jnp.zeros(len(st.actuator_pairs)),
    )


def solve(model, y0, g, ts, rtol=1e-11, atol=1e-11, dt=None):
    """Integrate with fixed gates and save at `ts`: Dopri8 with error control at
    `rtol`, `atol`, or Dopri5 at the fixed step `dt`. One compiled program per walker
    structure, solver and number of times: the parameters, state, gates, times,
    tolerances and step are its arguments."""
    adaptive = dt is None
    return _solve(model, jnp.asarray(y0, dtype=float), g, jnp.asarray(ts, dtype=float),
                  jnp.asarray(rtol, dtype=float), jnp.asarray(atol, dtype=float),
                  jnp.asarray(1e-4 if adaptive else dt, dtype=float), adaptive)


@eqx.filter_jit
def _solve(model, y0, g, ts, rtol, atol, dt0, adaptive: bool):
    term = diffrax.ODETerm(lambda t, y, a: jw.vector_field(model, y, a))
    if adaptive:
        solver, ctrl = diffrax.Dopri8(), diffrax.PIDController(rtol=rtol, atol=atol)
    else:
        solver, ctrl = diffrax.Dopri5(), diffrax.ConstantStepSize()
    return diffrax.diffeqsolve(
        term, solver, ts[0], ts[-1], dt0, y0, args=g, stepsize_controller=ctrl,
        saveat=diffrax.SaveAt(ts=ts), max_steps=2_000_000,
    ).ys


def check_image(path, size=None):
    """A valid picture (of `size` pixels, where given) that is not blank: the
    pixel standard deviation of a drawn figure is tens of grey levels; a blank
    (single-colour) image has 0."""
    import numpy as np
    from PIL import Image

    with Image.open(path) as im:
        assert size is None or im.size == size
        px = np.asarray(im.convert("L"), dtype=float)
    assert px.std() > 5.0
