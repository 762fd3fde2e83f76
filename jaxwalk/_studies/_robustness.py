r"""Robustness: the largest step-up and the deepest step-down a periodic gait
survives (the study's section 4.3 and Fig. 6), by a bisection batched over many
heights at once.

The gait is walked into from the config's initial state. From its last Poincare
section (a foot has just landed, at slope coordinate x_f; L the step length) the
ground gets a block of height h (> 0 up, < 0 down), one of two kinds:

- `stone` (the study's test, the default): "the step position and width are
  carefully set to let just one foot step through it": the block spans x_f + L/2
  to x_f + 3L/2, so that the next footfall lands on it and the one after lands
  past its far edge, back on the original ground (a step-up is followed by a
  step-down of the same height, and the reverse; the swing foot must clear the
  far edge). The footfall positions of the rollouts at both ends of the final
  bracket are checked: a bracket where the next footfall does not land on the
  stone, or the one after does not land past it, is refused (a ConfigError
  naming the height and the positions).
- `plateau`: from x_f + L/2 on to far ahead: the walker steps up (or down) once
  and walks on at the new height.

The gait survives h when the walker then completes `steps_after` more steps
without falling, timing out or diverging.

Each round rolls out `per_round` heights evenly spaced over the current bracket in
one batched program (the height is a traced parameter) and keeps the first
interval where survival turns into failure; rounds go on until the bracket is
narrower than `resolution`. The step-up and the step-down are bracketed side by
side: a round rolls out both limits' heights in one call, each limit's a block
of its own, so that the local devices run them at once (one block per device).
The result is the lower end of the final bracket (a height that survived) and
the bracket itself. Survival need not be monotonic in h; the search reports the
first failure counted from h = 0.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .._config import ConfigError
from .._io import LOG
from .._physics._dynamics import Gates, contact_state
from .._sim._batch import batched_rollout, round_block
from .._sim._strategies import PERIODIC, WALKING, footfall_phase
from ._record import Record
from ._section import footfall_mode_only, walk_to_gait

BLOCKS = ("stone", "plateau")


@dataclasses.dataclass(frozen=True, eq=False)
class RobustnessResult(Record):
    """What [`robustness`][jaxwalk.robustness] found (fields also read as keys, as in
    the JSON file of `jaxwalk robustness`).

    - `step_up`, `step_down` (negative): the largest step-up and deepest
      step-down survived (m); `step_up_fraction`, `step_down_fraction`: the same
      over `leg_length` (m); `resolution` (m): the final brackets' width bound.
    - `brackets`: per limit (`step_up`, `step_down`) the final [survived, failed]
      heights; a failed end of None means every height up to the search's
      `max_fraction` leg lengths survived.
    - `steps_after`: the steps walked after the block to count as survived;
      `block`: `stone` or `plateau`; `block_span`: [start, end] slope x of the
      block; `foot_x`: x of the foot that had just landed.
    - `footfalls`: per limit, the landing foot's mean x at the first two
      footfalls of the rollouts at the two ends of the bracket: [[survived 1st,
      2nd], [failed 1st, 2nd]], None where there was none.
    """

    step_up: float
    step_down: float
    leg_length: float
    resolution: float
    step_up_fraction: float
    step_down_fraction: float
    brackets: dict
    steps_after: int
    block: str
    block_span: list
    foot_x: float
    footfalls: dict


def _height(h: float) -> str:
    return "flat ground" if h == 0 else f"{h:+.4f} m"


def block_models(cfg, heights, x0: float, x1: float):
    """The config's model over a block from `x0` to `x1` (slope coordinates, m)
    of each of `heights` (m): one model with a leading axis of len(heights),
    every other parameter and the `[strategies]` the config's
    ([`Config.batched_model`][jaxwalk.Config.batched_model])."""
    placed = cfg.with_values({"ground.step_x0": x0, "ground.step_x1": x1})
    return placed.batched_model({"ground.step_height": np.asarray(heights, dtype=float)})


def footfall_x(model, section_y, section_lead, n_steps):
    """Slope x of every contact point of the landing foot at each footfall: an
    array (..., S, c) over rollouts (leading axes) and sections, NaN past
    `n_steps` (and at section 0, the start), `c` the foot's contact points."""
    st = model.structure
    n = st.n_q
    ys = np.asarray(section_y, float)
    lead = np.asarray(section_lead)
    gates = Gates.all_on(st)
    flat = ys.reshape(-1, ys.shape[-1])
    x = np.asarray(jax.vmap(lambda y: contact_state(model, y[:n], y[n:], gates).x)(
        jnp.asarray(np.nan_to_num(flat))))
    x = x.reshape(ys.shape[:-1] + (x.shape[-1],))
    feet = np.asarray(st.contact_feet)
    per_foot = [np.flatnonzero(feet == f) for f in range(st.n_feet)]
    width = max(len(c) for c in per_foot)
    out = np.full(ys.shape[:-1] + (width,), np.nan)
    for f, cols in enumerate(per_foot):
        sel = lead == f
        out[..., : len(cols)] = np.where(sel[..., None], x[..., cols], out[..., : len(cols)])
    k = np.arange(ys.shape[-2])
    valid = (k >= 1) & (k <= np.asarray(n_steps)[..., None])
    return np.where(valid[..., None], out, np.nan)


