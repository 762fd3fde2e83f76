"""Parameter sweeps: the compass walker's six Table III cases, their cost of
transport against the closed form, the files, and bad [sweep] sections."""

import csv
import json
import math

import pytest

from jaxwalk._cli import main

# Table III of the study (spec 4.1): case -> (b, r_g)
CASES = {1: (0.1356, 0.1192), 2: (0.1547, 0.1112), 3: (0.1739, 0.1077),
         4: (0.1930, 0.1067), 5: (0.2122, 0.1091), 6: (0.2313, 0.1146)}


def test_compass_cases_sweep(tmp_path, capsys):
    assert main(["sweep", "configs/compass.toml", "--json", "--out", str(tmp_path)]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["param"] == "params.case"
    assert [p["value"] for p in r["points"]] == [4, 3, 2, 1, 5, 6]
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
    # m/s at case 1 to 0.378 m/s at case 6)
    by_case = sorted(r["points"], key=lambda p: p["value"])
    assert by_case[0]["speed"] > by_case[-1]["speed"] + 0.05
    with open(tmp_path / "sweep_case.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6 and rows[0]["params.case"] == "4"
    assert (tmp_path / "sweep_case.png").stat().st_size > 0


@pytest.mark.parametrize("sets, key", [
    (["sweep.param=spring"], "no such parameter"),
    (["sweep.values=[]"], "empty"),
    (["sweep.values=[1.5, 2]"], "takes integers"),
    (["sweep.values=[1, 9]"], "params.case = 9"),
    (["sweep.start=random"], "sweep.start"),
    (["sweep.param=slope_deg", "sweep.values=[2.0, 60.0]"], "ground.slope_deg = 60.0"),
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
