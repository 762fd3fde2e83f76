"""Shared pieces of the tests: parameter dicts and a plain diffrax solve of the
vector field with fixed gates."""

import diffrax
import jax
import jax.numpy as jnp

import jaxwalk as jw
from jaxwalk.internal import CONTACT_PARAMS, GROUND_PARAMS
from jaxwalk.walkers import COMPASS as compass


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
    """Integrate with fixed gates and save at `ts`."""
    term = diffrax.ODETerm(lambda t, y, a: jw.vector_field(model, y, a))
    if dt is None:
        solver, ctrl, dt0 = diffrax.Dopri8(), diffrax.PIDController(rtol=rtol, atol=atol), 1e-4
    else:
        solver, ctrl, dt0 = diffrax.Dopri5(), diffrax.ConstantStepSize(), dt
    sol = jax.jit(
        lambda y: diffrax.diffeqsolve(
            term, solver, float(ts[0]), float(ts[-1]), dt0, y, args=g,
            stepsize_controller=ctrl, saveat=diffrax.SaveAt(ts=jnp.asarray(ts)),
            max_steps=2_000_000,
        ).ys
    )
    return sol(y0)
