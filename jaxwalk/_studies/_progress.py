r"""Progress lines of a cell map on the terminal: cells decided, outcomes so far,
simulated time reached and an estimate of the time left once it is informative.
"""

from __future__ import annotations

import sys

from .._sim._strategies import (
    OUTCOME_NAMES,
)


def map_progress(n_cells, say, t_max=None):
    """A `progress` callback of [`cellmap`][] that passes one line to `say`: the
    simulated time (of `t_max`), the cells decided and by outcome, the wall time and,
    from the second chunk on, an estimate of the time left: the last chunk's wall
    time per simulated second and per cell still running, times the cells running
    now and the simulated time left. It is an upper estimate: cells keep retiring
    (most are decided long before t_max), and the first chunks carry compilation;
    one above ten times the wall time so far says nothing and is left out."""
    last = {}

    def show(t_sim, n_active, per_code, wall):
        counts = {OUTCOME_NAMES[c]: int(per_code[c]) for c in range(1, 5)}
        done = n_cells - n_active
        of = f" of {t_max:g}" if t_max else ""
        left = ""
        if t_max and last and t_sim > last["t"] and n_active and last["active"]:
            per_cell = (wall - last["wall"]) / ((t_sim - last["t"]) * last["active"])
            est = per_cell * n_active * max(t_max - t_sim, 0.0)
            left = f" | <~{est:.0f} s left" if est <= 10.0 * wall else ""
        last.update(t=t_sim, wall=wall, active=n_active)
        say(f"cellmap t = {t_sim:5.1f}{of} s simulated | {done}/{n_cells} cells "
            f"decided | periodic {counts['periodic']}, fell {counts['fell']}, timeout "
            f"{counts['timeout']}, diverged {counts['diverged']} | {wall:6.1f} s{left}")

    return show


def stderr_progress(n_cells, t_max=None, stream=None):
    """The command line's progress on stderr after every chunk: on a terminal one
    line rewritten in place with a bar of the simulated time, otherwise (a log
    file, a pipe) a line per chunk."""
    stream = stream or sys.stderr
    tty = bool(getattr(stream, "isatty", lambda: False)()) and t_max

    def say(line):
        if not tty:
            print(f"jaxwalk: {line}", file=stream, flush=True)
            return
        frac = min(max(float(line_t[0]) / float(t_max), 0.0), 1.0)
        bar = "#" * int(20 * frac) + "-" * (20 - int(20 * frac))
        stream.write(f"\r\033[Kjaxwalk: [{bar}] {line}")
        if line_t[1] == 0:  # every cell decided: the line stays
            stream.write("\n")
        stream.flush()

    line_t = [0.0, n_cells]
    inner = map_progress(n_cells, say, t_max)

    def show(t_sim, n_active, per_code, wall):
        line_t[:] = [t_sim, n_active]
        inner(t_sim, n_active, per_code, wall)

    return show
