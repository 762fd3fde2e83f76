"""What a walker provides: parameters, a model builder and a reduced initial state."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import TYPE_CHECKING

from .._sim._options import KNEE_UNLOCK

if TYPE_CHECKING:  # imported where used: reading a config needs no JAX
    from .._physics._contact import ContactLaw, Ground


def solve_root(f, y0, *, tol: float = 1e-13, max_steps: int = 40, lower=None,
               upper=None):
    """The root of `f(y, None) = 0` near `y0` (a scalar or vector) by Newton's
    method ([`newton`][jaxwalk._physics._newton.newton]: the Jacobian by
    forward-mode autodiff, the update by LU), for the reduced initial states:
    pure and batchable, so that every cell of a map solves its own start inside
    one program. It stops after the update that is below `tol` relative and
    absolute where `f` is below `tol`, or after `max_steps` updates; `lower`,
    `upper` (broadcast to `y0`) bound the iterates. A start where it does not
    converge keeps its last iterate, one where an iterate or update is not
    finite is not finite (the rollout then decides the cell's outcome as for any
    other start)."""
    import jax.numpy as jnp

    from .._physics._newton import newton, newton_jacobian

    y0 = jnp.asarray(y0, dtype=float)

    def flat(b):
        return None if b is None else jnp.broadcast_to(b, y0.shape).reshape(1, -1)

    root = newton(newton_jacobian(lambda v: f(v.reshape(y0.shape), None).reshape(-1)),
                  y0.reshape(1, -1), tol=tol, max_steps=max_steps, step_tol=tol,
                  lower=flat(lower), upper=flat(upper))
    return root.y[0].reshape(y0.shape)


@dataclasses.dataclass(frozen=True)
class Param:
    """One configurable value of a walker (a `[params]` or `[initial]` key).

    - `default`: its value when the config does not give it; None: the config
      must give it (a `list` value, `initial.q` / `initial.qd`, may be left out).
    - `unit`: its unit as the key tables print it (`"m"`, `"rad/s"`, `"-"` for a
      pure number or a choice).
    - `doc`: what it is, in a few words (shown by `jaxwalk keys`).
    - `check`, `allowed`: a predicate the value must pass and its wording in the
      error (`allowed="> 0"`); [`positive`][jaxwalk.positive] and
      [`nonnegative`][jaxwalk.nonnegative] give the common pairs.
    - `kind`: `float` (traced: a new value compiles nothing), `int`, `bool`,
      `str` (static: each value is its own program) or `list`.
    """

    default: object
    unit: str
    doc: str
    check: Callable | None = None
    allowed: str = ""
    kind: type = float


def positive():
    """`Param` keywords for a value that must be > 0: `Param(1.0, "m", "...",
    **positive())`."""
    return dict(check=lambda v: v > 0, allowed="> 0")


def nonnegative():
    """`Param` keywords for a value that must be >= 0."""
    return dict(check=lambda v: v >= 0, allowed=">= 0")


PARAM_KINDS = (float, int, bool, str, list)


@dataclasses.dataclass(frozen=True, eq=False)
class Walker:
    """A walker kind: what a config's `[walker] type` names.

    - `name`: the walker's name (in titles, logs and results; a walker of your
      own may not take the name of a walker jaxwalk ships).
    - `doc`: a description (the first line is its summary).
    - `params`: the `[params]` keys, `{name: Param}`.
    - `initial`: the `[initial]` keys of the reduced initial state,
      `{name: Param}`; the float ones are the cell map's possible axes. Give
      `q` and `qd` (`kind=list`, default None) to let a config set the full
      state.
    - `build(p, strategies) -> Model`: a pure function of the parameter dict `p`
      (every model section flattened: `p["l"]`, `p["k_c"]`, `p["slope_deg"]`,
      ...; float values may be traced arrays, so use `jax.numpy`) and the chosen
      `[strategies]` (`{key: value}`, the keys of `strategies` below). Build the
      [`Model`][jaxwalk.Model] with a [`ModelBuilder`][jaxwalk.ModelBuilder],
      with the contact law and ground of the config
      ([`contact_law`][jaxwalk.contact_law]`(p)`, [`ground`][jaxwalk.ground]`(p)`)
      and the event strategies ([`default_strategies`][jaxwalk.default_strategies]
      for a passive walker).
    - `initial_state(p, init) -> y0`: the full state `(q, qd)`, shape `(2 n_q,)`,
      from the reduced one (`init`: the `[initial]` values); pure JAX (it is
      traced for every cell of a map), [`solve_root`][jaxwalk.solve_root] for
      the roots it needs. The rollout starts at a footfall of the left foot
      (phase DSLF), both feet on the ground.
    - `n_q`: the number of generalised coordinates (2 for the hip's position,
      one angle per body).
    - `cross_checks(p) -> list[(key, value, message)]`: consistency checks of
      the values (`("params.rho", 0.5, "must be < params.l = 0.41")`).
    - `prepare(p) -> p`: derived parameter values, applied before the checks.
    - `headline`: parameters named in the titles of pictures.
    - `angles(q) -> {name: (T,)}`: the angles of the time-history picture from
      `q (T, n_q)` (default: the angle between the first two bodies).
    - `strategies`: the `[strategies]` keys this walker has
      ([`STRATEGY_KEYS`][jaxwalk.STRATEGY_KEYS]) with its defaults.

    A malformed walker raises a ValueError (one line) when it is made.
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
        problem = _walker_problem(self)
        if problem:
            name = self.name if isinstance(self.name, str) else repr(self.name)
            raise ValueError(f"walker {name}: {problem}")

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


