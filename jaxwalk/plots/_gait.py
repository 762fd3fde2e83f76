r"""Gait pictures: the stick figure, the animation and the time histories of a
[`GaitRecord`][jaxwalk.plots.GaitRecord].
"""

from __future__ import annotations

import math
import os
import shutil

import numpy as np

from .. import _io
from . import _common
from ._common import DPI, LEFT, NEUTRAL, RIGHT, PlotError, _plt, _title
from ._data import GaitRecord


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

        from .._physics._dynamics import Kinematics
        from .._physics._model import HIP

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
    return _common.saved(fig, out)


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

    from .._physics._dynamics import Gates, contact_state, foot_sums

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
    return _common.saved(fig, out)
