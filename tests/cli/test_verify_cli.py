"""``odocov verify`` through click's CliRunner, on sets written by ``odocov simulate``.

Exit codes (0 pass, 1 fail, 2 bad input), the JSON with its fixed keys, JUnit parsed back,
Markdown, the --out report, directory search, parallel runs and bad logs.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result

from odocov.cli.main import cli
from odocov.cli.options import progress_bar
from odocov.params import params_to_toml
from odocov.runner import verify_paths
from tests.vehicles import REPO, ROBOT_TOML, SEED_VEHICLE, scaled

PARAMS = SEED_VEHICLE
RUNS = 12


def scaled_toml(factor: float) -> str:
    return params_to_toml(scaled(PARAMS, factor), header=f"declared uncertainty x {factor}")


def run(*args: str | Path | int) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A simulated set of RUNS CSV logs and params files declaring x1, x0.2 and x5 the truth."""
    root = tmp_path_factory.mktemp("verify_cli")
    paths = {}
    for name, factor in (("true", 1.0), ("small", 0.2), ("large", 5.0)):
        paths[name] = root / f"{name}.toml"
        paths[name].write_text(scaled_toml(factor), encoding="utf-8")
    logs = root / "logs"
    result = run(
        "simulate", logs, "--params", paths["true"], "--path", "straight:1,spin:90,straight:1",
        "--runs", RUNS, "--seed", 7, "--rate", 10, "--fix-every", 3,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    paths["logs"] = logs
    return paths


def verify_json(tmp_path: Path, *args: str | Path | int, code: int | None = None) -> dict[str, Any]:
    out = tmp_path / "v.json"
    result = run("verify", *args, "--json", out, "--jobs", 1)
    if code is not None:
        assert result.exit_code == code, result.output + result.stderr
    document: dict[str, Any] = json.loads(out.read_text(encoding="utf-8"))
    return document


def test_declared_model_passes(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "v.json"
    result = run("verify", data["logs"], "--params", data["true"], "--json", out, "--jobs", 1)
    assert result.exit_code == 0, result.output
    assert result.stderr == ""  # no progress bar when stderr is not a terminal
    assert "verdict  PASS" in result.output
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["confidence"] == 0.95
    assert doc["verdict"] == "pass"
    assert [e["log"] for e in doc["logs"]] == [
        str(data["logs"] / f"run_{i:03d}") for i in range(RUNS)
    ]
    for entry in doc["logs"]:
        end = entry["endpoint"]
        assert {"odometry", "reference", "cov", "d2", "inside"} <= set(end)
        assert np.asarray(end["cov"]).shape == (3, 3)
        assert end["inside"] == (end["d2"] <= 5.991464547107979)
        assert entry["fixes"]["count"] >= 2  # --fix-every 3: intermediate fixes tested too
    inside = sum(e["endpoint"]["inside"] for e in doc["logs"])
    assert doc["inside_rate"] == pytest.approx(inside / RUNS)
    assert doc["method"] == "sigma"
    assert doc["errors"] == []
    assert 0.0 <= doc["binomial"]["p_value"] <= 1.0
    assert doc["anees"]["lower"] < doc["anees"]["upper"]


def test_sigma_method_and_integration_are_named(data: dict[str, Path], tmp_path: Path) -> None:
    doc = verify_json(
        tmp_path, data["logs"], "--params", data["true"], "--method", "sigma",
        "--integration", "midpoint", code=0,
    )  # fmt: skip
    assert (doc["method"], doc["integration"]) == ("sigma", "midpoint")
    for entry in doc["logs"]:
        end = entry["endpoint"]
        # innovation = reference - (odometry + mean shift), heading wrapped
        e = np.array(end["reference"]) - np.array(end["odometry"]) - np.array(end["mean_shift"])
        np.testing.assert_allclose(end["innovation"][:2], e[:2], rtol=0, atol=1e-12)
        assert entry["linearisation"]["confidence"] == 0.95
    md = tmp_path / "s.md"
    result = run(
        "verify", data["logs"], "--params", data["true"], "--method", "sigma", "--jobs", 1,
        "--markdown", md,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert result.output.startswith(f"verify   {RUNS} log(s), sigma method, arc integration")
    assert "integration: `arc`" in md.read_text(encoding="utf-8")


def test_uncertainty_declared_too_small_fails(data: dict[str, Path], tmp_path: Path) -> None:
    doc = verify_json(tmp_path, data["logs"], "--params", data["small"], code=1)
    assert doc["verdict"] == "fail"
    assert doc["anees"]["consistency"] == "overconfident"
    assert doc["reasons"]


def test_uncertainty_declared_too_large_is_conservative(
    data: dict[str, Path], tmp_path: Path
) -> None:
    doc = verify_json(tmp_path, data["logs"], "--params", data["large"], code=0)
    assert doc["inside_rate"] == 1.0
    assert doc["anees"]["consistency"] == "conservative"


def test_single_run_passes_iff_inside(data: dict[str, Path], tmp_path: Path) -> None:
    for name in ("true", "small"):
        log = data["logs"] / "run_000"
        out = tmp_path / f"{name}.json"
        result = run("verify", log, "--params", data[name], "--json", out)
        doc = json.loads(out.read_text(encoding="utf-8"))
        inside = doc["logs"][0]["endpoint"]["inside"]
        assert result.exit_code == (0 if inside else 1)
        assert doc["verdict"] == ("pass" if inside else "fail")
    assert not inside  # five times too small an uncertainty: outside


def test_strict_and_confidence(data: dict[str, Path], tmp_path: Path) -> None:
    # At 50 % about half the endpoints are outside, which the binomial test accepts;
    # --strict fails on any of them.
    doc = verify_json(tmp_path, data["logs"], "--params", data["true"], "--confidence", "0.5")
    assert doc["confidence"] == 0.5
    outside = doc["outside"]
    assert 0 < outside < RUNS
    assert doc["verdict"] == "pass"
    doc = verify_json(
        tmp_path, data["logs"], "--params", data["true"], "--confidence", "0.5", "--strict",
        "--force", code=1,
    )  # fmt: skip
    assert doc["verdict"] == "fail"
    assert doc["strict"] is True


# Python 3.12+ warns that fork() in a process with threads (numpy's) may deadlock; the
# default start method is kept because spawning workers costs seconds each.
@pytest.mark.filterwarnings("ignore:.*fork.*:DeprecationWarning")
def test_parallel_gives_the_same_results_in_input_order(
    data: dict[str, Path], tmp_path: Path
) -> None:
    serial = tmp_path / "serial.json"
    parallel = tmp_path / "parallel.json"
    result = run("verify", data["logs"], "--params", data["true"], "--json", serial, "-j", 1)
    assert result.exit_code == 0, result.output
    result = run("verify", data["logs"], "--params", data["true"], "--json", parallel, "-j", 2)
    assert result.exit_code == 0, result.output
    assert json.loads(serial.read_text()) == json.loads(parallel.read_text())


def test_a_bad_log_is_reported_without_losing_the_others(
    data: dict[str, Path], tmp_path: Path
) -> None:
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "encoders.csv").write_text("t,left,right\n0,0,0\nzero,1,1\n", encoding="utf-8")
    missing = tmp_path / "nowhere"
    good = [data["logs"] / "run_000", data["logs"] / "run_001"]
    out = tmp_path / "v.json"
    junit = tmp_path / "junit.xml"
    result = run(
        "verify", good[0], bad, missing, good[1], "--params", data["true"], "--json", out,
        "--junit", junit,
    )  # fmt: skip
    assert result.exit_code == 2
    errors = result.stderr.strip().splitlines()
    assert len(errors) == 2
    assert errors[0].startswith("odocov: error: ") and "encoders.csv" in errors[0]
    assert "line 3" in errors[0]
    assert str(missing) in errors[1]
    assert "Traceback" not in result.output + result.stderr
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert [e["log"] for e in doc["logs"]] == [str(g) for g in good]
    assert [(e["log"], e["index"]) for e in doc["errors"]] == [(str(bad), 1), (str(missing), 2)]
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases[:4]] == [str(p) for p in (good[0], bad, missing, good[1])]
    assert cases[1].find("error") is not None and cases[2].find("error") is not None


def test_log_without_fixes_is_bad_input(tmp_path: Path, data: dict[str, Path]) -> None:
    log = tmp_path / "nofix"
    log.mkdir()
    (log / "encoders.csv").write_text("t,left,right\n0,0,0\n1,10,10\n", encoding="utf-8")
    result = run("verify", log, "--params", data["true"])
    assert result.exit_code == 2
    assert "no reference fixes" in result.stderr


def test_outputs_junit_markdown_and_report(data: dict[str, Path], tmp_path: Path) -> None:
    from matplotlib import image

    junit, markdown, report = tmp_path / "j.xml", tmp_path / "s.md", tmp_path / "report"
    result = run(
        "verify", data["logs"], "--params", data["small"], "--junit", junit, "--markdown",
        markdown, "--out", report, "--jobs", 1,
    )  # fmt: skip
    assert result.exit_code == 1, result.output

    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None
    cases = suite.findall("testcase")
    assert len(cases) == RUNS + 1
    failures = [f for f in (c.find("failure") for c in cases) if f is not None]
    assert int(suite.get("failures", "-1")) == len(failures) > 0
    assert "d2 = " in failures[0].get("message", "")

    text = markdown.read_text(encoding="utf-8")
    assert text.startswith("## odocov verify: ❌ FAIL")
    assert "| runs | 12 |" in text

    for name in ("report.html", "report.json", "path.png", "endpoints.png", "d2.png"):
        assert (report / name).stat().st_size > 0, name
    for name in ("path.png", "endpoints.png", "d2.png"):
        assert (report / name).stat().st_size > 10_000
        pixels = image.imread(report / name)
        assert pixels.ndim == 3 and float(np.std(pixels[..., :3])) > 0.02
    page = (report / "report.html").read_text(encoding="utf-8")
    assert page.count("data:image/png;base64,") == 3
    assert json.loads((report / "report.json").read_text())["verdict"] == "fail"


def test_refuses_to_overwrite_outputs(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "v.json"
    out.write_text("keep me", encoding="utf-8")
    result = run("verify", data["logs"] / "run_000", "--params", data["true"], "--json", out)
    assert result.exit_code == 2
    assert "exists already" in result.stderr
    assert out.read_text(encoding="utf-8") == "keep me"
    result = run(
        "verify", data["logs"] / "run_000", "--params", data["true"], "--json", out, "--force"
    )
    assert result.exit_code in (0, 1)
    assert json.loads(out.read_text(encoding="utf-8"))["logs"]


def test_usage_errors_exit_2(data: dict[str, Path], tmp_path: Path) -> None:
    assert run("verify", "--params", data["true"]).exit_code == 2  # no LOG
    result = run("verify", data["logs"], "--params", tmp_path / "none.toml")
    assert result.exit_code == 2 and "params file not found" in result.stderr
    result = run("verify", data["logs"], "--params", data["true"], "--confidence", "1.5")
    assert result.exit_code == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    result = run("verify", empty, "--params", data["true"])
    assert result.exit_code == 2 and "no logs found" in result.stderr


# --- progress ------------------------------------------------------------------------


def test_progress_bar_only_on_a_terminal(
    data: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    import io
    import sys

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    logs = [data["logs"] / f"run_{i:03d}" for i in range(3)]
    for stream, shown in ((Terminal(), True), (io.StringIO(), False)):
        monkeypatch.setattr(sys, "stderr", stream)
        with progress_bar("verifying") as on_progress:
            result = verify_paths(logs, PARAMS, jobs=1, on_progress=on_progress)
        assert [r.index for r in result.runs] == [0, 1, 2]
        assert ("verifying" in stream.getvalue()) is shown


# --- one rule for what a log is --------------------------------------------------------


def test_replay_info_and_verify_agree_on_a_folder_of_mcap_logs(
    data: dict[str, Path], tmp_path: Path
) -> None:
    from odocov.io import read_log
    from odocov.io.bag.writer import write_bag

    folder = tmp_path / "bags"
    for i, name in enumerate(("one", "two")):
        log = read_log(data["logs"] / f"run_{i:03d}")
        write_bag(log, folder / f"{name}.mcap", "mcap", "jointstate", PARAMS.counts_per_revolution)
    result = run("verify", folder, "--params", data["true"], "--jobs", 1)
    assert result.exit_code == 0, result.output + result.stderr
    assert result.output.startswith("verify   2 log(s)")
    assert str(folder / "one.mcap") in result.output and str(folder / "two.mcap") in result.output
    commands: list[list[str | Path]] = [
        ["replay", folder, "--params", data["true"]],
        ["info", folder],
    ]
    for command in commands:
        refused = run(*command)
        assert refused.exit_code == 2
        assert refused.stderr.startswith(
            f"odocov: error: {folder}: not a log directory but a folder of 2 separate .mcap logs"
        )
        assert len(refused.stderr.splitlines()) == 1


def test_the_sample_logs_count_their_copies_once(tmp_path: Path) -> None:
    # sample_logs/formats holds the 90 deg curve again as MCAP, ROS 2 and ROS 1 bags (wheel
    # angles in float64) and the ccw square as a ROS 1 bag of tick topics: the same counts
    # and fixes as their CSV twins (int64 counts), found and counted once.
    doc = verify_json(tmp_path, REPO / "sample_logs", "--params", ROBOT_TOML, code=0)
    assert len(doc["logs"]) == 11 and doc["runs"] == 7 and doc["verified"] == 11
    copies = {(c["log"], c["same_as"]) for c in doc["copies"]}
    curve, square = "sample_logs/curve_90", "sample_logs/formats/square_ccw_ros1_ticks/run.bag"
    assert copies == {
        (str(REPO / f"sample_logs/formats/curve_90_{f}"), str(REPO / curve))
        for f in ("mcap/run.mcap", "ros1/run.bag", "ros2_sqlite3/bag")
    } | {(str(REPO / "sample_logs/square_ccw"), str(REPO / square))}
    text = run("verify", REPO / "sample_logs", "--params", ROBOT_TOML).output
    assert "counted once, 7 independent runs" in text
    assert "set      7 of 7 endpoints inside" in text


def test_no_verdict_when_no_log_can_be_verified(data: dict[str, Path], tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "encoders.csv").write_text("t,left,right\n0,0,0\nzero,1,1\n", encoding="utf-8")
    out = tmp_path / "v.json"
    result = run("verify", bad, tmp_path / "nowhere", "--params", data["true"], "--json", out)
    assert result.exit_code == 2
    last = result.output.splitlines()[-1]
    assert last == "verdict  no verdict: none of the 2 logs could be verified (exit code 2)"
    assert "PASS" not in result.output and "FAIL" not in result.output
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["verdict"] == "none" and doc["logs"] == [] and doc["not_verified"] == 2
    assert "runs" not in doc  # no statistics over nothing


def test_a_verdict_beside_an_unverified_log_says_what_it_is_over(
    data: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "v.json"
    result = run("verify", data["logs"] / "run_000", tmp_path / "nowhere", "--params",
                 data["true"], "--json", out)  # fmt: skip
    assert result.exit_code == 2
    verdict = json.loads(out.read_text(encoding="utf-8"))["verdict"].upper()
    assert result.output.splitlines()[-1] == (
        f"verdict  {verdict} over the 1 verified log; 1 not verified (exit code 2)"
    )
