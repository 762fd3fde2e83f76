r"""A cell map's result ([`CellMapResult`][]) and its files: `results.npz`
(per-cell arrays over the grid, readable by numpy and by any tool that reads zip
archives of .npy files) and `summary.json`; the grouping of periodic cells into
gaits; reading a results folder back. We chose .npz plus JSON over NetCDF because
it needs no library beyond numpy, keeps the exact float64 values, and the JSON
side is readable by anything (`CellMapResult.to_netcdf` writes NetCDF where
xarray is installed).
"""

from __future__ import annotations

import dataclasses
import os
import zipfile

import numpy as np

from .. import _io
from .._config import (
    ConfigError,
    apply_overrides,
    config_from_dict,
)
from .._sim._strategies import (
    OUTCOME_NAMES,
    PERIODIC,
    PHASE_NAMES,
    R_CONTRACTING,
    R_PERIODIC,
    REASON_NAMES,
    footfall_phase,
)
from ..walkers._load import initial_spec
from ._record import Record

# The results folder: per-cell arrays and the summary
RESULTS_NPZ = "results.npz"
SUMMARY_JSON = "summary.json"

# The arrays every reader of a results.npz relies on
RESULT_ARRAYS = ("outcome", "reason", "gait_id", "n_steps", "step_speed", "gait_speed",
                 "section_state")

# Outcome names in the summary: `walking` at t_max counts as timed out.
SUMMARY_OUTCOMES = ("periodic", "fell", "timeout", "diverged")


