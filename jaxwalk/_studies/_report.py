r"""Gait reports: speed, step, cost of transport, Froude number, double support and
the energy balance of one periodic step by source (`jaxwalk report`).

A gait is given by a Poincare section state (the start of a double support). The
report rolls out one step (with `periodicity.per = "cycle"`: one gait cycle of two
footfalls, every figure below the cycle's) from it with [`EnergyAccounting`][jaxwalk._sim._energy.
EnergyAccounting] and reads:

- `speed`, `step_length`, `step_period` of that step;
- `mcot`: mechanical cost of transport, input work over weight times distance
  (the hip's displacement along the ground); for a passive walker the input is the
  gravity work and the value must equal sin(gamma) (`mcot_expected`); for a
  powered walker it is the positive work of its powered actuators (ankle and hip;
  the knee locks are passive devices, their work is an input of the balance but
  not of the cost);
- `froude`: v / sqrt(g l), l = the walker's leg length (`Model.ref_length`);
- `double_support`: fraction of the step spent in double support;
- `inputs`: net work of gravity and of each actuator (J) and their shares of the
  total;
- `actuators`: per powered actuator its net and positive work and its share of the
  positive work; `actuator_shares`: the shares summed over both legs (for the
  kneed walker: `ankle push-off` and `hip`);
- `losses`: dissipation by source (J) and shares; `loss_shares`: the shares by
  kind, both legs together (each joint damper, each joint stop, `foot contact`:
  the feet's contact damping and friction);
- `balance`: input work, dissipation, change of stored energy and the residual
  `input - dissipation - change` (J), and the residual relative to the input;
- `marks`: the times of the events the strategies mark (the trailing foot's
  foot-off; the kneed walker's knee lock, knee release and push-off), in seconds
  after the footfall that starts each step, one per footfall (None where it did
  not happen in that step).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from .._config import ConfigError
from .._physics._dynamics import Gates
from .._sim._energy import n_inputs, source_names, stored_energy, with_energy
from .._sim._options import save_slots
from .._sim._rollout import prefetch_simulate, simulate
from .._sim._strategies import (
    OUTCOME_NAMES,
    PHASE_NAMES,
    REASON_NAMES,
    footfall_lead,
    footfall_phase,
    mark_names,
    reason_detail,
)
from ._record import Record
from ._section import PERIOD_UNKNOWN, map_stats, walk_to_gait


@dataclasses.dataclass(frozen=True, eq=False)
class GaitReport(Record):
    """The report of one periodic step or cycle (fields also read as keys, as in
    the JSON of `jaxwalk report --json`): `walker`, `per` (`footfall`: one step;
    `cycle`: the gait cycle of two footfalls, every figure the cycle's), and the
    figures of the module doc: `speed`, `step_length`, `step_period`, `mcot`,
    `mcot_expected`, `froude`, `double_support`, `inputs`, `actuators`,
    `actuator_shares`, `losses`, `loss_shares`, `balance`, `marks`."""

    walker: str
    per: str
    speed: float
    step_length: float
    step_period: float
    mcot: float
    mcot_expected: float | None
    froude: float
    double_support: float
    inputs: dict
    actuators: dict
    actuator_shares: dict
    losses: dict
    loss_shares: dict
    balance: dict
    marks: dict = dataclasses.field(default_factory=dict)


def step_report(cfg, section_state, lead: int = 0, *,
                period_hint: float | None = None) -> GaitReport:
    """The report ([`GaitReport`][jaxwalk.GaitReport]) of the step that starts at
    `section_state` (lead 0: the left foot just landed, 1: the right). With
    `periodicity.per = "cycle"` it is the report of the gait cycle of two
    footfalls from there, in one rollout (works, losses and double support over
    both; `period_hint`: the cycle's period), and `per` says which."""
    return _report(cfg, *_step_rollout(cfg, section_state, lead, period_hint))


def _step_rollout(cfg, section_state, lead, period_hint, save_dt=None, model=None):
    """The rollout of the report's step or cycle (its trajectory sampled every
    `save_dt` seconds, or not at all): (model with the energy accounting, start
    state, rollout result, footfalls). `model`: that model where the caller has
    built it ([`_report_rollout`][])."""
    model, opts, k = _report_rollout(cfg, period_hint, save_dt, model)
    y0 = jnp.asarray(section_state, dtype=float)
    return model, y0, jax.device_get(simulate(model, y0, opts, footfall_phase(lead))), k


def _report_rollout(cfg, period_hint, save_dt=None, model=None):
    """(the model with the energy accounting, the options of the report's
    rollout, its footfalls): one step, or a cycle of two, of about `period_hint`
    seconds each (traced: the program does not depend on it unless the
    trajectory is sampled, whose slots it sizes)."""
    model = with_energy(cfg.model()) if model is None else model
    k = 2 if cfg.options.per == "cycle" else 1
    t_max = 4.0 * period_hint if period_hint else cfg.options.t_max
    saving = {"n_save": 0} if save_dt is None else {
        "save_dt": save_dt, "n_save": save_slots(math.ceil(t_max / save_dt) + 2)}
    opts = dataclasses.replace(cfg.options, max_steps=k, stop_when_periodic=False,
                               t_max=t_max, **saving)
    return model, opts, k


def _report(cfg, model, y0, res, k: int) -> GaitReport:
    st = model.structure
    if int(res.n_steps) < k:
        raise ConfigError(f"{cfg.walker.name}: the {'cycle' if k == 2 else 'step'} from "
                          "this section state did not complete "
                          f"({OUTCOME_NAMES[int(res.outcome)]})")
    names = source_names(st)
    n_in = n_inputs(st)
    # cumulative since t = 0, the first section: at the k-th section, the k steps'
    e = np.asarray(res.memory["energy_sections"][1])
    pos = np.asarray(res.memory["positive_sections"][1])
    on = Gates.all_on(st)
    y1 = jnp.asarray(res.section_y[k])
    change = float(stored_energy(model, y1, on) - stored_energy(model, y0, on))
    w_in = float(np.sum(e[:n_in]))
    loss = float(np.sum(e[n_in:]))
    speed, length, period = map_stats(res, k)  # one step, or the cycle of two
    distance = speed * period
    weight = float(model.total_mass) * float(model.ground.gravity)
    powered = [j for j, p in enumerate(st.actuator_powered) if p]
    passive = not powered
    work = w_in if passive else float(np.sum(pos[powered]))
    if k == 1:  # the step starts at t = 0 in double support
        t_single = float(res.memory["t_single"])
        ds = t_single / period if math.isfinite(t_single) else float("nan")
    else:
        ds = float(res.memory["t_double"]) / period

    def shares(vals, total):
        return {n: {"joules": float(v), "share": float(v / total) if total else None}
                for n, v in vals}

    actuators, groups = {}, {}
    for j in powered:
        name = st.actuator_names[j]
        actuators[name] = {"net_joules": float(e[1 + j]), "positive_joules": float(pos[j]),
                           "share": float(pos[j] / work) if work else None}
        side_free = _side(name)
        groups[side_free] = groups.get(side_free, 0.0) + float(pos[j])

    return GaitReport(
        walker=cfg.walker.name,
        per=cfg.options.per,
        speed=speed,
        step_length=length,
        step_period=period,
        mcot=work / (weight * distance),
        mcot_expected=math.sin(float(model.ground.slope)) if passive else None,
        froude=speed / math.sqrt(float(model.ground.gravity) * float(model.ref_length)),
        double_support=ds,
        inputs=shares(zip(names[:n_in], e[:n_in]), w_in),
        actuators=actuators,
        actuator_shares={g: (v / work if work else None) for g, v in groups.items()},
        losses=shares(zip(names[n_in:], e[n_in:]), loss),
        loss_shares=loss_groups(st, e[n_in:], loss),
        balance={"input": w_in, "dissipation": loss, "stored_change": change,
                 "residual": w_in - loss - change,
                 "relative_residual": (w_in - loss - change) / w_in if w_in else None},
        marks=step_marks(st, res, k),
    )


def step_marks(st, res, k: int) -> dict:
    """`{name: [seconds after footfall j - 1 of the mark in step j, j = 1..k]}`
    of a rollout's first `k` steps (None where the step has none)."""
    t = np.asarray(res.section_t)
    rows = np.asarray(res.step_marks)[1:k + 1] - t[:k, None]
    return {m: [_num(rows[j, i]) for j in range(k)] for i, m in enumerate(mark_names(st))}


def _side(name: str) -> str:
    return name.removeprefix("left ").removeprefix("right ")


def loss_groups(st, losses, total) -> dict:
    """Shares of the dissipation by kind, both legs together: each joint
    damper (`ankle damping`), each joint stop (`knee stop`), and the feet's
    contact damping and friction together (`foot contact`)."""
    keys = ([f"{_side(n)} damping" for n in st.torsion_names]
            + [_side(n) for n in st.stop_names]
            + ["foot contact"] * (2 * len(st.contact_names)))
    out: dict = {}
    for key, v in zip(keys, losses):
        out[key] = out.get(key, 0.0) + float(v)
    return {k: (v / total if total else None) for k, v in out.items()}


def step_energy_breakdown(cfg, *, save_dt: float = 2e-4):
    """Cumulative loss by source over one periodic step of the gait that the
    config's initial state walks into, and that gait's report (one rollout for
    both): `({source: (t, joules)}, report)`, the input of
    [`jaxwalk.plots.energy`][].

    The curves are the accounting's cumulative energies (see
    `jaxwalk._sim._energy`) sampled every `save_dt` seconds and at the end of the
    step, so they end at the step's totals (the report's, or with
    `periodicity.per = "cycle"` those of the cycle's first footfall)."""
    g = walk_to_gait(cfg, "the energy plot needs a gait")
    model, y0, res, k = _step_rollout(cfg, g.section_state, g.lead, g.step_period,
                                      save_dt)
    report = _report(cfg, model, y0, res, k)
    tr = res.trajectory
    n = int(tr.count)
    t, cum = np.asarray(tr.t)[:n], np.asarray(tr.energy)[:n]
    end = float(res.section_t[1])
    keep = t <= end
    t = np.append(t[keep], end)
    cum = np.concatenate([cum[keep], np.asarray(res.memory["energy_sections"])[1:2]])
    names = source_names(model.structure)
    n_in = n_inputs(model.structure)
    return {names[i]: (t - t[0], cum[:, i]) for i in range(n_in, len(names))}, report


def config_report(cfg) -> list[GaitReport]:
    """Reports of the gait the config's initial state walks into (a list of one),
    or a ConfigError when it reaches none. The report's program is made ready
    while the walk runs."""
    model, opts, _ = _report_rollout(cfg, PERIOD_UNKNOWN)
    prefetch_simulate(model, opts)
    g = walk_to_gait(cfg, "report a cell map result instead")
    return [_report(cfg, *_step_rollout(cfg, g.section_state, g.lead, g.step_period,
                                        model=model))]


def cellmap_report(cfg, gaits: list) -> list[GaitReport]:
    """Reports of the gaits of a cell map summary (their section states)."""
    return [step_report(cfg, g["section_state"], footfall_lead(g["section_phase"]),
                        period_hint=g["step_period"]) for g in gaits]


def format_report(reports: list) -> str:
    lines = []
    for k, r in enumerate(reports):
        step = "cycle" if r.get("per") == "cycle" else "step"
        lines.append(f"gait {k} ({r['walker']}): speed {r['speed']:.4f} m/s, {step} "
                     f"{r['step_length']:.4f} m in {r['step_period']:.4f} s")
        exp = f" (sin(gamma) = {r['mcot_expected']:.5f})" if r["mcot_expected"] is not None else ""
        lines.append(f"  mCOT {r['mcot']:.5f}{exp}, Froude {r['froude']:.4f}, double "
                     f"support {100 * r['double_support']:.1f} % of the {step}")
        lines.append(f"  {'input':<28} {'J':>10} {'share':>7}")
        for n, v in r["inputs"].items():
            lines.append(f"  {n:<28} {v['joules']:>10.4f} {_pct(v['share'])}")
        if r["actuators"]:
            lines.append(f"  {'actuator (positive work)':<28} {'J':>10} {'share':>7}")
            for n, v in r["actuators"].items():
                lines.append(f"  {n:<28} {v['positive_joules']:>10.4f} {_pct(v['share'])}")
            lines.append("  " + ", ".join(f"{g} {_pct(v).strip()}"
                                          for g, v in r["actuator_shares"].items()))
        lines.append(f"  {'loss':<28} {'J':>10} {'share':>7}")
        for n, v in r["losses"].items():
            lines.append(f"  {n:<28} {v['joules']:>10.4f} {_pct(v['share'])}")
        lines.append("  " + ", ".join(f"{g} {_pct(v).strip()}"
                                      for g, v in r["loss_shares"].items()))
        marks = {m: v for m, v in (r.get("marks") or {}).items()
                 if any(x is not None for x in v)}
        if marks:
            lines.append(f"  events, s after the {'footfall' if step == 'step' else 'footfalls'}"
                         ": " + ", ".join(
                             f"{m} " + " / ".join("-" if x is None else f"{x:.4f}" for x in v)
                             for m, v in marks.items()))
        b = r["balance"]
        lines.append(f"  balance: input {b['input']:.5f} J = dissipation "
                     f"{b['dissipation']:.5f} J + stored change {b['stored_change']:.2e} J "
                     f"(residual {b['residual']:.1e} J)")
    return "\n".join(lines)


def _pct(x):
    return f"{100 * x:6.1f}%" if x is not None else "      -"


def _num(x):
    """A float, or None where it is not finite (JSON has no NaN)."""
    x = float(x)
    return x if math.isfinite(x) else None


def result_summary(cfg, res) -> dict:
    """The JSON-ready summary of one rollout (see `jaxwalk simulate --json`)."""
    n = int(res.n_steps)
    # the marked events' times since each step's footfall (s; None: not in it)
    st = cfg.model().structure
    marks = step_marks(st, res, n)
    steps = [
        {
            "length": _num(res.step_length[k]),
            "period": _num(res.step_period[k]),
            "speed": _num(res.step_speed[k]),
            "marks": {m: v[k - 1] for m, v in marks.items()},
        }
        for k in range(1, n + 1)
    ]
    outcome = OUTCOME_NAMES[int(res.outcome)]
    gait = None
    if outcome == "periodic":
        gait = {
            "step_length": _num(res.gait_length),
            "step_period": _num(res.gait_period),
            "speed": _num(res.gait_speed),
        }
    last = n
    section = np.asarray(res.section_y[last]).tolist()
    lead = int(res.section_lead[last])
    return {
        "walker": cfg.walker.name,
        "outcome": outcome,
        "reason": REASON_NAMES[int(res.reason)],
        # what the reason names: the guard, phase or coordinate ("" if nothing)
        "reason_detail": reason_detail(st, int(res.reason), int(res.reason_detail)),
        "steps": steps,
        "gait": gait,
        "per": cfg.options.per,  # the gait's step: one footfall, or a cycle of two
        "section_state": section,
        "section_phase": PHASE_NAMES[footfall_phase(lead)],
        "t_end": _num(res.t_end),
        "integration_steps": {"accepted": int(res.n_accepted), "rejected": int(res.n_rejected)},
    }
