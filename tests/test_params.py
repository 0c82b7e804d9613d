"""Params file: the README's format, its model forms, round trip and error messages."""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odocov.errors import OdocovError, ParamsError
from odocov.params import (
    DEFAULT_EFFECTS,
    MAX_RELATIVE_SIGMA,
    Effect,
    EffectName,
    ModelForm,
    ModelUncertainty,
    RobotParams,
    check_effects,
    effects_cov,
    load_params,
    params_from_mapping,
    params_to_toml,
    with_effects,
)

# Verbatim from the README's params-file section (comments included).
README_EXAMPLE = """\
[kinematics]
counts_per_revolution = 4000
right_wheel_radius = 0.0898      # m
left_wheel_radius = 0.0898
wheelbase = 0.7543
[uncertainty]                    # standard uncertainties, same units
right_wheel_radius = 0.0002
left_wheel_radius = 0.0002
wheelbase = 0.0005
# correlation = [[1,0,0],[0,1,0],[0,0,1]]   optional, order RR, RL, b
[uncertainty.model]              # C_ξ
form = "increment_squared"       # or "increment": keys xy, heading
xy = 1e-4                        # or "wheel": keys right, left (m²/m)
heading = 1e-4
"""

KINEMATICS = """\
[kinematics]
counts_per_revolution = 4000
right_wheel_radius = 0.0898
left_wheel_radius = 0.0899
wheelbase = 0.7543
"""

UNCERTAINTY = """\
[uncertainty]
right_wheel_radius = 0.0002
left_wheel_radius = 0.0003
wheelbase = 0.0005
"""

NOT_PSD = [[1, 0.9, 0.9], [0.9, 1, -0.9], [0.9, -0.9, 1]]


def write(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def base_doc() -> dict[str, Any]:
    """A valid parsed params document (fresh nested dicts each call)."""
    return tomllib.loads(README_EXAMPLE)


def toml_matrix(m: list[list[float]]) -> str:
    return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in m) + "]"


def assert_same_params(a: RobotParams, b: RobotParams) -> None:
    """Field-by-field equality, so a failure names the field that differs."""
    for f in dataclasses.fields(RobotParams):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


def params_error(tmp_path: Path, text: str) -> tuple[Path, str]:
    path = write(tmp_path, text)
    with pytest.raises(ParamsError) as info:
        load_params(path)
    return path, str(info.value)


# --- known answers -----------------------------------------------------------------------


def test_design_example_loads(tmp_path: Path) -> None:
    p = load_params(write(tmp_path, README_EXAMPLE))
    assert p.counts_per_revolution == 4000.0
    assert p.right_wheel_radius_m == 0.0898
    assert p.left_wheel_radius_m == 0.0898
    assert p.wheelbase_m == 0.7543
    assert p.sigma_right_wheel_radius_m == 0.0002
    assert p.sigma_left_wheel_radius_m == 0.0002
    assert p.sigma_wheelbase_m == 0.0005
    assert p.model == ModelUncertainty(ModelForm.INCREMENT_SQUARED, xy=1e-4, heading=1e-4)
    np.testing.assert_array_equal(p.correlation, np.eye(3))
    assert not p.has_correlation
    np.testing.assert_array_equal(p.nominal, [0.0898, 0.0898, 0.7543])
    np.testing.assert_array_equal(p.sigma, [0.0002, 0.0002, 0.0005])
    np.testing.assert_allclose(
        p.cov_params, np.diag([0.0002**2, 0.0002**2, 0.0005**2]), rtol=1e-15, atol=0
    )


def test_load_params_accepts_str_path(tmp_path: Path) -> None:
    path = write(tmp_path, README_EXAMPLE)
    assert_same_params(load_params(str(path)), load_params(path))


def test_increment_form(tmp_path: Path) -> None:
    text = KINEMATICS + UNCERTAINTY + '[uncertainty.model]\nform = "increment"\nxy = 2e-5\n'
    text += "heading = 3e-6\n"
    p = load_params(write(tmp_path, text))
    assert p.model.form is ModelForm.INCREMENT
    assert (p.model.xy, p.model.heading) == (2e-5, 3e-6)
    assert (p.model.right, p.model.left) == (0.0, 0.0)
    assert not p.model.is_zero


def test_wheel_form(tmp_path: Path) -> None:
    text = KINEMATICS + UNCERTAINTY + '[uncertainty.model]\nform = "wheel"\nright = 1e-6\n'
    text += "left = 2e-6\n"
    p = load_params(write(tmp_path, text))
    assert p.model.form is ModelForm.WHEEL
    assert (p.model.right, p.model.left) == (1e-6, 2e-6)
    assert (p.model.xy, p.model.heading) == (0.0, 0.0)


def test_a_model_table_needs_its_form(tmp_path: Path) -> None:
    text = KINEMATICS + UNCERTAINTY + "[uncertainty.model]\nxy = 1e-5\nheading = 1e-6\n"
    path, message = params_error(tmp_path, text)
    assert message == (
        f"{path}: missing key uncertainty.model.form (one of 'increment_squared', 'increment',"
        " 'wheel'; the paper's is 'increment_squared')"
    )


