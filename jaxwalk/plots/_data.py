r"""What the pictures read: a gait's rollout with its trajectory saved
([`GaitRecord`][], from a config, a `simulate --out` file or a cell map's
gait), and a cell map's arrays ([`CellMapData`][], from a result or its
folder).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np

from .._sim._options import save_slots
from ._common import PlotError, _title

# -- gait records -------------------------------------------------------------------


@dataclasses.dataclass
class GaitRecord:
    """A rollout with its saved trajectory (numpy arrays).

    - `cfg`: the [`Config`][jaxwalk.Config]; `model`: its model.
    - `t (T,)`, `y (T, ny)`, `phase (T,)`, `contact_on (T, nf)`: the samples.
    - `section_t (S,)`, `section_lead (S,)`, `n_steps`: the Poincare sections.
    - `outcome`: outcome name; `summary`: as `jaxwalk simulate --json`.
    """

    cfg: object
    model: object
    t: np.ndarray
    y: np.ndarray
    phase: np.ndarray
    contact_on: np.ndarray
    section_t: np.ndarray
    section_lead: np.ndarray
    n_steps: int
    outcome: str
    summary: dict


def gait_record(cfg, *, save_dt: float | None = None, progress=None, y0=None,
                phase0: int = 0) -> GaitRecord:
    """Simulate `cfg` from its initial state (or from the full state `y0 (2 n_q,)`,
    at the start of phase `phase0`) with the trajectory saved every `save_dt`
    seconds (default: the config's `output.save_dt`) until the outcome is decided
    (or `t_max`)."""
    import jax

    from .._sim._rollout import simulate
    from .._studies._report import result_summary

    opts = cfg.options
    dt = float(save_dt or opts.save_dt)
    opts = dataclasses.replace(opts, save_dt=dt,
                               n_save=save_slots(math.ceil(opts.t_max / dt) + 2))
    model = cfg.model()
    if progress:
        progress(f"{cfg.walker.name}: simulating up to {opts.t_max:g} s for the pictures ...")
    start = cfg.initial_state() if y0 is None else np.asarray(y0, dtype=float)
    res = jax.device_get(simulate(model, start, opts, phase0))
    tr = res.trajectory
    k = int(tr.count)
    return GaitRecord(
        cfg=cfg, model=model, t=np.asarray(tr.t)[:k], y=np.asarray(tr.y)[:k],
        phase=np.asarray(tr.phase)[:k], contact_on=np.asarray(tr.contact_on)[:k],
        section_t=np.asarray(res.section_t), section_lead=np.asarray(res.section_lead),
        n_steps=int(res.n_steps), outcome=result_summary(cfg, res)["outcome"],
        summary=result_summary(cfg, res),
    )


def _read_npz(path: str):
    try:
        data = np.load(path, allow_pickle=False)
        meta = json.loads(str(data["meta_json"])) if "meta_json" in data.files else {}
    except (OSError, ValueError, KeyError) as e:
        raise PlotError(f"{path}: not a jaxwalk results file ({e})") from None
    return data, meta


def load_gait(path: str, overrides=(), *, save_dt=None, progress=None) -> GaitRecord:
    """A [`GaitRecord`][] from a config (simulated now), a `jaxwalk cellmap` folder
    (its gait with the most cells, simulated from its footfall) or a `.npz` written
    by `jaxwalk simulate --out` with the trajectory saved (`output.n_save > 0`)."""
    from .._config import config_from_dict, load_config, resolve_path

    if path.endswith(".npz"):
        if not os.path.isfile(path):
            raise PlotError(f"{path}: no such file")
        data, meta = _read_npz(path)
        kind = meta.get("kind")
        if kind != "jaxwalk.simulate":
            raise PlotError(f"{path}: a {kind or 'non-jaxwalk'} file; gait pictures need a "
                            "config or a file of `jaxwalk simulate --out`")
        if "traj_t" not in data.files:
            raise PlotError(f"{path}: no trajectory saved; rerun `jaxwalk simulate` with "
                            "--set output.n_save=N")
        cfg = config_from_dict(meta["config"], path=path)
        return GaitRecord(
            cfg=cfg, model=cfg.model(), t=data["traj_t"], y=data["traj_y"],
            phase=data["traj_phase"], contact_on=data["traj_contact_on"],
            section_t=data["section_t"], section_lead=data["section_lead"],
            n_steps=int(data["n_steps"]), outcome=meta["summary"]["outcome"],
            summary=meta["summary"],
        )
    if os.path.isdir(path):
        return _cellmap_gait(path, overrides, save_dt, progress)
    resolved = resolve_path(path)
    if not os.path.isfile(resolved):
        raise PlotError(f"{path}: no such file")
    return gait_record(load_config(resolved, overrides), save_dt=save_dt, progress=progress)


def _cellmap_gait(path, overrides, save_dt, progress) -> GaitRecord:
    """The [`GaitRecord`][] of the gait with the most cells of a `jaxwalk cellmap`
    folder, simulated from its footfall state (`summary.json`'s first gait)."""
    from .._config import ConfigError
    from .._sim._strategies import footfall_lead, footfall_phase
    from .._studies._mapfiles import load_result

    try:
        cfg, _, summary = load_result(path, overrides)
    except ConfigError as e:
        raise PlotError(f"{path}: a folder, but {e}; gait pictures need a cell-map "
                        "folder, a config or a file of `jaxwalk simulate --out`") from None
    gaits = (summary or {}).get("gaits") or []
    if not gaits:
        raise PlotError(f"{path}: the cell map found no periodic gait to draw")
    g = gaits[0]
    if progress:
        progress(f"{path}: its gait 0 ({g['cells']} cells, {g['speed']:.4f} m/s)")
    phase = footfall_phase(footfall_lead(g["section_phase"]))
    return gait_record(cfg, save_dt=save_dt, progress=progress, y0=g["section_state"],
                       phase0=phase)


# -- cell maps ----------------------------------------------------------------------


@dataclasses.dataclass
class CellMapData:
    """What the cell-map pictures read (arrays shaped like the grid)."""

    walker: str
    axes: list
    axis_values: list
    outcome: np.ndarray
    gait_id: np.ndarray
    n_steps: np.ndarray
    step_speed: np.ndarray
    n_gaits: int
    title: str = ""
    gait_speeds: tuple = ()  # m/s, one per gait
    units: dict = dataclasses.field(default_factory=dict)  # axis -> unit ("" unknown)


def _params_title(raw) -> str:
    """'slope .. deg, k = ..' from a merged config document (empty if unreadable)."""
    if not raw:
        return ""
    try:
        from .._config import config_from_dict

        return _title(config_from_dict(raw), "").split("\n", 1)[1]  # the parameters' lines
    except Exception:  # noqa: BLE001 - a title is not worth failing a picture for
        return ""


def _units(config: dict | None, walker: str, axes) -> dict:
    """{axis: unit} of a cell map's axes, from its walker's `[initial]` keys
    (the walker found by the type its config records, else by its name)."""
    from ..walkers._load import initial_spec

    wtype = ((config or {}).get("walker") or {}).get("type", walker)
    spec = initial_spec(wtype)
    return {a: getattr(spec.get(a), "unit", "") for a in axes}


def load_cellmap(path) -> CellMapData:
    """Cell-map data from a [`CellMapResult`][jaxwalk.CellMapResult], a results
    folder of `jaxwalk cellmap` or its `results.npz`."""
    from .._config import ConfigError
    from .._studies._mapfiles import CellMapResult, read_result_files

    if isinstance(path, CellMapResult):
        cm = path
        return CellMapData(cm.walker, list(cm.axes), list(cm.axis_values), cm.outcome,
                           cm.gait_id, cm.n_steps, cm.step_speed, len(cm.gaits),
                           _params_title(cm.config),
                           tuple(float(g["speed"]) for g in cm.gaits),
                           _units(cm.config, cm.walker, cm.axes))
    try:
        meta, data, _ = read_result_files(path, with_summary=False)
    except ConfigError as e:
        raise PlotError(str(e)) from None
    axes = list(meta["axes"])
    gid = data["gait_id"]
    n_gaits = int(gid.max()) + 1 if gid.size else 0
    speeds = tuple(float(np.mean(data["gait_speed"][gid == g])) for g in range(n_gaits))
    return CellMapData(
        meta["walker"], axes, [data[f"axis_{a}"] for a in axes], data["outcome"], gid,
        data["n_steps"], data["step_speed"], n_gaits, _params_title(meta.get("config")),
        speeds, _units(meta.get("config"), meta["walker"], axes),
    )
