r"""Cell-map pictures: slices of the grid coloured by outcome or gait, and the
convergence of the cells that walked.
"""

from __future__ import annotations

import numpy as np

from . import _common
from ._common import (
    GAIT_COLOURS,
    NO_GAIT,
    NO_GAIT_LINE,
    OUTCOME_COLOURS,
    PlotError,
    _plt,
)
from ._data import CellMapData, load_cellmap


def _axis_label(d: CellMapData, name: str) -> str:
    unit = d.units.get(name, "")
    return f"{name} ({unit})" if unit not in ("-", "") else name


def _axis_value(d: CellMapData, name: str, value) -> str:
    label = _axis_label(d, name)
    if label.endswith(")"):
        name, unit = label[:-1].split(" (", 1)
        return f"{name} = {value:.3g} {unit}"
    return f"{name} = {value:.3g}"


def _gait_name(d: CellMapData, g: int) -> str:
    """'gait 0, 1.249 m/s' (the speed where known)."""
    if g < len(d.gait_speeds) and np.isfinite(d.gait_speeds[g]):
        return f"gait {g}, {d.gait_speeds[g]:.3f} m/s"
    return f"gait {g}"


def _gait_colour(g):
    return GAIT_COLOURS[g % len(GAIT_COLOURS)] if g >= 0 else NO_GAIT


