"""The start flags of ``replay`` and ``verify``, and logs whose fixes do not know their heading.

``--start x,y,theta`` with units, ``--start-from``, ``--no-reference``, ``--start-heading``
and ``--start-cov``; a LEGO-style CSV log (4 Hz encoders with repeated rows, a ``t,x,y``
reference) and the Clearpath Husky bag of robot_localization (GPS fixes, odometry) replayed
and verified end to end.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result

from odocov.cli.main import cli
from odocov.io import read_log
from odocov.params import ModelForm, ModelUncertainty, RobotParams, params_to_toml
from tests.vehicles import ROBOT_TOML

REPO_DATA = Path(__file__).resolve().parents[1] / "data"
HUSKY_BAG = REPO_DATA / "robot_localization_test_bags" / "test1.bag"
HUSKY_ODOM = "/husky_velocity_controller/odom"

#: A LEGO-style robot: 56 mm wheels 12 cm apart, motor encoders of 360 counts a turn.
LEGO = RobotParams(
    counts_per_revolution=360.0, right_wheel_radius_m=0.028, left_wheel_radius_m=0.028,
    wheelbase_m=0.12,
).with_uncertainty(
    sigma=np.array([2e-4, 2e-4, 2e-3]),
    model=ModelUncertainty(form=ModelForm.INCREMENT, xy=1e-5, heading=1e-4),
)  # fmt: skip

#: Clearpath's nominal Husky (robot_localization README) with a declared uncertainty.
HUSKY = RobotParams(
    counts_per_revolution=1000.0, right_wheel_radius_m=0.165, left_wheel_radius_m=0.165,
    wheelbase_m=0.555,
).with_uncertainty(sigma=np.array([1e-3, 1e-3, 5e-3]))  # fmt: skip


def run(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def one_line_error(result: Result, *needles: str) -> str:
    assert result.exit_code == 2, (result.exit_code, result.output, result.stderr)
    (line,) = result.stderr.splitlines()
    assert line.startswith("odocov: error: ") and "Traceback" not in result.output
    for needle in needles:
        assert needle in line, line
    return line


def json_of(tmp_path: Path, *args: object, code: int = 0) -> dict[str, Any]:
    out = tmp_path / "out.json"
    if out.exists():
        out.unlink()
    result = run(*args, "--json", out)
    assert result.exit_code == code, (result.output, result.stderr)
    doc: dict[str, Any] = json.loads(out.read_text(encoding="utf-8"))
    return doc


@pytest.fixture
def curve(tmp_path: Path) -> Path:
    """A simulated 90 deg curve of the paper's vehicle with fixes at the start and the end."""
    log = tmp_path / "curve"
    result = run("simulate", log, "--params", ROBOT_TOML, "--path", "straight:1,arc:1:90",
                 "--seed", 3, "--rate", 10)  # fmt: skip
    assert result.exit_code == 0, result.output
    return log


# --- --start and its units ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "theta"), [("90deg", math.pi / 2), ("90°", math.pi / 2), ("0.5rad", 0.5), ("0.5", 0.5)]
)
def test_start_heading_units(tmp_path: Path, curve: Path, text: str, theta: float) -> None:
    doc = json_of(tmp_path, "replay", curve, "--params", ROBOT_TOML, "--start", f"1,2,{text}",
                  "--start-from", "given")  # fmt: skip
    assert doc["start"]["source"] == "given start pose"
    assert doc["start"]["pose"] == pytest.approx([1.0, 2.0, theta], abs=1e-15)
    assert doc["start"]["given"] == ["x", "y", "theta"]
    assert not any("taken as" in note for note in doc["notes"])


