"""JSON documents of replay and verify: the fixed keys, plain JSON, one cleaning rule."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from odocov.log import EncoderSamples, Fixes, Log
from odocov.replay import Replay, replay
from odocov.report.document import clean, json_text, replay_document, verify_document
from odocov.verify import VerifyResult
from tests.vehicles import SEED_VEHICLE


def test_document_has_the_fixed_keys(passing_result: VerifyResult) -> None:
    doc = verify_document(passing_result, {"params": "robot.toml"})
    json.dumps(doc, allow_nan=False)  # plain JSON
    stats = passing_result.statistics
    assert stats is not None
    assert doc["confidence"] == 0.95
    assert doc["verdict"] == "pass"
    assert doc["inside_rate"] == stats.inside_rate
    assert [entry["log"] for entry in doc["logs"]] == [r.source for r in passing_result.runs]
    for entry, run in zip(doc["logs"], passing_result.runs, strict=True):
        end = entry["endpoint"]
        assert set(end) >= {"odometry", "reference", "cov", "d2", "inside"}
        assert len(end["odometry"]) == 3 and len(end["reference"]) == 3
        assert len(end["cov"]) == 3 and all(len(row) == 3 for row in end["cov"])
        assert end["d2"] == run.d2
        assert end["inside"] == run.inside
        assert end["cov"] == run.endpoint.cov_odo.tolist()
        assert entry["fixes"]["count"] == len(run.fixes)
    assert doc["errors"] == [
        {
            "log": "logs/broken|run",
            "index": 40,
            "error": "logs/broken|run: encoders.csv: line 3 bad",
        }
    ]
    assert doc["anees"]["dof"] == 2
    assert doc["binomial"]["p_value"] == stats.p_value
    assert doc["params"] == "robot.toml"


def test_document_writes_infinity_as_null(single_result: VerifyResult) -> None:
    run = single_result.runs[0]
    fixes = dataclasses.replace(run.fixes, d2=np.array([np.inf]))
    result = dataclasses.replace(single_result, runs=(dataclasses.replace(run, fixes=fixes),))
    doc = verify_document(result)
    json.dumps(doc, allow_nan=False)
    assert doc["logs"][0]["endpoint"]["d2"] is None
    assert doc["logs"][0]["endpoint"]["inside"] is False


def test_clean_is_plain_json() -> None:
    value = {
        1: np.float32(0.25),
        "arr": np.eye(2),
        "t": (np.int64(3), -math.inf, math.nan, "s", None, True),
    }
    assert clean(value) == {
        "1": 0.25,
        "arr": [[1.0, 0.0], [0.0, 1.0]],
        "t": [3, None, None, "s", None, True],
    }
    assert json_text({"a": [1.5]}) == '{\n  "a": [\n    1.5\n  ]\n}\n'


class _Level(enum.IntEnum):
    LOW = 1


class _Word(enum.StrEnum):
    HI = "hi"


class _Metres(float):
    pass


class _Frozen(Mapping[str, Any]):
    """A mapping that is not a dict."""

    def __init__(self, items: dict[str, Any]) -> None:
        self._items = items

    def __getitem__(self, key: str) -> Any:
        return self._items[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)


def _standard(document: Any) -> str:
    return json.dumps(clean(document), indent=2, allow_nan=False) + "\n"


def test_json_text_is_the_standard_encoders_text() -> None:
    rng = np.random.default_rng(3)
    document = {
        "floats": [0.1, -0.0, 1e-300, 5e-324, 1.7976931348623157e308, 1e16, 123456789.0],
        "specials": [math.nan, math.inf, -math.inf, np.float64(np.nan), np.float32(np.inf)],
        "numpy": {"matrix": rng.normal(size=(3, 3)), "vector": np.arange(4), "empty": np.zeros(0)},
        "scalars": [np.float64(0.3), np.float32(0.3), np.int64(-7), np.bool_(True), np.uint8(9)],
        "plain": [True, False, None, 0, -1, 2**80, "", 'é ✓ "quoted"\n\t', "\u0000"],
        "nested": (([], {}), [[[]]], {"a": {"b": {"c": [1.5, (2.5,)]}}}),
        "keys": {3: "int key", 2.5: "float key", True: "bool key", None: "none key"},
        "subclasses": [_Level.LOW, _Word.HI, _Metres(2.5), _Metres(math.inf)],
        "mapping": _Frozen({"x": np.array([1.0, math.nan]), "y": _Frozen({})}),
        "": "empty key",
    }
    assert json_text(document) == _standard(document)
    assert json_text({}) == "{}\n"
    assert json_text({"a": [1.5]}) == '{\n  "a": [\n    1.5\n  ]\n}\n'


def test_json_text_of_real_documents(passing_result: VerifyResult, replayed: Replay) -> None:
    for document in (
        verify_document(passing_result, {"params": "robot.toml"}),
        replay_document(replayed, Path("robot.toml"), ["a note"]),
    ):
        assert json_text(document) == _standard(document)


def test_json_text_refuses_what_json_refuses() -> None:
    document = {"path": [Path("x")]}
    with pytest.raises(TypeError) as standard:
        _standard(document)
    with pytest.raises(TypeError) as ours:
        json_text(document)
    message = f"Object of type {type(Path('x')).__name__} is not JSON serializable"
    assert str(ours.value) == str(standard.value) == message


@pytest.fixture
def replayed() -> Replay:
    """A 1 m straight from a fix at (0.5, 0, 0) with a covariance, to the last sample."""
    per_m = SEED_VEHICLE.counts_per_revolution / (2 * math.pi * SEED_VEHICLE.right_wheel_radius_m)
    t = np.linspace(0.0, 2.0, 21)
    counts = np.linspace(0.0, per_m, 21)
    cov0 = np.diag([1e-6, 4e-6, 1e-8])
    fixes = Fixes(t[[0]], np.array([[0.5, 0.0, 0.0]]), cov0[None], np.array([True]))
    return replay(Log("straight", EncoderSamples(t, counts, counts), fixes), SEED_VEHICLE)


def test_replay_document_has_the_fixed_keys(replayed: Replay) -> None:
    doc = replay_document(replayed, Path("robot.toml"), ["a note"])
    json.dumps(doc, allow_nan=False)  # plain JSON
    assert list(doc)[:3] == ["method", "steps", "endpoint"]
    assert doc["method"] == "sigma" and doc["steps"] == 20
    end = doc["endpoint"]
    assert end["t"] == 2.0
    assert end["pose"] == pytest.approx([1.5, 0.0, 0.0], abs=1e-12)
    cov = np.array(end["cov"])
    assert cov.shape == (3, 3)
    np.testing.assert_array_equal(cov, cov.T)
    np.testing.assert_allclose(cov, replayed.end.cov[0], rtol=1e-12, atol=0)
    assert doc["start"] == {
        "t": 0.0,
        "pose": [0.5, 0.0, 0.0],
        "cov": np.diag([1e-6, 4e-6, 1e-8]).tolist(),
        "source": "first reference fix",
        "given": [],
    }
    assert doc["params"] == "robot.toml" and doc["log"] == "straight"
    assert doc["notes"] == ["a note"]
    assert doc["integration"] == "arc"
    check = replayed.linearisation()
    assert doc["linearisation"] == {
        "confidence": 0.95,
        "first_order_coverage": check.first_order_coverage,
        "first_order_coverage_pose": check.first_order_coverage_pose,
        "mean_shift": check.mean_shift.tolist(),
        "semi_axis_ratio": check.semi_axis_ratio.tolist(),
        "heading_sigma": check.heading_sigma_rad,
        "disagree": False,
        "heading_too_uncertain": False,
    }


def test_replay_document_sigma_and_ellipse(replayed: Replay) -> None:
    doc = replay_document(replayed, "robot.toml")
    cov = np.array(doc["endpoint"]["cov"])
    assert [doc["sigma"][k] for k in ("x", "y", "theta")] == list(np.sqrt(np.diag(cov)))
    # The 95 % ellipse of a 2x2 covariance: semi-axes sqrt(chi2_2(0.95) * eigenvalue).
    k = -2.0 * math.log(0.05)  # chi2_2 quantile in closed form
    low, high = np.linalg.eigvalsh(cov[:2, :2])
    e = doc["ellipse"]
    assert e["confidence"] == 0.95
    assert e["semi_major"] == pytest.approx(math.sqrt(k * high), rel=1e-12)
    assert e["semi_minor"] == pytest.approx(math.sqrt(k * low), rel=1e-12)


def test_fixes_without_heading_are_null_and_copies_are_named(mixed_result: VerifyResult) -> None:
    doc = verify_document(mixed_result)
    json.dumps(doc, allow_nan=False)
    assert [e["log"] for e in doc["logs"]] == [*(f"logs/run_{i:03d}" for i in range(6)),
                                              "copies/run_001.mcap"]  # fmt: skip
    for entry in doc["logs"][:3]:
        end = entry["endpoint"]
        assert end["d2_pose"] is None and end["inside_pose"] is None
        assert end["pose_tested"] is False
        assert end["reference"][2] is None and end["innovation"][2] is None
        assert isinstance(end["d2"], float)
        assert entry["fixes"]["pose_tested"] == 0 and entry["fixes"]["inside_pose"] == 0
        assert all(d is None for d in entry["fixes"]["d2_pose"])
        assert entry["start"]["given"] == ["theta"]
    for entry in doc["logs"][3:6]:
        assert entry["endpoint"]["pose_tested"] is True
        assert isinstance(entry["endpoint"]["d2_pose"], float)
        assert entry["copy_of"] is None
    copy = doc["logs"][6]
    assert copy["copy_of"] == {"log": "logs/run_001", "index": 1}
    assert copy["endpoint"] == doc["logs"][1]["endpoint"]
    assert doc["copies"] == [
        {"log": "copies/run_001.mcap", "index": 6, "same_as": "logs/run_001", "same_as_index": 1}
    ]
    assert doc["runs"] == 6 and doc["verified"] == 7 and doc["not_verified"] == 1
    assert doc["pose_tested"] == 3 and doc["pose_inside"] == mixed_result.pose_inside


def test_no_verdict_is_none(single_result: VerifyResult) -> None:
    nothing = dataclasses.replace(single_result, runs=(), statistics=None)
    doc = verify_document(nothing)
    assert doc["verdict"] == "none" and doc["inside_rate"] is None and doc["logs"] == []
