"""``sweep`` without Dask: names, grid and Monte Carlo expansion, seeding, one run, the outputs."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from asoc_ugv_control import sweep
from asoc_ugv_control.sweep_plan import (
    KNOBS,
    METRICS,
    SweepError,
    draw,
    expand,
    flat_values,
    knob,
    parse_grid,
    parse_mc,
    run_one,
    sample_seed,
    value_columns,
)
from asoc_ugv_sim.params import VehicleParams

TABLE2 = VehicleParams.table2()
LINE = {"shape": "line", "size": 1.0, "speed": 1.0, "max_accel": 3.0}  # a cheap run: 1 m at 1 m/s


def test_every_vehicle_parameter_is_a_name() -> None:
    assert set(TABLE2.to_mapping()) <= {k for k, v in KNOBS.items() if v.group == "vehicle"}
    assert knob("plant.caster_mass") is KNOBS["caster_mass"]


@pytest.mark.parametrize(("name", "hint"), [
    ("kpp", "'kp'"), ("chasis_mass", "'chassis_mass'"), ("plant.kp", "'kp' is a controller one"),
    ("plant.wheel_radus", "'plant.wheel_radius'"),
])
def test_unknown_names_suggest_the_nearest(name: str, hint: str) -> None:
    with pytest.raises(SweepError, match="unknown parameter") as err:
        knob(name)
    assert hint in str(err.value)


@pytest.mark.parametrize(("item", "text"), [
    ("kp=-1", "kp: must be > 0"), ("kp=abc", "not a number"), ("model=exakt", "did you mean 'exact'"),
    ("hold_compensation=maybe", "not true or false"), ("steps=1.5", "not an integer"), ("kp", "NAME=VALUE"),
    ("kp=1,1", "given twice"), ("kd=0:1:x", "must be an integer"),
])
def test_bad_grid_values(item: str, text: str) -> None:
    with pytest.raises(SweepError, match=text):
        parse_grid([item])


def test_grid_values_and_ranges() -> None:
    g = parse_grid(["kp=1,3", "kd=0:2:5", "steps=1:3:3", "model=paper,exact", "hold_compensation=true,no"])
    assert g == {"kp": [1.0, 3.0], "kd": [0.0, 0.5, 1.0, 1.5, 2.0], "steps": [1, 2, 3], "model": ["paper", "exact"],
                 "hold_compensation": [True, False]}


def test_grid_expansion_is_the_product_last_name_fastest() -> None:
    runs = expand(parse_grid(["kp=1,3", "kd=0.5,1,2"]), {}, samples=1, seed=0, nominal=TABLE2)
    assert [(r.values["kp"], r.values["kd"]) for r in runs] == [(1.0, 0.5), (1.0, 1.0), (1.0, 2.0),
                                                               (3.0, 0.5), (3.0, 1.0), (3.0, 2.0)]
    assert [r.index for r in runs] == list(range(6)) and [r.point for r in runs] == list(range(6))
    assert len({r.values["sensor_seed"] for r in runs}) == 1  # one sample: the same sensor seed everywhere


def test_mc_checks() -> None:
    with pytest.raises(SweepError, match="only these are drawn"):
        parse_mc(["kp=0.1"], "normal")
    with pytest.raises(SweepError, match=r"< 0\.3333"):
        parse_mc(["chassis_mass=0.4"], "normal")
    assert parse_mc(["chassis_mass=0.4"], "uniform") == {"plant.chassis_mass": 0.4}
    with pytest.raises(SweepError, match="given twice"):
        parse_mc(["chassis_mass=0.1", "plant.chassis_mass=0.2"], "normal")
    with pytest.raises(SweepError, match="both in --grid and --mc"):
        expand(parse_grid(["chassis_mass=2"]), parse_mc(["chassis_mass=0.1"], "normal"), samples=2, seed=0,
               nominal=TABLE2)


def test_mc_expansion_seeding_and_common_random_numbers() -> None:
    mc = parse_mc(["chassis_mass=0.1", "caster_mount_radius=0.02", "wheel_radius_error=0.01"], "normal")
    runs = expand(parse_grid(["kp=1,3"]), mc, samples=4, seed=7, nominal=TABLE2)
    assert len(runs) == 8 and [r.sample for r in runs] == [0, 1, 2, 3] * 2
    # every grid point sees the same draws
    for j in range(4):
        a, b = runs[j].values, runs[4 + j].values
        assert {k: v for k, v in a.items() if k != "kp"} == {k: v for k, v in b.items() if k != "kp"}
    # the sample's seed is SeedSequence(seed).spawn's child: the same without spawning
    child = np.random.SeedSequence(7).spawn(4)[2].spawn(6)[5]
    assert np.array_equal(sample_seed(7, 2, 5).generate_state(4), child.generate_state(4))
    assert runs[2].values["sensor_seed"] == int(sample_seed(7, 2, 0).generate_state(1)[0])
    # the draws: clipped normal, relative; lists per element; radius errors per wheel
    masses = np.array([r.values["plant.chassis_mass"] for r in runs[:4]])
    assert np.all(np.abs(masses / TABLE2.chassis_mass - 1.0) <= 0.3 + 1e-12) and len(set(masses)) == 4
    assert len(runs[0].values["plant.caster_mount_radius"]) == 4
    assert len(runs[0].values["wheel_radius_error"]) == 8
    # reproducible, and a name's draws do not depend on the other names
    again = draw({"plant.chassis_mass": 0.1}, TABLE2, 1, 7)
    assert again["plant.chassis_mass"] == runs[1].values["plant.chassis_mass"]
    assert draw({"plant.chassis_mass": 0.1}, TABLE2, 1, 8)["plant.chassis_mass"] != again["plant.chassis_mass"]


def test_mc_statistics_of_the_draws() -> None:
    # 2000 samples: the relative draw has sd 0.1 (normal, clipped at 3 sd) or is uniform on +-0.1
    normal = np.array([draw({"plant.caster_mass": 0.1}, TABLE2, j, 3)["plant.caster_mass"] for j in range(2000)])
    z = normal / TABLE2.caster_mass - 1.0
    assert abs(z.mean()) < 0.01 and abs(z.std() - 0.1) < 0.01 and np.max(np.abs(z)) <= 0.3 + 1e-12
    uni = np.array([draw({"plant.caster_mass": 0.1}, TABLE2, j, 3, "uniform")["plant.caster_mass"]
                    for j in range(2000)]) / TABLE2.caster_mass - 1.0
    assert np.max(np.abs(uni)) <= 0.1 and abs(uni.std() - 0.1 / math.sqrt(3.0)) < 0.005


def test_one_run_metrics_and_odometry_drift() -> None:
    nominal = TABLE2.to_mapping()
    (ideal,) = expand({}, {}, samples=1, seed=0, nominal=TABLE2)
    row = run_one(ideal, LINE, nominal)
    assert set(row) == set(METRICS)
    assert row["completed"] and row["error"] == "" and row["saturations"] == 0
    assert 0.0 < row["rms_position_error_mm"] < 5.0 and row["odom_final_error_mm"] < 1e-6
    # a radius error of 1 % on every wheel: the odometry counts 1 % more of the 1 m line
    (off,) = expand(parse_grid(["wheel_radius_error=0.01"]), {}, samples=1, seed=0, nominal=TABLE2)
    drift = run_one(off, LINE, nominal)["odom_final_error_mm"]
    assert drift == pytest.approx(10.0, rel=0.01)
    # plant.NAME changes the plant only (a model error); NAME the vehicle both know (none)
    (plant_only,) = expand(parse_grid(["plant.caster_mass=9"]), {}, samples=1, seed=0, nominal=TABLE2)
    (both,) = expand(parse_grid(["caster_mass=9"]), {}, samples=1, seed=0, nominal=TABLE2)
    assert run_one(plant_only, LINE, nominal)["rms_position_error_mm"] != row["rms_position_error_mm"]
    assert run_one(both, LINE, nominal)["rms_position_error_mm"] != run_one(plant_only, LINE, nominal)[
        "rms_position_error_mm"]
    # a limit that saturates is counted; a run that cannot be built is a failed row, not an exception
    (sat,) = expand(parse_grid(["torque_limit=0.5"]), {}, samples=1, seed=0, nominal=TABLE2)
    assert run_one(sat, LINE, nominal)["saturations"] > 0
    (bad,) = expand(parse_grid(["control_rate=300"]), {}, samples=1, seed=0, nominal=TABLE2)
    failed = run_one(bad, LINE, nominal)
    assert not failed["completed"] and "control_rate" in failed["error"] and math.isnan(failed["peak_torque_nm"])


def test_outputs_without_dask(tmp_path: Path) -> None:
    grid = parse_grid(["kp=2,4"])
    mc = parse_mc(["wheel_radius_error=0.01"], "normal")
    runs = expand(grid, mc, samples=2, seed=1, nominal=TABLE2)
    rows = [run_one(r, LINE, TABLE2.to_mapping()) for r in runs]
    cols = value_columns(grid, mc, runs)
    assert cols[:2] == ["kp", "wheel_radius_error[0]"] and cols[-1] == "sensor_seed" and len(cols) == 10
    sweep.write_csv(tmp_path / "results.csv", cols, runs, rows)
    with (tmp_path / "results.csv").open() as f:
        read = list(csv.DictReader(f))
    assert len(read) == 4 and read[3]["kp"] == "4.0" and read[0]["completed"] == "true"
    assert float(read[1]["wheel_radius_error[7]"]) == flat_values(runs[1])["wheel_radius_error[7]"]  # exact text
    assert float(read[2]["rms_position_error_mm"]) == rows[2]["rms_position_error_mm"]
    summary = sweep.summarise(grid, runs, rows)
    assert summary["completed"] == 4 and [p["runs"] for p in summary["by_point"]] == [2, 2]
    assert summary["metrics"]["odom_final_error_mm"]["n"] == 4
    written = sweep.write_plots(tmp_path, grid, summary, rows)
    assert sorted(p.name for p in written) == ["histograms.png", "line_kp.png"]


def test_main_refuses_bad_options_with_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "o")
    assert sweep.main(["--grid", "kpp=1", "--out", out]) == 2
    assert "did you mean 'kp'" in capsys.readouterr().err
    assert sweep.main(["--grid", "shape=lin", "--out", out]) == 2
    assert "did you mean 'line'" in capsys.readouterr().err
    assert sweep.main(["--grid", "wheel_split=-1", "--out", out]) == 2  # the vehicle refuses it
    assert "wheel_split" in capsys.readouterr().err
    assert sweep.main(["--mc", "chassis_mass=0.1", "--samples", "0", "--out", out]) == 2
    assert sweep.main(["--grid", "kp=1", "--workers", "0", "--out", out]) == 2
    assert not (tmp_path / "o").exists()


def test_summary_json_is_plain_json(tmp_path: Path) -> None:
    # NaN (a failed run) becomes null
    assert json.loads(json.dumps(sweep.jsonable({"a": math.nan, "b": [1.0, math.inf]}))) == {"a": None,
                                                                                             "b": [1.0, None]}