def test_an_angle_without_unit_beyond_two_pi_is_noted(tmp_path: Path, curve: Path) -> None:
    doc = json_of(tmp_path, "replay", curve, "--params", ROBOT_TOML, "--start", "1,2,90",
                  "--start-from", "given")  # fmt: skip
    assert doc["start"]["pose"][2] == 90.0  # what was said, in rad
    assert "--start: 90 taken as 90 rad (14.3 turns); write 90deg for degrees" in doc["notes"]
    result = run("replay", curve, "--params", ROBOT_TOML, "--start", "1,2,90", "--start-from",
                 "given")  # fmt: skip
    assert "note     --start: 90 taken as 90 rad" in result.output


@pytest.mark.parametrize("bad", ["1,2", "1,2,90grad", "1,2,nandeg", "1m,2,3", "1,2,3,4"])
def test_a_start_that_is_not_a_pose_is_one_line(curve: Path, bad: str) -> None:
    one_line_error(run("replay", curve, "--params", ROBOT_TOML, "--start", bad), "--start", bad)


def test_start_beside_fixes_needs_start_from(tmp_path: Path, curve: Path) -> None:
    one_line_error(
        run("replay", curve, "--params", ROBOT_TOML, "--start", "1,2,0"),
        f"{curve}: a start pose is given (--start) and the log has reference fixes",
        "--start-from given or --start-from fix",
    )
    by_fix = json_of(tmp_path, "replay", curve, "--params", ROBOT_TOML, "--start", "1,2,0",
                     "--start-from", "fix")  # fmt: skip
    plain = json_of(tmp_path, "replay", curve, "--params", ROBOT_TOML)
    assert by_fix["endpoint"] == plain["endpoint"]
    assert any(n.startswith("--start not used") for n in by_fix["notes"])
    given = json_of(tmp_path, "replay", curve, "--params", ROBOT_TOML, "--start", "1,2,0",
                    "--start-from", "given")  # fmt: skip
    # The same counts from another pose: the endpoint moves by the difference of the starts
    # (both headings are near zero, so it is nearly a translation).
    shift = np.subtract(given["endpoint"]["pose"], plain["endpoint"]["pose"])
    start_shift = np.subtract(given["start"]["pose"], plain["start"]["pose"])
    np.testing.assert_allclose(shift[:2], start_shift[:2], atol=5e-3)


def test_start_from_given_needs_a_start(curve: Path) -> None:
    one_line_error(
        run("replay", curve, "--params", ROBOT_TOML, "--start-from", "given"),
        "--start-from given needs the start pose: --start X,Y,THETA",
    )


def test_no_reference_ignores_the_fixes(tmp_path: Path, curve: Path) -> None:
    doc = json_of(tmp_path, "replay", curve, "--params", ROBOT_TOML, "--no-reference")
    assert doc["start"]["source"].startswith("zero")
    doc = json_of(tmp_path, "replay", curve, "--params", ROBOT_TOML, "--no-reference",
                  "--start", "1,2,0", "--start-cov", "1e-6,4e-6,1e-4")  # fmt: skip
    assert doc["start"]["source"] == "given start pose"
    assert doc["start"]["cov"] == np.diag([1e-6, 4e-6, 1e-4]).tolist()
    one_line_error(
        run("replay", curve, "--params", ROBOT_TOML, "--no-reference", "--start", "1,2,0",
            "--start-from", "fix"),
        "--start-from fix and --no-reference contradict each other",
    )  # fmt: skip
    one_line_error(
        run("replay", curve, "--params", ROBOT_TOML, "--no-reference", "--reference-topic", "/x"),
        "--no-reference and --reference-topic",
    )


def test_no_reference_does_not_open_fixes_csv(tmp_path: Path, curve: Path) -> None:
    (curve / "fixes.csv").write_text("t,x,y\nnot,a,fix\n", encoding="utf-8")
    one_line_error(run("replay", curve, "--params", ROBOT_TOML), "fixes.csv")
    doc = json_of(tmp_path, "replay", curve, "--params", ROBOT_TOML, "--no-reference")
    assert doc["start"]["source"].startswith("zero")


