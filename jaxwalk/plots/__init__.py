r"""Pictures of gaits and cell maps, headless (matplotlib's Agg backend).

Gait pictures read a [`GaitRecord`][] (a rollout with its trajectory saved): from a
config with [`gait_record`][], or from a file of `jaxwalk simulate --out` with
[`load_gait`][]. Cell-map pictures read a [`CellMapResult`][jaxwalk.CellMapResult]
or a results folder (see [`load_cellmap`][]).

- [`stick`][]: snapshots of the walker evenly spaced in time over the last gait
  cycle, left and right bodies told apart by colour, the hip path traced.
- [`animate`][]: the whole rollout as GIF (or MP4 where ffmpeg is present),
  real time by default, with the time and the step count.
- [`history`][]: hip and ankle angles, normal and friction force of each foot over
  normalised gait-cycle time, the double-support phases shaded.
- [`cellmap_image`][]: 2-D slices of the grid coloured by outcome or by gait.
- [`convergence`][]: average speed of every step of every cell that walked,
  coloured by the gait it reached.
- [`energy`][]: cumulative energy loss by source within one step (the breakdown
  from [`jaxwalk.step_energy_breakdown`][], or any of the same form).

Colours are the same in every picture: left blue, right red; outcomes and gaits
as `OUTCOME_COLOURS` and `GAIT_COLOURS`. The same input gives the same file.

Importing the module loads neither JAX nor matplotlib: each function imports what
it needs where it runs.
"""

from ._charts import branch, energy, sweep
from ._common import (
    DPI,
    GAIT_COLOURS,
    LEFT,
    NEUTRAL,
    NO_GAIT,
    NO_GAIT_LINE,
    OUTCOME_COLOURS,
    RIGHT,
    PlotError,
)
from ._common import _write as _save  # noqa: F401 - every picture is saved through it
from ._data import CellMapData, GaitRecord, gait_record, load_cellmap, load_gait
from ._gait import animate, history, stick
from ._maps import cellmap_image, convergence

__all__ = ["DPI", "GAIT_COLOURS", "LEFT", "NEUTRAL", "NO_GAIT", "NO_GAIT_LINE",
           "OUTCOME_COLOURS", "RIGHT", "CellMapData", "GaitRecord", "PlotError",
           "animate", "branch", "cellmap_image", "convergence", "energy",
           "gait_record", "history", "load_cellmap", "load_gait", "stick", "sweep"]
