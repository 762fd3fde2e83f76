"""Parameter sweeps: the compass walker's six Table III cases, three of them swept,
their cost of transport against the closed form, the files, and bad [sweep]
sections."""

import csv
import json
import math

import pytest
from helpers import COMPASS_COARSE, check_image

from jaxwalk import load_config, main

# Table III of the study (Example 1): case -> (b, r_g)
CASES = {1: (0.1356, 0.1192), 2: (0.1547, 0.1112), 3: (0.1739, 0.1077),
         4: (0.1930, 0.1067), 5: (0.2122, 0.1091), 6: (0.2313, 0.1146)}


def test_the_cases_are_table_iii():
    for case, (b, r_g) in CASES.items():
        p = load_config("configs/compass.toml", [f"params.case={case}"]).params
        assert (p["b"], p["r_g"]) == (b, r_g)


def test_compass_cases_sweep(tmp_path, capsys):
    # The config's case and its two neighbours, each walked into from the gait of
    # the nearest case solved (the config sweeps all six, 4, 3, 2, 1, 5, 6; case 6
    # alone takes 35 steps to pass the periodicity test, as long as the others
    # together). On the coarser step cap (tests/helpers.py): the same gaits to
    # 1e-6 m/s and mCOTs within 1.2e-5 of sin(gamma), as on the config's
    # (measured).
    assert main(["sweep", "configs/compass.toml", "--json", "--out", str(tmp_path),
                 "--set", "sweep.values=[4, 3, 5]", "--set", COMPASS_COARSE]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["param"] == "params.case"
    assert [p["value"] for p in r["points"]] == [4, 3, 5]
    for p in r["points"]:
        assert p["outcome"] == "periodic", p
        assert (p["b"], p["r_g"]) == CASES[p["value"]]
        # passive walker: the energy accounting's mCOT is sin(gamma) (the
        # balance closes to ~1e-4 relative at the config's tolerance)
        assert p["mcot"] == pytest.approx(math.sin(math.radians(2.05)), rel=1e-3)
        assert p["mcot_expected"] == pytest.approx(math.sin(math.radians(2.05)))
        assert p["speed"] == pytest.approx(p["step_length"] / p["step_period"], rel=1e-3)
    # case 4 is the config's own gait (Table II values; the main job's gait)
    case4 = r["points"][0]
    assert case4["speed"] == pytest.approx(0.4298, abs=2e-4)
    # moving mass down the leg (larger b) slows the compass gait (measured 0.463
    # m/s at case 1 to 0.378 m/s at case 6; 0.449, 0.430 and 0.405 at cases 3 to 5)
    speed = {p["value"]: p["speed"] for p in r["points"]}
    assert speed[3] > speed[4] + 0.01 and speed[4] > speed[5] + 0.01
    with open(tmp_path / "sweep_case.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 and rows[0]["params.case"] == "4"
    check_image(tmp_path / "sweep_case.png")


@pytest.mark.parametrize("sets, key", [
    (["sweep.param=spring"], "no such parameter"),
    (["sweep.values=[]"], "empty"),
    (["sweep.values=[1.5, 2]"], "takes integers"),
    (["sweep.values=[1, 9]"], "params.case = 9"),
    (["sweep.start=random"], "sweep.start"),
    (["sweep.param=slope_deg", "sweep.values=[2.0, 60.0]"], "ground.slope_deg = 60.0"),
    (["sweep.follow={ spring = 1.0 }"], "sweep.follow: spring"),
    (["sweep.follow={ case = 1.0 }"], "params.case: not a continuous parameter"),
    (["sweep.param=slope_deg", "sweep.values=[2.0, 3.0]", "sweep.follow={ slope_deg = 1.0 }"],
     "the swept parameter itself"),
    (["sweep.follow={ mu_d = 0.2 }", "sweep.param=mu_s", "sweep.values=[0.5, 0.3]"],
     "mu_d"),  # mu_d = 0.5 at mu_s = 0.3: beyond mu_s
    (["sweep.param=slope_deg", "sweep.values=[2.0, 3.0]", "sweep.redesign=true"],
     "also an optimize variable"),
    (["sweep.redesign=yes"], "sweep.redesign"),
])
def test_sweep_bad_input(tmp_path, capsys, sets, key):
    argv = ["sweep", "configs/compass.toml", "--out", str(tmp_path)]
    for s in sets:
        argv += ["--set", s]
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and key in errors[0], err
    assert not list(tmp_path.iterdir())


def test_study_configs_build_on_their_walker(tmp_path):
    """The study configs name their walker's config as `base` and change only
    their [sweep]; a `base` loop is refused."""
    from jaxwalk import ConfigError, load_config
    from jaxwalk.internal import read_toml

    ff = read_toml("configs/flatfoot.toml")
    for name, param in (("flatfoot_stiffness", "contact.k_c"),
                        ("flatfoot_damping", "contact.c_c"),
                        ("flatfoot_friction", "contact.mu_s"),
                        ("flatfoot_froude", "ground.slope_deg")):
        doc = read_toml(f"configs/{name}.toml")
        assert doc["sweep"]["param"] == param
        assert {k: v for k, v in doc.items() if k != "sweep"} == {
            k: v for k, v in ff.items() if k != "sweep"}
    kneed = load_config("configs/kneed_froude.toml")
    assert kneed.walker.name == "kneed" and kneed.extra["sweep"]["param"] == "params.tau_a"
    fr = load_config("configs/flatfoot_friction.toml")
    assert fr.extra["sweep"]["follow"] == {"mu_d": -0.1}
    (tmp_path / "a.toml").write_text('base = "b.toml"\n')
    (tmp_path / "b.toml").write_text('base = "a.toml"\n')
    with pytest.raises(ConfigError, match="in a loop"):
        read_toml(str(tmp_path / "a.toml"))
    # a key given over the base replaces the base's, the others stay
    (tmp_path / "c.toml").write_text('base = "compass"\n[ground]\nslope_deg = 3.0\n')
    c = load_config(str(tmp_path / "c.toml"))
    assert c.params["slope_deg"] == 3.0 and c.params["k_c"] == 9.392e5


def test_follow_sets_the_offset_parameter():
    from jaxwalk import load_config
    from jaxwalk.internal import sweep_points

    _, values, _, cfgs = sweep_points(load_config("configs/flatfoot_friction.toml"))
    assert [c.params["mu_s"] for c in cfgs] == values
    assert [c.params["mu_d"] for c in cfgs] == pytest.approx([v - 0.1 for v in values],
                                                             abs=1e-15)


@pytest.mark.slow
def test_redesign_sweep(tmp_path, capsys):
    """A redesign sweep of the compass walker's contact stiffness: at each value
    the slope is re-optimised to the [optimize] targets; the optimum's gait meets
    them, and its step-height limits bracket zero."""
    argv = ["sweep", "configs/compass.toml", "--set", "sweep.param=contact.k_c",
            "--set", "sweep.values=[9.392e5, 1.2e6]", "--set", "sweep.redesign=true",
            "--json", "--out", str(tmp_path)]
    assert main(argv) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["redesign"] and "ground.slope_deg" in r["columns"]
    for p in r["points"]:
        assert p["outcome"] == "periodic"
        # slope_weight = 0 in compass.toml: the objective is the squared miss of
        # the targets alone, small at an optimum inside the bounds
        assert p["objective"] < 1e-4
        assert p["step_up"] > 0 > p["step_down"]
    with open(tmp_path / "sweep_k_c.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["contact.k_c"]) for r in rows] == [9.392e5, 1.2e6]


def test_a_redesign_sweep_point(tmp_path, capsys):
    """The slow test's second value alone, the gradient method cut to 3
    iterations: at a stiffer contact (1.2e6 against the config's 9.392e5) the
    slope re-optimised from the config's 2.05 deg meets the [optimize] targets
    (measured, at 3 iterations as at 20: 2.52355 deg, objective 1.295e-6, 0.2330
    m in 0.4957 s), and the optimum's gait survives a step of 2.2 mm up and 2.8
    mm down."""
    argv = ["sweep", "configs/compass.toml", "--set", "sweep.param=contact.k_c",
            "--set", "sweep.values=[1.2e6]", "--set", "sweep.redesign=true",
            "--set", "optimize.iterations=3", "--json", "--out", str(tmp_path)]
    assert main(argv) == 0
    (p,) = json.loads(capsys.readouterr().out)["points"]
    assert p["outcome"] == "periodic" and p["stable"]
    # the slope moved off the config's 2.05 deg to the stiffer contact's optimum
    assert p["ground.slope_deg"] == pytest.approx(2.5236, abs=2e-3)
    # the optimum's own miss of the targets (mostly the period's 1.1 ms, which
    # the slope alone cannot take out): a slope off the optimum adds to it
    assert p["objective"] < 1.5e-6
    assert p["step_length"] == pytest.approx(0.2333, abs=2e-3)
    assert p["step_period"] == pytest.approx(0.4946, abs=2e-3)
    # the stone's limits of the redesigned gait: within the robustness
    # bisection's resolution (1 mm) of the measured ones
    assert p["step_up"] == pytest.approx(2.2e-3, abs=1e-3)
    assert p["step_down"] == pytest.approx(-2.8e-3, abs=1e-3)


def test_length_exponent_closed_form_and_redesign():
    """l = c v^a exactly gives a back; speeds within 1 % (a redesign sweep holds
    the speed) or fewer than 3 gaits give no fit."""
    from jaxwalk.internal import length_exponent

    gaits = [{"speed": v, "step_length": 0.3 * v**0.42} for v in (0.5, 0.8, 1.1, 1.4)]
    assert length_exponent(gaits) == pytest.approx(0.42, rel=1e-12)
    assert length_exponent(gaits[:2]) is None
    held = [{"speed": 1.25 * (1 + 1e-3 * k), "step_length": 0.62 + 1e-3 * k}
            for k in range(4)]
    assert length_exponent(held) is None


def test_redesign_sweep_picture(monkeypatch):
    """The picture of a redesign sweep plots against the swept value (its
    Froude numbers are held by the design), marks the value without a gait and
    claims no length fit."""
    from jaxwalk import plots

    pts = [{"value": v, "outcome": "periodic", "speed": 1.2497, "step_period": 0.5,
            "step_length": 0.6249, "froude": 0.4259, "mcot": m, "step_up": 0.019,
            "step_down": -0.011, "ground.slope_deg": s}
           for v, m, s in ((5e5, 0.0378, 2.16), (1e6, 0.0274, 1.57), (1.5e6, 0.0256, 1.47))]
    pts.append({"value": 2e5, "outcome": "no gait"})
    res = {"walker": "flatfoot", "param": "contact.k_c", "points": pts,
           "redesign": True, "columns": ["value", "outcome", "ground.slope_deg"],
           "length_exponent": -0.36}
    figs = []
    monkeypatch.setattr(plots, "_save", lambda fig, out: figs.append(fig) or out)
    plots.sweep(res, "unused.png")
    (fig,) = figs
    assert "v^" not in fig._suptitle.get_text()
    assert [ax.get_xlabel() for ax in fig.axes] == ["contact.k_c"] * 3
    assert list(fig.axes[2].lines[0].get_ydata()) == [0.0378, 0.0274, 0.0256]
    assert list(fig.axes[0].lines[0].get_ydata()) == [2.16, 1.57, 1.47]
    for ax in fig.axes:  # the value without a gait is marked on every panel
        assert [list(ln.get_xdata()) for ln in ax.lines if ln.get_linestyle() == ":"] == [
            [2e5, 2e5]]


def test_a_stopped_sweep_resumes_from_its_checkpoint(tmp_path):
    """A sweep stopped after its first value (a Ctrl-C in its progress line, right
    after that value's record is saved) resumes from the folder with that value
    taken from the record and the second run, and ends with the points of an
    uninterrupted sweep (the same rollouts: equal to the last digit)."""
    from jaxwalk import sweep
    from jaxwalk.internal import RunFolder

    cfg = load_config("configs/compass.toml", [
        COMPASS_COARSE, "sweep.param=contact.k_c", "sweep.values=[9.392e5, 1.2e6]",
        'sweep.start="config"'])
    whole = sweep(cfg)

    def folder():
        return RunFolder(str(tmp_path / "s"), "sweep", cfg.raw, {}, key="sweep_k_c")

    def stop_after_one(msg):
        if msg.startswith("1/2:"):
            raise KeyboardInterrupt

    run = folder()
    run.check_fresh()
    run.begin(1)
    with pytest.raises(KeyboardInterrupt):
        sweep(cfg, progress=stop_after_one, run=run)
    said = []
    again = folder()
    again.check_resume()
    resumed = sweep(cfg, progress=said.append, run=again, resume=True)
    assert "resuming with 1 of the 2 values finished" in said[0]
    assert [m.split(":")[0] for m in said[1:]] == ["2/2"]  # only the second rolled out
    assert resumed.points == whole.points
