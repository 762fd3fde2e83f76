r"""The step-to-step map, its derivatives, fixed points and Floquet multipliers.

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

[`refine`][] runs Newton's method on $P(u) - u$ (the Jacobian from autodiff),
batched over any number of candidates at once. The **Floquet multipliers** are
the eigenvalues of $\partial P / \partial u$ at the fixed point: one is about 0
(the direction along the flow, which the section removes), and the gait is
stable when all others lie inside the unit circle.

The same map with parameters, $P(u; x)$ ([`parametric_map`][]: its Jacobian in u
and x from one `jax.jacfwd`), and Newton's method on it ([`newton_correct`][]:
in u at fixed x, or bordered by a tangent) serve the continuation of a gait in a
parameter and the gradient design of one.
"""

from __future__ import annotations

import dataclasses
import math
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._config import ConfigError
from .._io import LOG
from .._sim._rollout import rollout, simulate
from .._sim._strategies import (
    DSLF,
    OUTCOME_NAMES,
    PERIODIC,
    RolloutOptions,
    cycle_stats,
    footfall_phase,
)
from ._record import Record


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
    at `rtol`, `atol` where given (else `opts`' own)."""
    return dataclasses.replace(opts, max_steps=map_footfalls(opts),
                               stop_when_periodic=False, t_max=4.0 * period,
                               n_save=0, exact_sections=True,
                               rtol=opts.rtol if rtol is None else rtol,
                               atol=opts.atol if atol is None else atol,
                               solver=opts.solver if solver is None else solver)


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


def map_stats(res, k: int):
    """(speed, length, period) of the first `k` footfalls of a rollout result
    (one step, or the cycle of two)."""
    st = np.stack([np.asarray(res.step_length[1:k + 1]), np.asarray(res.step_period[1:k + 1]),
                   np.asarray(res.step_speed[1:k + 1])], -1)
    if k == 2:
        st = np.asarray(cycle_stats(st[0], st[1]))[None]
    length, period, speed = (float(v) for v in st[0])
    return speed, length, period


def footfall_mode_only(opts: RolloutOptions, what: str):
    """A ConfigError for a study that works on the one-footfall step map when the
    config's periodicity is per cycle."""
    if opts.per != "footfall":
        raise ConfigError(f"periodicity.per = {opts.per!r}: {what} works on the step "
                          "map of one footfall; set periodicity.per = \"footfall\" "
                          "(refine, report, cellmap, continue and optimize take "
                          "\"cycle\")")


@eqx.filter_jit
def _newton_pass(model, u, opts: RolloutOptions):
    """One Newton pass on every candidate `u (k, n)`: (u + du, |P(u) - u|, dP/du at
    u), P(u) and dP/du from one forward-mode pass (the primal rides along)."""
    p = section_map(model, opts)

    def p_twice(u):
        pu = p(u)
        return pu, pu

    def newton(u):
        jac, pu = jax.jacfwd(p_twice, has_aux=True)(u)
        f = pu - u
        du = jnp.linalg.solve(jac - jnp.eye(u.shape[0]), -f)
        return u + du, jnp.linalg.norm(f), jac

    return jax.vmap(newton)(u)


def floquet_multipliers(jac) -> np.ndarray:
    """Eigenvalues of dP/du (`jac (..., n, n)`), largest modulus first along the
    last axis: the Floquet multipliers of a fixed point."""
    m = np.linalg.eigvals(np.asarray(jac))
    return np.take_along_axis(m, np.argsort(-np.abs(m), axis=-1), -1)


def multiplier_pairs(m) -> list:
    """Multipliers as [re, im] pairs of floats (the results' JSON form)."""
    return [[float(z.real), float(z.imag)] for z in m]


ROUND_OFF = 1e-12  # |P(u) - u| below this: the fixed point is exact to round-off
STALL = 1e-9  # below this, a residual that no longer halves sits on the map's floor
DEFAULT_TOL = 1e-10  # Newton converged: |P(u) - u| below this (`refine.tol`)


def newton_settled(norm, prev, tol: float = ROUND_OFF):
    """Candidates whose Newton iteration has nothing more to gain: residual below
    `tol` or at round-off, stalled on the map's noise floor, or not finite."""
    stalled = (norm < STALL) & (norm > 0.5 * prev)
    return ~np.isfinite(norm) | (norm < max(tol, ROUND_OFF)) | stalled


def unstable_count(m) -> int:
    """Multipliers outside the unit circle, the flow's (the smallest) left out."""
    return int(np.sum(np.abs(np.asarray(m)[:-1]) > 1.0))


def stability_verdict(moduli, converged: bool = True) -> str:
    """The stability of a fixed point in words, from its multipliers' moduli
    (largest first; the smallest is the flow's)."""
    if not converged:
        return "none (Newton did not converge: no fixed point, no multipliers)"
    n = unstable_count(moduli)
    if n == 0:
        return (f"stable (every multiplier but the flow's inside the unit circle; "
                f"largest modulus {moduli[0]:.4g})")
    return (f"unstable ({n} multiplier{'s' if n > 1 else ''} outside the unit circle; "
            f"largest modulus {moduli[0]:.4g})")


def no_fixed_point(cfg, what: str, residual: float, tol: float,
                   iterations: int | None = None) -> str:
    """The one line of a Newton solve on the config's step map that did not
    converge (`what` names where), with what to try."""
    rtol, atol = map_tolerances(cfg)
    after = f" after {iterations} update(s)" if iterations is not None else ""
    return (f"{what}: Newton on the step map did not converge: |P(u) - u| = "
            f"{residual:.1e}{after}, {tol:g} needed (refine.tol); try a tighter "
            f"integration of the map (refine.rtol, refine.atol, now {rtol:g}, "
            f"{atol:g}), more --iterations, or a looser refine.tol")


@dataclasses.dataclass(frozen=True, eq=False)
class NewtonResult(Record):
    """What [`refine`][jaxwalk.refine] found for k candidates (numpy arrays; fields
    also read as keys): `u (k, n)` the last iterate, `residual (k, passes)` the
    norm of P(u) - u before each update and at the last iterate, `jacobian (k, n,
    n)` dP/du at the last iterate, `multipliers (k, n)` its eigenvalues (largest
    modulus first), `converged (k,)` the last residual below the tolerance,
    `stable (k,)` converged and all but the flow multiplier inside the unit
    circle (False where not converged: no fixed point, no verdict), `tol` the
    tolerance."""

    u: np.ndarray
    residual: np.ndarray
    jacobian: np.ndarray
    multipliers: np.ndarray
    stable: np.ndarray
    converged: np.ndarray
    tol: float


@dataclasses.dataclass(frozen=True, eq=False)
class FixedPoint(Record):
    """The fixed point of [`config_fixed_point`][jaxwalk.config_fixed_point]
    (fields also read as keys, as in the JSON of `jaxwalk refine --json`):
    `walker`, `per` (`footfall`: the step map; `cycle`: the stride map, the step
    figures the cycle's), `residual` (|P(u) - u| per iteration), `speed`,
    `step_length`, `step_period` of one step from the fixed point,
    `section_state` (a left footfall, hip at x = 0), `multipliers` as [re, im]
    pairs, `moduli`, `stable`, `footfalls_agree` (both footfalls refined to the
    same point, to 1e-9) and `periodicity_std` (the rollout's own periodicity
    residual for comparison: the speeds' standard deviation over its last N_c
    steps); `converged` (the residual below `tol`, `refine.tol`): where False
    the point is no fixed point, `stable` is None and the figures are those
    of the last iterate."""

    walker: str
    per: str
    converged: bool
    tol: float
    residual: list
    speed: float
    step_length: float
    step_period: float
    section_state: list
    multipliers: list
    moduli: list
    stable: bool | None
    footfalls_agree: bool
    periodicity_std: float


@dataclasses.dataclass(frozen=True, eq=False)
class FixedPoints(Record):
    """The distinct fixed points of a cell map's periodic cells
    ([`cellmap_fixed_points`][]; fields also read as keys, as in the JSON of
    `jaxwalk refine FOLDER --json`): `walker`, `per`, `candidates` (cells
    refined: one per gait of the map, a second where the first fails),
    `converged` (gaits whose Newton converged), `tol`, `gaits`: one dict per
    distinct fixed point (`cells`, `residual`, `section_state`, `multipliers`,
    `moduli`, `stable`, `speed`, `step_length`, `step_period`), most cells
    first, and `failed`: one dict per map gait whose candidates did not converge
    (`gait_id`, `cells`, `residual`)."""

    walker: str
    per: str
    candidates: int
    converged: int
    tol: float
    gaits: list
    failed: list


def refine(model, opts: RolloutOptions, u0, *, iterations: int = 8,
           tol: float = DEFAULT_TOL, progress=None) -> NewtonResult:
    """Newton's method on P(u) - u from the candidates `u0 (k, 2 n_q - 1)` (left
    footfalls without the hip's x), all at once, for at most `iterations`
    updates (>= 1): it stops as soon as every candidate's residual is below
    `tol` or has stalled below 1e-9 (the map's own noise). A candidate has
    converged where its last residual is below `tol`. One compiled program
    serves any number of iterations, and any number of candidates up to the
    same power of two (at least 2; the last is repeated to fill it);
    `progress(message)` hears of each pass (default: the logger `"jaxwalk"` at
    INFO).

    Returns a [`NewtonResult`][jaxwalk.NewtonResult]; a ValueError for
    `iterations` < 1, a `tol` that is not positive or a start that is not
    finite."""
    if int(iterations) != iterations or iterations < 1:
        raise ValueError(f"iterations = {iterations!r}: must be an integer >= 1")
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol = {tol!r}: must be a positive number")
    width = 2 * model.structure.n_q - 1
    if np.ndim(u0) != 2 or np.shape(u0)[1] != width or np.shape(u0)[0] < 1:
        raise ValueError(f"u0: shape {np.shape(u0)}; wants (k, {width}): k >= 1 left "
                         "footfalls without the hip's x")
    if not np.all(np.isfinite(np.asarray(u0, dtype=float))):
        raise ValueError("u0: every start must be finite")
    progress = progress or LOG.info  # from Python: the logger "jaxwalk", at INFO
    k = int(np.shape(u0)[0])
    # the candidates padded (the last repeated) to a power of two, at least 2: one
    # compiled pass serves a config's two footfalls and a map's one gait, and any
    # count up to the next power of two
    lanes = max(2, 1 << (k - 1).bit_length())
    u0 = np.asarray(u0, dtype=float)
    u = jnp.asarray(np.concatenate([u0, np.repeat(u0[-1:], lanes - k, 0)]))
    topts = opts.traced()
    norms, prev = [], np.full(lanes, np.inf)
    if progress is not None:
        progress(f"Newton on {k} candidate(s), at most {iterations} updates "
                 "(the first pass compiles the step map and its derivatives) ...")
    t0 = time.perf_counter()
    for it in range(iterations + 1):
        nxt, norm, jac = jax.device_get(_newton_pass(model, u, topts))
        norms.append(norm)
        if progress is not None:
            finite = norm[:k][np.isfinite(norm[:k])]
            worst = f"{finite.max():.1e}" if finite.size else "nan"
            progress(f"Newton pass {it}: largest |P(u) - u| {worst} over {k} "
                     f"candidate(s) ({time.perf_counter() - t0:.1f} s)")
        if it == iterations or np.all(newton_settled(norm, prev, tol)):
            break
        u, prev = jnp.asarray(nxt), norm
    u = np.asarray(u)[:k]
    res = np.stack(norms, axis=1)[:k]
    jac = np.asarray(jac)[:k]
    mult = floquet_multipliers(jac)
    converged = np.isfinite(res[:, -1]) & (res[:, -1] < tol)
    stable = converged & np.array([unstable_count(m) == 0 for m in np.abs(mult)])
    return NewtonResult(u=u, residual=res, jacobian=jac, multipliers=mult,
                        stable=stable, converged=converged, tol=float(tol))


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


def walk_to_gait(cfg, needed_for: str) -> Gait:
    """The config's initial state walked into its gait (a [`Gait`][]); a
    ConfigError saying what it was `needed_for` when it reaches none."""
    model = cfg.model()
    walk = jax.device_get(simulate(model, cfg.initial_state(), cfg.options))
    if int(walk.outcome) != PERIODIC:
        raise ConfigError(f"{cfg.path}: the initial state reaches no periodic gait "
                          f"({OUTCOME_NAMES[int(walk.outcome)]} after "
                          f"{int(walk.n_steps)} steps); {needed_for}")
    return Gait(model, walk)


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


def refine_tol(cfg) -> float:
    """Newton's tolerance on the config's step map: `refine.tol`."""
    return float((cfg.extra.get("refine") or {}).get("tol", DEFAULT_TOL))


def config_fixed_point(cfg, *, iterations: int = 6, progress=None) -> FixedPoint:
    """Walk the config's initial state into its gait, refine the gait's fixed point
    from its last two footfalls (one mirrored) by Newton's method and report it (a
    [`FixedPoint`][jaxwalk.FixedPoint]). Per cycle (`periodicity.per`), the stride
    map from the last two left footfalls, and the step figures are the cycle's."""
    gait = walk_to_gait(cfg, "refine a state that reaches a gait")
    model, walk, n = gait.model, gait.walk, gait.n
    opts = config_step_options(cfg, gait.step_period)
    k_map = map_footfalls(opts)
    perm = mirror_permutation(model.structure)
    if k_map == 1:  # the last two footfalls, the right one mirrored
        rows = [n - 1, n]
    else:  # the last two left footfalls, a cycle apart
        last_left = n if int(walk.section_lead[n]) == 0 else n - 1
        rows = [last_left - 2, last_left]
    secs = np.asarray(walk.section_y[rows])
    leads = np.asarray(walk.section_lead[rows])
    left = np.where(leads[:, None] == 1, secs[:, perm], secs)
    tol = refine_tol(cfg)
    r = refine(model, opts, left[:, 1:], iterations=iterations, tol=tol,
               progress=progress)
    best = int(np.argmin(np.where(np.isfinite(r["residual"][:, -1]),
                                  r["residual"][:, -1], np.inf)))
    y_star = np.concatenate([[0.0], r["u"][best]])
    one = jax.device_get(simulate(model, jnp.asarray(y_star), opts, DSLF))
    speed, length, period = map_stats(one, k_map)
    mult = r["multipliers"][best]
    converged = bool(r["converged"][best])
    k = cfg.options.n_check
    steps = np.stack([walk.step_length, walk.step_period, walk.step_speed], -1)[1:n + 1]
    if k_map == 2:  # the cycles ending at each footfall from the second on
        steps = np.asarray(cycle_stats(steps[:-1], steps[1:]))
    speeds = steps[-k:, 2]
    return FixedPoint(
        walker=cfg.walker.name,
        per=opts.per,
        converged=converged,
        tol=tol,
        residual=[float(v) for v in r["residual"][best]],
        speed=speed,
        step_length=length,
        step_period=period,
        section_state=[float(v) for v in y_star],
        multipliers=multiplier_pairs(mult),
        moduli=[float(abs(z)) for z in mult],
        stable=bool(r["stable"][best]) if converged else None,
        footfalls_agree=bool(np.abs(r["u"][0] - r["u"][1]).max() < 1e-9),
        periodicity_std=float(np.std(speeds)),
    )


def gait_candidates(arrays: dict, ys: np.ndarray, cells: np.ndarray, per_gait: int):
    """{gait id: up to `per_gait` cells of that gait, nearest the group's centre
    first}: `cells` the periodic cells, `ys (len(cells), n)` their left footfalls,
    the groups the cell map's `gait_id`."""
    ids = np.asarray(arrays["gait_id"]).reshape(-1)[cells]
    out = {}
    for gid in np.unique(ids):
        rows = np.flatnonzero(ids == gid)
        centre = np.median(ys[rows], axis=0)
        scale = 1.0 + np.abs(centre)
        dist = np.max(np.abs(ys[rows] - centre) / scale, axis=1)
        out[int(gid)] = rows[np.argsort(dist, kind="stable")][:per_gait]
    return out


def cellmap_fixed_points(cfg, arrays: dict, *, iterations: int = 6,
                         tol: float = 1e-6, progress=None) -> FixedPoints:
    """Refine one candidate per gait of a cell map (`arrays` as
    `jaxwalk._studies._cellmap.load_result` gives them): the periodic cell nearest
    the centre of each gait's cells, and a second one where the first does not
    converge; merge the fixed points that agree to `tol` (max-norm, relative to
    1 + |u|) and return their
    [`FixedPoints`][jaxwalk._studies._stepmap.FixedPoints]. Newton's tolerance is
    `refine.tol`. Per cycle (`periodicity.per`) the stride map's fixed points, a
    gait and its mirror image merged, and the step figures are the cycle's."""
    model = cfg.model()
    perm = mirror_permutation(model.structure)
    flat = {k: np.asarray(v).reshape(-1, *np.shape(v)[np.ndim(arrays["outcome"]):])
            for k, v in arrays.items() if k in ("outcome", "section_state", "n_steps",
                                                 "gait_period", "gait_id")}
    cells = np.flatnonzero(flat["outcome"] == PERIODIC)
    if cells.size == 0:
        raise ConfigError("the cell map has no periodic cell to refine")
    ys = left_footfalls(model.structure, flat["section_state"][cells],
                        flat["n_steps"][cells])
    opts = config_step_options(cfg, float(np.nanmax(flat["gait_period"][cells])))
    k_map = map_footfalls(opts)
    newton_tol = refine_tol(cfg)
    picks = gait_candidates(flat, ys, cells, 2)
    sizes = {gid: int(np.sum(flat["gait_id"][cells] == gid)) for gid in picks}
    done: dict = {}  # gait id -> (row in ys, u, residuals, multipliers, stable)
    failed: dict = {}
    n_refined = 0
    for round_ in (0, 1):
        todo = [(gid, rows[round_]) for gid, rows in picks.items()
                if gid not in done and len(rows) > round_]
        if not todo:
            break
        if progress is not None and round_ == 1:
            progress(f"{len(todo)} gait(s) did not converge from their first "
                     "candidate: trying a second cell of each")
        n_refined += len(todo)
        r = refine(model, opts, ys[[row for _, row in todo], 1:], iterations=iterations,
                   tol=newton_tol, progress=progress)
        for j, (gid, _) in enumerate(todo):
            if r["converged"][j]:
                done[gid] = (r["u"][j], r["residual"][j, -1], r["multipliers"][j],
                             bool(r["stable"][j]))
                failed.pop(gid, None)
            else:
                failed[gid] = float(r["residual"][j, -1])

    def same(u, ref):
        return np.all(np.abs(u - ref) <= tol * (1.0 + np.abs(ref)))

    groups: list[list[int]] = []
    for gid in done:
        for g in groups:
            if same(done[gid][0], done[g[0]][0]):
                g.append(gid)
                break
        else:
            groups.append([gid])
    runs = {g[0]: jax.device_get(simulate(model, jnp.asarray(
        np.concatenate([[0.0], done[g[0]][0]])), opts, DSLF)) for g in groups}
    if k_map == 2:
        # a right footfall mirrored starts the stride map on the gait's mirror
        # image: merge a fixed point with the mirrored middle footfall of another
        merged: list[list[int]] = []
        for g in groups:
            for h in merged:
                twin = np.asarray(runs[h[0]].section_y[1])[perm][1:]
                if same(done[g[0]][0], twin):
                    h.extend(g)
                    break
            else:
                merged.append(list(g))
        groups = merged
    gaits = []
    for g in groups:
        u, residual, mult, stable = done[g[0]]
        speed, length, period = map_stats(runs[g[0]], k_map)
        gaits.append({
            "cells": sum(sizes[gid] for gid in g), "residual": float(residual),
            "section_state": [float(v) for v in np.concatenate([[0.0], u])],
            "multipliers": multiplier_pairs(mult),
            "moduli": [float(abs(z)) for z in mult], "stable": stable,
            "speed": speed, "step_length": length, "step_period": period,
        })
    gaits.sort(key=lambda d: d["cells"], reverse=True)
    return FixedPoints(
        walker=cfg.walker.name, per=opts.per,
        candidates=n_refined,
        converged=len(done), tol=newton_tol, gaits=gaits,
        failed=[{"gait_id": gid, "cells": sizes[gid], "residual": res}
                for gid, res in sorted(failed.items())])


# -- the step map with parameters, and Newton on it (continuation, design) ---------


_MAPS: dict = {}


def parametric_map(cfg, keys, lo, span, opts):
    """The step map with parameters: a function of z = (u, s), u the left
    footfall without the hip's x, s the parameters `keys` scaled as
    x = lo + span * s, returning (F, dF/dz, g, dg/dz) as numpy arrays, F = P(u; x)
    - u and g = (speed, step length, step period) of that step, or of the stride
    with `opts.per == "cycle"` (P and the step from
    [`section_step`][jaxwalk._studies._stepmap.section_step], the step map of
    every study); one `jax.jacfwd` through the rollout gives both Jacobians. The
    config's real parameters, `lo` and `span` are arguments of the compiled
    program, so that it is compiled once per walker, strategies, `keys` and
    options (a sweep re-designing at every value reuses it)."""
    keys = tuple(keys)
    traced = {k: float(v) for k, v in cfg.params.items()
              if isinstance(v, float) and k not in keys}
    fixed = tuple(sorted((k, v) for k, v in cfg.params.items()
                         if k not in traced and k not in keys))
    key = (cfg.walker, repr(sorted(cfg.strategies.items())), keys, fixed,
           tuple(sorted(traced)), opts.static_key())
    ev = _MAPS.get(key)
    if ev is None:
        walker, strategies = cfg.walker, dict(cfg.strategies)
        n = 2 * walker.n_q - 1

        def fg(z, params, lo, span, opts):
            u, x = z[:n], lo + span * z[n:]
            model = walker.build({**params, **dict(fixed), **dict(zip(keys, x))},
                                 strategies)
            pu, res = section_step(model, opts)(u)
            # (length, period, speed) of each footfall of the map, then of the
            # step or the stride (two footfalls: lengths and periods add)
            st = jnp.stack([res.step_length, res.step_period, res.step_speed], -1)
            length, period, speed = (st[1] if map_footfalls(opts) == 1
                                     else cycle_stats(st[1], st[2]))
            out = jnp.concatenate([pu - u, jnp.stack([speed, length, period])])
            return out, out

        @jax.jit
        def ev(z, params, lo, span, opts):
            jac, out = jax.jacfwd(fg, has_aux=True)(z, params, lo, span, opts)
            return out[:n], jac[:n], out[n:], jac[n:]

        _MAPS[key] = ev
    lo, span = jnp.asarray(lo, dtype=float), jnp.asarray(span, dtype=float)
    return lambda z: jax.device_get(ev(jnp.asarray(z, dtype=float), traced, lo, span,
                                       opts))


NOISE_MAX = 1e-3  # a residual floor above this is no fixed point at all


def noisy_tolerance(cfg, floor: float, progress=None) -> float:
    """Newton's tolerance on a step map that is smooth only to `floor` (its
    residual stalls there: the integration tolerance's doing), 3 x the floor."""
    tol = 3.0 * floor
    if progress:
        progress(f"the step map is smooth to about {floor:.1e} at refine.rtol = "
                 f"{map_tolerances(cfg)[0]:g}: Newton stops at |P(u) - u| < {tol:.1e} "
                 "(tighten refine.rtol and refine.atol for sharper fixed points)")
    return tol


def no_convergence(cfg, residual: float, tol: float) -> str:
    """The error of a fixed point that Newton cannot sharpen from the config's
    gait ([`no_fixed_point`][])."""
    return no_fixed_point(cfg, f"{cfg.path}: from the config's gait", residual, tol)


def first_fixed_point(cfg, solve, seen: dict, progress=None):
    """A study's first Newton solve, `solve()` (reading its tolerance from
    `seen["tol"]`), with one retry at the map's noise floor ([`noisy_tolerance`][],
    stored in `seen["tol"]`) where it fails with its smallest residual below
    `NOISE_MAX`. Returns the solve's result; a ConfigError where none is found."""
    sol = solve()
    if sol is None and seen["best"] < NOISE_MAX:
        seen["tol"] = noisy_tolerance(cfg, seen["best"], progress)
        sol = solve()
    if sol is None:
        raise ConfigError(no_convergence(cfg, seen["residual"], seen["tol"]))
    return sol


def map_multipliers(jf_u):
    """Eigenvalues of dP/du from dF/du = dP/du - I, largest modulus first."""
    return floquet_multipliers(jf_u + np.eye(jf_u.shape[0]))


@dataclasses.dataclass(frozen=True)
class Correction:
    """A converged Newton solve on a [`parametric_map`][]: `z`, and there `f` (F),
    `jac` (dF/dz), `g` (the metrics), `jg` (dg/dz), `residual` (|F|),
    `iterations` (updates made) and `tol` (the tolerance it met)."""

    z: np.ndarray
    f: np.ndarray
    jac: np.ndarray
    g: np.ndarray
    jg: np.ndarray
    residual: float
    iterations: int
    tol: float


def newton_correct(step_map, zp, tangent, tol: float, newton_max: int, seen: dict,
                   on_stall=None) -> Correction | None:
    """Newton's method on a [`parametric_map`][] from `zp`: on F(z) = 0 and
    `tangent` . (z - zp) = 0 (continuation's corrector, the bordered system), or,
    with `tangent` None, on F(u; s) = 0 in u with the parameters s of `zp` fixed
    (dF/du alone). Returns the [`Correction`][] once |F| < `tol`, or None (not
    finite, singular, or still above `tol` after `newton_max` updates).

    `seen` keeps count across calls: `residual` (the latest |F|), `best` (the
    smallest) and `evaluations` (of the map, each with its Jacobians). Where a
    residual fails to halve, `on_stall(tol)` (if given) returns the tolerance to
    use from then on (the map's noise floor: [`noisy_tolerance`][])."""
    z, n, previous = np.array(zp, dtype=float), None, math.inf
    for k in range(newton_max + 1):
        fz, jac, g, jg = step_map(z)
        n = fz.size
        seen["evaluations"] = seen.get("evaluations", 0) + 1
        res = seen["residual"] = float(np.linalg.norm(fz))
        seen["best"] = min(seen.get("best", math.inf), res)
        if not (math.isfinite(res) and np.all(np.isfinite(jac))
                and np.all(np.isfinite(jg))):
            return None
        if on_stall is not None and res > 0.5 * previous:
            tol = on_stall(tol)
        if res < tol:
            return Correction(z, fz, jac, g, jg, res, k, tol)
        if k == newton_max:
            return None
        previous = res
        try:
            if tangent is None:  # dF/du = dP/du - I
                z[:n] = z[:n] - np.linalg.solve(jac[:, :n], fz)
            else:
                a = np.vstack([jac, tangent[None]])
                b = np.concatenate([-fz, [-(tangent @ (z - zp))]])
                z = z + np.linalg.solve(a, b)
        except np.linalg.LinAlgError:
            return None
    return None