def test_no_model_table_means_no_model_uncertainty(tmp_path: Path) -> None:
    p = load_params(write(tmp_path, KINEMATICS + UNCERTAINTY))
    assert p.model.is_zero
    assert p.model.form is ModelForm.INCREMENT_SQUARED


def test_integers_are_numbers(tmp_path: Path) -> None:
    text = KINEMATICS.replace("0.7543", "1") + UNCERTAINTY.replace("0.0005", "0")
    p = load_params(write(tmp_path, text))
    assert p.wheelbase_m == 1.0
    assert isinstance(p.wheelbase_m, float)
    assert p.sigma_wheelbase_m == 0.0


def test_correlation_gives_hadamard_covariance(tmp_path: Path) -> None:
    r = [[1.0, 0.5, -0.2], [0.5, 1.0, 0.1], [-0.2, 0.1, 1.0]]
    text = KINEMATICS + UNCERTAINTY + f"correlation = {toml_matrix(r)}\n"
    p = load_params(write(tmp_path, text))
    assert p.has_correlation
    np.testing.assert_array_equal(p.correlation, r)
    s = np.array([0.0002, 0.0003, 0.0005])
    expected = np.array(r) * np.outer(s, s)  # C_p = R ∘ σσᵀ
    np.testing.assert_allclose(p.cov_params, expected, rtol=1e-14, atol=0)
    # by hand, one entry: C[0,2] = ρ_RR,b σ_RR σ_b
    assert p.cov_params[0, 2] == pytest.approx(-0.2 * 0.0002 * 0.0005, rel=1e-14)
    assert p.cov_params[2, 0] == p.cov_params[0, 2]
    assert np.all(np.linalg.eigvalsh(p.cov_params) >= -1e-20)


def test_identity_correlation_is_not_correlated(tmp_path: Path) -> None:
    text = KINEMATICS + UNCERTAINTY + f"correlation = {toml_matrix(np.eye(3).tolist())}\n"
    assert not load_params(write(tmp_path, text)).has_correlation


