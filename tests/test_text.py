"""The command line's text tables on constructed results: each figure a reader
looks for is in its place and formatted as the table says (a table that drops a
row, a column or the stability verdict fails here)."""

from jaxwalk import load_config
from jaxwalk.internal import (
    format_report,
    print_cellmap,
    print_multipliers,
    print_sweep,
)


def test_cellmap_table(capsys):
    summary = {"walker": "compass", "cells": 384, "per": "footfall",
               "outcomes": {"periodic": 120, "fell": 250, "timeout": 14, "diverged": 0},
               "gaits": [{"speed": 0.42981, "step_length": 0.21012, "step_period": 0.48906,
                          "cells": 120}]}
    print_cellmap(summary, False)
    out = capsys.readouterr().out.splitlines()
    assert out[0] == ("walker: compass   cells: 384   periodic 120, fell 250, timeout 14, "
                      "diverged 0")
    assert out[1] == ("gait 0: speed 0.4298 m/s, step length 0.2101 m, step period "
                      "0.4891 s, 120 cells")
    print_cellmap({**summary, "gaits": [], "per": "cycle"}, False)
    assert capsys.readouterr().out.splitlines()[1] == "no stable periodic gait found"


def test_multiplier_table_and_verdict(capsys):
    m = [complex(0.61, 0.2), complex(0.61, -0.2), complex(-0.05, 0), complex(1e-9, 0)]
    r = {"multipliers": [[z.real, z.imag] for z in m], "moduli": [abs(z) for z in m]}
    print_multipliers(r)
    line, verdict = capsys.readouterr().out.splitlines()
    # three listed with their moduli; the one below 1e-6 (the flow's) counted
    assert line == ("  Floquet multipliers (modulus): 0.61+0.2j (0.642), 0.61-0.2j (0.642), "
                    "-0.05+0j (0.05), and 1 below 1e-6 (the flow's among them)")
    assert verdict == ("  stability: stable (every multiplier but the flow's inside the "
                       "unit circle; largest modulus 0.642)")
    r["moduli"][0] = r["moduli"][1] = 1.2
    print_multipliers(r)
    assert capsys.readouterr().out.splitlines()[1].startswith(
        "  stability: unstable (2 multipliers outside")


def test_sweep_table(capsys):
    cfg = load_config("configs/compass.toml")
    pts = [{"value": v, "outcome": "periodic", "speed": s, "step_length": s * 0.49,
            "step_period": 0.49, "mcot": 0.0358, "froude": s / 2.0,
            **{h: 0.1 for h in cfg.walker.headline}} for v, s in ((1.5, 0.38), (2.5, 0.47))]
    pts.append({"value": 4.0, "outcome": "fell"})
    print_sweep({"walker": "compass", "points": pts, "length_exponent": 0.987}, cfg,
                "ground.slope_deg")
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "walker: compass   sweep of ground.slope_deg"
    rows = out[2:5]
    assert rows[0].split()[:6] == ["1.5", "periodic", "0.3800", "0.1862", "0.4900", "0.0358"]
    assert rows[2].split() == ["4.0", "fell", "-", "-", "-", "-", "-"] + ["-"] * len(
        cfg.walker.headline)
    assert out[-1] == "step length ~ speed^0.987 over the gaits"


def test_report_table():
    r = {"walker": "compass", "per": "footfall", "speed": 0.42981, "step_length": 0.21012,
         "step_period": 0.48906, "mcot": 0.035779, "mcot_expected": 0.035773,
         "froude": 0.2143, "double_support": 0.0123,
         "inputs": {"gravity": {"joules": 0.9476, "share": 1.0}}, "actuators": {},
         "losses": {"right foot contact damping": {"joules": 0.8496, "share": 0.8966},
                    "right foot friction": {"joules": 0.0980, "share": 0.1034}},
         "loss_shares": {"contact damping": 0.8966, "friction": 0.1034},
         "balance": {"input": 0.9476, "dissipation": 0.9476, "stored_change": -1.2e-5,
                     "residual": 4.7e-7}}
    lines = format_report([r]).splitlines()
    assert lines[0] == "gait 0 (compass): speed 0.4298 m/s, step 0.2101 m in 0.4891 s"
    assert lines[1] == ("  mCOT 0.03578 (sin(gamma) = 0.03577), Froude 0.2143, double "
                        "support 1.2 % of the step")
    body = "\n".join(lines)
    for name, v in r["losses"].items():
        assert f"{name:<28} {v['joules']:>10.4f}" in body
    assert lines[-1] == ("  balance: input 0.94760 J = dissipation 0.94760 J + stored "
                         "change -1.20e-05 J (residual 4.7e-07 J)")
