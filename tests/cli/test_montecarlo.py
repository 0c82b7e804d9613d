"""``odocov montecarlo``, ``verify --method montecarlo`` and ``--effects`` through CliRunner."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result

from odocov.cli.main import cli
from tests.vehicles import REPO, ROBOT_TOML

CURVE = REPO / "sample_logs" / "curve_90"
FB = REPO / "sample_logs" / "fb_2m"
EFFECTS_TOML = REPO / "sample_logs" / "robot_effects.toml"
PNG = b"\x89PNG\r\n\x1a\n"


def run(*args: str | Path | int | float) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def montecarlo_json(tmp_path: Path, *args: str | Path | int | float) -> dict[str, Any]:
    out = tmp_path / "mc.json"
    result = run("montecarlo", CURVE, "--params", ROBOT_TOML, "--json", out, *args)
    assert result.exit_code == 0, result.output
    document: dict[str, Any] = json.loads(out.read_text(encoding="utf-8"))
    return document


def test_the_fixed_keys_and_the_comparison(tmp_path: Path) -> None:
    doc = montecarlo_json(tmp_path, "--samples", 5000, "--seed", 3)
    assert doc["samples"] == 5000 and doc["seed"] == 3
    assert np.asarray(doc["mc"]["mean"]).shape == (3,)
    assert np.asarray(doc["mc"]["cov"]).shape == (3, 3)
    assert {"paper", "exact"} <= set(doc["propagated"])
    for method in ("paper", "exact", "sigma"):
        assert np.asarray(doc["propagated"][method]["cov"]).shape == (3, 3)
        assert {"norm2_xy", "norm2", "frobenius", "axis_angle", "max_z"} <= set(
            doc["comparison"][method]
        )
    assert doc["method"] == "sigma" and doc["integration"] == "arc"
    assert doc["effects"] == ["normal"] and doc["model_noise"] is False
    # the paper's finding on the 90 degree curve, and the exact method within sampling error
    assert abs(doc["comparison"]["paper"]["norm2_xy"]) < 0.05
    assert doc["comparison"]["paper"]["norm2"] < -0.10
    assert doc["comparison"]["exact"]["within_sampling_error"] is True
    assert 0.0 <= doc["mc"]["normality"]["xy"]["p_value"] <= 1.0


def test_the_printed_comparison(tmp_path: Path) -> None:
    result = run("montecarlo", CURVE, "--params", ROBOT_TOML, "--samples", 2000, "--seed", 1,
                 "--at", "9", "--integration", "euler")  # fmt: skip
    assert result.exit_code == 0, result.output
    out = result.output
    assert "2000 runs (seed 1)" in out and "euler integration like every propagation" in out
    assert "2-norm x-y (paper eq. 7)" in out and "at           t = 9.000 s" in out
    assert "normality    x-y p = " in out


def test_the_same_seed_gives_the_same_numbers(tmp_path: Path) -> None:
    one = montecarlo_json(tmp_path, "--samples", 1000, "--seed", 11)
    two = montecarlo_json(tmp_path, "--samples", 1000, "--seed", 11, "--force")
    assert one["mc"] == two["mc"]
    other = montecarlo_json(tmp_path, "--samples", 1000, "--seed", 12, "--force")
    assert other["mc"]["cov"] != one["mc"]["cov"]


def test_without_a_seed_one_is_chosen_and_written(tmp_path: Path) -> None:
    doc = montecarlo_json(tmp_path, "--samples", 100)
    assert isinstance(doc["seed"], int) and doc["seed"] >= 0


def test_out_writes_the_figures(tmp_path: Path) -> None:
    out = tmp_path / "mc"
    result = run("montecarlo", FB, "--params", ROBOT_TOML, "--samples", 1000, "--seed", 2,
                 "--out", out, "--envelope", "--k", 1.5)  # fmt: skip
    assert result.exit_code == 0, result.output
    for name in ("cloud.png", "track.png", "envelope.png"):
        assert (out / name).read_bytes().startswith(PNG)
    doc = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert doc["envelope"]["k"] == 1.5
    exact = doc["envelope"]["methods"]["exact"]["right_wheel_radius"]["plus"]
    assert exact["median"] == pytest.approx(1.0, abs=0.01)
    # a forward-and-back run without model noise comes back: no spread at the end
    assert doc["mc"]["no_spread"] is True
    assert "no spread" in result.output


def test_effects_from_the_params_file(tmp_path: Path) -> None:
    out = tmp_path / "mc.json"
    result = run("montecarlo", CURVE, "--params", EFFECTS_TOML, "--effects", "thermal,load",
                 "--samples", 4000, "--seed", 5, "--json", out)  # fmt: skip
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["effects"] == ["thermal", "load"]
    assert "declared" in doc and doc["comparison"]["exact"]["within_sampling_error"]
    assert "effects thermal, load" in result.output


def test_an_effect_without_its_section_is_a_bad_input() -> None:
    result = run("montecarlo", CURVE, "--params", ROBOT_TOML, "--effects", "normal,load")
    assert result.exit_code == 2
    assert "robot.toml: the load effect was asked for" in result.stderr


@pytest.mark.parametrize("value", ["heat", "", "normal,,"])
def test_an_unknown_effect_is_a_bad_flag(value: str) -> None:
    result = run("montecarlo", CURVE, "--params", ROBOT_TOML, "--effects", value)
    assert result.exit_code == 2
    assert result.stderr.startswith("odocov: error: --effects:")


def test_a_time_outside_the_log_is_a_bad_input() -> None:
    result = run("montecarlo", CURVE, "--params", ROBOT_TOML, "--samples", 100, "--at", "99")
    assert result.exit_code == 2
    assert "lies outside the encoder log" in result.stderr


def test_too_few_samples_is_a_bad_flag() -> None:
    result = run("montecarlo", CURVE, "--params", ROBOT_TOML, "--samples", 5)
    assert result.exit_code == 2


def test_json_to_stdout_is_the_only_output() -> None:
    result = run("montecarlo", CURVE, "--params", ROBOT_TOML, "--samples", 200, "--json", "-")
    assert result.exit_code == 0
    assert json.loads(result.stdout)["samples"] == 200


def test_verify_with_montecarlo(tmp_path: Path) -> None:
    out = tmp_path / "v.json"
    result = run("verify", CURVE, FB, "--params", ROBOT_TOML, "--method", "montecarlo",
                 "--samples", 500, "--seed", 4, "--json", out, "--jobs", 1)  # fmt: skip
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["method"] == "montecarlo" and doc["samples"] == 500 and doc["seed"] == 4
    for entry in doc["logs"]:
        mc = entry["montecarlo"]
        assert mc["samples"] == 500
        assert entry["endpoint"]["d2"] == pytest.approx(-2.0 * np.log(mc["p_value"][-1]))
    assert "montecarlo: 500 runs per log (seed 4)" in result.output
    # the same in two processes: each log draws from its own stream
    out2 = tmp_path / "v2.json"
    again = run("verify", CURVE, FB, "--params", ROBOT_TOML, "--method", "montecarlo",
                "--samples", 500, "--seed", 4, "--json", out2, "--jobs", 2)  # fmt: skip
    assert again.exit_code == 0
    assert json.loads(out2.read_text(encoding="utf-8"))["logs"] == doc["logs"]


def test_replay_and_verify_take_the_effects(tmp_path: Path) -> None:
    plain, more = tmp_path / "plain.json", tmp_path / "more.json"
    assert run("replay", CURVE, "--params", EFFECTS_TOML, "--json", plain).exit_code == 0
    result = run("replay", CURVE, "--params", EFFECTS_TOML, "--effects", "normal,thermal,load",
                 "--json", more)  # fmt: skip
    assert result.exit_code == 0, result.output
    a = json.loads(plain.read_text(encoding="utf-8"))
    b = json.loads(more.read_text(encoding="utf-8"))
    assert a["effects"] == ["normal"] and b["effects"] == ["normal", "thermal", "load"]
    assert np.trace(b["endpoint"]["cov"]) > np.trace(a["endpoint"]["cov"])
    v = tmp_path / "v.json"
    result = run("verify", CURVE, "--params", EFFECTS_TOML, "--effects", "load", "--json", v)
    assert result.exit_code in (0, 1), result.output
    assert json.loads(v.read_text(encoding="utf-8"))["effects"] == ["load"]
    bad = run("verify", CURVE, "--params", ROBOT_TOML, "--effects", "thermal")
    assert bad.exit_code == 2 and "no [thermal] section" in bad.stderr


def test_the_start_flags_as_for_replay(tmp_path: Path) -> None:
    # A reference of t,x,y only (GPS, a LEGO robot's camera): the runs cannot start
    # without a heading, --start-heading gives it; --no-reference --start starts them at
    # a given pose at the first encoder sample, like replay.
    log = tmp_path / "curve"
    made = run("simulate", log, "--params", ROBOT_TOML, "--path", "straight:1,arc:1:90",
               "--seed", 3, "--rate", 10)  # fmt: skip
    assert made.exit_code == 0, made.output
    rows = (log / "fixes.csv").read_text(encoding="utf-8").splitlines()
    (log / "fixes.csv").write_text(
        "\n".join(",".join(r.split(",")[:3]) for r in rows) + "\n", encoding="utf-8"
    )
    refused = CliRunner().invoke(cli, ["montecarlo", str(log), "--params", str(ROBOT_TOML),
                                       "--samples", "100", "--seed", "1"])  # fmt: skip
    assert refused.exit_code == 2 and "--start-heading" in refused.stderr
    out = tmp_path / "mc.json"
    given = run("montecarlo", log, "--params", ROBOT_TOML, "--samples", 200, "--seed", 1,
                "--start-heading", "0deg", "--json", out)  # fmt: skip
    assert given.exit_code == 0, given.output
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["start"]["pose"][2] == 0.0
    assert any("start heading" in note for note in doc["notes"])
    bare = run("montecarlo", log, "--params", ROBOT_TOML, "--samples", 200, "--seed", 1,
               "--no-reference", "--start", "1,2,90deg", "--json", out, "--force")  # fmt: skip
    assert bare.exit_code == 0, bare.output
    doc = json.loads(out.read_text(encoding="utf-8"))
    np.testing.assert_allclose(doc["start"]["pose"], [1.0, 2.0, np.pi / 2])
    assert doc["start"]["t"] == 0.0