def test_psd_correlation_on_the_boundary_is_accepted(tmp_path: Path) -> None:
    # RR and RL fully correlated: singular but positive semi-definite.
    r = [[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    text = KINEMATICS + UNCERTAINTY + f"correlation = {toml_matrix(r)}\n"
    p = load_params(write(tmp_path, text))
    np.testing.assert_array_equal(p.correlation, r)


# --- the frozen value object ---------------------------------------------------------------


def test_robot_params_is_frozen(tmp_path: Path) -> None:
    p = load_params(write(tmp_path, README_EXAMPLE))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.wheelbase_m = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.model.xy = 1.0  # type: ignore[misc]


def test_arrays_are_read_only_or_fresh(tmp_path: Path) -> None:
    p = load_params(write(tmp_path, README_EXAMPLE))
    assert not p.correlation.flags.writeable
    with pytest.raises(ValueError):
        p.correlation[0, 1] = 0.5
    # derived arrays are fresh copies: changing them does not change the params
    for name in ("nominal", "sigma", "cov_params"):
        arr = getattr(p, name)
        if arr.flags.writeable:
            arr[...] = -1.0
    np.testing.assert_array_equal(p.nominal, [0.0898, 0.0898, 0.7543])
    np.testing.assert_array_equal(p.sigma, [0.0002, 0.0002, 0.0005])
    assert p.cov_params[0, 0] > 0


def test_correlation_is_copied_from_caller() -> None:
    r = np.eye(3)
    p = RobotParams(4000, 0.09, 0.09, 0.75, correlation=r)
    r[0, 1] = r[1, 0] = 0.5
    np.testing.assert_array_equal(p.correlation, np.eye(3))
    assert r.flags.writeable  # the caller's array is untouched


def test_with_nominal_and_with_uncertainty_validate_and_copy() -> None:
    p = RobotParams(4000, 0.09, 0.09, 0.75, 1e-4, 1e-4, 1e-4)
    q = p.with_nominal([0.1, 0.2, 0.3])
    assert (q.right_wheel_radius_m, q.left_wheel_radius_m, q.wheelbase_m) == (0.1, 0.2, 0.3)
    assert p.wheelbase_m == 0.75
    with pytest.raises(ParamsError, match=r"kinematics\.wheelbase"):
        p.with_nominal([0.1, 0.2, -0.3])
    with pytest.raises(ParamsError, match=r"uncertainty\.wheelbase"):
        p.with_uncertainty(sigma=[0.0, 0.0, -1.0])
    with pytest.raises(ParamsError, match=r"uncertainty\.correlation"):
        p.with_uncertainty(correlation=NOT_PSD)


def test_robot_params_equality_and_hash() -> None:
    a = RobotParams(4000, 0.09, 0.09, 0.75, 1e-4, 1e-4, 1e-4)
    b = RobotParams(4000, 0.09, 0.09, 0.75, 1e-4, 1e-4, 1e-4)
    assert a == b
    assert a != a.with_nominal([0.09, 0.09, 0.76])
    assert hash(a) == hash(b)


def test_params_error_is_an_odocov_error() -> None:
    assert issubclass(ParamsError, OdocovError)


# --- round trip ---------------------------------------------------------------------------


ROUND_TRIP_CASES = [
    RobotParams(4000, 0.0898, 0.0899, 0.7543, 2e-4, 3e-4, 5e-4),
    RobotParams(
        2048.0,
        0.1 / 3,
        0.2 / 7,
        math.pi / 4,
        1e-5,
        2e-5,
        3e-5,
        correlation=np.array([[1.0, 0.3, -0.1], [0.3, 1.0, 0.2], [-0.1, 0.2, 1.0]]),
        model=ModelUncertainty(ModelForm.INCREMENT, xy=1.0 / 3e5, heading=7e-7),
    ),
    RobotParams(
        1000,
        0.05,
        0.05,
        0.4,
        0.0,
        0.0,
        0.0,
        correlation=np.array([[1.0, -0.75, 0.0], [-0.75, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        model=ModelUncertainty(ModelForm.WHEEL, right=1.234e-6, left=9.87e-7),
    ),
    RobotParams(500, 1.0, 1.0, 2.0, model=ModelUncertainty(ModelForm.INCREMENT_SQUARED)),
]


@pytest.mark.parametrize("params", ROUND_TRIP_CASES, ids=["plain", "correlated", "wheel", "zero"])
def test_round_trip_through_file(tmp_path: Path, params: RobotParams) -> None:
    path = write(tmp_path, params_to_toml(params, header="made by a test\n\nsecond line"))
    back = load_params(path)
    assert_same_params(back, params)
    np.testing.assert_array_equal(back.correlation, params.correlation)
    np.testing.assert_array_equal(back.cov_params, params.cov_params)
    assert back.has_correlation == params.has_correlation


def test_a_whole_count_is_written_as_an_integer() -> None:
    assert "counts_per_revolution = 500\n" in params_to_toml(ROUND_TRIP_CASES[-1])
    geared = dataclasses.replace(ROUND_TRIP_CASES[-1], counts_per_revolution=4096.5)
    assert "counts_per_revolution = 4096.5\n" in params_to_toml(geared)


def test_params_to_toml_header_is_comment() -> None:
    text = params_to_toml(ROUND_TRIP_CASES[0], header="line one\nline two")
    assert text.startswith("# line one\n# line two\n[kinematics]\n")
    assert text.endswith("\n")


positive = st.floats(min_value=1e-9, max_value=1e6, allow_nan=False, allow_infinity=False)
fraction = st.one_of(st.just(0.0), st.floats(min_value=1e-12, max_value=0.0999))
variance = st.one_of(st.just(0.0), st.floats(min_value=1e-300, max_value=0.999))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    n0=positive,
    nominal=st.tuples(positive, positive, positive),
    relative_sigma=st.tuples(fraction, fraction, fraction),
    rho=st.floats(min_value=-1.0, max_value=1.0),
    form=st.sampled_from(list(ModelForm)),
    a=variance,
    b=variance,
    effects=st.lists(
        st.one_of(
            st.none(),
            st.tuples(positive, st.tuples(fraction, fraction, fraction), st.booleans()),
        ),
        min_size=2,
        max_size=2,
    ),
)
def test_round_trip_is_exact(
    n0: float,
    nominal: tuple[float, float, float],
    relative_sigma: tuple[float, float, float],
    rho: float,
    form: ModelForm,
    a: float,
    b: float,
    effects: list[tuple[float, tuple[float, float, float], bool] | None],
) -> None:
    # a 2x2 block [[1, ρ], [ρ, 1]] is PSD for every |ρ| <= 1
    corr = np.array([[1.0, rho, 0.0], [rho, 1.0, 0.0], [0.0, 0.0, 1.0]])
    if form is ModelForm.WHEEL:
        model = ModelUncertainty(form, right=a, left=b)
    else:
        model = ModelUncertainty(form, xy=a, heading=b)
    p_hat = np.array(nominal)
    sigma = np.array(relative_sigma) * p_hat
    thermal, load = (
        None if e is None else Effect(e[0], np.array(e[1]) * p_hat * (-1.0 if e[2] else 1.0))
        for e in effects
    )
    p = RobotParams(
        n0, p_hat[0], p_hat[1], p_hat[2], sigma[0], sigma[1], sigma[2],
        correlation=corr, model=model, thermal=thermal, load=load,
    )  # fmt: skip
    back = params_from_mapping(tomllib.loads(params_to_toml(p)))
    assert_same_params(back, p)


# --- errors: the message names the file and the key ------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ParamsError) as info:
        load_params(path)
    assert str(path) in str(info.value)
    assert "not found" in str(info.value)


def test_directory_instead_of_file(tmp_path: Path) -> None:
    with pytest.raises(ParamsError) as info:
        load_params(tmp_path)
    assert str(tmp_path) in str(info.value)


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(b"[kinematics]\n# caf\xe9\n")
    with pytest.raises(ParamsError) as info:
        load_params(path)
    assert str(path) in str(info.value)


def test_broken_toml(tmp_path: Path) -> None:
    path, message = params_error(tmp_path, "[kinematics\nwheelbase = 0.7\n")
    assert str(path) in message
    assert "TOML" in message
    assert "\n" not in message


def test_missing_kinematics_table(tmp_path: Path) -> None:
    path, message = params_error(tmp_path, UNCERTAINTY)
    assert str(path) in message
    assert "[kinematics]" in message


def test_missing_uncertainty_table(tmp_path: Path) -> None:
    path, message = params_error(tmp_path, KINEMATICS)
    assert str(path) in message
    assert "[uncertainty]" in message


def test_kinematics_not_a_table(tmp_path: Path) -> None:
    path, message = params_error(tmp_path, "kinematics = 3\n" + UNCERTAINTY)
    assert str(path) in message
    assert "kinematics" in message


def test_model_not_a_table(tmp_path: Path) -> None:
    path, message = params_error(tmp_path, KINEMATICS + UNCERTAINTY + "model = 1\n")
    assert str(path) in message
    assert "uncertainty.model" in message


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ("kinematics", "counts_per_revolution"),
        ("kinematics", "right_wheel_radius"),
        ("kinematics", "left_wheel_radius"),
        ("kinematics", "wheelbase"),
        ("uncertainty", "right_wheel_radius"),
        ("uncertainty", "left_wheel_radius"),
        ("uncertainty", "wheelbase"),
        ("model", "xy"),
        ("model", "heading"),
    ],
)
def test_missing_key(tmp_path: Path, table: str, key: str) -> None:
    doc = base_doc()
    target = doc["uncertainty"]["model"] if table == "model" else doc[table]
    del target[key]
    where = "uncertainty.model" if table == "model" else table
    with pytest.raises(ParamsError) as info:
        params_from_mapping(doc, source="robot.toml")
    message = str(info.value)
    assert message.startswith("robot.toml: ")
    assert f"{where}.{key}" in message
    assert "missing" in message


def test_missing_key_through_file(tmp_path: Path) -> None:
    text = README_EXAMPLE.replace("wheelbase = 0.7543\n", "")
    path, message = params_error(tmp_path, text)
    assert str(path) in message
    assert "kinematics.wheelbase" in message


@pytest.mark.parametrize("key", ["right", "left"])
def test_wheel_form_missing_key(tmp_path: Path, key: str) -> None:
    text = KINEMATICS + UNCERTAINTY + '[uncertainty.model]\nform = "wheel"\n'
    text += "right = 1e-6\n" if key == "left" else "left = 1e-6\n"
    path, message = params_error(tmp_path, text)
    assert str(path) in message
    assert f"uncertainty.model.{key}" in message


def test_increment_form_with_wheel_keys_names_the_keys_of_the_form(tmp_path: Path) -> None:
    text = KINEMATICS + UNCERTAINTY + '[uncertainty.model]\nform = "increment"\nright = 1e-6\n'
    text += "left = 1e-6\n"
    path, message = params_error(tmp_path, text)
    assert message == (
        f"{path}: uncertainty.model.right is not a key of form 'increment'"
        " (its keys are xy, heading)"
    )


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("wheelbase", '"0.75"'),
        ("wheelbase", "true"),
        ("counts_per_revolution", "false"),
        ("right_wheel_radius", "[0.09]"),
        ("left_wheel_radius", "{ value = 0.09 }"),
        ("wheelbase", "1979-05-27"),
    ],
)
def test_kinematics_not_a_number(tmp_path: Path, key: str, value: str) -> None:
    text = README_EXAMPLE.replace(f"\n{key} = ", f"\n{key} = {value}  # was ", 1)
    path, message = params_error(tmp_path, text)
    assert str(path) in message
    assert f"kinematics.{key}" in message
    assert "must be a number" in message


