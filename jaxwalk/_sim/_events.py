r"""Event functions, and the location of their crossings inside a step.

Every switch a strategy makes is triggered by a condition of the form
"$g(y) > 0$" for a smooth scalar $g$ of the state: an **event function**. The
walker's event functions are one flat vector (`Observation.g`), its conditions
the vector `Observation.cond = g > 0`:

| block | $g$ | condition |
|---|---|---|
| `force (nf,)` | $F^{2/3} - F_\mathrm{th}^{2/3}$, $F$ the foot's normal force, $F_\mathrm{th}$ `force_threshold` (N$^{2/3}$) | loaded ($F > F_\mathrm{th}$) |
| `clear (nf,)` | minus the foot's deepest penetration, less `off_height` (m) | clear of the ground (by `off_height`) |
| `ahead (nf,)` | foot x minus the largest x of the other feet (m) | swung past |
| one block per strategy with an `event_key` | the strategy's own (`Strategy.event_values`) | the strategy's |

(foot-above is "clear and ahead"; loaded is the force's condition, or with
`RolloutOptions.off_height` > 0 held from a foot-on until the force is at most
the threshold and the foot clear: [`held_loaded`][], where the clearance is
then located too). The force enters as $F^{2/3}$, which a
Hunt-Crossley force ($\propto \delta^{3/2}$) makes about linear in the depth and
so in time, where $F$ itself is flat at touchdown and Newton's method on it
crawls. With `RolloutOptions.locate_events` (the
default), after an accepted step from $t_0$ to $t_1$ the conditions that changed
over it and are located (the feet's forces, and a strategy's where it declares
them active, `Strategy.event_active`; the feet's clearance and lead make only
the foot-above event, a switch at zero force that needs no location) are
located: the earliest crossing, by the linear estimate from the step's ends, is
found on the solver's dense output $y(t)$ by a safeguarded Newton iteration on
$g_k(y(t))$ (a bracket kept, bisection where a Newton step leaves it or $g_k$
is flat; on a force function, which rests on a floor where the force is 0,
Newton's step on a power law fitted to the last two iterates: [`locate`][]),
and the
step is redone from $t_0$ to that time $t^*$: the state at the switch is then an
integration step's (the dense output is less accurate than the step, and
differently so from one cut to the next). At the end of the redone step that
condition takes its new value (its function is 0 there, to round-off) and the
strategies act; every other condition is read from the state, so an event that
comes later in the same step fires on a later step, in time order. Because the switch time
is a root of a smooth function, the state after it, and with it the step map, is
a smooth function of the start (to the step-size controller's decisions, which
jump at the level of the tolerance).

The root's derivatives are those of the implicit function: the iteration runs
without tangents and one last Newton step, $t^* = t_s - g_k(t_s) / \dot g_k(t_s)$,
carries them ($\mathrm{d}t^* = -\partial g_k / \dot g_k$ where $g_k(t_s) = 0$).

The location runs only in batches where some cell needs it (`unvmap_any`): a
step without a crossing in any cell of the batch costs nothing more.
"""

from __future__ import annotations

import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp

# Safeguarded Newton iterations on the dense output, at most: from the linear
# estimate a crossing of a smooth g inside one step is within 1e-9 of the step
# after one or two; the bracket, with bisection where a Newton step leaves it or
# g is flat (a foot's force before touchdown), keeps it inside the step, and
# 30 bisections alone reach 1e-9 of it. The iteration stops once an update is below
# LOCATE_TOL of the step; the last Newton step after it, which carries the
# derivatives, squares that error (round-off).
LOCATE_ITERATIONS = 40
LOCATE_TOL = 1e-9


def foot_event_values(force, depth, foot_x, force_threshold, off_height=0.0):
    """The feet's event functions `(3 nf,)`: the normal force's and the
    threshold's 2/3 powers' difference, minus the depth less `off_height`
    (the clearance a foot-off asks for; 0 by default), and the lead over the
    other feet (module doc), from per-foot
    `force (nf,)` (N), `depth (nf,)` (m) and `foot_x (nf,)` (m)."""
    nf = foot_x.shape[0]
    ahead = []
    for i in range(nf):
        others = [foot_x[j] for j in range(nf) if j != i]
        if not others:  # a single foot is always ahead
            ahead.append(jnp.asarray(jnp.inf, dtype=foot_x.dtype))
            continue
        m = others[0]
        for o in others[1:]:
            m = jnp.maximum(m, o)
        ahead.append(foot_x[i] - m)
    pos = force > 0
    c = jnp.cbrt(jnp.where(pos, force, 1.0))
    f23 = jnp.where(pos, c * c, 0.0)
    return jnp.concatenate([f23 - _threshold_23(force_threshold, force.dtype),
                            -depth - off_height, jnp.stack(ahead)])


