"""The command line's text tables (stdout)."""

from __future__ import annotations

import json


def print_cellmap(summary, as_json) -> None:
    if as_json:
        print(json.dumps(summary))
        return
    print(f"walker: {summary['walker']}   cells: {summary['cells']}   "
          + ", ".join(f"{k} {v}" for k, v in summary["outcomes"].items()))
    if not summary["gaits"]:
        print("no stable periodic gait found")
    step = "cycle" if summary.get("per") == "cycle" else "step"
    for k, g in enumerate(summary["gaits"]):
        print(f"gait {k}: speed {g['speed']:.4f} m/s, {step} length {g['step_length']:.4f} m, "
              f"{step} period {g['step_period']:.4f} s, {g['cells']} cells")


def print_multipliers(r):
    """The Floquet multipliers of a converged fixed point and its stability (the
    multipliers below 1e-6 in modulus, the flow's among them, counted, not
    listed)."""
    from .._studies._floquet import stability_verdict

    big = [(z, m) for z, m in zip(r["multipliers"], r["moduli"]) if m >= 1e-6]
    small = len(r["moduli"]) - len(big)
    print("  Floquet multipliers (modulus): " + ", ".join(
        f"{complex(*z):.4g} ({m:.3g})" for z, m in big) +
        (f", and {small} below 1e-6 (the flow's among them)" if small else ""))
    print(f"  stability: {stability_verdict(r['moduli'])}")


def print_branch(r: dict) -> None:
    """The table of a continuation result (see `jaxwalk continue`)."""
    from .._studies._continuation import branch_table

    name = r["param"]
    print(f"walker: {r['walker']}   {name}: {r['start']:g} -> {r['to']:g}   "
          f"method: {r['method']}")
    print(f"{'#':>3} {name:>18} {'speed':>9} {'length':>9} {'period':>9} "
          f"{'max|m|':>7}  note")

    def num(x, f=".5f"):
        return format(x, f) if x is not None else "-"

    for k, (lam, v, sl, per, mm, stable, event) in enumerate(branch_table(r)):
        note = event or ("" if stable else "unstable" if mm is not None else "no gait")
        print(f"{k + 1:>3} {lam:>18.6g} {num(v):>9} {num(sl):>9} {num(per):>9} "
              f"{num(mm, '.3f'):>7}  {note}")
    if r["method"] == "study":
        print("reached the target" if r["reached"] else
              f"no stable periodic gait at {name} = {r['failed_at']:g}: the target is "
              "declared to have none")
    else:
        print(f"branch: {r['end']}" + "".join(
            f"; {e['kind']} at {e['param']:.6g}" for e in r["events"]))


def print_sweep(r: dict, cfg, name: str) -> None:
    """The sweep's table: a gait's figures per value, or (a redesign sweep) the
    optimum's design and step heights per value."""
    if r.get("redesign"):
        names = [c for c in r["columns"] if "." in c]
        print(f"walker: {r['walker']}   sweep of {name}, the design re-optimised at each "
              "value; step heights on a stone one footfall wide")
        print(f"{name:>18} {'outcome':>9} " + " ".join(f"{n.rpartition('.')[2]:>10}"
                                                     for n in names)
              + f" {'objective':>10} {'length':>7} {'period':>7} {'step-up':>8} "
              f"{'step-down':>9}")
        for p in r["points"]:
            if p["outcome"] != "periodic":
                print(f"{p['value']!s:>18} {p['outcome']:>9}")
                continue

            def lim(k, w):
                return format(p[k], f">+{w}.4f") if p[k] is not None else f"{'-':>{w}}"
            print(f"{p['value']!s:>18} {p['outcome']:>9} "
                  + " ".join(f"{p[n]:>10.5g}" for n in names)
                  + f" {p['objective']:>10.3e} {p['step_length']:>7.4f} "
                  f"{p['step_period']:>7.4f} {lim('step_up', 8)} {lim('step_down', 9)}")
        return
    heads = list(cfg.walker.headline)
    print(f"walker: {r['walker']}   sweep of {name}")
    print(f"{name:>18} {'outcome':>9} {'speed':>8} {'length':>8} {'period':>8} "
          f"{'mCOT':>8} {'Froude':>7} " + " ".join(f"{h:>8}" for h in heads))
    for p in r["points"]:
        def num(k, f=".4f"):
            return format(p[k], f) if p.get(k) is not None else "-"
        print(f"{p['value']!s:>18} {p['outcome']:>9} {num('speed'):>8} "
              f"{num('step_length'):>8} {num('step_period'):>8} {num('mcot'):>8} "
              f"{num('froude', '.3f'):>7} " + " ".join(f"{num(h):>8}" for h in heads))
    if r["length_exponent"] is not None:
        print(f"step length ~ speed^{r['length_exponent']:.3f} over the gaits")