@pytest.mark.parametrize(
    ("where", "key"), [("uncertainty", "wheelbase"), ("uncertainty.model", "heading")]
)
@pytest.mark.parametrize("value", ['"1e-4"', "true"])
def test_uncertainty_not_a_number(where: str, key: str, value: str) -> None:
    doc = base_doc()
    table = doc["uncertainty"]["model"] if where == "uncertainty.model" else doc["uncertainty"]
    table[key] = tomllib.loads(f"v = {value}")["v"]
    with pytest.raises(ParamsError) as info:
        params_from_mapping(doc, source="p.toml")
    assert str(info.value).startswith("p.toml: ")
    assert f"{where}.{key}" in str(info.value)
    assert "must be a number" in str(info.value)


@pytest.mark.parametrize(
    "key", ["counts_per_revolution", "right_wheel_radius", "left_wheel_radius", "wheelbase"]
)
@pytest.mark.parametrize("value", ["0", "0.0", "-0.1", "-4000", "nan", "inf", "-inf"])
def test_kinematics_must_be_positive_and_finite(tmp_path: Path, key: str, value: str) -> None:
    doc = base_doc()
    doc["kinematics"][key] = tomllib.loads(f"v = {value}")["v"]
    path = write(tmp_path, "")
    with pytest.raises(ParamsError) as info:
        params_from_mapping(doc, source=str(path))
    message = str(info.value)
    assert str(path) in message
    assert f"kinematics.{key}" in message
    assert "positive" in message


