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

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import textwrap

import numpy as np

from . import _io
from ._sim._options import save_slots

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


def _save(fig, out: str) -> str:
    """Write a figure atomically (format from the extension); returns `out`."""
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fmt = os.path.splitext(out)[1].lstrip(".").lower() or "png"
    with _io.atomic_path(out) as tmp:
        fig.savefig(tmp, format=fmt, metadata={"Software": None} if fmt == "png" else None)
    _plt().close(fig)
    return out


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

    from ._sim._rollout import simulate
    from ._studies._report import result_summary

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
    from ._config import config_from_dict, load_config, resolve_path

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
    from ._config import ConfigError
    from ._sim._strategies import footfall_lead, footfall_phase
    from ._studies._mapfiles import load_result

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


def _cycle_window(rec: GaitRecord, cycles: int = 1):
    """(t0, t1) of the last `cycles` full gait cycles (from a left-foot landing to
    a left-foot landing), or of the whole rollout if it has fewer steps."""
    n = rec.n_steps
    sec_t = rec.section_t[: n + 1]
    lead = rec.section_lead[: n + 1]
    left = [k for k in range(n + 1) if lead[k] == 0 and np.isfinite(sec_t[k])]
    if len(left) >= cycles + 1:
        return float(sec_t[left[-cycles - 1]]), float(sec_t[left[-1]]), True
    return float(rec.t[0]), float(rec.t[-1]), False


# -- geometry -----------------------------------------------------------------------


def _to_world(model, xy):
    """Slope-frame points (..., 2) to world coordinates: downhill to the right."""
    g = float(model.ground.slope)
    c, s = math.cos(g), math.sin(g)
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([x * c + y * s, -x * s + y * c], -1)


def _side_colour(name: str) -> str:
    return LEFT if name.startswith("left") else RIGHT if name.startswith("right") else NEUTRAL


class _Skeleton:
    """The drawable points of a model (any walker of the builder): each body's
    joint, its children's joints, its contact points (and the arcs of round feet),
    computed for many samples at once."""

    def __init__(self, model):
        import jax

        from ._physics._dynamics import Kinematics
        from ._physics._model import HIP

        st = model.structure
        self.model = model
        self.names = st.body_names
        locals_ = []  # (body, lx, ly)
        self.segments = []  # (body, index a, index b)
        self.arcs = []  # (body, centre index, radius)

        def add(b, lx, ly):
            locals_.append((b, float(lx), float(ly)))
            return len(locals_) - 1

        joint = {b: add(b, 0.0, 0.0) for b in range(st.n_bodies)}
        for b, parent in enumerate(st.parents):
            if parent != HIP:
                a = model.attach[b]
                self.segments.append((parent, joint[parent], add(parent, a[0], a[1])))
        for b in range(st.n_bodies):
            if st.parents[b] == HIP:
                self.segments.append((b, self._hip_index(locals_), joint[b]))
        pts_by_body: dict = {}
        for i, b in enumerate(st.contact_bodies):
            if b == HIP:
                continue
            pos = model.contact_pos[i]
            k = add(b, pos[0], pos[1])
            r = float(model.contact_radius[i])
            self.segments.append((b, joint[b], k))
            if r > 0:
                self.arcs.append((b, k, r))
            else:
                pts_by_body.setdefault(b, []).append(k)
        for b, ks in pts_by_body.items():  # the sole between the contact points
            for a, c in zip(ks, ks[1:]):
                self.segments.append((b, a, c))
        self.hip = self._hip_index(locals_)
        self.locals = locals_

        def points(q):
            kin = Kinematics(model, q)
            out = []
            for b, lx, ly in locals_:
                p = kin.point(b, lx, ly) if b >= 0 else kin.point(HIP, 0.0, 0.0)
                out.append(jax.numpy.stack([p.x + 0 * q[0], p.y + 0 * q[0]]))
            return jax.numpy.stack(out)

        self._points = jax.jit(jax.vmap(points))

    @staticmethod
    def _hip_index(locals_):
        for i, (b, _, _) in enumerate(locals_):
            if b == -1:
                return i
        locals_.append((-1, 0.0, 0.0))
        return len(locals_) - 1

    def points(self, q):
        """World positions (T, n_points, 2) for coordinates q (T, n_q)."""
        return _to_world(self.model, np.asarray(self._points(np.asarray(q, float))))

    def draw(self, ax, pts, angles, alpha=1.0, lw=2.0):
        """Draw one pose (pts: (n_points, 2); angles: body angles)."""
        g = float(self.model.ground.slope)
        for b, i, j in self.segments:
            ax.plot(pts[[i, j], 0], pts[[i, j], 1], color=_side_colour(self.names[b]),
                    alpha=alpha, lw=lw, solid_capstyle="round")
        for b, k, r in self.arcs:  # a round foot: the arc below its centre
            th = np.linspace(-np.pi / 4, np.pi / 4, 25) + angles[b] - g
            c = _side_colour(self.names[b])
            ax.plot(pts[k, 0] + r * np.sin(th), pts[k, 1] - r * np.cos(th), color=c,
                    alpha=alpha, lw=lw)
            mid = angles[b] - g
            ax.plot([pts[k, 0], pts[k, 0] + r * np.sin(mid)],
                    [pts[k, 1], pts[k, 1] - r * np.cos(mid)], color=c, alpha=alpha, lw=lw)
        ax.plot(pts[self.hip, 0], pts[self.hip, 1], "o", color=NEUTRAL, ms=5, alpha=alpha)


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