def _threshold_23(force_threshold, dtype):
    r"""$F_\mathrm{th}^{2/3}$: the force functions' offset and their floor (the
    two computed alike, so that a force function with no force plus its floor
    is 0 bit for bit)."""
    thr = jnp.cbrt(jnp.asarray(force_threshold, dtype=dtype))
    return thr * thr


def event_floors(nf: int, force_threshold, n_events: int):
    r"""The floor each event function rests on where its condition is false
    `(n_events,)` ([`locate`][]'s `floor`): the feet's force functions
    ($F^{2/3} - F_\mathrm{th}^{2/3}$ is $-F_\mathrm{th}^{2/3}$ wherever the force
    is 0) $F_\mathrm{th}^{2/3}$ (N$^{2/3}$), the others (clearance, lead, the
    strategies' own) 0: no floor."""
    return jnp.concatenate([jnp.full((nf,), _threshold_23(force_threshold, float)),
                            jnp.zeros((n_events - nf,))])


def held_loaded(prev_loaded, cond, nf: int, off_height):
    """Which feet are loaded `(nf,)`, with the foot-off's clearance
    (`RolloutOptions.off_height` > 0): a foot loaded before stays loaded until
    its force is at most the threshold and it is clear by `off_height`; a foot
    not loaded before is loaded once its force exceeds the threshold. With
    `off_height` 0 the force's condition alone (`cond[:nf]`)."""
    force, clear = cond[:nf], cond[nf:2 * nf]
    return force | (prev_loaded & (off_height > 0) & ~clear)


def split_conditions(cond, nf: int, own_sizes: dict):
    """(loaded (nf,), above (nf,), own: {key: (k,)}) from the flat conditions
    `cond` (module doc's layout; `own_sizes` the strategies' block sizes, in
    order)."""
    loaded = cond[:nf]
    above = cond[nf:2 * nf] & cond[2 * nf:3 * nf]
    own, off = {}, 3 * nf
    for key, size in own_sizes.items():
        own[key] = cond[off:off + size]
        off += size
    return loaded, above, own


def _no_tangents(tree):
    return jax.tree.map(
        lambda x: jax.lax.stop_gradient(x) if eqx.is_inexact_array(x) else x, tree)