@pytest.mark.parametrize(
    ("flag", "bad"),
    [("--start-heading", "north"), ("--start-heading", "infdeg"), ("--start-cov", "1,2"),
     ("--start-cov", "0,0,-1"), ("--start-cov", "0,0,4grad2")],
)  # fmt: skip
def test_bad_start_flags_are_one_line(curve: Path, flag: str, bad: str) -> None:
    for command in ("replay", "verify"):
        one_line_error(run(command, curve, "--params", ROBOT_TOML, flag, bad), flag, bad)


def test_start_cov_takes_the_heading_variance_in_degrees(tmp_path: Path, curve: Path) -> None:
    doc = json_of(tmp_path, "replay", curve, "--params", ROBOT_TOML, "--no-reference",
                  "--start-cov", "0,0,4deg2")  # fmt: skip
    assert doc["start"]["cov"][2][2] == pytest.approx(math.radians(2.0) ** 2, rel=1e-15)


# --- a LEGO-style CSV log: 4 Hz, repeated rows, t,x,y fixes -----------------------------------


@pytest.fixture
def lego(tmp_path: Path) -> tuple[Path, Path]:
    """A LEGO-style log made by ``odocov simulate`` and edited as a LEGO logger writes it:
    encoders at 4 Hz with a few rows written twice, fixes as ``t,x,y`` only."""
    params = tmp_path / "lego.toml"
    params.write_text(params_to_toml(LEGO), encoding="utf-8")
    log = tmp_path / "lego"
    path = "straight:1,arc:0.3:90,straight:0.5"
    result = run("simulate", log, "--params", params, "--path", path, "--rate", 4, "--speed", 0.1,
                 "--fix-every", 5, "--seed", 7)  # fmt: skip
    assert result.exit_code == 0, result.output
    rows = (log / "encoders.csv").read_text(encoding="utf-8").splitlines()
    twice = [
        rows[0],
        *(r for i, r in enumerate(rows[1:], 1) for _ in range(2 if i in (9, 39) else 1)),
    ]
    (log / "encoders.csv").write_text("\n".join(twice) + "\n", encoding="utf-8")
    fixes = (log / "fixes.csv").read_text(encoding="utf-8").splitlines()
    (log / "fixes.csv").write_text(
        "\n".join(",".join(line.split(",")[:3]) for line in fixes) + "\n", encoding="utf-8"
    )
    return log, params


def test_the_lego_log_is_what_it_should_be(lego: tuple[Path, Path]) -> None:
    log, _ = lego
    assert (log / "fixes.csv").read_text(encoding="utf-8").startswith("t,x,y\n0,")
    data = read_log(log)
    assert len(data.wheels) == 80 and len(data.fixes) == 5
    assert not data.fixes.known[:, 2].any() and data.fixes.known[:, :2].all()
    assert "2 exact duplicate rows dropped" in data.notes[0]


def test_the_lego_log_replays_with_its_start_heading(
    lego: tuple[Path, Path], tmp_path: Path
) -> None:
    log, params = lego
    one_line_error(
        run("replay", log, "--params", params),
        f"{log}: the first reference fix at 0.000000 s does not know its heading",
        "--start-heading THETA",
    )
    doc = json_of(tmp_path, "replay", log, "--params", params, "--start-heading", "0deg")
    fixes = read_log(log).fixes
    start = doc["start"]
    assert start["source"] == "first reference fix" and start["given"] == ["theta"]
    assert start["pose"] == [*fixes.pose[0, :2].tolist(), 0.0]
    assert start["cov"] == np.zeros((3, 3)).tolist()  # t,x,y carries no covariance
    assert any("exact duplicate rows dropped" in n for n in doc["notes"])
    assert any("taken as exact" in n for n in doc["notes"])
    text = run("replay", log, "--params", params, "--start-heading", "0deg").output
    assert "start from first reference fix (heading given)" in text


