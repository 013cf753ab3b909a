"""The ``reproduce`` tool end to end, and the findings of the study it prints.

``reproduce --quick`` (shorter paths: trajectory 1 at half size, one 6 m stair) runs
as a user runs it, through its console script; the full study is run in-process
(no plots) to check the claims the documentation makes about it.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from conftest import executable

from asoc_ugv_control.reproduce import PAIRS, format_table, main, run_study

PNGS = (
    "fig6_7_trajectory1_xy.png",
    "fig7_trajectory1_error.png",
    "fig8_step_xy.png",
    "fig9_step_heading.png",
    "fig10_step_speed.png",
    "fig11_step_caster.png",
    "model_mismatch_error.png",
)


def test_quick_run_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.run(
        [executable("reproduce"), "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    # ONE table: one header, one rule, one row per run; the paper's values in brackets
    assert sum(line.startswith("trajectory ") for line in lines) == 1
    for paper_value in ("[1.3]", "[21.7]", "[3.21]", "[3.20]", "[44]"):
        assert paper_value in proc.stdout
    for name in PNGS:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert len(data) > 10_000, name
    doc = json.loads((out / "reproduce.json").read_text())
    runs = doc["runs"]
    assert len(runs) == 2 * 2 * len(PAIRS)  # trajectories x corner modes x (plant, controller)
    assert {(r["trajectory"], r["corners"]) for r in runs} == {
        (s, c) for s in ("trajectory1", "step") for c in ("impulse", "blend")
    }
    for r in runs:
        for key in ("rms_position_error_m", "rms_speed_mps", "max_heading_error_rad"):
            assert isinstance(r["metrics"][key], float), (r["controller"], key)
    assert doc["settings"]["control_rate_hz"] == 200.0
    assert doc["paper"]["trajectory1"]["id"]["rms_position_error_m"] == pytest.approx(1.3e-3)


def test_bad_params_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--params", str(tmp_path / "missing.yaml"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.fixture(scope="module")
def study() -> dict[tuple[str, str, str, str], dict[str, float]]:
    rows = run_study()
    table = format_table(rows)
    assert len(table.splitlines()) == 2 + len(rows)
    return {(r.scenario, r.corner, r.plant, r.controller): r.metrics for r in rows}


def test_study_model_mismatch_findings(study: dict[tuple[str, str, str, str], dict[str, float]]) -> None:
    # The claim checked (docs/control.md): on the step trajectory at 3 m/s with blended corners,
    # an ID controller built on the paper's model, driving a plant that follows the exact
    # model, is off by hundreds of millimetres (the unmodelled rotating-frame force of each
    # swivelling caster, ~m b alpha_dot u / L_O, against the soft K_P = 3), worse than the
    # kinematic baseline, while the exact-model controller on that plant is back to the
    # millimetre level of a matching model.
    rms = lambda *k: study[("step", "blend", *k)]["rms_position_error_m"]  # noqa: E731 (a one-line lookup of this test)
    assert rms("exact", "id_paper") > 0.1  # measured ~240 mm
    assert rms("exact", "id_paper") > 10 * rms("exact", "kinematic")
    assert rms("exact", "id_exact") < 5e-3  # measured ~2.8 mm (zero-order hold)
    assert rms("exact", "id_exact_zoh") < 0.5e-3  # measured ~0.1 mm
    # a matching model is a matching model: the paper's on its own plant does as well
    assert rms("paper", "id_paper") < 5e-3


def test_study_corner_handling_findings(study: dict[tuple[str, str, str, str], dict[str, float]]) -> None:
    # Corners as given (velocity jumps, no impulse fed forward): the ID loop meets each jump
    # as a velocity error of |dV| and corrects it with e'' + e' + 3e = 0, slowly: metres of
    # error on the step. The kinematic controller's servo follows the jump within ~14 ms.
    t1 = lambda corner, ctrl: study[("trajectory1", corner, "paper", ctrl)]["rms_position_error_m"]  # noqa: E731 (a one-line lookup of this test)
    assert t1("impulse", "id_paper") > 10 * t1("impulse", "kinematic")
    # Blended corners: the paper's ordering (ID better than kinematic) holds
    assert t1("blend", "kinematic") > t1("blend", "id_paper")
    for corner in ("impulse", "blend"):
        for plant, ctrl in PAIRS:
            m = study[("step", corner, plant, ctrl)]
            assert m["max_heading_error_rad"] < 1e-6  # heading held at 0 (symmetric vehicle)
            assert m["n_corners"] == 5.0


def test_own_vehicle_is_named_and_gets_no_paper_values(tmp_path: Path) -> None:
    # The shipped 3-caster example runs offline as a user runs it; the paper's bracketed
    # values are for Table II's vehicle only, so none appear, and the vehicle is named.
    from asoc_ugv_sim.params import default_params_file

    three = default_params_file("three_caster.yaml")
    proc = subprocess.run(
        [executable("reproduce"), "--quick", "--no-plots", "--params", str(three), "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=180, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"vehicle: 3 casters, from {three}; not Table II's vehicle" in proc.stdout
    assert "[" not in proc.stdout.split("vehicle:", 1)[1]
    doc = json.loads((tmp_path / "reproduce.json").read_text())
    assert len(doc["settings"]["vehicle"]["caster_mount_angle"]) == 3


def test_table2_vehicle_is_recognised_from_the_shipped_file() -> None:
    from asoc_ugv_control.reproduce import is_table2, vehicle_line
    from asoc_ugv_sim.params import VehicleParams, default_params_file, load_vehicle_params

    assert is_table2(load_vehicle_params(default_params_file()))
    assert not is_table2(load_vehicle_params(default_params_file("three_caster.yaml")))
    assert vehicle_line(VehicleParams.table2(), None).startswith("vehicle: 4 casters, built in")
