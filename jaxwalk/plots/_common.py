r"""What every picture shares: colours (left blue, right red; outcomes and gaits),
the figure's resolution, the headless matplotlib and the atomic save, the
parameter lines of titles, and the error of a bad input.
"""

from __future__ import annotations

import os
import textwrap

from .. import _io

LEFT, RIGHT, NEUTRAL = "#1f5fbf", "#d6402b", "#333333"
OUTCOME_COLOURS = {
    "periodic": "#2e9e4f",
    "fell": "#cfcfcf",
    "timeout": "#f2a93b",
    "walking": "#f2a93b",  # still walking at t_max: counted as timeout
    "diverged": "#6a3d9a",
}
GAIT_COLOURS = ("#2e9e4f", "#1f5fbf", "#d6402b", "#f2a93b", "#6a3d9a", "#17becf",
                "#8c564b", "#e377c2", "#bcbd22", "#7f7f7f")
NO_GAIT = "#e6e6e6"
NO_GAIT_LINE = "#a8a8a8"  # the same on a line plot, where the fill colour vanishes
DPI = 100


class PlotError(ValueError):
    """Bad input to a plot (one line, like `ConfigError`)."""


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update({
        "font.size": 11, "axes.titlesize": 12, "axes.labelsize": 11,
        "legend.fontsize": 9, "figure.dpi": DPI, "savefig.dpi": DPI,
        "axes.grid": True, "grid.alpha": 0.3,
    })
    return plt


def _write(fig, out: str) -> str:
    """Write a figure atomically (format from the extension); returns `out`."""
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fmt = os.path.splitext(out)[1].lstrip(".").lower() or "png"
    with _io.atomic_path(out) as tmp:
        fig.savefig(tmp, format=fmt, metadata={"Software": None} if fmt == "png" else None)
    _plt().close(fig)
    return out


def _title(cfg, what: str) -> str:
    w = cfg.walker
    bits = [f"slope {cfg.params['slope_deg']:g} deg"]
    for key in w.headline:
        p = w.params[key]
        # the parameter's meaning beside its symbol: "b = 0.193 m (leg centre of
        # mass below the hip)", its doc up to a parenthesis or a semicolon
        doc = p.doc.split(" (")[0].split(";")[0].strip()
        bits.append(f"{key} = {cfg.params[key]:g}{' ' + p.unit if p.unit != '-' else ''}"
                    + (f" ({doc})" if doc else ""))
    # the parameters' line wrapped to a narrow picture's width
    return f"{w.name} walker, {what}\n" + "\n".join(textwrap.wrap(", ".join(bits), 64))


def saved(fig, out: str) -> str:
    """Save `fig` to `out` through the package's `jaxwalk.plots._save` (`_write`,
    looked up when called, so that a test can stand in for it to see the
    figure); returns `out`."""
    from . import _save

    return _save(fig, out)