def test_non_positive_through_file(tmp_path: Path) -> None:
    text = README_EXAMPLE.replace("counts_per_revolution = 4000", "counts_per_revolution = 0")
    path, message = params_error(tmp_path, text)
    assert str(path) in message
    assert "kinematics.counts_per_revolution" in message


def test_nan_through_file(tmp_path: Path) -> None:
    text = README_EXAMPLE.replace("wheelbase = 0.7543", "wheelbase = nan")
    path, message = params_error(tmp_path, text)
    assert str(path) in message
    assert "kinematics.wheelbase" in message


@pytest.mark.parametrize(
    ("where", "key"),
    [
        ("uncertainty", "right_wheel_radius"),
        ("uncertainty", "left_wheel_radius"),
        ("uncertainty", "wheelbase"),
        ("uncertainty.model", "xy"),
        ("uncertainty.model", "heading"),
    ],
)
@pytest.mark.parametrize("value", ["-1e-9", "-0.5", "nan", "inf"])
def test_negative_or_non_finite_variance(where: str, key: str, value: str) -> None:
    doc = base_doc()
    table = doc["uncertainty"]["model"] if where == "uncertainty.model" else doc["uncertainty"]
    table[key] = tomllib.loads(f"v = {value}")["v"]
    with pytest.raises(ParamsError) as info:
        params_from_mapping(doc, source="/some/dir/robot.toml")
    message = str(info.value)
    assert message.startswith("/some/dir/robot.toml: ")
    assert f"{where}.{key}" in message
    assert "zero or positive" in message


def test_negative_variance_through_file(tmp_path: Path) -> None:
    text = README_EXAMPLE.replace("wheelbase = 0.0005", "wheelbase = -0.0005")
    path, message = params_error(tmp_path, text)
    assert str(path) in message
    assert "uncertainty.wheelbase" in message
    text = README_EXAMPLE.replace("heading = 1e-4", "heading = -1e-4")
    path, message = params_error(tmp_path, text)
    assert str(path) in message
    assert "uncertainty.model.heading" in message


@pytest.mark.parametrize("key", ["right", "left"])
def test_wheel_form_negative_variance(tmp_path: Path, key: str) -> None:
    other = "left" if key == "right" else "right"
    text = KINEMATICS + UNCERTAINTY + '[uncertainty.model]\nform = "wheel"\n'
    text += f"{key} = -1e-6\n{other} = 1e-6\n"
    path, message = params_error(tmp_path, text)
    assert str(path) in message
    assert f"uncertainty.model.{key}" in message


@pytest.mark.parametrize("form", ['"quadratic"', '"Increment"', "3", '["wheel"]'])
def test_unknown_form(tmp_path: Path, form: str) -> None:
    text = README_EXAMPLE.replace('form = "increment_squared"', f"form = {form}")
    path, message = params_error(tmp_path, text)
    assert str(path) in message
    assert "uncertainty.model.form" in message
    for known in ("increment_squared", "increment", "wheel"):
        assert known in message


@pytest.mark.parametrize(
    ("matrix", "what"),
    [
        ("[[1, 0], [0, 1]]", "3x3"),
        ("[[1, 0, 0], [0, 1, 0]]", "3x3"),
        ("[1, 0, 0, 0, 1, 0, 0, 0, 1]", "3x3"),
        ("[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]", "3x3"),
        ("0.5", "3x3"),
        ("[[1, 0, 0], [0, 1], [0, 0, 1]]", "3x3"),
        ('[[1, 0, 0], [0, 1, "a"], [0, 0, 1]]', "3x3"),
        ("[[1, 0.5, 0], [0.2, 1, 0], [0, 0, 1]]", "symmetric"),
        ("[[1, 0, 0], [0, 0.9, 0], [0, 0, 1]]", "diagonal"),
        ("[[2, 0, 0], [0, 2, 0], [0, 0, 2]]", "diagonal"),
        ("[[1, 1.5, 0], [1.5, 1, 0], [0, 0, 1]]", "[-1, 1]"),
        ("[[1, -1.01, 0], [-1.01, 1, 0], [0, 0, 1]]", "[-1, 1]"),
        (toml_matrix(NOT_PSD), "positive semi-definite"),
        ("[[1, nan, 0], [nan, 1, 0], [0, 0, 1]]", "finite"),
    ],
)
def test_bad_correlation(tmp_path: Path, matrix: str, what: str) -> None:
    path, message = params_error(tmp_path, KINEMATICS + UNCERTAINTY + f"correlation = {matrix}\n")
    assert str(path) in message
    assert "uncertainty.correlation" in message
    assert what in message
    assert "\n" not in message


def test_not_psd_example_really_is_not_psd() -> None:
    assert np.linalg.eigvalsh(np.array(NOT_PSD))[0] < 0
    assert np.all(np.abs(NOT_PSD) <= 1)


