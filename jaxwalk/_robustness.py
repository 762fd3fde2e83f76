r"""Robustness: the largest step-up and the deepest step-down a periodic gait
survives (spec section 8), by a bisection batched over many heights at once.

The gait is walked into from the config's initial state. From its last Poincare
section (a foot has just landed, at slope coordinate x_f) the ground gets a block
from x_f + L/2 to far ahead, L the step length: the foot that just landed stays on
the old level and the next foot to land lands on the block, of height h (> 0 up,
< 0 down). The gait survives h when the walker then completes `steps_after` more
steps without falling, timing out or diverging.

Each round rolls out `per_round` heights evenly spaced over the current bracket in
one batched program (the height is a traced parameter) and keeps the first
interval where survival turns into failure; rounds go on until the bracket is
narrower than `resolution`. The result is the lower end of the final bracket (a
height that survived) and the bracket itself. Survival need not be monotonic in
h; the search reports the first failure counted from h = 0.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._batch import batched_rollout
from ._config import ConfigError
from ._dynamics import Gates, contact_state
from ._report import gait_section
from ._strategies import DSLF, DSRF, PERIODIC, WALKING


def _gait_start(cfg):
    """(section state, phase, lead foot, step length, step period) of the gait."""
    y_s, lead, length, period = gait_section(cfg, "robustness needs one")
    return y_s, DSRF if lead == 1 else DSLF, lead, length, period


def robustness(cfg, *, resolution: float = 1e-3, per_round: int = 16,
               steps_after: int = 6, max_fraction: float = 0.3, progress=None,
               section=None) -> dict:
    """Largest step-up and deepest step-down (m) the config's gait survives:
    the gait its initial state walks into, or the one whose left footfall is
    `section` (a state on the start of DSLF, its step length and period).

    **Returns** a dict: `step_up`, `step_down` (negative), `leg_length`,
    `resolution`, `step_up_fraction`, `step_down_fraction` (of the leg length),
    `brackets` (the final [survived, failed] heights; a failed end of None means
    every height up to `max_fraction` leg lengths survived), `steps_after`."""
    if not resolution > 0:
        raise ConfigError(f"resolution = {resolution}: must be > 0")
    if per_round < 3:
        raise ConfigError(f"per_round = {per_round}: must be >= 3")
    if section is None:
        y_s, phase0, lead, length, period = _gait_start(cfg)
    else:
        y_s, length, period = section
        y_s, phase0, lead = np.asarray(y_s, float), DSLF, 0
    model = cfg.model()
    st = model.structure
    n = st.n_q
    gates = Gates(contact=jnp.ones(st.n_feet), actuator=jnp.zeros(len(st.actuator_pairs)))
    info = contact_state(model, jnp.asarray(y_s[:n]), jnp.asarray(y_s[n:]), gates)
    feet = np.asarray(st.contact_feet)
    x_f = float(np.mean(np.asarray(info.x)[feet == lead]))
    leg = float(model.ref_length)
    opts = dataclasses.replace(cfg.options, stop_when_periodic=False, max_steps=steps_after,
                               t_max=(steps_after + 2) * period, n_save=0)
    params = {k: v for k, v in cfg.params.items() if isinstance(v, int | float)
              and not isinstance(v, bool)}
    params.update(step_x0=x_f + 0.5 * length, step_x1=x_f + 1e3)

    def survives(heights):
        p = {k: jnp.full(len(heights), float(v)) for k, v in params.items()}
        p["step_height"] = jnp.asarray(heights, dtype=float)
        models = jax.vmap(cfg.walker.build)(p)
        ys = np.tile(y_s, (len(heights), 1))
        r = batched_rollout(models, ys, opts, model_batched=True, phase0=phase0)
        # still walking after the steps (finalize calls it periodic if it is)
        oc = np.asarray(r.outcome)
        return np.isin(oc, (WALKING, PERIODIC)) & (np.asarray(r.n_steps) >= steps_after)

    out = {}
    for name, sign in (("step_up", 1.0), ("step_down", -1.0)):
        lo, hi = 0.0, sign * max_fraction * leg
        failed_end = None
        while True:
            hs = np.linspace(lo, hi, per_round)
            ok = survives(hs)
            if not ok[0]:
                if lo == 0.0:
                    raise ConfigError(f"{cfg.path}: the gait does not survive flat ground "
                                      f"for {steps_after} steps from its section")
                raise RuntimeError("bracket lost its surviving end")  # not expected
            bad = np.flatnonzero(~ok)
            if len(bad) == 0:
                lo = hs[-1]
                break
            k = int(bad[0])
            lo, hi = float(hs[k - 1]), float(hs[k])
            failed_end = hi
            if progress:
                progress(f"{name}: survives {lo:+.4f} m, fails {hi:+.4f} m")
            if abs(hi - lo) < resolution:
                break
        out[name] = float(lo)
        out.setdefault("brackets", {})[name] = [float(lo), failed_end]
    return {
        "step_up": out["step_up"], "step_down": out["step_down"], "leg_length": leg,
        "resolution": resolution, "step_up_fraction": out["step_up"] / leg,
        "step_down_fraction": out["step_down"] / leg, "brackets": out["brackets"],
        "steps_after": steps_after,
    }