def cellmap_image(cm, out: str, *, by: str = "outcome") -> str:
    """2-D slices of the grid, coloured `by` "outcome" or "gait": the two longest
    axes span each panel, one panel per combination of the other axes."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator

    from .._sim._strategies import OUTCOME_NAMES

    if by not in ("outcome", "gait"):
        raise PlotError(f"by = {by!r}: allowed: outcome, gait")
    d = cm if isinstance(cm, CellMapData) else load_cellmap(cm)
    plt = _plt()
    shape = d.outcome.shape
    order = sorted(range(len(shape)), key=lambda i: (-shape[i], i))
    if len(shape) == 1:
        ix, iy, rest = order[0], None, []
    else:
        ix, iy = order[0], order[1]
        rest = [i for i in range(len(shape)) if i not in (ix, iy) and shape[i] > 1]
    if by == "outcome":
        names = ["periodic", "fell", "timeout", "diverged"]
        code = np.vectorize(lambda c: names.index(
            "timeout" if OUTCOME_NAMES[c] == "walking" else OUTCOME_NAMES[c]))(d.outcome)
        colours = [OUTCOME_COLOURS[n] for n in names]
        # "timeout" counts the cells still walking at t_max too (no outcome yet)
        shown = {"timeout": "timeout or walking at t_max"}
        labels = [f"{shown.get(n, n)} ({int(np.sum(code == k))})"
                  for k, n in enumerate(names)]
    else:
        code = d.gait_id + 1
        n = max(d.n_gaits, 0)
        colours = [NO_GAIT] + [_gait_colour(g) for g in range(n)]
        labels = [f"no gait ({int(np.sum(code == 0))})"] + [
            f"{_gait_name(d, g)} ({int(np.sum(code == g + 1))})" for g in range(n)]
    cmap = ListedColormap(colours)
    combos = list(np.ndindex(*[shape[i] for i in rest])) or [()]
    ncols = min(len(combos), shape[rest[-1]] if rest else 1)
    ncols = max(1, min(ncols, 8))
    nrows = -(-len(combos) // ncols)
    title = f"{d.walker} walker: cell map of {d.outcome.size} cells by {by}"
    title_lines = [title] + (d.title.split("\n") if d.title else [])
    size, grid, legend_cols, legend_top = _layout(nrows, ncols, len(rest), title_lines,
                                                  labels)
    fig, axs = plt.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True,
                            figsize=size, gridspec_kw=grid)
    # at most five ticks an axis: the axes are shared, and so are their locators
    axs[0][0].xaxis.set_major_locator(MaxNLocator(nbins=5))
    axs[0][0].yaxis.set_major_locator(MaxNLocator(nbins=5))
    xv = d.axis_values[ix]
    yv = d.axis_values[iy] if iy is not None else np.array([0.0])
    for k, combo in enumerate(combos):
        ax = axs[k // ncols][k % ncols]
        index = [slice(None)] * len(shape)
        for axis_i, v in zip(rest, combo):
            index[axis_i] = v
        for i in range(len(shape)):
            if i not in (ix, iy) and i not in rest:
                index[i] = 0
        img = code[tuple(index)]
        img = img[:, None] if iy is None else img
        if iy is not None and ix > iy:
            img = img.T
        # rows: y values, columns: x values
        ax.imshow(img.T, origin="lower", cmap=cmap, vmin=-0.5, vmax=len(colours) - 0.5,
                  aspect="auto", interpolation="nearest",
                  extent=_extent(xv, yv))
        ax.grid(False)
        # one line per axis: a panel's width holds one value, not three
        ax.set_title("\n".join(_axis_value(d, d.axes[a], d.axis_values[a][v])
                                for a, v in zip(rest, combo)), fontsize=PANEL_TITLE_PT)
        if k + ncols >= len(combos):  # no panel below: the x axis's labels here
            ax.set_xlabel(_axis_label(d, d.axes[ix]), fontsize=9)
            ax.tick_params(labelbottom=True)
        if k % ncols == 0 and iy is not None:
            ax.set_ylabel(_axis_label(d, d.axes[iy]), fontsize=9)
        ax.tick_params(labelsize=7)
    for k in range(len(combos), nrows * ncols):
        axs[k // ncols][k % ncols].axis("off")
    fig.text(MARGIN / size[0], 1 - MARGIN / size[1], "\n".join(title_lines),
             ha="left", va="top", fontsize=HEADER_PT)
    fig.legend(handles=[Patch(color=c, label=lab) for c, lab in zip(colours, labels)],
               loc="upper left", bbox_to_anchor=(0.0, 1 - legend_top / size[1]),
               ncol=legend_cols, frameon=False, fontsize=LEGEND_PT)
    return _common.saved(fig, out)


# The cell map's picture, in inches and points: each panel's size (wider where
# the header needs the room), the gaps between panels (a panel's title lines
# above it), the margins (the tick labels and the axis names at the left and
# the bottom), the header's text and the legend's, and an estimate of a
# character's width in the legend (DejaVu Sans averages about 0.6 of its size).
PANEL_W, PANEL_H, MIN_WIDTH = 1.9, 1.6, 6.6
GAP_W, GAP_BELOW_TITLE = 0.3, 0.12
LEFT, RIGHT, BOTTOM, MARGIN = 0.85, 0.2, 0.6, 0.1
PANEL_TITLE_PT, HEADER_PT, LEGEND_PT = 8, 11, 9
LINE = 1.3 / 72  # a line's height per point of type, inches
CHAR = 0.6 / 72  # a character's width per point of type, inches
LEGEND_ENTRY = 0.55  # a legend entry's handle and spacing, inches


def _layout(nrows, ncols, panel_title_lines, header_lines, legend_labels):
    """The cell map's picture of `nrows` x `ncols` panels sharing their axes, each
    under `panel_title_lines` lines of its title, below the `header_lines` of the
    title and a legend of `legend_labels`: (figsize, gridspec_kw, the legend's
    columns, the legend's top below the figure's top in inches). The margins are
    set here, not measured: matplotlib's tight layout measures every tick label of
    every panel, which takes seconds on a map of 40 panels."""
    w = max(MIN_WIDTH, LEFT + RIGHT + PANEL_W * ncols + GAP_W * (ncols - 1))
    entries = [LEGEND_ENTRY + CHAR * LEGEND_PT * len(s) for s in legend_labels]
    cols = len(entries)  # as many columns as fit the width
    while cols > 1 and max(entries) * cols > w - 2 * MARGIN:
        cols -= 1
    legend_rows = -(-len(entries) // cols)
    legend_top = MARGIN + LINE * HEADER_PT * len(header_lines)
    gap_h = LINE * PANEL_TITLE_PT * panel_title_lines + GAP_BELOW_TITLE
    top = legend_top + LINE * LEGEND_PT * legend_rows + 0.15 + gap_h
    h = top + BOTTOM + PANEL_H * nrows + gap_h * (nrows - 1)
    panel_w = (w - LEFT - RIGHT - GAP_W * (ncols - 1)) / ncols
    grid = {"left": LEFT / w, "right": 1 - RIGHT / w, "bottom": BOTTOM / h,
            "top": 1 - top / h, "wspace": GAP_W / panel_w, "hspace": gap_h / PANEL_H}
    return (w, h), grid, cols, legend_top


def _extent(xv, yv):
    def edges(v):
        v = np.asarray(v, float)
        if len(v) == 1:
            return v[0] - 0.5, v[0] + 0.5
        h = 0.5 * (v[1] - v[0])
        return v[0] - h, v[-1] + h

    return (*edges(xv), *edges(yv))


def convergence(cm, out: str) -> str:
    """Average speed of each step (a half gait cycle) against the gait-cycle number
    for every cell that walked at least one step, coloured by the gait it reached
    (light grey: none)."""
    d = cm if isinstance(cm, CellMapData) else load_cellmap(cm)
    plt = _plt()
    speeds = d.step_speed.reshape(-1, d.step_speed.shape[-1])
    steps = d.n_steps.ravel()
    gid = d.gait_id.ravel()
    fig, ax = plt.subplots(figsize=(9, 5))
    walked = np.flatnonzero(steps >= 1)
    for i in sorted(walked, key=lambda i: gid[i]):  # gaits drawn over the rest
        k = np.arange(1, steps[i] + 1) / 2.0  # gait cycles: two steps each
        ax.plot(k, speeds[i, 1: steps[i] + 1],
                color=_gait_colour(gid[i]) if gid[i] >= 0 else NO_GAIT_LINE,
                lw=1.0 if gid[i] >= 0 else 0.7, alpha=0.5 if gid[i] >= 0 else 0.7,
                # a cell that fell after one step is one point: a line shows nothing
                marker="o" if gid[i] < 0 else None, ms=2.5)
    for g in range(d.n_gaits):
        ax.plot([], [], color=_gait_colour(g),
                label=f"{_gait_name(d, g)} ({int(np.sum(gid == g))} cells)")
    ax.plot([], [], color=NO_GAIT_LINE, marker="o", ms=2.5, label="no gait")
    ax.set_xlabel("gait cycle (one point per step, a half cycle)")
    ax.set_ylabel("average speed of the step (m/s)")
    ax.set_title(f"{d.walker} walker: convergence of the {len(walked)} cells that walked"
                 f"{chr(10) + d.title if d.title else ''}")
    ax.legend(loc="best")
    fig.tight_layout()
    return _common.saved(fig, out)
