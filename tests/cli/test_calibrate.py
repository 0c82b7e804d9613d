"""``odocov calibrate`` and ``odocov verify --same-robot`` through click's CliRunner.

Runs of one vehicle are written by ``odocov simulate`` from a params file whose nominal
values are the vehicle's truth (``--fixed-params``), and calibrated against the paper's
params: the params file written, its round trip through replay and verify, the JSON
summary, the report directory, what is kept of the input, and the refusals.
"""

from __future__ import annotations

import json
import math
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result

from odocov.cli.main import cli
from odocov.params import Effect, load_params, params_to_toml
from tests.vehicles import REPO, ROBOT_TOML, SEED_VEHICLE

ROBOT_EFFECTS_TOML = REPO / "sample_logs" / "robot_effects.toml"

#: The vehicle: 1 sigma off in each radius, 2 sigma in the wheelbase.
TRUTH = SEED_VEHICLE.nominal + SEED_VEHICLE.sigma * np.array([1.0, -1.0, 2.0])
#: The calibration drives: the paper's forward-and-back runs, UMBmark squares, straights.
DRIVES = ("fb:2", "fb:4", "fb:6", "fb:8", "square:2:cw", "square:2:ccw", "straight:4")


def run(*args: str | Path | int | float) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Calibration runs (2 of each drive) and held-out runs of the vehicle TRUTH."""
    root = tmp_path_factory.mktemp("calibrate_cli")
    vehicle = root / "vehicle.toml"
    vehicle.write_text(params_to_toml(SEED_VEHICLE.with_nominal(TRUTH)), encoding="utf-8")
    runs = root / "runs"
    for i, spec in enumerate(DRIVES):
        result = run(
            "simulate", runs / spec.replace(":", "_"), "--params", vehicle, "--fixed-params",
            "--path", spec, "--runs", 2, "--seed", i, "--rate", 10,
        )  # fmt: skip
        assert result.exit_code == 0, result.output
    held_out = root / "held_out"
    result = run(
        "simulate", held_out, "--params", vehicle, "--fixed-params", "--path",
        "straight:2,arc:1:90,straight:2", "--runs", 6, "--seed", 99, "--rate", 10,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return {"root": root, "runs": runs, "held_out": held_out}


def calibrate_json(tmp_path: Path, *args: str | Path, code: int = 0) -> dict[str, Any]:
    out = tmp_path / "c.json"
    result = run("calibrate", *args, "--json", out)
    assert result.exit_code == code, result.output + result.stderr
    document: dict[str, Any] = json.loads(out.read_text(encoding="utf-8"))
    return document


def test_calibrated_params_round_trip_through_replay_and_verify(
    data: dict[str, Path], tmp_path: Path
) -> None:
    out, report = tmp_path / "calibrated.toml", tmp_path / "report"
    result = run(
        "calibrate", data["runs"], "--params", ROBOT_TOML, "--out", out, "--json",
        tmp_path / "c.json", "--report", report,
    )  # fmt: skip
    assert result.exit_code == 0, result.output + result.stderr
    text = result.output
    for line in ("calibrate 14 log(s)", "model     form increment", "kinematics", "umbmark",
                 "before", "after", f"wrote     {out}"):  # fmt: skip
        assert line in text, line
    calibrated = load_params(out)
    doc = json.loads((tmp_path / "c.json").read_text(encoding="utf-8"))
    # The file holds what the JSON reports, exactly.
    k = doc["kinematics"]
    assert calibrated.right_wheel_radius_m == k["nominal"]["right_wheel_radius"]
    assert calibrated.sigma_wheelbase_m == k["sigma"]["wheelbase"]
    assert calibrated.model.xy == doc["model"]["estimates"]["xy"]["value"]
    np.testing.assert_allclose(calibrated.correlation, k["correlation"], rtol=1e-12)
    # Closer to the truth than the input, each parameter within 4 of its new sigmas.
    assert np.all(np.abs(calibrated.nominal - TRUTH) <= 4.0 * calibrated.sigma)
    assert np.linalg.norm(calibrated.nominal - TRUTH) < np.linalg.norm(SEED_VEHICLE.nominal - TRUTH)
    # replay and verify read it; the held-out runs of the vehicle pass as one vehicle's.
    replayed = run("replay", data["held_out"] / "run_000", "--params", out)
    assert replayed.exit_code == 0, replayed.output
    verified = run("verify", data["held_out"], "--params", out, "--same-robot", "--jobs", 1)
    assert verified.exit_code == 0, verified.output
    assert "same     one vehicle (--same-robot)" in verified.output
    # The report: figures that are images, a page embedding them, the JSON again.
    from matplotlib import image

    for name in ("d2", "endpoints_before", "endpoints_after", "profile", "umbmark"):
        pixels = image.imread(report / f"{name}.png")
        assert pixels.ndim == 3 and float(np.std(pixels[..., :3])) > 0.02, name
    page = (report / "report.html").read_text(encoding="utf-8")
    assert page.count("data:image/png;base64,") == 5
    assert "Kinematic parameters" in page and "UMBmark" in page
    assert json.loads((report / "report.json").read_text(encoding="utf-8"))["runs"] == 14


def test_the_json_summary(data: dict[str, Path], tmp_path: Path) -> None:
    doc = calibrate_json(tmp_path, data["runs"], "--params", ROBOT_TOML, "--out",
                         tmp_path / "o.toml")  # fmt: skip
    assert doc["method"] == "sigma" and doc["integration"] == "arc" and doc["fit"] == "all"
    assert doc["runs"] == 14 and doc["observations"] == 14 * 3
    assert doc["params"] == str(ROBOT_TOML) and doc["out"] == str(tmp_path / "o.toml")
    for estimate in doc["model"]["estimates"].values():
        assert estimate["lower"] <= estimate["value"] <= estimate["upper"]
        assert estimate["prior"] == 1e-6
    assert doc["kinematics"]["not_identifiable"] == []
    assert len(doc["kinematics"]["directions"]) == 3
    u = doc["umbmark"]
    assert len(u["clockwise"]) == len(u["counter_clockwise"]) == 2
    assert u["side"] == pytest.approx(2.0, rel=1e-3)
    assert set(u["least_squares"]) == {"e_d", "e_b"}
    assert u["after"]["e_max_syst"] < u["e_max_syst"]
    for stage in ("before", "after"):
        same = doc[stage]["same_robot"]
        assert same["endpoints"]["dof"] == 28
        assert same["verdict"] in ("pass", "fail")
    assert [entry["log"] for entry in doc["logs"]][:2] == [
        str(data["runs"] / "fb_2" / "run_000"), str(data["runs"] / "fb_2" / "run_001")
    ]  # fmt: skip
    assert doc["before"]["runs"] == doc["after"]["runs"] == 14


def test_fit_model_keeps_the_kinematics_and_everything_else(
    data: dict[str, Path], tmp_path: Path
) -> None:
    base = SEED_VEHICLE
    thermal = Effect(max_delta=10.0, variation=np.array([2e-5, 2e-5, 8e-5]))
    params = tmp_path / "in.toml"
    prior = base.with_uncertainty(correlation=[[1.0, 0.3, 0.0], [0.3, 1.0, 0.0], [0, 0, 1.0]])
    import dataclasses

    prior = dataclasses.replace(prior, thermal=thermal)
    params.write_text(params_to_toml(prior), encoding="utf-8")
    out = tmp_path / "model.toml"
    doc = calibrate_json(tmp_path, data["runs"] / "fb_2", data["runs"] / "fb_4", data["runs"] /
                         "fb_6", data["runs"] / "fb_8", "--params", params, "--out", out,
                         "--fit", "model")  # fmt: skip
    assert doc["kinematics"] is None and doc["umbmark"] is None
    fitted = load_params(out)
    assert fitted.with_uncertainty(model=prior.model) == prior  # only the model changed
    assert fitted.model != prior.model
    assert fitted.thermal == thermal
    # --fit kinematics keeps the model; --form fits another one.
    out2 = tmp_path / "kin.toml"
    assert run("calibrate", data["runs"], "--params", params, "--out", out2, "--fit",
               "kinematics").exit_code == 0  # fmt: skip
    assert load_params(out2).model == prior.model
    out3 = tmp_path / "wheel.toml"
    result = run("calibrate", data["runs"], "--params", params, "--out", out3, "--form", "wheel")
    assert result.exit_code == 0, result.output
    wheel = tomllib.loads(out3.read_text(encoding="utf-8"))["uncertainty"]["model"]
    assert wheel["form"] == "wheel" and wheel["right"] > 0 and wheel["left"] > 0


def test_refusals(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "out.toml"
    out.write_text("keep me", encoding="utf-8")
    one = data["runs"] / "fb_2" / "run_000"
    result = run("calibrate", one, "--params", ROBOT_TOML, "--out", out)
    assert result.exit_code == 2 and "exists already" in result.stderr
    assert out.read_text(encoding="utf-8") == "keep me"
    assert run("calibrate", one, "--params", ROBOT_TOML, "--out", out, "--force").exit_code == 0
    assert load_params(out).model.form.value == "increment"
    # The params file is an input: never written, not even with --force.
    copy = tmp_path / "in.toml"
    copy.write_text(ROBOT_TOML.read_text(encoding="utf-8"), encoding="utf-8")
    result = run("calibrate", one, "--params", copy, "--out", copy, "--force")
    assert result.exit_code == 2 and "is an input" in result.stderr
    result = run("calibrate", one, "--params", ROBOT_TOML, "--out", tmp_path / "p.toml",
                 "--method", "paper")  # fmt: skip
    assert result.exit_code == 2 and "--method paper" in result.stderr
    assert not (tmp_path / "p.toml").exists()
    # A log that cannot be calibrated on stops the command before anything is written.
    nofix = tmp_path / "nofix"
    nofix.mkdir()
    (nofix / "encoders.csv").write_text("t,left,right\n0,0,0\n1,10,10\n", encoding="utf-8")
    target = tmp_path / "n.toml"
    result = run("calibrate", one, nofix, "--params", ROBOT_TOML, "--out", target)
    assert result.exit_code == 2 and "no reference fixes" in result.stderr
    assert not target.exists()
    result = run("calibrate", tmp_path / "missing", "--params", ROBOT_TOML, "--out", target)
    assert result.exit_code == 2 and "no such file" in result.stderr
    assert run("calibrate", one, "--params", ROBOT_TOML).exit_code == 2  # --out is required


def test_verify_same_robot_says_so_in_every_output(data: dict[str, Path], tmp_path: Path) -> None:
    js, junit, md, out = (tmp_path / n for n in ("v.json", "j.xml", "s.md", "report"))
    result = run(
        "verify", data["held_out"], "--params", ROBOT_TOML, "--same-robot", "--json", js,
        "--junit", junit, "--markdown", md, "--out", out, "--jobs", 1,
    )  # fmt: skip
    doc = json.loads(js.read_text(encoding="utf-8"))
    same = doc["same_robot"]
    assert same["endpoints"]["dof"] == 12 and same["endpoints_pose"]["dof"] == 18
    assert doc["verdict"] == same["verdict"]
    assert result.exit_code == (0 if same["verdict"] == "pass" else 1)
    assert math.isclose(same["endpoints"]["p_value"], math.exp(-same["endpoints"]["d2"] / 2) *
                        sum((same["endpoints"]["d2"] / 2) ** i / math.factorial(i)
                            for i in range(6)), rel_tol=1e-9)  # fmt: skip
    assert "one vehicle (--same-robot)" in result.output
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None
    props = {p.get("name"): p.get("value") for p in suite.iter("property")}
    assert props["same_robot"] == "true" and props["same_robot_dof"] == "12"
    assert "one vehicle (--same-robot)" in md.read_text(encoding="utf-8")
    assert "--same-robot" in (out / "report.html").read_text(encoding="utf-8")
    assert json.loads((out / "report.json").read_text(encoding="utf-8"))["same_robot"] == same
    # Without the flag the JSON says the runs were taken as independent.
    plain = run("verify", data["held_out"], "--params", ROBOT_TOML, "--json", tmp_path / "p.json")
    assert plain.exit_code in (0, 1)
    assert json.loads((tmp_path / "p.json").read_text(encoding="utf-8"))["same_robot"] is None
    paper = run("verify", data["held_out"], "--params", ROBOT_TOML, "--same-robot", "--method",
                "paper")  # fmt: skip
    assert paper.exit_code == 2 and "--same-robot needs" in paper.stderr
    thermal = run("verify", data["held_out"], "--params", ROBOT_EFFECTS_TOML, "--same-robot",
                  "--effects", "normal,thermal", "--json", tmp_path / "t.json")  # fmt: skip
    assert thermal.exit_code == 2 and "changes from run to run" in thermal.stderr
    assert thermal.stderr.count("\n") == 1 and not (tmp_path / "t.json").exists()
