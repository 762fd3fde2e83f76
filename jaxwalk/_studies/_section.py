r"""The step-to-step map: footfall sections, their mirror, and the map of one step or
stride, with and without parameters.

The Poincare section is the start of a double support: a foot has just landed. A
symmetric two-legged walker's period-one gait maps a left footfall to a right
footfall that is its mirror image (left and right bodies swapped), so the map
studied here is

$$P(u) = \mathrm{drop}_x\big(M\, S((0, u))\big),$$

$S$ one step of a rollout from a left footfall (the state `(x, u)` with the hip at
x = 0) to the next footfall, the landing foot's foot-on located in time as every
switch of the rollout is (`jaxwalk._sim._events`); $M$ the mirror (swap every
`left_*` body with its `right_*` twin); the hip's x is dropped because the motion
does not depend on it. Every switch happens at the root of a smooth event
function, so S is a smooth function of u; derivatives come from `jax.jacfwd`
through the rollout (forward mode through its loops), with the step sizes the
controller picks held fixed: the derivatives of the flow on the step grid. The
map's values still jump where the controller's sequence of steps changes, at
about the integration tolerance: Newton's method integrates the map at a
tolerance of its own (`[refine]`: Dopri5 at 1e-10, [`config_step_options`][]),
where those jumps are near 1e-10.

With `periodicity.per = "cycle"` (gaits whose footfalls alternate: period two)
the map is the **stride map** $P_2(u) = \mathrm{drop}_x(S(S((0, u))))$, two
footfalls from a left footfall to the next left footfall, with no mirror; its
fixed points are the period-two gaits and the period-one gaits alike, and a
period-two gait and its mirror image are two fixed points of it.

The same map with parameters, $P(u; x)$ ([`parametric_map`][]: its Jacobian in u
and x from one `jax.jacfwd`), serves the continuation of a gait in a parameter
and the gradient design of one. Fixed points: `jaxwalk._studies._stepmap`.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._config import ConfigError
from .._physics._newton import Newton, newton_pass, newton_start
from .._sim._programs import cached_jit
from .._sim._rollout import rollout, simulate
from .._sim._strategies import (
    DSLF,
    OUTCOME_NAMES,
    PERIODIC,
    RolloutOptions,
    cycle_stats,
    footfall_phase,
)


def mirror_permutation(structure) -> np.ndarray:
    """Index permutation of the state (q, qd) that swaps every `left_*` body with
    its `right_*` twin (a ValueError if a body has no twin)."""
    names = structure.body_names
    perm = list(range(structure.n_q))
    for b, name in enumerate(names):
        for a, c in (("left", "right"), ("right", "left")):
            if name.startswith(a):
                twin = c + name[len(a):]
                if twin not in names:
                    raise ValueError(f"{structure.name}: body {name!r} has no mirror "
                                     f"twin {twin!r}")
                perm[2 + b] = 2 + names.index(twin)
    n = structure.n_q
    return np.array(perm + [n + i for i in perm])


def left_footfalls(structure, section_state, n_steps) -> np.ndarray:
    """The cells' last footfalls as left footfalls (a right one mirrored): the
    starts of the step map from a cell map's `section_state (k, 2 n_q)` and
    `n_steps (k,)` (the sections alternate from a left footfall at 0)."""
    ys = np.asarray(section_state)
    right = np.asarray(n_steps) % 2 == 1
    return np.where(right[:, None], ys[:, mirror_permutation(structure)], ys)


def map_footfalls(opts: RolloutOptions) -> int:
    """Footfalls in one application of the step map: 1, or 2 (the stride map)
    with `opts.per == "cycle"`."""
    return 2 if opts.per == "cycle" else 1


def step_options(opts: RolloutOptions, period: float, rtol: float | None = None,
                 atol: float | None = None, solver: str | None = None) -> RolloutOptions:
    """Rollout options for one step (or stride: [`map_footfalls`][]) of a gait of
    about `period` seconds (its step's, or its cycle's), integrated by `solver`
    at `rtol`, `atol` where given (else `opts`' own). The map starts at a
    footfall (`start = "footfall"`), whatever the config's rollouts start from,
    and its Runge-Kutta stages run in a loop (`stages = "loop"`): a step map is
    rolled out one candidate, with its tangents, at a time, where the loop's
    steps cost less and its program compiles in about half the time
    (`jaxwalk._sim._solvers`)."""
    return dataclasses.replace(opts, max_steps=map_footfalls(opts),
                               stop_when_periodic=False, t_max=4.0 * period,
                               n_save=0, exact_sections=True, start="footfall",
                               stages="loop",
                               rtol=opts.rtol if rtol is None else rtol,
                               atol=opts.atol if atol is None else atol,
                               solver=opts.solver if solver is None else solver)


PERIOD_UNKNOWN = 1.0
"""s: the period given to [`step_options`][] for a program made ready before the
walk that finds the gait's own (a prefetch): the period sets `t_max` only,
which is traced, so the program is the same."""


def config_step_options(cfg, period: float) -> RolloutOptions:
    """[`step_options`][] for the config's step map with its `[refine]` solver
    and tolerances (default Dopri5 at 1e-10: Newton's method needs a map smooth
    to well below its own tolerance; the cell map's 1e-5 is not)."""
    rtol, atol = map_tolerances(cfg)
    solver = (cfg.extra.get("refine") or {}).get("solver")
    return step_options(cfg.options, period, rtol, atol, solver)


def map_tolerances(cfg) -> tuple[float, float]:
    """(rtol, atol) the config's step map is integrated at for Newton's method:
    its `[refine]` section's (the rollout's own where a config has none)."""
    ref = cfg.extra.get("refine") or {}
    return (float(ref.get("rtol", cfg.options.rtol)),
            float(ref.get("atol", cfg.options.atol)))


def section_step(model, opts: RolloutOptions):
    """u -> (P(u), the rollout of that step or stride): P(u) of the module doc (or
    the stride map), for `opts` from [`step_options`][]; the rollout holds the
    step's figures (`step_speed`, `step_length`, `step_period` at index 1 on)."""
    k = map_footfalls(opts)
    perm = jnp.asarray(mirror_permutation(model.structure) if k == 1
                       else np.arange(2 * model.structure.n_q))

    def p(u):
        y0 = jnp.concatenate([jnp.zeros(1, dtype=u.dtype), u])
        res = rollout(model, y0, opts, DSLF)
        return res.section_y[k][perm][1:], res

    return p


def section_map(model, opts: RolloutOptions):
    """P(u) of the module doc (or the stride map), for `opts` from
    [`step_options`][] ([`section_step`][] without the rollout)."""
    step = section_step(model, opts)
    return lambda u: step(u)[0]


def map_figures(res, k: int):
    """(speed, length, period) of a step map's rollout `res` (traced, `(3,)`): of
    its one footfall, or (`k` = 2) of the cycle of two (lengths and periods add)."""
    st = jnp.stack([res.step_length, res.step_period, res.step_speed], -1)
    length, period, speed = st[1] if k == 1 else cycle_stats(st[1], st[2])
    return jnp.stack([speed, length, period])


def map_stats(res, k: int):
    """(speed, length, period) of the first `k` footfalls of a rollout result
    (one step, or the cycle of two), as floats."""
    speed, length, period = (float(v) for v in np.asarray(map_figures(res, k)))
    return speed, length, period


def footfall_mode_only(opts: RolloutOptions, what: str):
    """A ConfigError for a study that works on the one-footfall step map when the
    config's periodicity is per cycle."""
    if opts.per != "footfall":
        raise ConfigError(f"periodicity.per = {opts.per!r}: {what} works on the step "
                          "map of one footfall; set periodicity.per = \"footfall\" "
                          "(refine, report, cellmap, continue and optimize take "
                          "\"cycle\")")


@dataclasses.dataclass(frozen=True)
class Gait:
    """The config's initial state walked into its periodic gait
    ([`walk_to_gait`][]): the `model`, the rollout `walk`, and from its last
    footfall the section state, the lead foot (0 left, 1 right), the phase that
    starts there, the gait's step length and period (per cycle of two footfalls
    with `periodicity.per = "cycle"`)."""

    model: object
    walk: object

    @property
    def n(self) -> int:
        return int(self.walk.n_steps)

    @property
    def section_state(self) -> np.ndarray:
        return np.asarray(self.walk.section_y[self.n])

    @property
    def lead(self) -> int:
        return int(self.walk.section_lead[self.n])

    @property
    def phase(self) -> int:
        return footfall_phase(self.lead)

    @property
    def step_length(self) -> float:
        return float(self.walk.gait_length)

    @property
    def step_period(self) -> float:
        return float(self.walk.gait_period)

    @property
    def left_footfall(self) -> np.ndarray:
        """The last footfall as a left one, hip at x = 0 ([`left_footfall`][])."""
        return left_footfall(self.model, self.walk)


def walk_to_gait(cfg, needed_for: str, model=None) -> Gait:
    """The config's initial state walked into its gait (a [`Gait`][]); a
    ConfigError saying what it was `needed_for` when it reaches none. `model`:
    the config's model where the caller has built it already."""
    model = cfg.model() if model is None else model
    walk = jax.device_get(simulate(model, cfg.initial_state(), cfg.options))
    if int(walk.outcome) != PERIODIC:
        raise ConfigError(f"{cfg.path}: the initial state reaches no periodic gait "
                          f"({OUTCOME_NAMES[int(walk.outcome)]} after "
                          f"{int(walk.n_steps)} steps); {needed_for}")
    return Gait(model, walk)


def check_full_state(cfg, what: str) -> None:
    """A ConfigError naming `what` unless the config gives the full state
    (`initial.q`, `initial.qd`) that [`state_footfall`][] starts from: checked by
    the command line before its results folder is made."""
    if cfg.initial.get("q") is None:
        raise ConfigError(f"{cfg.path}: {what} needs the full state initial.q and "
                          "initial.qd (a left footfall)")


def state_footfall(cfg, what: str) -> tuple[np.ndarray, float]:
    """The config's full initial state (`initial.q`, `initial.qd`) as a start of
    the step map, a left footfall with the hip at x = 0, and the period of the
    first step from it (s): a start on a gait that walking into cannot reach (an
    unstable one, whose footfall state a branch or a shooting gave). A
    ConfigError naming `what` without a full state or without a step."""
    check_full_state(cfg, what)
    y = np.asarray(cfg.initial_state(), dtype=float).copy()
    walk = jax.device_get(simulate(cfg.model(), y, cfg.options))
    if int(walk.n_steps) < 1:
        raise ConfigError(f"{cfg.path}: {what}: the initial state takes no step "
                          f"({OUTCOME_NAMES[int(walk.outcome)]})")
    y[0] = 0.0
    return y, float(walk.step_period[1])


def left_footfall(model, walk) -> np.ndarray:
    """The rollout's last footfall as a left footfall (a right one seen through the
    mirror) with the hip at x = 0: a start of the step map."""
    n = int(walk.n_steps)
    y = np.asarray(walk.section_y[n])
    if int(walk.section_lead[n]) == 1:
        y = y[mirror_permutation(model.structure)]
    y = y.copy()
    y[0] = 0.0
    return y


# -- the step map with parameters, and Newton on it (continuation, design) ---------


# The chord method takes over from Newton's once every running row's Jacobian
# was evaluated where its residual is below CHORD_FROM: a Jacobian that close to
# the solution (within about CHORD_FROM times the inverse Jacobian's norm) gains
# as much as a new one on the next updates, whose residuals the map's own noise
# floors (1e-13 to 1e-10 at the [refine] tolerances), and what is read from it
# (multipliers, tangents, gradients) is the solution's to that distance. A chord
# pass that does not cut every residual by CHORD_GAIN hands back to Newton's for
# the rest of the solve (chord_next's `failed`).
# Starting it further from the solution (1e-6) left the kneed walking gait's
# first chord pass on the map's noise: P alone and P with its derivatives are
# two programs whose values differ at the floor (about 1e-10 there).
CHORD_FROM = 1e-5
CHORD_GAIN = 0.1


def chord_next(chord: bool, residual, before, failed: bool = False) -> bool:
    """Whether the next pass of a Newton solve is a chord pass (P alone, the
    Jacobian of the last Newton pass reused): after a Newton pass, where every
    running row's `residual` (at the iterate its Jacobian was evaluated) is below
    `CHORD_FROM`; after a chord pass, where each cut its row's residual from
    `before` by `CHORD_GAIN`; never once a chord pass of this solve has not
    (`failed`): P alone is then on its own noise, which Newton's program need
    not share (the two differ at the map's floor), so Newton's passes finish
    the solve, and judge its stall ([`judges_stall`][]). `residual`, `before`:
    the running rows' (none running: False)."""
    residual, before = np.asarray(residual), np.asarray(before)
    if residual.size == 0 or failed:
        return False
    if chord:
        return bool(np.all(residual < CHORD_GAIN * before))
    return bool(np.all(residual < CHORD_FROM))


def judges_stall(chord: bool, previous: str | None) -> bool:
    """Whether a pass of a Newton solve may end a row as stalled on the map's
    noise (its residual no longer halving): a Newton pass (`chord` False) whose
    `previous` pass ("newton", "chord", or None for the first) was one too.
    Stalling says the map's noise only between two values of one program: P
    alone (a chord pass) and P with its derivatives (a Newton pass) are two
    programs whose values differ at the map's floor, so a chord pass that does
    not cut its residual hands back to Newton's ([`chord_next`][]) instead of
    ending the row, and the Newton pass after it is judged from the next one."""
    return not chord and previous != "chord"


@dataclasses.dataclass
class PassKinds:
    """The kinds of one Newton solve's passes, pass by pass (refine's and the
    corrector's one rule): `chord`, whether the next pass is a chord pass
    ([`chord_next`][]); `judged`, whether it may end a row as stalled
    ([`judges_stall`][]); `kinds`, the passes run ("newton" | "chord");
    `failed`, whether a chord pass did not cut its residuals (Newton's passes
    from then on)."""

    chord: bool = False
    failed: bool = False
    kinds: list = dataclasses.field(default_factory=list)

    @property
    def judged(self) -> bool:
        """Whether the next pass may end a row as stalled on the map's noise."""
        return judges_stall(self.chord, self.kinds[-1] if self.kinds else None)

    def ran(self, residual, before) -> None:
        """The next pass has run: `residual`, `before` its running rows'
        residuals after and before it (as [`chord_next`][] reads them)."""
        self.kinds.append("chord" if self.chord else "newton")
        following = chord_next(self.chord, residual, before, self.failed)
        self.failed = self.failed or (self.chord and not following)
        self.chord = following


@dataclasses.dataclass(frozen=True)
class ParametricMap:
    """The step map with parameters of [`parametric_map`][], ready for Newton's
    method: `n` the unknowns u, `m` the parameters s, z = (u, s), `n_g` the
    metrics g beside F; [`newton_pass`][] one pass on F(z) = P(u; s) - u = 0
    bordered by m more equations."""

    n: int
    m: int
    _pass: object
    _chord: object  # the chord method's pass (the same arguments as `_pass`)
    _args: tuple
    n_g: int = 3  # speed, step length, step period

    def start(self, zp) -> Newton:
        """The Newton state from z = (u, s) `zp`, its aux (F, dF/dz, g, dg/dz)
        zeros."""
        n, m, k = self.n, self.m, self.n_g
        aux = (jnp.zeros((1, n)), jnp.zeros((1, n, n + m)), jnp.zeros((1, k)),
               jnp.zeros((1, k, n + m)))
        return newton_start(jnp.asarray(zp, dtype=float)[None], aux)

    def newton_pass(self, state: Newton, zp, tangent, tol: float, max_steps: int,
                    stall: float, chord: bool = False) -> Newton:
        """One pass of the one Newton
        ([`newton_pass`][jaxwalk._physics._newton.newton_pass]) from `state` on
        F(z) = 0 and B (z - `zp`) = 0: B = `tangent` (one row, m = 1: the bordered
        system of continuation's corrector), or, with `tangent` None, B = [0 I]
        (m rows: s fixed at `zp`'s, its iterates held there exactly). Either way
        one compiled program per map. The state's aux at its last iterate: F,
        dF/dz, g and dg/dz (numpy arrays, leading axis 1). With `chord`, a chord
        pass: F and g alone are evaluated, dF/dz and dg/dz kept from the state's
        aux (the last Newton pass's; [`chord_next`][] says when)."""
        call = self._chord if chord else self._pass
        return jax.device_get(call(
            *self._pass_args(state, zp, tangent, tol, max_steps, stall)))

    def prefetch(self, tangent: bool) -> None:
        """Make the compiled passes of [`newton_pass`][] (Newton's and the chord
        method's) ready in the background
        ([`cached_jit`][jaxwalk._sim._programs.cached_jit]'s `prefetch`), while
        the caller walks to the gait it starts from: with a `tangent` or
        without (one program each for a map of one parameter either way)."""
        zp = np.zeros(self.n + self.m)
        border = zp if tangent else None
        args = self._pass_args(self.start(zp), zp, border, 1.0, 1, 1.0)
        for call in (self._pass, self._chord):  # functools.partial(program, spec)
            call.func.prefetch(*call.args, *args)

    def _pass_args(self, state, zp, tangent, tol, max_steps, stall) -> tuple:
        """The arguments of the compiled pass after its `spec` (built one way for
        a pass and its prefetch: the same shapes, dtypes and weak types)."""
        n, m = self.n, self.m
        zp = jnp.asarray(zp, dtype=float)
        if tangent is None:
            border = jnp.eye(n + m)[n:]
            held = np.arange(n + m) >= n
        else:
            if m != 1:
                raise ValueError(f"a tangent borders a map of one parameter, not {m}")
            border = jnp.asarray(tangent, dtype=float)[None]
            held = np.zeros(n + m, bool)
        lower = jnp.where(held, zp, -jnp.inf)[None]
        upper = jnp.where(held, zp, jnp.inf)[None]
        return (state, zp, border, lower, upper, *self._args, jnp.asarray(tol, dtype=float),
                jnp.asarray(max_steps), jnp.asarray(stall, dtype=float))


def prefetch_parametric_map(cfg, keys, lo, span, *, tangent: bool) -> None:
    """Make the passes (Newton's and the chord method's) of the config's
    [`parametric_map`][] in `keys` ready in the background
    ([`ParametricMap.prefetch`][]), before the walk that finds
    the gait's period: with the config's step options at `PERIOD_UNKNOWN`."""
    parametric_map(cfg, keys, lo, span,
                   config_step_options(cfg, PERIOD_UNKNOWN)).prefetch(tangent)


def parametric_map(cfg, keys, lo, span, opts) -> ParametricMap:
    """The step map with parameters: a function of z = (u, s), u the left
    footfall without the hip's x, s the parameters `keys` scaled as
    x = lo + span * s, F = P(u; x) - u and g = (speed, step length, step period)
    of that step, or of the stride with `opts.per == "cycle"` (P and the step
    from [`section_step`][], the step map of every study), for Newton's method
    ([`ParametricMap`][]); one `jax.jacfwd` through the rollout gives dF/dz and
    dg/dz. The config's real parameters, `lo`, `span`, the tolerances and the
    iterate are arguments of the compiled pass, so that it is compiled once per
    walker, strategies, `keys` and options: a sweep re-designing at every value
    reuses it, and a design in one parameter the continuation's in it."""
    keys = tuple(keys)
    traced = {k: jnp.asarray(float(v)) for k, v in cfg.params.items()
              if isinstance(v, float) and k not in keys}
    fixed = tuple(sorted((k, v) for k, v in cfg.params.items()
                         if k not in traced and k not in keys))
    n = 2 * cfg.walker.n_q - 1
    # what the program depends on besides its arrays: the walker's build, its
    # strategies, the parameters s and those that are not floats
    spec = (cfg.walker.build, tuple(sorted(cfg.strategies.items())), keys, fixed, n)
    lo, span = jnp.asarray(lo, dtype=float), jnp.asarray(span, dtype=float)
    return ParametricMap(n=n, m=len(keys), _pass=functools.partial(_parametric_pass, spec),
                         _chord=functools.partial(_parametric_chord, spec),
                         _args=(traced, lo, span, opts.traced()))


def _parametric_fg(spec):
    """fg(z, params, lo, span, opts) of [`bordered_pass`][] for a
    [`parametric_map`][]'s `spec`: F = P(u; x) - u and g = (speed, length,
    period) of [`map_figures`][], x = lo + span * s."""
    build, strategies, keys, fixed, n = spec

    def fg(z, params, lo, span, opts):
        u, x = z[:n], lo + span * z[n:]
        model = build({**params, **dict(fixed), **dict(zip(keys, x))}, dict(strategies))
        pu, res = section_step(model, opts)(u)
        return jnp.concatenate([pu - u, map_figures(res, map_footfalls(opts))])

    return fg


@cached_jit
def _parametric_pass(spec, state, zp, border, lower, upper, *rest):
    """The compiled pass of a [`parametric_map`][] (its arguments those of
    [`bordered_pass`][]'s program, after the static `spec`): one program per
    walker, strategies, parameters and options, traced once per machine."""
    return _bordered(_parametric_fg(spec), spec[-1], state, zp, border, lower, upper,
                     *rest)


@cached_jit
def _parametric_chord(spec, state, zp, border, lower, upper, *rest):
    """The chord pass of a [`parametric_map`][] ([`_parametric_pass`][]'s
    arguments)."""
    return _bordered_chord(_parametric_fg(spec), spec[-1], state, zp, border, lower,
                           upper, *rest)


def _bordered(fg, n, state, zp, border, lower, upper, *rest):
    """The pass of [`bordered_pass`][] for `fg` with `n` unknowns (traced)."""
    *args, tol, max_steps, stall = rest

    def fg2(z, *args):
        out = fg(z, *args)
        return out, out

    def linearize(z):
        jac, out = jax.jacfwd(fg2, has_aux=True)(z, *args)
        big_f, big_j = out[:n], jac[:n]
        f = jnp.concatenate([big_f, border @ (z - zp)])
        return (f, jnp.concatenate([big_j, border]),
                (big_f, big_j, out[n:], jac[n:]))

    return newton_pass(linearize, state, tol=tol, max_steps=max_steps,
                       stall=stall, lower=lower, upper=upper)


def _bordered_chord(fg, n, state, zp, border, lower, upper, *rest):
    """The chord pass of [`bordered_pass`][] for `fg` with `n` unknowns: F and g
    evaluated alone, dF/dz and dg/dz kept from the state's aux (the last Newton
    pass's), the update from them."""
    *args, tol, max_steps, stall = rest

    def linearize(z, aux):
        _, big_j, _, jg = aux
        out = fg(z, *args)
        big_f = out[:n]
        f = jnp.concatenate([big_f, border @ (z - zp)])
        return f, jnp.concatenate([big_j, border]), (big_f, big_j, out[n:], jg)

    return newton_pass(linearize, state, tol=tol, max_steps=max_steps, stall=stall,
                       lower=lower, upper=upper, with_aux=True)


def bordered_pass(fg, n: int, *, chord: bool = False):
    """The compiled pass of a [`ParametricMap`][]: `fg(z, *args) -> (F (n,), g)`
    concatenated, z = (u, s); its arguments (state, zp, border, lower, upper,
    *args, tol, max_steps, stall), Newton on (F(z), border (z - zp)) = 0 with the
    Jacobian [dF/dz; border] (one `jax.jacfwd` for dF/dz and dg/dz) and the
    iterates kept in [lower, upper]; the aux (F, dF/dz, g, dg/dz). With `chord`,
    the chord method's pass on the same arguments: `fg` alone, dF/dz and dg/dz
    read from the state's aux."""
    return jax.jit(functools.partial(_bordered_chord if chord else _bordered, fg, n))