def _param_problem(section: str, key, p) -> str:
    """What is wrong with one `Param` of a walker ("" if nothing)."""
    if not isinstance(key, str) or not key.isidentifier():
        return f"{section} key {key!r}: must be a name (letters, digits, _)"
    if not isinstance(p, Param):
        return f"{section}.{key} is a {type(p).__name__}, not a jaxwalk.Param"
    if not isinstance(p.unit, str) or not p.unit:
        return f'{section}.{key}: no unit (give one, "-" for a pure number)'
    if not isinstance(p.doc, str) or not p.doc:
        return f"{section}.{key}: no doc (what the value is, in a few words)"
    if p.kind not in PARAM_KINDS:
        return (f"{section}.{key}: kind {p.kind!r} is not one of "
                "float, int, bool, str, list")
    if p.default is None:
        return ""
    ok = (isinstance(p.default, (int, float)) and not isinstance(p.default, bool)
          if p.kind is float else isinstance(p.default, p.kind)
          and (p.kind is bool or not isinstance(p.default, bool)))
    if not ok:
        return (f"{section}.{key}: default {p.default!r} is not a "
                f"{p.kind.__name__}")
    if p.check is not None and not p.check(p.default):
        return f"{section}.{key}: default {p.default!r} fails its own check ({p.allowed})"
    return ""


def _walker_problem(w: Walker) -> str:
    """What is wrong with a walker's description ("" if nothing): checked when it
    is made, so that a walker of the user's own fails where it is written."""
    if not isinstance(w.name, str) or not w.name.strip():
        return "name must be a non-empty string"
    for section, spec in (("params", w.params), ("initial", w.initial)):
        if not isinstance(spec, dict):
            return f"{section} must be a dict of jaxwalk.Param"
        for key, p in spec.items():
            problem = _param_problem(section, key, p)
            if problem:
                return problem
    common = {*CONTACT_PARAMS, *GROUND_PARAMS}
    clash = sorted((set(w.params) & common) | (set(w.initial) & common)
                   | (set(w.params) & set(w.initial)))
    if clash:
        return (f"{', '.join(clash)}: a key of two sections (every model section "
                "is one parameter dict; [contact] and [ground] keys are jaxwalk's)")
    for field in ("build", "initial_state", "cross_checks", "prepare", "angles"):
        if not callable(getattr(w, field)):
            return f"{field} must be a function"
    if not isinstance(w.n_q, int) or isinstance(w.n_q, bool) or w.n_q < 3:
        return f"n_q = {w.n_q!r}: must be an integer >= 3 (the hip's x, y, an angle a body)"
    if not isinstance(w.strategies, dict):
        return "strategies must be a dict {key: default}"
    for key, default in w.strategies.items():
        if key not in STRATEGY_KEYS:
            return (f"strategies key {key!r}: unknown; allowed: "
                    f"{', '.join(STRATEGY_KEYS)}")
        problem = _param_problem("strategies", key, dataclasses.replace(
            STRATEGY_KEYS[key], default=default))
        if problem:
            return problem
    if not isinstance(w.headline, tuple) or any(
            h not in w.params and h not in common for h in w.headline):
        return "headline must be a tuple of parameter names"
    return ""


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
        "foot's foot-off (foot_off), at the other foot's heel strike, so the "
        "trailing knee is free through the double support (heel_strike), or at its "
        "foot-off but not before the other foot's heel strike has stopped "
        "compressing it (impact_end: held through the impact), or at its foot-off "
        "or after it, once the knee's rate is below params.knee_quiet_rate (quiet)",
        check=lambda v: v in KNEE_UNLOCK, allowed=" | ".join(KNEE_UNLOCK), kind=str),
    "ankle_actuation": Param(
        True, "-", "ankle torque from the ankle's largest compression to toe-off "
        "(false: none; a toggle runs the same program)", kind=bool),
    "hip_actuation": Param(
        True, "-", "hip torque from the end of double support until the swing knee "
        "locks (false: none; a toggle runs the same program)", kind=bool),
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
    """`{"hip angle": q[:, 2] - q[:, 3]}`: the angle between the first two bodies
    (left minus right) over `q (T, n_q)`, a walker's default `angles`."""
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