def test_bool_correlation_is_rejected(tmp_path: Path) -> None:
    matrix = "[[true, false, false], [false, true, false], [false, false, true]]"
    _, message = params_error(tmp_path, KINEMATICS + UNCERTAINTY + f"correlation = {matrix}\n")
    assert "uncertainty.correlation" in message


def test_error_from_mapping_names_default_source() -> None:
    doc = base_doc()
    doc["kinematics"]["wheelbase"] = -1.0
    with pytest.raises(ParamsError, match=r"^params: kinematics\.wheelbase"):
        params_from_mapping(doc)


# --- typos: unknown keys and tables are errors with the nearest known name -------------------


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            "[uncertainty.model]",
            "[uncertainty.modle]",
            "unknown table [uncertainty.modle] (did you mean [uncertainty.model]?)",
        ),
        (
            "# correlation = [[1,0,0],[0,1,0],[0,0,1]]   optional, order RR, RL, b",
            "corelation = [[1,0,0],[0,1,0],[0,0,1]]",
            "unknown key uncertainty.corelation (did you mean uncertainty.correlation?)",
        ),
        (
            "wheelbase = 0.7543",
            "wheelbase = 0.7543\nwheel_base = 0.75",
            "unknown key kinematics.wheel_base (did you mean kinematics.wheelbase?)",
        ),
        (
            "[kinematics]",
            "[kinematic]",
            "unknown table [kinematic] (did you mean [kinematics]?)",
        ),
        ("heading = 1e-4", "headin = 1e-4", "unknown key uncertainty.model.headin"),
        (
            "xy = 1e-4",
            "xy = 1e-4\ncolour = 3",
            "unknown key uncertainty.model.colour (known here: form, xy, heading)",
        ),
        ("[kinematics]", "top = 1\n[kinematics]", "unknown key top (known here: kinematics,"),
        ("[kinematics]", '"a b\\n" = 1\n[kinematics]', 'unknown key "a b\\n" (known here:'),
    ],
)
def test_an_unknown_key_or_table_names_the_nearest_known_one(
    tmp_path: Path, old: str, new: str, expected: str
) -> None:
    text = README_EXAMPLE.replace(old, new, 1)
    assert text != README_EXAMPLE
    path, message = params_error(tmp_path, text)
    assert message.startswith(f"{path}: {expected}")
    assert "\n" not in message


def test_a_typo_in_an_effect_table_is_an_error(tmp_path: Path) -> None:
    text = README_EXAMPLE + "[thermal]\nmax_delta = 10.0\nright_whel_radius = 2e-5\n"
    path, message = params_error(tmp_path, text)
    assert message == (
        f"{path}: unknown key thermal.right_whel_radius (did you mean thermal.right_wheel_radius?)"
    )


# --- implausible values: an ellipse that means nothing is refused at load time ----------------


@pytest.mark.parametrize(
    ("where", "key", "nominal"),
    [
        ("uncertainty", "right_wheel_radius", 0.0898),
        ("uncertainty", "left_wheel_radius", 0.0898),
        ("uncertainty", "wheelbase", 0.7543),
    ],
)
@pytest.mark.parametrize("factor", [0.1, 1.0, 1e300 / 0.7543])
def test_a_sigma_of_a_tenth_of_the_value_or_more_is_refused(
    where: str, key: str, nominal: float, factor: float
) -> None:
    doc = base_doc()
    doc[where][key] = factor * nominal
    with pytest.raises(ParamsError) as info:
        params_from_mapping(doc, source="robot.toml")
    message = str(info.value)
    assert message.startswith(f"robot.toml: {where}.{key} = ")
    assert "is not plausible" in message and "10 %" in message


def test_a_sigma_just_below_a_tenth_is_accepted() -> None:
    doc = base_doc()
    doc["uncertainty"]["wheelbase"] = 0.0999 * 0.7543
    assert params_from_mapping(doc).sigma_wheelbase_m == 0.0999 * 0.7543


@pytest.mark.parametrize(
    ("form", "key"),
    [("increment_squared", "xy"), ("increment", "heading"), ("wheel", "right"), ("wheel", "left")],
)
@pytest.mark.parametrize("value", [1.0, 1e300])
def test_a_model_variance_of_one_or_more_is_refused(form: str, key: str, value: float) -> None:
    doc = base_doc()
    keys = ("right", "left") if form == "wheel" else ("xy", "heading")
    doc["uncertainty"]["model"] = {"form": form, **dict.fromkeys(keys, 1e-6), key: value}
    with pytest.raises(ParamsError) as info:
        params_from_mapping(doc, source="robot.toml")
    assert str(info.value).startswith(f"robot.toml: uncertainty.model.{key} = {value!r}")
    assert "not plausible" in str(info.value)


def test_messages_show_plain_numbers_not_numpy_reprs() -> None:
    with pytest.raises(ParamsError) as info:
        RobotParams(4000, 0.09, 0.09, np.float64(-0.791))
    assert str(info.value) == "kinematics.wheelbase must be a positive number, got -0.791"
    with pytest.raises(ParamsError) as info:
        RobotParams(4000, 0.09, 0.09, 0.75, correlation=np.diag([1.0, 0.5, 1.0]))
    assert (
        str(info.value) == "uncertainty.correlation must have ones on its diagonal, got 1, 0.5, 1"
    )


