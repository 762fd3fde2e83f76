"""Every plot kind writes a valid, non-blank image of the expected size; the
animation has the expected number of frames; bad input exits with status 2."""

import jax
import numpy as np
import pytest
from helpers import check_image
from PIL import Image

import jaxwalk as jw
from jaxwalk import load_config, main, plots

# names of the functions traced in this process (a program is traced whenever it
# is not in memory yet, whether it is then compiled or loaded from the cache)
_TRACED = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, fun_name="", **kw: _TRACED.append(fun_name)
    if event.endswith("jaxpr_trace_duration") else None)

# A short compass rollout: 2.5 s is five steps, two full gait cycles (2048
# slots: the program of tests/test_rollout.py's sampled rollout).
SIM_SETS = ["--set", "integrate.t_max=2.5", "--set", "output.n_save=2048",
            "--set", "output.save_dt=0.01"]
# A 2 x 2 x 2 compass cell map around the gait, 2.5 s per cell.
MAP_SETS = ["--set", "integrate.t_max=2.5",
            "--set", "grid.theta_h={lo=0.45,hi=0.55,count=2}",
            "--set", "grid.omega_right_leg={lo=-2.4,hi=-2.2,count=2}",
            "--set", "grid.omega_left_leg={lo=-2.1,hi=-1.9,count=2}"]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    assert main(["simulate", "configs/compass.toml", *SIM_SETS, "--out",
                 str(d / "sim.npz")]) == 0
    assert main(["cellmap", "configs/compass.toml", *MAP_SETS, "--out", str(d / "map")]) == 0
    return d


# the stick figure is shaped like the walk it shows: the compass walker's short
# steps give the narrowest figure (6.5 + 1.3 in wide, 3 + 1.5 in high, 100 dpi)
@pytest.mark.parametrize("kind,size", [("stick", (780, 450)), ("history", (900, 850))])
def test_gait_pictures(results, kind, size, capsys):
    out = results / f"{kind}.png"
    assert main(["plot", kind, str(results / "sim.npz"), "--out", str(out)]) == 0
    check_image(out, size)
    # deterministic: the same input gives the same bytes
    again = results / f"{kind}_again.png"
    assert main(["plot", kind, str(results / "sim.npz"), "--out", str(again)]) == 0
    assert out.read_bytes() == again.read_bytes()