@dataclasses.dataclass(frozen=True, eq=False)
class CellMapResult(Record):
    """A cell map over a grid (arrays shaped like the grid, C order of `axes`).

    - `walker`, `axes` (names), `axis_values`: the grid.
    - `outcome`: codes (`jaxwalk.OUTCOME_NAMES`); `reason`: codes.
    - `gait_id`: index into `gaits`, -1 for cells that found no periodic gait.
    - `n_steps`, `final_speed` (average speed of the last step, NaN if none),
      `t_end` (simulated time at the end, s), `integration_steps` (accepted and
      rejected steps of the integrator), `step_speed` (grid..., S): average speed
      of each step (index k = step k; NaN where none),
      `gait_speed`, `gait_length`, `gait_period` (NaN unless periodic),
      `section_state` (grid..., 2 n_q): the state at the last Poincare section.
    - `gaits`: one dict per distinct gait (speed, step_length, step_period, cells,
      section_state), most cells first.
    - `wall_s`, `compile_s`: run and compile time.
    - `lane_occupancy`: the cells' integration steps over those computed by all
      lanes of the program calls (a lane idles once its cell is done until the
      block's longest cell is; this process's calls).
    - `config`: the merged config document (also in the results file's meta).

    Its fields also read as keys, as every study's result does ([`Record`][jaxwalk.Record]).
    """

    walker: str
    axes: list
    axis_values: list
    outcome: np.ndarray
    reason: np.ndarray
    gait_id: np.ndarray
    n_steps: np.ndarray
    final_speed: np.ndarray
    t_end: np.ndarray
    integration_steps: np.ndarray
    step_speed: np.ndarray
    gait_speed: np.ndarray
    gait_length: np.ndarray
    gait_period: np.ndarray
    section_state: np.ndarray
    gaits: list
    wall_s: float
    compile_s: float
    config: dict | None = None  # the merged config document it ran
    lane_occupancy: float = float("nan")

    @property
    def cells(self) -> int:
        return int(self.outcome.size)

    def outcome_counts(self) -> dict:
        codes = self.outcome.ravel()
        counts = {k: 0 for k in SUMMARY_OUTCOMES}
        for c in codes:
            name = OUTCOME_NAMES[int(c)]
            counts["timeout" if name == "walking" else name] += 1
        return counts

    def summary(self) -> dict:
        return {
            "walker": self.walker,
            "cells": self.cells,
            "outcomes": self.outcome_counts(),
            # periodic cells decided by contracting onto a gait found (not by the
            # study's test); see `cellmap.decide`
            "decided_early": int(np.sum(self.reason == R_CONTRACTING)),
            # what a gait's step_length and step_period are: one footfall's, or a
            # gait cycle's of two (periodicity.per)
            "per": (self.config or {}).get("periodicity", {}).get("per", "footfall"),
            "gaits": self.gaits,
            "wall_s": self.wall_s,
            "compile_s": self.compile_s,
            "lane_occupancy": self.lane_occupancy,
            "axes": {n: [float(v) for v in vals] for n, vals in zip(self.axes, self.axis_values)},
        }

    def save(self, folder: str) -> None:
        """Write `results.npz` and `summary.json` into `folder` (created if needed;
        each file written atomically)."""
        os.makedirs(folder, exist_ok=True)
        _io.write_npz(
            os.path.join(folder, RESULTS_NPZ),
            {
                "outcome": self.outcome, "reason": self.reason, "gait_id": self.gait_id,
                "n_steps": self.n_steps, "final_speed": self.final_speed,
                "t_end": self.t_end, "integration_steps": self.integration_steps,
                "step_speed": self.step_speed,
                "gait_speed": self.gait_speed, "gait_length": self.gait_length,
                "gait_period": self.gait_period, "section_state": self.section_state,
                "outcome_names": np.array(OUTCOME_NAMES),
                "reason_names": np.array(REASON_NAMES),
                **{f"axis_{n}": v for n, v in zip(self.axes, self.axis_values)},
            },
            meta={"kind": "jaxwalk.cellmap", "walker": self.walker, "axes": self.axes,
                  "config": self.config},
        )
        _io.write_json(os.path.join(folder, SUMMARY_JSON), self.summary())

    def to_xarray(self):
        """The map as an `xarray.Dataset` (needs the `xarray` extra: `pip install
        "jaxwalk[xarray]"`): the grid axes as coordinates (with their units), one
        variable per per-cell array, `step` and `state` as the extra dimensions of
        `step_speed` and `section_state`; outcome and reason codes carry CF
        `flag_values` / `flag_meanings`; the gaits, the config and the run's
        figures are attributes (the gaits and config as JSON text)."""
        import json

        try:
            import xarray as xr
        except ImportError:
            raise ImportError("CellMapResult.to_xarray needs xarray: pip install "
                              "'jaxwalk[xarray]'") from None

        spec = initial_spec(((self.config or {}).get("walker") or {}).get("type", self.walker))
        dims = list(self.axes)
        coords = {}
        for name, values in zip(self.axes, self.axis_values):
            unit = getattr(spec.get(name), "unit", "")
            coords[name] = (name, np.asarray(values, float),
                            {"units": unit} if unit and unit != "-" else {})
        units = {"final_speed": "m/s", "t_end": "s", "gait_speed": "m/s",
                 "gait_length": "m", "gait_period": "s", "step_speed": "m/s"}
        doc = {
            "outcome": "outcome code", "reason": "reason behind the outcome",
            "gait_id": "index into the gaits attribute; -1: no gait",
            "n_steps": "steps completed", "final_speed": "average speed of the last step",
            "t_end": "simulated time at the end", "integration_steps":
            "integration steps, accepted and rejected", "step_speed":
            "average speed of each step (step k; NaN where none)", "gait_speed":
            "gait speed (periodic cells)", "gait_length": "gait step length",
            "gait_period": "gait step period", "section_state":
            "state (q, qd) at the last Poincare section",
        }
        data = {}
        for name in ("outcome", "reason", "gait_id", "n_steps", "final_speed", "t_end",
                     "integration_steps", "gait_speed", "gait_length", "gait_period"):
            data[name] = (dims, np.asarray(getattr(self, name)))
        data["step_speed"] = (dims + ["step"], np.asarray(self.step_speed))
        data["section_state"] = (dims + ["state"], np.asarray(self.section_state))
        ds = xr.Dataset(data, coords=coords)
        for name, var in ds.data_vars.items():
            var.attrs["long_name"] = doc[name]
            if name in units:
                var.attrs["units"] = units[name]
        for name, names in (("outcome", OUTCOME_NAMES), ("reason", REASON_NAMES)):
            ds[name].attrs["flag_values"] = np.arange(len(names), dtype=np.int64)
            ds[name].attrs["flag_meanings"] = " ".join(names)
        ds.attrs.update(
            title=f"jaxwalk cell map of the {self.walker} walker", walker=self.walker,
            cells=self.cells, gaits=json.dumps(self.gaits),
            config=json.dumps(self.config) if self.config is not None else "",
            wall_s=self.wall_s, compile_s=self.compile_s,
            decided_early=int(np.sum(self.reason == R_CONTRACTING)),
        )
        return ds

    def save_netcdf(self, path: str) -> None:
        """Write [`to_xarray`][]'s dataset as NetCDF-4 (written whole or not at all)."""
        ds = self.to_xarray()
        with _io.atomic_path(path) as tmp:
            ds.to_netcdf(tmp, engine="h5netcdf")


def netcdf_available() -> str | None:
    """None when NetCDF-4 can be written, else what to install."""
    try:
        import h5netcdf  # noqa: F401
        import h5py  # noqa: F401
        import xarray  # noqa: F401
    except ImportError:
        return "pip install 'jaxwalk[xarray]' (xarray, h5netcdf and h5py)"
    return None


def first_fit_groups(metrics, tol: float, order=None):
    """Gaits told apart by their statistics `metrics (n, k)` (the one rule of
    the cell map's gaits and of the early decision's targets): the rows taken in
    `order` (default: as given), each joins the first group whose first row it
    matches in every statistic to `tol` relative to that row's, or starts a
    group; a row with a non-finite statistic joins none. Returns the group of
    each row (`(n,)`, -1: none; groups numbered as they start) and the first row
    of each group."""
    metrics = np.asarray(metrics, dtype=float)
    ids = np.full(len(metrics), -1, dtype=np.int64)
    firsts: list[int] = []
    for i in (range(len(metrics)) if order is None else order):
        m = metrics[i]
        if not np.all(np.isfinite(m)):
            continue
        for g, f in enumerate(firsts):
            if np.all(np.abs(m - metrics[f]) <= tol * np.abs(metrics[f])):
                ids[i] = g
                break
        else:
            firsts.append(int(i))
            ids[i] = len(firsts) - 1
    return ids, firsts