# --- the thermal and load effects ---------------------------------------------------------------

EFFECTS = """\
[thermal]                      # variation of each parameter at +max_delta
max_delta = 10.0               # K
right_wheel_radius = 2.0e-5    # m
left_wheel_radius = 2.0e-5
wheelbase = 8.0e-5
[load]
max_delta = 10.0               # kg
right_wheel_radius = -5.0e-5
left_wheel_radius = -4.0e-5
"""


def test_effects_load_with_a_missing_parameter_as_zero(tmp_path: Path) -> None:
    p = load_params(write(tmp_path, README_EXAMPLE + EFFECTS))
    assert p.thermal is not None and p.load is not None
    assert p.thermal.max_delta == 10.0
    np.testing.assert_array_equal(p.thermal.variation, [2.0e-5, 2.0e-5, 8.0e-5])
    assert p.load.max_delta == 10.0
    np.testing.assert_array_equal(p.load.variation, [-5.0e-5, -4.0e-5, 0.0])
    assert not p.thermal.variation.flags.writeable
    # no section: the effect is off
    plain = load_params(write(tmp_path, README_EXAMPLE, name="plain.toml"))
    assert plain.thermal is None and plain.load is None


def test_effect_covariance_is_v_vt_over_three() -> None:
    effect = Effect(10.0, np.array([2.0e-5, 2.0e-5, 8.0e-5]))
    # by hand: entry (0, 2) = 2e-5 * 8e-5 / 3, entry (2, 2) = (8e-5)^2 / 3
    assert effect.cov[0, 2] == pytest.approx(2e-5 * 8e-5 / 3, rel=1e-15)
    assert effect.cov[2, 2] == pytest.approx(6.4e-9 / 3, rel=1e-15)
    np.testing.assert_allclose(effect.cov, effect.cov.T, rtol=0, atol=0)
    values = np.linalg.eigvalsh(effect.cov)
    assert values[1] == pytest.approx(0.0, abs=1e-25)  # rank one
    assert values[2] == pytest.approx(float(effect.variation @ effect.variation) / 3, rel=1e-12)


def test_effect_covariance_matches_uniform_draws() -> None:
    """Sample covariance of v * delta / max_delta, delta uniform in [-max, max]."""
    effect = Effect(10.0, np.array([-5.0e-5, -4.0e-5, 0.0]))
    rng = np.random.default_rng(12)
    n = 100_000
    delta = rng.uniform(-effect.max_delta, effect.max_delta, n)
    changes = np.outer(delta / effect.max_delta, effect.variation)
    sample = changes.T @ changes / n  # the mean is zero by construction
    # Each entry is v_i v_j mean(u^2); sd of mean(u^2) is sqrt((1/5 - 1/9) / n).
    tolerance = (
        5 * math.sqrt((1 / 5 - 1 / 9) / n) * np.abs(np.outer(effect.variation, effect.variation))
    )
    assert np.all(np.abs(sample - effect.cov) <= tolerance + 1e-30)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("[thermal]\nright_wheel_radius = 2e-5\n", "missing key thermal.max_delta"),
        ("[thermal]\nmax_delta = 0.0\n", "thermal.max_delta must be a positive number, got 0.0"),
        ("[load]\nmax_delta = -1\n", "load.max_delta must be a positive number, got -1.0"),
        ("[load]\nmax_delta = nan\n", "load.max_delta must be a positive number, got nan"),
        ("[load]\nmax_delta = 1\nwheelbase = inf\n", "load.wheelbase must be a finite number"),
        ("[load]\nmax_delta = 1\nwheelbase = 0.1\n", "load.wheelbase = 0.1 m is not plausible"),
        ("[load]\nmax_delta = 1\nwheelbase = '1'\n", "load.wheelbase must be a number"),
        ("load = 3\n", "[load] must be a table"),
    ],
)
def test_bad_effects(tmp_path: Path, table: str, message: str) -> None:
    text = table + README_EXAMPLE if not table.startswith("[") else README_EXAMPLE + table
    path, got = params_error(tmp_path, text)
    assert got.startswith(f"{path}: {message}")


def test_effects_round_trip(tmp_path: Path) -> None:
    p = load_params(write(tmp_path, README_EXAMPLE + EFFECTS))
    text = params_to_toml(p)
    assert "[thermal]" in text and "[load]" in text
    back = load_params(write(tmp_path, text, name="back.toml"))
    assert back == p
    assert back.thermal == p.thermal and back.load == p.load
    assert back.thermal != back.load


# --- files that are not regular files ---------------------------------------------------------


def test_a_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "robot.toml"
    os.mkfifo(fifo)
    with pytest.raises(ParamsError) as info:
        load_params(fifo)  # reading it would block until a writer opened it
    assert str(info.value) == f"{fifo}: cannot read params file (it is a FIFO)"