def test_the_lego_log_verifies_in_x_y(lego: tuple[Path, Path], tmp_path: Path) -> None:
    log, params = lego
    doc = json_of(tmp_path, "verify", log, "--params", params, "--start-heading", "0deg",
                  "--start-cov", "0,0,4deg2", code=0)  # fmt: skip
    (entry,) = doc["logs"]
    end = entry["endpoint"]
    assert end["d2"] is not None and end["inside"] is True
    assert end["d2_pose"] is None and end["inside_pose"] is None and end["pose_tested"] is False
    assert end["reference"][2] is None and end["innovation"][2] is None
    assert entry["fixes"]["count"] == 4 and entry["fixes"]["pose_tested"] == 0
    assert all(d is None for d in entry["fixes"]["d2_pose"])
    assert entry["start"]["cov"][2][2] == pytest.approx(math.radians(2.0) ** 2)
    assert doc["pose_tested"] == 0 and doc["pose_inside"] == 0
    text = run("verify", log, "--params", params, "--start-heading", "0deg", "--start-cov",
               "0,0,4deg2").output  # fmt: skip
    assert "d2 pose = not tested" in text
    assert "full pose: not tested (no endpoint fix knows its heading)" in text
    assert "verdict  PASS" in text


# --- the Husky bag: GPS fixes (no heading), odometry ---------------------------------------


@pytest.fixture(scope="module")
def husky_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("husky") / "husky.toml"
    path.write_text(params_to_toml(HUSKY), encoding="utf-8")
    return path


def test_the_husky_bag_needs_its_start_heading(husky_toml: Path) -> None:
    one_line_error(
        run("verify", HUSKY_BAG, "--params", husky_toml, "--odometry-topic", HUSKY_ODOM),
        str(HUSKY_BAG), "does not know its heading", "--start-heading",
    )  # fmt: skip


def test_the_husky_bag_replays_and_verifies_from_its_gps(husky_toml: Path, tmp_path: Path) -> None:
    flags = ["--params", husky_toml, "--odometry-topic", HUSKY_ODOM, "--start-heading", "0",
             "--start-cov", "0,0,1"]  # fmt: skip
    replayed = json_of(tmp_path, "replay", HUSKY_BAG, *flags)
    assert replayed["steps"] == 3951
    assert replayed["start"]["given"] == ["theta"] and replayed["start"]["pose"][:2] == [0.0, 0.0]
    assert replayed["start"]["cov"][2][2] == 1.0
    gps = replayed["start"]["cov"]
    assert gps[0][0] > 0 and gps[1][1] > 0  # the first GPS fix keeps its east-north covariance
    out = tmp_path / "verify"
    result = run("verify", HUSKY_BAG, *flags, "--json", out / "v.json", "--junit", out / "j.xml",
                 "--markdown", out / "s.md", "--out", out / "report")  # fmt: skip
    assert result.exit_code in (0, 1), (result.output, result.stderr)
    doc = json.loads((out / "v.json").read_text(encoding="utf-8"))
    (entry,) = doc["logs"]
    assert entry["fixes"]["count"] == 988 and entry["fixes"]["pose_tested"] == 0
    end = entry["endpoint"]
    assert end["d2_pose"] is None and end["pose_tested"] is False and end["reference"][2] is None
    assert math.isfinite(end["d2"])
    # The GPS fix keeps its east-north covariance in the test; its heading has none.
    cov_fix = np.array(end["cov_fix"])
    assert cov_fix[0, 0] > 0.1 and cov_fix[1, 1] > 0.1  # sigma 0.9 m (README)
    np.testing.assert_array_equal(cov_fix[2], 0.0)
    assert doc["verdict"] == ("pass" if result.exit_code == 0 else "fail")
    assert "d2 pose = not tested" in result.output
    junit = (out / "j.xml").read_text(encoding="utf-8")
    assert 'name="pose_tested" value="false"' in junit and 'name="d2_pose"' not in junit
    assert "not tested" in (out / "s.md").read_text(encoding="utf-8")
    page = re.sub(r'base64,[^"]*', "", (out / "report" / "report.html").read_text(encoding="utf-8"))
    assert "not tested" in page and "not known" in page and "nan" not in page