def stone_holds(fx, x0, x1) -> np.ndarray:
    """Per rollout (footfall positions `fx` from [`footfall_x`][]): the first
    footfall, if there is one, lands with every contact on the stone [x0, x1],
    and the second, if there is one, past its far edge."""
    first, second = fx[..., 1, :], fx[..., 2, :]

    def on(a):
        return np.all(np.isnan(a) | ((a >= x0) & (a <= x1)), -1)

    def past(a):
        return np.all(np.isnan(a) | (a > x1), -1)

    return on(first) & past(second)


def robustness(cfg, *, resolution: float = 1e-3, per_round: int = 16,
               steps_after: int = 6, max_fraction: float = 0.3, progress=None,
               section=None, block: str = "stone") -> RobustnessResult:
    """Largest step-up and deepest step-down (m) the config's gait survives:
    the gait its initial state walks into, or the one whose left footfall is
    `section` (a state on the start of DSLF, its step length and period), on a
    `block` of kind `stone` (one footfall wide, the study's test) or `plateau`
    (see the module doc).

    **Returns** a [`RobustnessResult`][jaxwalk.RobustnessResult].
    `progress(message)` hears of each round (default: the logger `"jaxwalk"` at
    INFO)."""
    if block not in BLOCKS:
        raise ConfigError(f"block = {block!r}: must be one of {', '.join(BLOCKS)}")
    footfall_mode_only(cfg.options, "robustness (the stone is one footfall wide)")
    progress = progress or LOG.info  # from Python: the logger "jaxwalk", at INFO
    if not resolution > 0:
        raise ConfigError(f"resolution = {resolution}: must be > 0")
    if per_round < 3:
        raise ConfigError(f"per_round = {per_round}: must be >= 3")
    y_s, phase0, lead, length, period = _start(cfg, section)
    model = cfg.model()
    st = model.structure
    n = st.n_q
    gates = Gates.all_on(st)
    info = contact_state(model, jnp.asarray(y_s[:n]), jnp.asarray(y_s[n:]), gates)
    feet = np.asarray(st.contact_feet)
    x_f = float(np.mean(np.asarray(info.x)[feet == lead]))
    leg = float(model.ref_length)
    opts = dataclasses.replace(cfg.options, stop_when_periodic=False,
                               max_steps=max(steps_after, 2),
                               t_max=(steps_after + 2) * period, n_save=0)
    x0 = x_f + 0.5 * length
    x1 = x_f + (1.5 * length if block == "stone" else 1e3)

    seen = {}  # height -> (sections, leads, steps) of its rollout (the latest round)
    # a block per limit: one limit's heights in a program call of their own (the
    # block of a lone limit's round, so that every round runs one program)
    block_cells = round_block(per_round, per_round)

    def survives(heights):
        models = block_models(cfg, heights, x0, x1)
        ys = np.tile(y_s, (len(heights), 1))
        r = batched_rollout(models, ys, opts, model_batched=True, phase0=phase0,
                            block=block_cells)
        # still walking after the steps (finalize calls it periodic if it is)
        oc = np.asarray(r.outcome)
        ok = np.isin(oc, (WALKING, PERIODIC)) & (np.asarray(r.n_steps) >= steps_after)
        seen.update({float(h): (y, ld, n) for h, y, ld, n in zip(
            heights, np.asarray(r.section_y), np.asarray(r.section_lead),
            np.asarray(r.n_steps))})
        return ok

    limits = {"step_up": max_fraction * leg, "step_down": -max_fraction * leg}
    found = _bisect(survives, limits, per_round, block_cells, resolution, progress)
    out = {}
    for name in limits:
        lo, failed_end = found[name]
        if lo is None:
            raise ConfigError(f"{cfg.path}: the gait does not survive flat ground "
                              f"for {steps_after} steps from its section")
        out[name] = lo
        out.setdefault("brackets", {})[name] = [lo, failed_end]
        hs = [h for h in (lo, failed_end) if h is not None]
        ys, leads, steps = (np.stack(a) for a in zip(*(seen[h] for h in hs)))
        fx = footfall_x(model, ys, leads, steps)
        if block == "stone":
            _check_stone(cfg, name, hs, fx, x0, x1, x_f)
        out.setdefault("footfalls", {})[name] = _footfall_means(fx)
    return RobustnessResult(
        step_up=out["step_up"], step_down=out["step_down"], leg_length=leg,
        resolution=resolution, step_up_fraction=out["step_up"] / leg,
        step_down_fraction=out["step_down"] / leg, brackets=out["brackets"],
        steps_after=steps_after, block=block, block_span=[x0, x1],
        foot_x=x_f, footfalls=out["footfalls"])


