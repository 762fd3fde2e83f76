"""The options of a rollout ([`RolloutOptions`][]): a plain dataclass, so that a
config is read and checked without JAX; `jaxwalk._sim._strategies` registers it
as a pytree (its float fields the leaves) when the simulation is imported."""

from __future__ import annotations

import dataclasses

# The float options and the chunk length: traced, so that a new time budget,
# tolerance or threshold (a gait's period sets `t_max` in a step map) or another
# chunk runs the same compiled program.
TRACED_OPTIONS = ("rtol", "atol", "dt_max", "dt0", "dt_min", "t_max", "force_threshold",
                  "off_height",
                  "phase_timeout", "min_hip_height", "max_rate", "eps_check", "save_dt",
                  "chunk")
# The shapes and solver choices: static, a change compiles a new program.
STATIC_OPTIONS = ("solver", "stages", "n_check", "per", "stop_when_periodic", "max_steps",
                  "n_save", "exact_sections", "locate_events", "start")
# What the periodicity test compares: footfalls, or gait cycles of two footfalls.
PERIODICITY_PER = ("footfall", "cycle")
# Where a rollout's phase and switches come from: the phase it is given (a
# footfall), or the state it starts in.
START_FROM = ("footfall", "state")
# When a locked knee frees (`KneeLock.unlock`, the walkers' `knee_unlock`): here,
# with the other choices a config reads before JAX is imported.
KNEE_UNLOCK = ("foot_off", "heel_strike", "impact_end", "quiet")


def save_slots(n: int) -> int:
    """Trajectory slots (`n_save`) for at least `n` samples: the next power of
    two, at least 64. `n_save` is a shape, so a count computed from a gait's
    period or a time budget would compile a new program for every gait; rounded
    up, nearby gaits share one (the trajectory's `count` says how many samples
    were written)."""
    return max(64, 1 << (max(int(n), 1) - 1).bit_length())


@dataclasses.dataclass(frozen=True)
class RolloutOptions:
    """Options of a rollout: a pytree whose float fields and chunk length
    (`TRACED_OPTIONS`: the tolerances, step sizes, `t_max`, thresholds,
    `eps_check`, `save_dt`, `chunk`) are its leaves, traced by `jax.jit`, and whose
    shapes and solver choices (`solver`, `stages`, `n_check`, `stop_when_periodic`,
    `max_steps`, `n_save`, `exact_sections`, `locate_events`) are static: changing one of those
    compiles a new program, changing a traced field does not (`per` is static
    too). Under `eqx.filter_jit`, pass [`traced`][] options (its leaves are
    arrays).

    **Integration.** `solver`: "dopri5" | "tsit5" | "bosh3" (diffrax explicit RK);
    `stages`: "unrolled" (the default: the stages written out, the cheapest
    steps at large batches) | "loop" (a loop over one vector field evaluation:
    about half the compilation, and cheaper steps at small batches: the step
    maps' choice; see `jaxwalk._sim._solvers`), the same method to rounding;
    `rtol`, `atol`: error tolerances of the PID step-size controller; `dt_max`:
    largest step (s); `dt0`: first step (s); `dt_min`: a step below this means the
    rollout diverged; `t_max`: simulated time budget (s).

    **Events.** `force_threshold`: a foot is loaded when its normal force exceeds
    this (N); `off_height`: where > 0 (m), a loaded foot stays loaded until its
    force is at most the threshold *and* every contact of it is this far above
    the ground, so that a heel's rebound or a chattering contact, whose force
    drops to zero for an instant without the foot leaving the ground, fires no
    foot-off (0, the default: the foot-off is the force's fall alone; the
    foot-above event also asks for this clearance); `phase_timeout`: a phase longer than this (s) ends the rollout as
    `timeout`; `min_hip_height`: fall when the hip is lower than this fraction of the
    leg length above the ground; `max_rate`: any generalised velocity above this
    (m/s or rad/s) means the rollout diverged.

    **Periodicity.** `n_check` (N_c) steps whose average speeds have a standard
    deviation below `eps_check` (eps_c, m/s) make the gait periodic;
    `stop_when_periodic` ends the rollout there; `max_steps` sizes the per-step
    record (the rollout ends as `walking` when it is full). `per`: what a "step"
    of the test and of the gait's statistics is: one footfall (`"footfall"`) or a
    gait cycle of two footfalls (`"cycle"`: after each footfall, the cycle that
    ends there; its length and period are the two footfalls' sums and its speed
    the hip's displacement over it), so that a gait whose footfalls alternate
    (period two) is periodic per cycle.

    **Saving.** `n_save` samples of the trajectory every `save_dt` seconds (0 = none).

    **Chunks.** `chunk`: integration steps between two copies of the pending
    sections into the per-step record (a cost knob; results do not depend on it).

    **Sections.** `exact_sections`: locate each Poincare section by Newton's method
    on the landing foot's depth along the solver's dense output (the step map's
    setting, see [`jaxwalk._studies._section`][]) instead of the linear interpolation of
    the depth between the step's ends (the cell map's: cheaper, and as accurate as
    the periodicity test needs).

    **Events.** `locate_events`: cut each integration step at the earliest
    crossing of an event function in it, found on the dense output, so that
    every switch happens at the time its condition changes and the state after
    it is a smooth function of the start (see `jaxwalk._sim._events`); False
    switches at the end of the step in which the condition changed (the
    study's scheme: cheaper, and not smooth).

    **Start.** `start`: `"footfall"` (the default): the rollout starts in the
    phase it is given (`phase0`, a footfall: both contacts on, both knees
    locked); `"state"`: the phase and the switches are read from the initial
    state instead, whatever `phase0` says (see
    `jaxwalk._sim._strategies.initial_switches`), so a rollout may start in any
    phase, e.g. just after a rigid heel strike.
    """

    solver: str = "dopri5"
    stages: str = "unrolled"
    rtol: float = 1e-5
    atol: float = 1e-5
    dt_max: float = 1e-4
    dt0: float = 1e-5
    dt_min: float = 1e-10
    t_max: float = 20.0
    force_threshold: float = 1e-6
    off_height: float = 0.0
    phase_timeout: float = 2.0
    min_hip_height: float = 0.5
    max_rate: float = 1e3
    n_check: int = 5
    per: str = "footfall"
    eps_check: float = 5e-5
    stop_when_periodic: bool = True
    max_steps: int = 64
    n_save: int = 0
    save_dt: float = 0.01
    chunk: int = 256
    exact_sections: bool = False
    locate_events: bool = True
    start: str = "footfall"

    def static_key(self) -> tuple:
        """The static fields: what a compiled program depends on."""
        return tuple(getattr(self, k) for k in STATIC_OPTIONS)

    def traced(self) -> RolloutOptions:
        """These options with the traced fields as float64 arrays (traced under
        `eqx.filter_jit`, which keeps Python numbers static; `chunk` counts steps
        and is exact in float64)."""
        import jax.numpy as jnp

        return dataclasses.replace(
            self, **{k: jnp.asarray(getattr(self, k), dtype=float) for k in TRACED_OPTIONS})