def locate(event_vector, model, t0, t1, interp, prev, obs1, active, min_step,
           floor=None):
    r"""The earliest crossing of an active event function in the step `[t0, t1]`.

    - `event_vector(model, y) -> g`: the flat event functions at a state;
    - `interp`: the step's dense output (`.evaluate(t)`);
    - `prev`, `obs1`: the observations at `t0` and `t1` (their `g`, `cond`);
    - `active`: which conditions are located (the others switch at step ends);
    - `min_step`: a crossing closer than this to `t0` is not cut there (the
      step's own end applies the switch), so that a condition sitting on its
      boundary at the start of a step cannot stall the rollout on empty steps;
    - `floor (ne,)`: for each function, the depth of the flat floor it rests on
      where its condition is false, or 0 where it has none (the feet's force
      functions: $F_\mathrm{th}^{2/3}$, their value $-F_\mathrm{th}^{2/3}$
      wherever the force is 0); default no floor anywhere.

    The iteration (module doc) is Newton's on a function without a floor. On
    one with a floor $\epsilon$ it models $\phi = g + \epsilon \ge 0$ as a
    power of the time to the moment it reaches the floor, $\phi \approx C\,|t -
    t_c|^p$, with $p$ from the last two iterates off the floor ($u = \phi /
    \phi'$ is linear in $t$ with slope $1/p$ there) and steps to the model's
    root $\phi = \epsilon$: a foot's force reaches the threshold inside the
    contact law's smoothed onset or damping clip, where $\phi$ goes as a power
    $p \ne 1$ of the time and Newton's steps overshoot onto the floor or creep
    (with $p = 1$ the step is Newton's). A step's end on the floor is no start
    (nothing is known there but the side): the iteration starts from the other
    end.

    Returns `(cut, t_star, k)`: whether the step is to be cut, the crossing time
    (t1 where not cut) and the index of the event located. Runs the iteration
    only where some cell of the batch has a crossing."""
    crossed = (prev.cond != obs1.cond) & active
    need = jnp.any(crossed)

    def find(_):
        g0, g1 = prev.g, obs1.g
        denom = g0 - g1
        ok = crossed & (denom != 0) & jnp.isfinite(denom)
        frac = jnp.clip(jnp.where(ok, g0 / jnp.where(ok, denom, 1.0), 1.0), 0.0, 1.0)
        k = jnp.argmin(jnp.where(crossed, frac, jnp.inf))
        pre = prev.cond[k]
        eps = (jnp.zeros((), g0.dtype) if floor is None
               else jax.lax.stop_gradient(jnp.asarray(floor, g0.dtype)[k]))
        floored = eps > 0

        def gk(t, model=model, interp=interp):
            return event_vector(model, interp.evaluate(t))[k]

        model_c, interp_c = _no_tangents((model, interp))

        t00, t11 = jax.lax.stop_gradient((t0, t1))
        tol = LOCATE_TOL * (t11 - t00) + 4e-16 * jnp.maximum(jnp.abs(t11), 1.0)

        def newton(carry):
            a, b, t, _, i, t_last, u_last, have_last = carry
            g, dg = jax.jvp(lambda tt: gk(tt, model_c, interp_c), (t,),
                            (jnp.ones_like(t),))
            at_pre = (g > 0) == pre
            a, b = jnp.where(at_pre, t, a), jnp.where(at_pre, b, t)
            phi = g + eps
            # off the floor with a slope: the model can step from here
            live = (dg != 0) & jnp.isfinite(dg) & (~floored | (phi > 0))
            u = phi / jnp.where(live, dg, 1.0)
            du = u - u_last
            p = jnp.where(floored & have_last & live & (du != 0),
                          (t - t_last) / jnp.where(du != 0, du, 1.0), 1.0)
            p = jnp.clip(jnp.where(jnp.isfinite(p), p, 1.0), 0.2, 5.0)
            t_c = t - p * u
            ratio = jnp.where(floored & live, eps / jnp.where(live & (phi > 0), phi, 1.0),
                              0.0)
            # with p = 1 (and always without a floor): t - g / g', Newton's step
            tn = t_c + (t - t_c) * ratio ** (1.0 / p)
            # a step within the tolerance is taken as it is, clipped to the
            # bracket (a < b): at the root it can fall on an end, or on t itself,
            # by round-off, where bisection would throw the converged iterate away
            # (and take up to 30 more iterations to come back)
            done = live & jnp.isfinite(tn) & (jnp.abs(tn - t) <= tol)
            ok = live & (tn > a) & (tn < b) & jnp.isfinite(tn)
            # where the step leaves the bracket, or g is flat (a foot's force
            # before touchdown): bisection (a secant between the ends creeps where
            # g is flat on one side)
            tn = jnp.where(done, jnp.clip(tn, a, b), jnp.where(ok, tn, 0.5 * (a + b)))
            t_last = jnp.where(live, t, t_last)
            u_last = jnp.where(live, u, u_last)
            return a, b, tn, jnp.abs(tn - t), i + 1, t_last, u_last, have_last | live

        def more(carry):
            # a cell without a crossing does not iterate (under vmap the loop
            # runs while any cell of the batch does)
            dt, i = carry[3], carry[4]
            return need & (dt > tol) & (i < LOCATE_ITERATIONS)

        # the iteration without tangents: its result's derivatives are the root's,
        # carried by the last step below; it starts from the linear estimate
        # between the step's ends, or from the end off the floor where the other
        # is on it
        on0 = floored & (g0[k] + eps <= 0) & (g1[k] + eps > 0)
        on1 = floored & (g1[k] + eps <= 0) & (g0[k] + eps > 0)
        start = jnp.where(on0, t11, jnp.where(
            on1, t00, t00 + jax.lax.stop_gradient(frac[k]) * (t11 - t00)))
        zero = jnp.zeros_like(t00)
        carry = (t00, t11, start, jnp.asarray(jnp.inf), jnp.asarray(0), zero, zero,
                 jnp.asarray(False))
        a, b, ts, *_ = jax.lax.while_loop(more, newton, carry)
        ts = jax.lax.stop_gradient(ts)
        g, dg = jax.jvp(gk, (ts,), (jnp.ones_like(ts),))
        # the last Newton step: its value where it stays in the bracket (it does
        # at a root of a smooth g, to round-off: a bracket collapsed onto ts can
        # leave it just outside; it cannot where the iteration stopped on a flat
        # g), its derivative (the implicit function's) in every case
        tn = ts - g / jnp.where(dg != 0, dg, 1.0)
        good = (dg != 0) & (tn >= a) & (tn <= b)
        t_star = jnp.clip(tn + jax.lax.stop_gradient(jnp.where(good, 0.0, ts - tn)),
                          t0, t1)
        cut = need & (t_star > t0 + min_step) & (t_star < t1)
        return cut, jnp.where(cut, t_star, t1), k.astype(jnp.int32)

    def skip(_):
        return jnp.asarray(False), t1, jnp.asarray(0, dtype=jnp.int32)

    # `find` masks the cells without a crossing itself (it runs for all of them)
    return jax.lax.cond(eqxi.unvmap_any(need), find, skip, None)