def _start(cfg, section):
    """(section state, phase, lead foot, step length, step period) of the gait the
    study tests: the config's, or the given `section` (a left footfall)."""
    if section is None:
        g = walk_to_gait(cfg, "robustness needs one")
        return g.section_state, g.phase, g.lead, g.step_length, g.step_period
    y_s, length, period = section
    return np.asarray(y_s, float), footfall_phase(0), 0, length, period


def _footfall_means(fx) -> list:
    """The landing foot's mean x at the first two footfalls (None where a rollout
    made none) of each rollout at the bracket's ends, padded to two rollouts."""
    means = [[None if np.all(np.isnan(f[k])) else float(np.nanmean(f[k]))
              for k in (1, 2)] for f in fx]
    return means + [[None, None]] * (2 - len(means))


def _bisect(survives, limits: dict, per_round: int, block: int, resolution: float,
            progress) -> dict:
    """{name: (the largest surviving height, the smallest failing one or None)}
    between 0 and each limit of `limits` ({name: limit}, either sign), all
    bracketed side by side: each round calls `survives(heights)` once on
    `per_round` heights of every limit still open, each limit's heights padded to
    `block` cells (a program call's block: the limits' blocks run on the local
    devices at once), and narrows each bracket to one interval of the last, to
    `resolution`. (None, None) for a limit where flat ground fails."""
    bracket = {name: (0.0, limit) for name, limit in limits.items()}
    failed = dict.fromkeys(limits)
    done = {}
    while len(done) < len(limits):
        open_ = [name for name in limits if name not in done]
        hs = {name: np.linspace(*bracket[name], per_round) for name in open_}
        # each limit's heights, then copies of its last up to the block's end:
        # cells of one limit never share a program call with another's
        padded = np.concatenate([np.pad(hs[name], (0, block - per_round), mode="edge")
                                 for name in open_])
        ok_all = np.asarray(survives(padded)).reshape(len(open_), block)[:, :per_round]
        for name, ok in zip(open_, ok_all):
            h, (lo, _) = hs[name], bracket[name]
            if not ok[0]:
                if lo == 0.0:
                    done[name] = (None, None)
                    continue
                raise RuntimeError("bracket lost its surviving end")  # not expected
            bad = np.flatnonzero(~ok)
            if len(bad) == 0:
                done[name] = (float(h[-1]), failed[name])
                continue
            k = int(bad[0])
            lo, hi = float(h[k - 1]), float(h[k])
            bracket[name], failed[name] = (lo, hi), hi
            if progress:
                progress(f"{name}: survives {_height(lo)}, fails {_height(hi)}")
            if abs(hi - lo) < resolution:
                done[name] = (lo, hi)
    return done


def _check_stone(cfg, name: str, heights, fx, x0: float, x1: float, x_f: float):
    """A ConfigError unless, at each end of the bracket (`heights`, their footfall
    positions `fx`), one footfall landed on the stone and the next past it."""
    for h, good, f in zip(heights, stone_holds(fx, x0, x1), fx):
        if not good:
            got = ", ".join("none" if np.all(np.isnan(f[k])) else
                            f"{np.nanmean(f[k]) - x_f:+.4f} m" for k in (1, 2))
            raise ConfigError(
                f"{cfg.path}: {name} at {h:+.4f} m: the stone spans "
                f"{x0 - x_f:+.4f} .. {x1 - x_f:+.4f} m from the foot that "
                f"landed, the next two footfalls land at {got}: not one "
                "footfall on the stone and the next past it (try --block "
                "plateau)")