def _ground(ax, model, x0, x1):
    xs = np.array([x0, x1])
    ends = _to_world(model, np.stack([xs, np.zeros(2)], -1))
    ax.plot(ends[:, 0], ends[:, 1], color="#7a5c3a", lw=2.5, zorder=0)


def stick(rec: GaitRecord, out: str, *, snapshots: int = 10, cycles: int = 1) -> str:
    """Stick figure: `snapshots` poses evenly spaced in time over the last `cycles`
    gait cycles (the whole rollout if it never completed one), the hip path
    traced. Writes `out` (PNG, SVG or PDF by extension)."""
    plt = _plt()
    t0, t1, full = _cycle_window(rec, cycles)
    n_q = rec.model.structure.n_q
    sel = (rec.t >= t0) & (rec.t <= t1)
    sk = _Skeleton(rec.model)
    path = sk.points(rec.y[sel, :n_q])[:, sk.hip]
    times = np.linspace(t0, t1, snapshots)
    idx = np.clip(np.searchsorted(rec.t, times), 0, len(rec.t) - 1)
    pts = sk.points(rec.y[idx, :n_q])
    fig, ax = plt.subplots(figsize=(11, 4.2))
    for k, i in enumerate(idx):
        sk.draw(ax, pts[k], rec.y[i, 2:n_q], alpha=0.25 + 0.75 * k / max(1, snapshots - 1))
    ax.plot(path[:, 0], path[:, 1], ":", color=NEUTRAL, lw=1.2, label="hip path")
    xs_slope = rec.y[sel, 0]
    pad = 0.3 * float(rec.model.ref_length)
    _ground(ax, rec.model, xs_slope.min() - pad, xs_slope.max() + pad)
    ax.plot([], [], color=LEFT, lw=2, label="left")
    ax.plot([], [], color=RIGHT, lw=2, label="right")
    # true proportions, and a figure shaped like what it shows (no empty half)
    (x0, y0), (x1, y1) = ax.dataLim.get_points()
    mx, my = 0.03 * (x1 - x0), 0.12 * (y1 - y0)
    ax.set_xlim(x0 - mx, x1 + mx)
    ax.set_ylim(y0 - my, y1 + my)
    ax.set_aspect("equal", adjustable="box")
    height = 3.0  # inches of axes
    width = min(max(height * (x1 - x0 + 2 * mx) / (y1 - y0 + 2 * my), 6.5), 16.0)
    fig.set_size_inches(width + 1.3, height + 1.5)
    ax.set_xlabel("x along the ground (m)")
    ax.set_ylabel("height (m)")
    span = f"last gait cycle, {t1 - t0:.3f} s" if full else f"{rec.outcome}, {t1 - t0:.2f} s"
    ax.set_title(_title(rec.cfg, f"stick figure ({snapshots} poses over the {span})"))
    ax.legend(loc="upper right")
    fig.tight_layout()
    return _save(fig, out)