def test_animation_frames(results):
    out = results / "walk.gif"
    # 2.5 s (the saved samples end at the last one, 2.49 s) at 10 frames per second,
    # twice real time: floor(2.49 * 10 / 2) + 1 = 13 frames.
    assert main(["plot", "animate", str(results / "sim.npz"), "--out", str(out),
                 "--fps", "10", "--speed", "2"]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 13
        assert im.size == (800, 450)


def test_cellmap_writes_its_images_and_convergence(results):
    # 2 x 2 x 2 cells: two panels of 2 x 2 on the narrowest figure (6.6 in), under
    # three lines of title (11 pt) and the legend: two rows of outcomes (9 pt), one
    # of gaits; each panel's title is one line (8 pt). Height in inches: margin
    # 0.1, title 3 x 1.3 x 11 / 72, legend rows x 1.3 x 9 / 72 + 0.15, panel title
    # 1.3 x 8 / 72 + 0.12, panel 1.6, bottom 0.6 (jaxwalk.plots._maps._layout).
    for by, size in (("outcome", (660, 363)), ("gait", (660, 347))):
        check_image(results / "map" / f"cellmap_{by}.png", size)
    out = results / "conv.png"
    assert main(["plot", "convergence", str(results / "map"), "--out", str(out)]) == 0
    check_image(out, (900, 500))
    out = results / "map_by_gait.png"
    assert main(["plot", "cellmap", str(results / "map" / "results.npz"), "--by", "gait",
                 "--out", str(out)]) == 0
    with Image.open(out) as a, Image.open(results / "map" / "cellmap_gait.png") as b:
        assert np.array_equal(np.asarray(a), np.asarray(b))


def _made_up_map(shape, title_lines=2, n_gaits=3):
    """A cell map of `shape` (no rollout): outcomes and gaits cycling through the
    codes, axes named like the flat-foot grid's, a title of `title_lines` lines."""
    names = ["omega_right_foot", "omega_right_leg", "omega_left_leg", "theta_h"][:len(shape)]
    n = int(np.prod(shape))
    return plots.CellMapData(
        walker="flatfoot", axes=names,
        axis_values=[np.linspace(-4.5, -0.5, k) for k in shape],
        outcome=(np.arange(n) % 4).reshape(shape),
        gait_id=(np.arange(n) % (n_gaits + 1) - 1).reshape(shape),
        n_steps=np.zeros(shape, int), step_speed=np.zeros((*shape, 2)), n_gaits=n_gaits,
        title="\n".join(["slope 1.567 deg, k_h = 109.15 N m/rad (hip spring stiffness),"]
                        * title_lines),
        gait_speeds=(1.249, 0.8, 0.5), units={a: "rad/s" for a in names})


@pytest.mark.parametrize("shape", [(2, 2, 2), (8, 8, 8, 5), (8, 8, 10), (3,)],
                         ids=["one_row", "study_grid", "short_last_row", "one_axis"])
@pytest.mark.parametrize("by", ["outcome", "gait"])
def test_cellmap_picture_text_does_not_overlap(shape, by, monkeypatch):
    # What the picture's layout (set, not measured) must give: the title, the
    # legend and every panel (its tick labels, axis names and title) each inside
    # the figure and none over another. Before the layout was set by hand the
    # legend covered the title on a narrow figure.
    from matplotlib.transforms import Bbox

    figs = []
    monkeypatch.setattr(plots, "_save", lambda fig, out: figs.append(fig) or out)
    plots.cellmap_image(_made_up_map(shape), "unused.png", by=by)
    (fig,) = figs
    r = fig.canvas.get_renderer()
    fig.draw(r)
    boxes = {"title": fig.texts[0].get_window_extent(r),
             "legend": fig.legends[0].get_window_extent(r)}
    boxes.update({f"panel {k}": ax.get_tightbbox(r)
                  for k, ax in enumerate(fig.axes) if ax.axison})
    page = fig.bbox
    for name, b in boxes.items():  # inside, to a pixel
        assert (b.x0 >= page.x0 - 1 and b.y0 >= page.y0 - 1 and b.x1 <= page.x1 + 1
                and b.y1 <= page.y1 + 1), f"{name} {b} outside the figure {page}"
    names = list(boxes)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            both = Bbox.intersection(boxes[a], boxes[b])
            assert both is None or both.width < 1 or both.height < 1, f"{a} over {b}"


def test_convergence_shows_a_cell_of_one_step(results, monkeypatch):
    # A cell that fell after its first step has one speed: drawn as a line alone
    # it would be invisible, so the no-gait curves carry markers.
    import dataclasses

    d = plots.load_cellmap(str(results / "map"))
    n_steps, gait_id = d.n_steps.copy(), d.gait_id.copy()
    i = int(np.argmax(n_steps))  # a cell that walked: its first speed is a number
    n_steps.flat[i], gait_id.flat[i] = 1, -1
    d = dataclasses.replace(d, n_steps=n_steps, gait_id=gait_id)
    figs = []
    monkeypatch.setattr(plots, "_save", lambda fig, out: figs.append(fig) or out)
    plots.convergence(d, "unused.png")
    (ax,) = figs[0].axes
    alone = [ln for ln in ax.lines if len(ln.get_xdata()) == 1]
    first = d.step_speed.reshape(-1, d.step_speed.shape[-1])[i, 1]
    assert any(ln.get_ydata()[0] == first for ln in alone)
    assert all(ln.get_marker() not in (None, "None", "") for ln in alone)


def test_energy_plot(tmp_path):
    out = tmp_path / "energy.png"
    assert main(["plot", "energy", "configs/compass.toml", "--out", str(out)]) == 0
    check_image(out, (900, 500))
    # Another gait needs no new rollout program: its period sets the time budget
    # (traced) and the samples (rounded up to the same power of two), and its
    # footfall the starting phase (traced).
    before = len(_TRACED)
    loss, report = jw.step_energy_breakdown(
        load_config("configs/compass.toml", ["ground.slope_deg=2.2"]))
    # another gait: faster down the steeper slope (0.4425 m/s against 0.4298)
    assert report["speed"] > 0.4298 + 5e-3
    assert loss and all(len(t) > 100 for t, _ in loss.values())
    # the curves and the report come from one rollout: they end at its losses
    assert {n: j[-1] for n, (_, j) in loss.items()} == {
        n: v["joules"] for n, v in report["losses"].items()}
    # each a loss accumulated from the step's start: 0 there, never decreasing
    for t, j in loss.values():
        assert t[0] == 0 and j[0] == 0 and np.diff(j).min() >= -1e-12
    # and together, at the last sample within the step, what the energy balance
    # says was lost: the input less the change in stored energy (kinetic and
    # potential, from the states), measured -3.9e-6 of the input: the 1.1e-4 s
    # between that sample and the step's end, at the step's end, in the swing
    b = report["balance"]
    lost = sum(j[-2] for _, j in loss.values())
    assert abs(lost - (b["input"] - b["stored_change"])) < 2e-5 * b["input"]
    assert [n for n in _TRACED[before:] if "rollout" in n] == []


@pytest.mark.parametrize("argv,needle", [
    (["plot", "sketch", "configs/compass.toml"], "plot kind 'sketch': unknown"),
    (["plot", "stick", "no/such/file.npz"], "no such file"),
    (["plot", "cellmap", "no/such/folder"], "no such file or folder"),
    (["plot", "cellmap", "{sim}"], "a jaxwalk.simulate file, not a cell map result"),
    (["plot", "stick", "{map}/results.npz"], "gait pictures need a config"),
    (["plot", "energy", "{sim}"], "the energy plot needs a config"),
])
def test_bad_input(results, capsys, argv, needle):
    argv = [a.format(sim=results / "sim.npz", map=results / "map") for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
