"""What a walker provides: parameters, a model builder and a reduced initial state."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported where used: reading a config needs no JAX
    from .._physics._contact import ContactLaw, Ground


def solve_root(f, y0, *, tol: float = 1e-13, max_steps: int = 40):
    """The root of `f(y, None) = 0` near `y0` (a scalar or vector) by Newton's
    method (the Jacobian by forward-mode autodiff, the update by LU), for the
    reduced initial states: pure and batchable, so that every cell of a map solves
    its own start inside one program. It stops after the update that finds both
    that update below `tol` relative and absolute and `f` below `tol` where it was
    taken (optimistix's Cauchy termination), at a non-finite iterate or update,
    or after `max_steps` updates; a start where it does not converge keeps its
    last iterate (the rollout then decides the cell's outcome as for any other
    start). Hand-written (the same iterates as `optimistix.root_find` with
    `optimistix.Newton`) because it is traced for every map and this loop traces
    in a fraction of the time."""
    import jax
    import jax.numpy as jnp

    y0 = jnp.asarray(y0, dtype=float)

    def update(y):
        fy, lin = jax.linearize(lambda v: f(v, None), y)
        if y.ndim == 0:
            return fy, fy / lin(jnp.ones_like(y))
        jac = jax.vmap(lin, out_axes=-1)(jnp.eye(y.size, dtype=y.dtype))
        return fy, jax.scipy.linalg.lu_solve(jax.scipy.linalg.lu_factor(jac), fy)

    def cond(carry):
        _, k, stop = carry
        return (k < max_steps) & ~stop

    def body(carry):
        y, k, _ = carry
        fy, diff = update(y)
        small = (jnp.max(jnp.abs(diff) / (tol + tol * jnp.abs(y))) < 1) & (
            jnp.max(jnp.abs(fy)) / tol < 1
        )
        bad = ~jnp.all(jnp.isfinite(diff)) | ~jnp.all(jnp.isfinite(y))
        return y - diff, k + 1, small | bad

    return jax.lax.while_loop(cond, body, (y0, 0, jnp.asarray(False)))[0]


@dataclasses.dataclass(frozen=True)
class Param:
    """One configurable value: default (None = required), unit, doc and the check
    that it must pass (a predicate and its wording)."""

    default: object
    unit: str
    doc: str
    check: Callable | None = None
    allowed: str = ""
    kind: type = float


def positive():
    return dict(check=lambda v: v > 0, allowed="> 0")


def nonnegative():
    return dict(check=lambda v: v >= 0, allowed=">= 0")


@dataclasses.dataclass(frozen=True)
class Walker:
    """A walker kind.

    - `name`: the `walker.type` of its configs.
    - `params`: the `[params]` keys.
    - `initial`: the `[initial]` keys of the reduced initial state.
    - `build(p) -> Model`: pure function of the parameter dict `p` (all config
      sections flattened: `p["l"]`, `p["k_c"]`, `p["slope"]`, ...).
    - `initial_state(p, init) -> y0`: the full state from the reduced one.
    - `cross_checks(p) -> list[(key, value, message)]`: physical consistency checks.
    - `n_q`: number of generalised coordinates.
    - `prepare(p) -> p`: derived parameter values, applied before the checks.
    """

    name: str
    doc: str
    params: dict
    initial: dict
    build: Callable
    initial_state: Callable
    n_q: int
    cross_checks: Callable = lambda p: []  # walker-specific checks (the common
    # contact and ground checks are applied to every walker by the config loader)
    prepare: Callable = lambda p: p  # fills derived values (e.g. a Table III case)
    headline: tuple = ()  # parameters named in the titles of pictures
    angles: Callable = None  # q (T, n_q) -> {name: angles (T,)} for time histories
    strategies: dict = dataclasses.field(
        default_factory=lambda: {"ground_clearance": True}
    )  # the [strategies] keys this walker has, with their defaults

    def __post_init__(self):
        if self.angles is None:
            object.__setattr__(self, "angles", hip_angle)

    def state(self, p, init):
        """The full initial state: `init["q"]`, `init["qd"]` when given, else the
        walker's reduced state construction, compiled once per walker (and integer
        or text settings): its float parameters and reduced state are arguments,
        so a config with other values runs the same program instead of solving op
        by op."""
        import jax.numpy as jnp

        if init.get("q") is not None:
            return jnp.concatenate(
                [jnp.asarray(init["q"], float), jnp.asarray(init["qd"], float)]
            )
        return _reduced_state_program()(self.initial_state, _floats_traced(p),
                                        _floats_traced(init))


def _floats_traced(d: dict) -> dict:
    """`d` with its float values as float64 arrays (traced by `eqx.filter_jit`,
    which keeps Python numbers static)."""
    import jax.numpy as jnp

    return {k: jnp.asarray(v, dtype=float) if isinstance(v, float) else v
            for k, v in d.items()}


@functools.cache
def _reduced_state_program():
    """`(construct, p, init) -> construct(p, init)`, compiled (made on first use:
    importing a walker needs no JAX)."""
    import equinox as eqx

    return eqx.filter_jit(lambda construct, p, init: construct(p, init))


STRATEGY_KEYS = {
    "ground_clearance": Param(
        True, "-", "a foot's contact off from its foot-off to its foot-above event",
        kind=bool),
    "knee_lock": Param(
        "events", "-", "knee-locking torque: on at knee-stop contact in single support "
        "and off at that foot's foot-off (events), on throughout (always) or never",
        check=lambda v: v in ("events", "always", "never"),
        allowed="events | always | never", kind=str),
    "knee_unlock": Param(
        "foot_off", "-", "with knee_lock = events, when a locked knee frees: at its "
        "foot's foot-off (foot_off) or at the other foot's heel strike, so the "
        "trailing knee is free through the double support (heel_strike)",
        check=lambda v: v in ("foot_off", "heel_strike"), allowed="foot_off | heel_strike",
        kind=str),
    "ankle_actuation": Param(
        True, "-", "ankle torque from the ankle's largest compression to toe-off",
        kind=bool),
    "hip_actuation": Param(
        True, "-", "hip torque from the end of double support until the swing knee "
        "locks", kind=bool),
    "hip_angle": Param(
        "legs", "-", "the angle the hip law reads: between the two leg lines, hip to "
        "ankle (legs) or between the two thighs (thighs)",
        check=lambda v: v in ("legs", "thighs"), allowed="legs | thighs", kind=str),
}

# What a walker lacks when it has no such strategy (for the error message).
STRATEGY_NEEDS = {
    "ground_clearance": "ground-clearance switch",
    "knee_lock": "knees",
    "knee_unlock": "knees",
    "ankle_actuation": "ankle actuators",
    "hip_actuation": "hip actuators",
    "hip_angle": "hip actuators",
}


def strategy_choice(defaults: dict, given: dict | None) -> dict:
    """The walker's strategy defaults updated by `given` (keys already checked)."""
    out = dict(defaults)
    out.update(given or {})
    return out