def animate(rec: GaitRecord, out: str, *, fps: float = 25.0, speed: float = 1.0,
            max_frames: int = 2000) -> tuple[str, int]:
    """Animation of the whole rollout, `speed` times real time at `fps` frames per
    second, as GIF (or MP4 when `out` ends with .mp4 and ffmpeg is installed).
    Returns (out, number of frames)."""
    plt = _plt()
    from matplotlib import animation

    ext = os.path.splitext(out)[1].lower()
    if ext not in (".gif", ".mp4"):
        raise PlotError(f"{out}: animations are written as .gif or .mp4")
    if ext == ".mp4" and shutil.which("ffmpeg") is None:
        raise PlotError(f"{out}: MP4 needs ffmpeg, which is not installed; write a .gif")
    if fps <= 0 or speed <= 0:
        raise PlotError(f"fps = {fps}, speed = {speed}: both must be > 0")
    n_q = rec.model.structure.n_q
    t_a, t_b = float(rec.t[0]), float(rec.t[-1])
    n_frames = int(math.floor((t_b - t_a) * fps / speed)) + 1
    if n_frames > max_frames:
        raise PlotError(f"{n_frames} frames at fps = {fps:g}, speed = {speed:g}: more than "
                        f"{max_frames}; raise the speed or lower the fps")
    times = t_a + np.arange(n_frames) * speed / fps
    idx = np.clip(np.searchsorted(rec.t, times), 0, len(rec.t) - 1)
    sk = _Skeleton(rec.model)
    pts = sk.points(rec.y[idx, :n_q])
    hip = sk.points(rec.y[:, :n_q])[:, sk.hip]
    sec = rec.section_t[1: rec.n_steps + 1]
    ref = float(rec.model.ref_length)
    fig, ax = plt.subplots(figsize=(8, 4.5))

    def frame(k):
        ax.clear()
        ax.grid(True, alpha=0.3)
        hx = pts[k, sk.hip, 0]
        x_slope = float(rec.y[idx[k], 0])
        _ground(ax, rec.model, x_slope - 3 * ref, x_slope + 3 * ref)
        upto = hip[: idx[k] + 1]
        ax.plot(upto[:, 0], upto[:, 1], ":", color=NEUTRAL, lw=1)
        sk.draw(ax, pts[k], rec.y[idx[k], 2:n_q])
        ax.set_xlim(hx - 1.6 * ref, hx + 1.6 * ref)
        ax.set_ylim(pts[k, sk.hip, 1] - 1.45 * ref, pts[k, sk.hip, 1] + 0.5 * ref)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("height (m)")
        steps = int(np.sum(sec <= times[k]))
        ax.set_title(_title(rec.cfg, f"t = {times[k]:6.2f} s, step {steps}"))
        return []

    anim = animation.FuncAnimation(fig, frame, frames=n_frames, blit=False)
    writer = (animation.FFMpegWriter(fps=fps) if ext == ".mp4"
              else animation.PillowWriter(fps=fps))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with _io.atomic_path(out) as tmp:
        tmp_ext = tmp + ext
        try:
            anim.save(tmp_ext, writer=writer, dpi=DPI)
            os.replace(tmp_ext, tmp)
        finally:
            if os.path.exists(tmp_ext):
                os.remove(tmp_ext)
    plt.close(fig)
    return out, n_frames


def _foot_forces(rec: GaitRecord, sel):
    import jax
    import jax.numpy as jnp

    from ._physics._dynamics import Gates, contact_state, foot_sums

    model = rec.model
    st = model.structure
    n_q = st.n_q

    def one(y, on):
        g = Gates(contact=on.astype(float), actuator=jnp.zeros(len(st.actuator_pairs)))
        info = contact_state(model, y[:n_q], y[n_q:], g)
        return foot_sums(model, info.normal), foot_sums(model, info.friction)

    fn, ft = jax.jit(jax.vmap(one))(rec.y[sel], rec.contact_on[sel])
    return np.asarray(fn), np.asarray(ft)