def group_gaits(res, tol: float):
    """Gait ids per cell (-1: none) and the gait list, most cells first."""
    n = len(res.outcome)
    ids = np.full(n, -1, dtype=np.int64)
    metrics = np.stack([res.gait_speed, res.gait_length, res.gait_period], 1)
    cells = np.flatnonzero(res.outcome == PERIODIC)
    groups, firsts = first_fit_groups(metrics[cells], tol)
    reps = [[int(c) for c in cells[groups == g]] for g in range(len(firsts))]
    ids[cells] = groups
    order = sorted(range(len(reps)), key=lambda g: -len(reps[g]))
    remap = {g: k for k, g in enumerate(order)}
    ids = np.array([remap[g] if g >= 0 else -1 for g in ids], dtype=np.int64)
    gaits = []
    study = np.asarray(res.reason) == R_PERIODIC
    for g in order:
        members = reps[g]
        # the statistics and footfall state come from the cells that passed the
        # study's test (a cell decided early carries its gait's statistics)
        own = [i for i in members if study[i]] or members
        mean = metrics[own].mean(0)
        rep = own[int(np.argmin(np.abs(metrics[own] - mean).sum(1)))]
        lead = int(res.section_lead[rep, res.n_steps[rep]])
        gaits.append({
            "speed": float(mean[0]), "step_length": float(mean[1]),
            "step_period": float(mean[2]), "cells": len(members),
            "section_state": [float(v) for v in res.section_y[rep, res.n_steps[rep]]],
            "section_phase": PHASE_NAMES[footfall_phase(lead)],
        })
    return ids, gaits


def read_result_files(src: str, *, with_summary: bool = True):
    """(meta, arrays, summary) of a `jaxwalk cellmap` results folder or its
    `results.npz` (`summary` None unless `with_summary`): the one reader of the
    folder's layout, for `refine`, `report` and the plots; a ConfigError (one line)
    when `src` is not one."""
    import json

    npz = os.path.join(src, RESULTS_NPZ) if os.path.isdir(src) else src
    if not os.path.exists(npz):
        raise ConfigError(f"{src}: not a cell map result (no {RESULTS_NPZ} in this "
                          "folder)" if os.path.isdir(src) else f"{src}: no such file or folder")
    if not npz.endswith(".npz"):
        raise ConfigError(f"{src}: not a cell map result (a folder of `jaxwalk cellmap` "
                          f"or its {RESULTS_NPZ})")
    try:
        with np.load(npz, allow_pickle=False) as f:
            meta = json.loads(str(f["meta_json"])) if "meta_json" in f.files else {}
            arrays = {k: f[k] for k in f.files if k != "meta_json"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise ConfigError(f"{npz}: unreadable, not a whole jaxwalk results file "
                          f"({_io.short(str(e) or type(e).__name__, 120)})") from None
    if meta.get("kind") != "jaxwalk.cellmap":
        raise ConfigError(f"{src}: a {meta.get('kind') or 'non-jaxwalk'} file, not a cell "
                          "map result")
    missing = [k for k in ("walker", "axes") if k not in meta] + [
        k for k in RESULT_ARRAYS if k not in arrays]
    if missing:
        raise ConfigError(f"{npz}: not a whole cell map result (no {', '.join(missing)} in "
                          "it); rerun the map")
    summary = None
    if with_summary:
        summ = os.path.join(os.path.dirname(npz), SUMMARY_JSON)
        if not os.path.isfile(summ):
            raise ConfigError(f"{src}: not a cell map result (no {SUMMARY_JSON} beside "
                              f"its {RESULTS_NPZ})")
        try:
            with open(summ) as f:
                summary = json.load(f)
            if not isinstance(summary, dict) or "gaits" not in summary:
                raise ValueError("no gaits in it")
        except (OSError, ValueError, UnicodeDecodeError) as e:
            raise ConfigError(f"{summ}: unreadable, not a whole cell map summary "
                              f"({_io.short(str(e), 120)})") from None
    return meta, arrays, summary


def load_result(src: str, overrides=()):
    """(config, arrays, summary) of a `jaxwalk cellmap` results folder (or its
    `results.npz`): the config it ran (with `overrides`), the per-cell arrays (flat,
    C order of the grid) and `summary.json`; a ConfigError when it is not one."""
    meta, arrays, summary = read_result_files(src)
    if not meta.get("config"):
        raise ConfigError(f"{src}: not a cell map result of this jaxwalk version")
    npz = os.path.join(src, RESULTS_NPZ) if os.path.isdir(src) else src
    cfg = config_from_dict(apply_overrides(meta["config"], overrides), path=npz)
    n = arrays["outcome"].size
    flat = {k: (v.reshape((n,) + v.shape[len(arrays["outcome"].shape):])
                if v.shape[:len(arrays["outcome"].shape)] == arrays["outcome"].shape else v)
            for k, v in arrays.items()}
    return cfg, flat, summary
