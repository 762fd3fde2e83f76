r"""Charts of the studies: the energy of a step by source, a continuation branch,
a sweep.
"""

from __future__ import annotations

import numpy as np

from . import _common
from ._common import GAIT_COLOURS, NEUTRAL, PlotError, _plt


def energy(breakdown: dict, out: str, *, title: str = "") -> str:
    """Cumulative energy loss by source within one step.

    `breakdown` maps each source name to `(t, cumulative_joules)` arrays over the
    step (time from the start of the step); the sources are drawn as stacked
    areas and their total as a line. The energy accounting of the rollouts
    (`jaxwalk report`) provides such a breakdown; any dict of that form works."""
    plt = _plt()
    if not breakdown:
        raise PlotError("energy: no sources to draw")
    fig, ax = plt.subplots(figsize=(9, 5))
    peak = max(float(np.max(np.abs(v[1]))) for v in breakdown.values())
    # sources below 1e-4 of the largest are left out (listed as zero in reports)
    names = [n for n in breakdown if np.max(np.abs(breakdown[n][1])) > 1e-4 * peak]
    names = names or list(breakdown)
    t = np.asarray(breakdown[names[0]][0], float)
    vals = [np.interp(t, *map(np.asarray, breakdown[n])) for n in names]
    colours = [GAIT_COLOURS[k % len(GAIT_COLOURS)] for k in range(len(names))]
    ax.stackplot(t, *vals, labels=names, colors=colours, alpha=0.8)
    ax.plot(t, np.sum(vals, 0), color=NEUTRAL, lw=1.5, label="total")
    ax.set_xlabel("time in the step (s)")
    ax.set_ylabel("cumulative energy loss (J)")
    ax.set_title(title or "energy loss by source within one step")
    ax.legend(loc="upper left")
    fig.tight_layout()
    return _common.saved(fig, out)


def branch(result: dict, out: str) -> str:
    """A continuation in one parameter (`jaxwalk continue`): speed and step period
    along the branch, and the largest Floquet multiplier's modulus (arclength;
    stable points solid, unstable hollow, folds and other crossings marked), or the
    study's points with the failed one crossed out."""
    plt = _plt()
    pts = result["points"]
    lam = np.array([p["param"] for p in pts], float)
    num = lambda k: np.array([np.nan if p.get(k) is None else p[k] for p in pts], float)  # noqa: E731
    arclength = result["method"] == "arclength"
    rows = 3 if arclength else 2
    fig, axes = plt.subplots(rows, 1, figsize=(8, 2.6 * rows + 0.6), sharex=True)
    stable = np.array([bool(p.get("stable", p.get("outcome") == "periodic")) for p in pts])
    for ax, key, label in zip(axes, ("speed", "step_period", "max_modulus"),
                              ("speed (m/s)", "step period (s)", "max |multiplier|")):
        y = num(key)
        ax.plot(lam, y, color=NEUTRAL, lw=1.2)
        ax.plot(lam[stable], y[stable], "o", color=GAIT_COLOURS[0], ms=5, label="stable")
        if arclength and (~stable).any():
            ax.plot(lam[~stable], y[~stable], "o", mfc="none", color=GAIT_COLOURS[1],
                    ms=6, label="unstable")
        for v in lam[~stable] if not arclength else ():
            ax.axvline(v, color=GAIT_COLOURS[2], lw=1.2, ls=":", label="no periodic gait")
        for e in result.get("events", []):
            ax.axvline(e["param"], color=GAIT_COLOURS[2], lw=1, ls="--")
        ax.set_ylabel(label)
    if arclength:
        axes[2].axhline(1.0, color="0.5", lw=1)
        for e in result.get("events", []):
            axes[2].annotate(e["kind"], (e["param"], 1.0), textcoords="offset points",
                             xytext=(3, 4), fontsize=9)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel(result["param"])
    how = "pseudo-arclength" if arclength else "the study's scheme"
    fig.suptitle(f"{result['walker']} walker: gait continued in {result['param']} ({how})")
    fig.tight_layout()
    return _common.saved(fig, out)


def sweep(result: dict, out: str) -> str:
    """A parameter sweep (`jaxwalk sweep`): speed and step period against the
    swept value (values without a gait marked on the axis), and mCOT against
    Froude number over the gaits. A redesign sweep (speed and period held by the
    design) shows the optimum's first design variable, its step-height limits and
    its mCOT against the value instead."""
    plt = _plt()
    pts = result["points"]
    if all(isinstance(p["value"], int | float) for p in pts):
        pts = sorted(pts, key=lambda p: p["value"])
    gaits = [p for p in pts if p["outcome"] == "periodic"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    labels = [str(p["value"]) for p in pts]
    numeric = all(isinstance(p["value"], int | float) for p in pts)
    xs = [p["value"] for p in pts] if numeric else list(range(len(pts)))
    xg = [x for x, p in zip(xs, pts) if p["outcome"] == "periodic"]

    def no_gait(ax):  # the values without a gait, marked on the value axis
        for x, p in zip(xs, pts):
            if p["outcome"] != "periodic":
                ax.axvline(x, color=GAIT_COLOURS[2], ls=":", lw=1.2)

    for ax, key, label in zip(axes[:2], ("speed", "step_period"),
                              ("speed (m/s)", "step period (s)")):
        ax.plot(xg, [p[key] for p in gaits], "o-", color=GAIT_COLOURS[0])
        no_gait(ax)
        ax.set_xlabel(result["param"])
        ax.set_ylabel(label)
        if not numeric:
            ax.set_xticks(xs, labels)
    if result.get("redesign"):
        names = [c for c in result["columns"] if "." in c]  # the design variables
        ax = axes[0]
        ax.clear()
        ax.plot(xg, [p[names[0]] for p in gaits], "o-", color=GAIT_COLOURS[0])
        no_gait(ax)
        ax.set_xlabel(result["param"])
        ax.set_ylabel(f"optimum {names[0]}")
        ax = axes[1]
        ax.clear()
        for key, mark, colour, label in (("step_up", "^-", 0, "largest step-up"),
                                          ("step_down", "v-", 1, "deepest step-down")):
            ax.plot(xg, [np.nan if p[key] is None else p[key] for p in gaits], mark,
                    color=GAIT_COLOURS[colour], label=label)
        ax.axhline(0.0, color="0.6", lw=0.8)
        no_gait(ax)
        ax.set_xlabel(result["param"])
        ax.set_ylabel("step height (m)")
        ax.legend(fontsize=8)
    ax = axes[2]
    if result.get("redesign"):
        ax.plot(xg, [p["mcot"] for p in gaits], "o-", color=GAIT_COLOURS[1])
        no_gait(ax)
        ax.set_xlabel(result["param"])
    else:
        ax.plot([p["froude"] for p in gaits], [p["mcot"] for p in gaits], "o",
                color=GAIT_COLOURS[1])
        ax.ticklabel_format(useOffset=False)
        for p in gaits:
            ax.annotate(str(p["value"]), (p["froude"], p["mcot"]),
                        textcoords="offset points", xytext=(4, 3), fontsize=8)
        ax.set_xlabel("Froude number v / sqrt(g l)")
    ax.set_ylabel("mCOT")
    exponent = None if result.get("redesign") else result.get("length_exponent")
    fig.suptitle(f"{result['walker']} walker: sweep of {result['param']}"
                 + (f" (step length ~ v^{exponent:.2f})" if exponent is not None else ""))
    fig.tight_layout()
    return _common.saved(fig, out)