def history(rec: GaitRecord, out: str, *, cycles: int = 1) -> str:
    """Time histories over normalised gait-cycle time (the last `cycles` cycles):
    the walker's angles (hip, and ankles where it has them), normal and friction
    force of each foot; double support shaded."""
    plt = _plt()
    t0, t1, full = _cycle_window(rec, cycles)
    sel = (rec.t >= t0) & (rec.t <= t1)
    t = rec.t[sel]
    u = 100.0 * cycles * (t - t0) / (t1 - t0) if t1 > t0 else t
    n_q = rec.model.structure.n_q
    angles = rec.cfg.walker.angles(rec.y[sel, :n_q])
    fn, ft = _foot_forces(rec, sel)
    feet = rec.model.structure.foot_names
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
    ds = np.isin(rec.phase[sel], (0, 2))  # DSLF, DSRF
    for ax in axes:
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ds.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            ax.axvspan(u[a], u[min(b, len(u) - 1)], color="#e8e8e8", zorder=0, lw=0)
    for name, vals in angles.items():
        colour = _side_colour(name)
        style = "-" if colour != NEUTRAL else "--"
        axes[0].plot(u, np.degrees(vals), style, color=colour, label=name.replace("_", " "))
    axes[0].set_ylabel("angle (deg)")
    axes[0].legend(loc="best", ncol=3)
    for k, foot in enumerate(feet):
        c = _side_colour(foot)
        axes[1].plot(u, fn[:, k], color=c, label=f"{foot} foot")
        axes[2].plot(u, ft[:, k], color=c, label=f"{foot} foot")
    axes[1].set_ylabel("normal force (N)")
    axes[2].set_ylabel("friction force (N)")
    axes[1].legend(loc="best")
    axes[2].set_xlabel("gait cycle (%)" if full else "time (%) of the rollout")
    what = "time histories (grey: double support)"
    fig.suptitle(_title(rec.cfg, what))
    fig.tight_layout()
    return _save(fig, out)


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
        from ._config import config_from_dict

        return _title(config_from_dict(raw), "").split("\n", 1)[1]  # the parameters' lines
    except Exception:  # noqa: BLE001 - a title is not worth failing a picture for
        return ""


def _units(config: dict | None, walker: str, axes) -> dict:
    """{axis: unit} of a cell map's axes, from its walker's `[initial]` keys
    (the walker found by the type its config records, else by its name)."""
    from .walkers._load import initial_spec

    wtype = ((config or {}).get("walker") or {}).get("type", walker)
    spec = initial_spec(wtype)
    return {a: getattr(spec.get(a), "unit", "") for a in axes}


def _axis_label(d: CellMapData, name: str) -> str:
    unit = d.units.get(name, "")
    return f"{name} ({unit})" if unit not in ("-", "") else name


def _axis_value(d: CellMapData, name: str, value) -> str:
    label = _axis_label(d, name)
    if label.endswith(")"):
        name, unit = label[:-1].split(" (", 1)
        return f"{name} = {value:.3g} {unit}"
    return f"{name} = {value:.3g}"


def load_cellmap(path) -> CellMapData:
    """Cell-map data from a [`CellMapResult`][jaxwalk.CellMapResult], a results
    folder of `jaxwalk cellmap` or its `results.npz`."""
    from ._config import ConfigError
    from ._studies._mapfiles import CellMapResult, read_result_files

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

    from ._sim._strategies import OUTCOME_NAMES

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
    fig, axs = plt.subplots(nrows, ncols, figsize=(2.3 * ncols + 1.5, 2.3 * nrows + 1.6),
                            squeeze=False)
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
        # one line per axis: a 2.3-inch panel holds one value, not three
        ax.set_title("\n".join(_axis_value(d, d.axes[a], d.axis_values[a][v])
                                for a, v in zip(rest, combo)), fontsize=8)
        if k // ncols == nrows - 1:
            ax.set_xlabel(_axis_label(d, d.axes[ix]), fontsize=9)
        if k % ncols == 0 and iy is not None:
            ax.set_ylabel(_axis_label(d, d.axes[iy]), fontsize=9)
        ax.tick_params(labelsize=7)
    for k in range(len(combos), nrows * ncols):
        axs[k // ncols][k % ncols].axis("off")
    fig.legend(handles=[Patch(color=c, label=lab) for c, lab in zip(colours, labels)],
               loc="upper right", ncol=min(len(colours), 5))
    fig.suptitle(f"{d.walker} walker: cell map of {d.outcome.size} cells by {by}"
                 f"{chr(10) + d.title if d.title else ''}", x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return _save(fig, out)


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
    return _save(fig, out)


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
    return _save(fig, out)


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
    return _save(fig, out)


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
    return _save(fig, out)