def test_a_device_is_refused() -> None:
    with pytest.raises(
        ParamsError, match=r"^/dev/zero: cannot read params file \(it is a character device"
    ):
        load_params("/dev/zero")  # reading it would never end


# --- fuzz: any TOML value anywhere gives RobotParams or one ParamsError line --------------------

toml_values = st.recursive(
    st.one_of(
        st.booleans(),
        st.integers(min_value=-(2**63), max_value=2**63 - 1),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=8),
    ),
    lambda children: st.one_of(
        st.lists(children, max_size=4), st.dictionaries(st.text(max_size=6), children, max_size=3)
    ),
    max_leaves=6,
)
places = st.sampled_from(
    [
        ("kinematics", "counts_per_revolution"),
        ("kinematics", "wheelbase"),
        ("uncertainty", "right_wheel_radius"),
        ("uncertainty", "correlation"),
        ("uncertainty", "model"),
        ("model", "form"),
        ("model", "xy"),
        ("model", "heading"),
        ("thermal", "max_delta"),
        ("thermal", "wheelbase"),
        ("load", "left_wheel_radius"),
        ("", "kinematics"),
        ("", "uncertainty"),
        ("", "thermal"),
        ("kinematics", "anything"),
    ]
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(changes=st.lists(st.tuples(places, toml_values), min_size=1, max_size=3))
def test_fuzzed_params_give_params_or_one_line_of_error(
    changes: list[tuple[tuple[str, str], Any]],
) -> None:
    doc = base_doc()
    for (table, key), value in changes:
        if table == "":
            target: Any = doc
        elif table == "model":
            target = doc.get("uncertainty")
            target = target.setdefault("model", {}) if isinstance(target, dict) else None
        else:
            target = doc.setdefault(table, {"max_delta": 1.0})
        if isinstance(target, dict):
            target[key] = value
    try:
        p = params_from_mapping(doc, source="fuzz.toml")
    except ParamsError as err:
        message = str(err)
        assert message.startswith("fuzz.toml: ")
        assert "\n" not in message
        assert "np." not in message
        return
    # accepted: every number finite and the covariance a covariance
    assert np.all(np.isfinite(p.nominal)) and np.all(p.nominal > 0)
    assert np.all(np.isfinite(p.cov_params))
    assert np.all(p.sigma < MAX_RELATIVE_SIGMA * p.nominal)
    assert np.linalg.eigvalsh(p.cov_params)[0] >= -1e-12 * max(float(np.max(p.cov_params)), 1e-300)
    assert params_from_mapping(tomllib.loads(params_to_toml(p))) == p


# --- the effects' covariance (--effects) --------------------------------------------------

EFFECTS_PARAMS = RobotParams(
    4000, 0.0898, 0.0898, 0.7543, 2e-4, 2e-4, 5e-4,
    correlation=np.array([[1.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 1.0]]),
    thermal=Effect(10.0, np.array([2e-5, 2e-5, 9e-5])),
    load=Effect(10.0, np.array([-5e-5, -4e-5, 0.0])),
)  # fmt: skip


def test_with_cov_params_round_trips_any_covariance() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.normal(0.0, 1e-4, (3, 3))
        cov = a @ a.T
        np.testing.assert_allclose(
            EFFECTS_PARAMS.with_cov_params(cov).cov_params, cov, rtol=1e-12, atol=1e-24
        )
    # a parameter without uncertainty: zero row and column, correlation 0 there
    singular = np.diag([4e-8, 4e-8, 0.0])
    p = EFFECTS_PARAMS.with_cov_params(singular)
    np.testing.assert_array_equal(p.correlation, np.eye(3))
    np.testing.assert_array_equal(p.cov_params, singular)


def test_effects_cov_is_the_sum_of_the_effects() -> None:
    p = EFFECTS_PARAMS
    v_t, v_l = p.thermal.variation, p.load.variation  # type: ignore[union-attr]
    np.testing.assert_allclose(effects_cov(p, [EffectName.THERMAL]), np.outer(v_t, v_t) / 3)
    everything = effects_cov(p, list(EffectName))
    np.testing.assert_allclose(
        everything, p.cov_params + np.outer(v_t, v_t) / 3 + np.outer(v_l, v_l) / 3, rtol=1e-15
    )
    # a uniform change moves the radii together: correlated, even without a declared one
    assert with_effects(p, [EffectName.LOAD]).correlation[0, 1] == pytest.approx(1.0)


def test_normal_alone_is_the_declared_params() -> None:
    assert with_effects(EFFECTS_PARAMS, DEFAULT_EFFECTS) is EFFECTS_PARAMS


def test_an_effect_without_its_section_names_the_file() -> None:
    bare = EFFECTS_PARAMS.with_uncertainty()
    bare = dataclasses.replace(bare, load=None)
    check_effects(bare, [EffectName.NORMAL, EffectName.THERMAL], "robot.toml")
    with pytest.raises(ParamsError, match=r"^robot\.toml: the load effect was asked for.*\[load\]"):
        with_effects(bare, [EffectName.LOAD], "robot.toml")