def hip_angle(q):
    """The angle between the first two bodies on the hip (left minus right)."""
    return {"hip angle": q[:, 2] - q[:, 3]}


CONTACT_PARAMS = {
    "k_c": Param(None, "N m^-1.5", "Hunt-Crossley contact stiffness", **positive()),
    "c_c": Param(None, "N s m^-2.5", "Hunt-Crossley contact damping", **nonnegative()),
    "mu_s": Param(0.5, "-", "static friction coefficient", **nonnegative()),
    "mu_d": Param(0.4, "-", "dynamic friction coefficient (<= mu_s)", **nonnegative()),
    "v_s": Param(0.01, "m/s", "slip speed where mu_s is reached", **positive()),
    "v_d": Param(0.02, "m/s", "slip speed where mu_d is reached (> v_s)", **positive()),
    "smooth_depth": Param(
        1e-7, "m", "smoothing width of the contact onset (0 = exact law)", **nonnegative()
    ),
    "smooth_rate": Param(
        1e-6, "m/s", "smoothing width of the force clip at zero (0 = exact)",
        **nonnegative(),
    ),
}

GROUND_PARAMS = {
    "slope_deg": Param(0.0, "deg", "slope angle gamma (downhill is +x)",
                       check=lambda v: -45 < v < 45, allowed="in (-45, 45)"),
    "g": Param(9.81, "m/s^2", "gravitational acceleration", **positive()),
    "step_height": Param(0.0, "m", "height of the step block (> 0 up, < 0 down)",
                         check=lambda v: abs(v) < 1.0, allowed="|h| < 1 m"),
    "step_x0": Param(1e9, "m", "slope coordinate where the block starts"),
    "step_x1": Param(2e9, "m", "slope coordinate where the block ends (> step_x0)"),
    "edge_width": Param(1e-4, "m", "smoothing width of the block edges (0 = sharp)",
                        **nonnegative()),
}


def contact_law(p) -> ContactLaw:
    import jax.numpy as jnp

    from .._physics._contact import ContactLaw

    f = lambda k: jnp.asarray(p[k], dtype=float)  # noqa: E731
    return ContactLaw(
        k_c=f("k_c"), c_c=f("c_c"), mu_s=f("mu_s"), mu_d=f("mu_d"), v_s=f("v_s"),
        v_d=f("v_d"), smooth_depth=f("smooth_depth"), smooth_rate=f("smooth_rate"),
    )


def ground(p) -> Ground:
    import jax.numpy as jnp

    from .._physics._contact import Ground

    f = lambda k: jnp.asarray(p[k], dtype=float)  # noqa: E731
    return Ground(
        slope=jnp.deg2rad(f("slope_deg")), gravity=f("g"), step_height=f("step_height"),
        step_x0=f("step_x0"), step_x1=f("step_x1"), edge_width=f("edge_width"),
    )


def common_checks(p):
    out = []
    if p["mu_d"] > p["mu_s"]:
        out.append(("contact.mu_d", p["mu_d"], f"must be <= contact.mu_s = {p['mu_s']}"))
    if p["v_d"] <= p["v_s"]:
        out.append(("contact.v_d", p["v_d"], f"must be > contact.v_s = {p['v_s']}"))
    if p["step_x1"] <= p["step_x0"]:
        out.append(
            ("ground.step_x1", p["step_x1"], f"must be > ground.step_x0 = {p['step_x0']}")
        )
    return out
