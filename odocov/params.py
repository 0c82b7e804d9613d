"""Robot parameters and their uncertainty, loaded from a TOML params file.

The file format (the README's "Params file" section)::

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
    [uncertainty.model]              # C_xi
    form = "increment_squared"       # or "increment": keys xy, heading
    xy = 1e-4                        # or "wheel": keys right, left (m^2/m)
    heading = 1e-4
    [thermal]                        # optional: variation of each parameter at +max_delta
    max_delta = 10.0                 # K
    right_wheel_radius = 2.0e-5      # m
    left_wheel_radius = 2.0e-5
    wheelbase = 8.0e-5
    [load]                           # optional, the same keys
    max_delta = 10.0                 # kg
    right_wheel_radius = -5.0e-5
    left_wheel_radius = -4.0e-5

Every key is checked: an unknown key or table is an error with the nearest known
name ("did you mean"), so a typo cannot silently switch a term off; ``form`` is
required in a model table; values that would make the propagated ellipse
meaningless (see :data:`MAX_RELATIVE_SIGMA` and :data:`MAX_MODEL_VARIANCE`) are
refused when the file is loaded.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import json
import math
import re
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from odocov._arrays import readonly_copy
from odocov._files import file_kind
from odocov.errors import ParamsError

FloatArray = npt.NDArray[np.float64]

#: A standard uncertainty (or an effect's variation) of this fraction of the nominal
#: value or more is refused. Both propagations are first order in the parameter errors
#: (the paper's eq. 3-5); the terms they leave out grow like sigma / p_hat, so at 10 % the
#: ellipse no longer describes where the vehicle is, and a 1e300 sigma would pass any
#: log trivially.
MAX_RELATIVE_SIGMA = 0.1

#: A model variance (C_xi entry, or the wheel form's k) of this or more is refused: it
#: means a standard deviation as large as the motion it belongs to (per step for
#: increment_squared, per metre or radian for increment, per metre of wheel travel for
#: wheel), which no vehicle that odometry is used on has.
MAX_MODEL_VARIANCE = 1.0

#: The three parameters [RR, RL, b] by their params-file keys, in that order.
PARAMETER_KEYS = ("right_wheel_radius", "left_wheel_radius", "wheelbase")


class ModelForm(enum.Enum):
    """How the uncorrelated model uncertainty Q_k grows per step (paper eq. 2, 4 and two more)."""

    INCREMENT_SQUARED = "increment_squared"  # Q_k = |Phi_k|^2 C_xi (the paper)
    INCREMENT = "increment"  # Q_k = |Phi_k| C_xi, independent of the control rate
    WHEEL = "wheel"  # Chong & Kleeman: var(s_wheel) = k |s_wheel|


#: The keys of ``[uncertainty.model]`` besides ``form``, for each form.
MODEL_KEYS = {
    ModelForm.INCREMENT_SQUARED: ("xy", "heading"),
    ModelForm.INCREMENT: ("xy", "heading"),
    ModelForm.WHEEL: ("right", "left"),
}


@dataclass(frozen=True)
class ModelUncertainty:
    """The uncorrelated model uncertainty C_xi.

    Attributes:
        form: which growth law applies.
        xy: C_xi[0,0] = C_xi[1,1] for the increment forms (m^2 per m^2 or per m).
        heading: C_xi[2,2] for the increment forms.
        right: k_R for the wheel form, variance of right-wheel travel per metre (m^2/m).
        left: k_L for the wheel form (m^2/m).
    """

    form: ModelForm = ModelForm.INCREMENT_SQUARED
    xy: float = 0.0
    heading: float = 0.0
    right: float = 0.0
    left: float = 0.0

    @property
    def is_zero(self) -> bool:
        """True when the model adds no uncertainty at all."""
        if self.form is ModelForm.WHEEL:
            return self.right == 0.0 and self.left == 0.0
        return self.xy == 0.0 and self.heading == 0.0


class _ByValue:
    """Equality and hash by value, through ``_key()``, for frozen dataclasses with arrays."""

    def _key(self) -> tuple[Any, ...]:
        raise NotImplementedError

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())


@dataclass(frozen=True, eq=False)
class Effect(_ByValue):
    """A systematic effect that moves the parameters together: temperature or load.

    The parameters change linearly with the effect's variable delta (a temperature
    change in K, a load in kg), ``p(delta) = p_hat + variation * delta / max_delta``,
    and a run sees one delta drawn uniformly from [-max_delta, max_delta] (the paper's
    thermal and load effects, Figs. 8 and 9).

    Attributes:
        max_delta: the largest |delta| (K, kg, ...), positive.
        variation: (3,) change of [RR, RL, b] at delta = +max_delta [m].
    """

    max_delta: float
    variation: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_delta", float(self.max_delta))
        object.__setattr__(self, "variation", readonly_copy(self.variation))
        if self.variation.shape != (3,):
            raise ValueError(f"variation must have shape (3,), got {self.variation.shape}")

    def _key(self) -> tuple[Any, ...]:
        return self.max_delta, self.variation.tobytes()

    @property
    def cov(self) -> FloatArray:
        """(3, 3) covariance of the parameter change [m^2]: rank one, v v^T / 3.

        With u = delta / max_delta uniform in [-1, 1], the change is v u, E[u] = 0
        and E[u^2] = 1/3, so Cov = v v^T E[u^2] = v v^T / 3 (the same as
        v v^T * Var(delta) / max_delta^2 with Var(delta) = max_delta^2 / 3).
        """
        v = self.variation
        return np.asarray(np.outer(v, v) / 3.0, dtype=np.float64)


class EffectName(enum.Enum):
    """A source of parameter error a run may see (``--effects``), the paper's eq. 6 and 8.

    A Monte Carlo run draws each named effect once and adds them up; the propagated
    C_p is the sum of their covariances (:func:`effects_cov`).
    """

    NORMAL = "normal"  # N(0, C_p) of [uncertainty] (the paper's eq. 6)
    THERMAL = "thermal"  # [thermal]: one uniform temperature change moves RR, RL, b together
    LOAD = "load"  # [load]: one uniform load change moves the radii together


#: The effects used unless told otherwise: the declared C_p alone.
DEFAULT_EFFECTS = (EffectName.NORMAL,)


@dataclass(frozen=True, eq=False)
class RobotParams(_ByValue):
    """Kinematic parameters of a differential-drive vehicle and their uncertainty.

    Attributes:
        counts_per_revolution: n0, encoder counts per wheel revolution.
        right_wheel_radius_m: RR [m].
        left_wheel_radius_m: RL [m].
        wheelbase_m: b [m].
        sigma_right_wheel_radius_m: standard uncertainty of RR [m].
        sigma_left_wheel_radius_m: standard uncertainty of RL [m].
        sigma_wheelbase_m: standard uncertainty of b [m].
        correlation: (3, 3) correlation matrix of [RR, RL, b]; identity when absent.
        model: the uncorrelated model uncertainty C_xi.
        thermal: the temperature effect ``[thermal]``, None when off.
        load: the load effect ``[load]``, None when off.
    """

    counts_per_revolution: float
    right_wheel_radius_m: float
    left_wheel_radius_m: float
    wheelbase_m: float
    sigma_right_wheel_radius_m: float = 0.0
    sigma_left_wheel_radius_m: float = 0.0
    sigma_wheelbase_m: float = 0.0
    correlation: FloatArray = field(default_factory=lambda: readonly_copy(np.eye(3)))
    model: ModelUncertainty = field(default_factory=ModelUncertainty)
    thermal: Effect | None = None
    load: Effect | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "correlation", readonly_copy(self.correlation))
        _validate(self)

    def _key(self) -> tuple[Any, ...]:
        values = tuple(
            getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "correlation"
        )
        return (*values, self.correlation.tobytes())

    @property
    def nominal(self) -> FloatArray:
        """p_hat = [RR, RL, b], shape (3,), metres."""
        return np.array([self.right_wheel_radius_m, self.left_wheel_radius_m, self.wheelbase_m])

    @property
    def sigma(self) -> FloatArray:
        """Standard uncertainties [sigma_RR, sigma_RL, sigma_b], shape (3,), metres."""
        return np.array(
            [
                self.sigma_right_wheel_radius_m,
                self.sigma_left_wheel_radius_m,
                self.sigma_wheelbase_m,
            ]
        )

    @property
    def cov_params(self) -> FloatArray:
        """C_p, the (3, 3) covariance of [RR, RL, b] in m^2."""
        s = self.sigma
        return np.asarray(self.correlation * np.outer(s, s), dtype=np.float64)

    @property
    def has_correlation(self) -> bool:
        """True when the parameter errors are declared correlated."""
        return bool(np.any(self.correlation != np.eye(3)))

    def with_nominal(self, nominal: npt.ArrayLike) -> RobotParams:
        """A copy with other nominal [RR, RL, b] (same uncertainty)."""
        rr, rl, b = (float(v) for v in np.asarray(nominal, dtype=float))
        return dataclasses.replace(
            self, right_wheel_radius_m=rr, left_wheel_radius_m=rl, wheelbase_m=b
        )

    def with_uncertainty(
        self,
        sigma: npt.ArrayLike | None = None,
        correlation: npt.ArrayLike | None = None,
        model: ModelUncertainty | None = None,
    ) -> RobotParams:
        """A copy with other standard uncertainties, correlation or model term."""
        changes: dict[str, Any] = {}
        if sigma is not None:
            srr, srl, sb = (float(v) for v in np.asarray(sigma, dtype=float))
            changes.update(
                sigma_right_wheel_radius_m=srr,
                sigma_left_wheel_radius_m=srl,
                sigma_wheelbase_m=sb,
            )
        if correlation is not None:
            changes["correlation"] = np.asarray(correlation, dtype=float)
        if model is not None:
            changes["model"] = model
        return dataclasses.replace(self, **changes)

    def with_cov_params(self, cov: npt.ArrayLike) -> RobotParams:
        """A copy whose C_p is ``cov``: standard uncertainties from its diagonal, the
        correlation from the rest (zero for a parameter without uncertainty).

        Args:
            cov: (3, 3) symmetric positive semi-definite covariance of [RR, RL, b] [m^2].
        """
        c = np.asarray(cov, dtype=np.float64).reshape(3, 3)
        c = 0.5 * (c + c.T)
        sigma = np.sqrt(np.maximum(np.diag(c), 0.0))
        scale = np.outer(sigma, sigma)
        known = scale > 0.0
        correlation = np.where(known, c / np.where(known, scale, 1.0), 0.0)
        correlation = np.clip(correlation, -1.0, 1.0)
        np.fill_diagonal(correlation, 1.0)
        return self.with_uncertainty(sigma=sigma, correlation=correlation)


def _number_text(value: object) -> str:
    """A number for a message: ``0.791``, not ``np.float64(0.791)``."""
    if isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool):
        return repr(float(value))
    return repr(value)


def _validate(p: RobotParams) -> None:
    """Raise ParamsError naming the params-file key when a value is impossible."""
    for key, value in (
        ("kinematics.counts_per_revolution", p.counts_per_revolution),
        ("kinematics.right_wheel_radius", p.right_wheel_radius_m),
        ("kinematics.left_wheel_radius", p.left_wheel_radius_m),
        ("kinematics.wheelbase", p.wheelbase_m),
    ):
        if not math.isfinite(value) or value <= 0.0:
            raise ParamsError(f"{key} must be a positive number, got {_number_text(value)}")
    for key, value in (
        ("uncertainty.right_wheel_radius", p.sigma_right_wheel_radius_m),
        ("uncertainty.left_wheel_radius", p.sigma_left_wheel_radius_m),
        ("uncertainty.wheelbase", p.sigma_wheelbase_m),
        ("uncertainty.model.xy", p.model.xy),
        ("uncertainty.model.heading", p.model.heading),
        ("uncertainty.model.right", p.model.right),
        ("uncertainty.model.left", p.model.left),
    ):
        if not math.isfinite(value) or value < 0.0:
            raise ParamsError(f"{key} must be zero or positive, got {_number_text(value)}")
    _validate_relative("uncertainty", p.sigma, p.nominal, "standard uncertainty")
    for key in MODEL_KEYS[p.model.form]:
        value = getattr(p.model, key)
        if value >= MAX_MODEL_VARIANCE:
            raise ParamsError(
                f"uncertainty.model.{key} = {_number_text(value)} is not plausible: a model"
                f" variance of {MAX_MODEL_VARIANCE:g} or more means a standard deviation as"
                " large as the motion itself, which makes the ellipse meaningless"
            )
    for name, effect in (("thermal", p.thermal), ("load", p.load)):
        if effect is None:
            continue
        if not (math.isfinite(effect.max_delta) and effect.max_delta > 0.0):
            raise ParamsError(
                f"{name}.max_delta must be a positive number, got {_number_text(effect.max_delta)}"
            )
        for key, value in zip(PARAMETER_KEYS, effect.variation, strict=True):
            if not math.isfinite(value):
                raise ParamsError(
                    f"{name}.{key} must be a finite number, got {_number_text(value)}"
                )
        _validate_relative(name, np.abs(effect.variation), p.nominal, "variation")
    _validate_correlation(p.correlation)


def _validate_relative(where: str, values: FloatArray, nominal: FloatArray, what: str) -> None:
    """Refuse a value of MAX_RELATIVE_SIGMA of its nominal parameter or more."""
    for key, value, p_hat in zip(PARAMETER_KEYS, values, nominal, strict=True):
        if value >= MAX_RELATIVE_SIGMA * p_hat:
            raise ParamsError(
                f"{where}.{key} = {_number_text(value)} m is not plausible: a {what} of"
                f" {100 * MAX_RELATIVE_SIGMA:g} % of the nominal value ({_number_text(p_hat)} m)"
                " or more is beyond first-order propagation and makes the ellipse meaningless"
            )


def _validate_correlation(r: FloatArray) -> None:
    key = "uncertainty.correlation"
    if r.shape != (3, 3):
        raise ParamsError(f"{key} must be a 3x3 matrix (order RR, RL, b)")
    if not np.all(np.isfinite(r)):
        raise ParamsError(f"{key} holds a value that is not a finite number")
    if not np.allclose(np.diag(r), 1.0, rtol=0.0, atol=1e-12):
        diagonal = ", ".join(f"{v:g}" for v in np.diag(r))
        raise ParamsError(f"{key} must have ones on its diagonal, got {diagonal}")
    if not np.allclose(r, r.T, rtol=0.0, atol=1e-12):
        raise ParamsError(f"{key} is not symmetric")
    if np.any(np.abs(r) > 1.0 + 1e-12):
        raise ParamsError(f"{key} has an entry outside [-1, 1]")
    smallest = float(np.linalg.eigvalsh(r)[0])
    if smallest < -1e-10:
        raise ParamsError(
            f"{key} is not positive semi-definite (smallest eigenvalue {smallest:.3g})"
        )


def effect_of(params: RobotParams, name: EffectName) -> Effect | None:
    """The [thermal] or [load] effect of the params (None when the file has no such
    section, and for NORMAL, which is not an Effect)."""
    if name is EffectName.THERMAL:
        return params.thermal
    if name is EffectName.LOAD:
        return params.load
    return None


def check_effects(params: RobotParams, effects: Iterable[EffectName], source: str) -> None:
    """Refuse effects that the params file does not configure.

    Raises:
        ParamsError: naming ``source`` (the params file) and the missing section.
    """
    for name in effects:
        if name is not EffectName.NORMAL and effect_of(params, name) is None:
            raise ParamsError(
                f"{source}: the {name.value} effect was asked for, but the params file has no"
                f" [{name.value}] section (max_delta and the variation of each parameter at"
                " +max_delta)"
            )


def effects_cov(
    params: RobotParams, effects: Iterable[EffectName], source: str = "params"
) -> FloatArray:
    """C_p of a run that sees these effects: the sum of their covariances [m^2].

    NORMAL contributes the declared C_p, THERMAL and LOAD their rank-one v v^T / 3 (a
    uniform change moves the parameters together, :attr:`Effect.cov`); the effects are
    independent of each other.

    Raises:
        ParamsError: an effect the params file has no section for.
    """
    chosen = set(effects)
    check_effects(params, chosen, source)
    cov = params.cov_params if EffectName.NORMAL in chosen else np.zeros((3, 3))
    for name in (EffectName.THERMAL, EffectName.LOAD):
        effect = effect_of(params, name)
        if name in chosen and effect is not None:
            cov = cov + effect.cov
    return np.asarray(cov, dtype=np.float64)


def with_effects(
    params: RobotParams, effects: Iterable[EffectName], source: str = "params"
) -> RobotParams:
    """The params whose C_p is that of the effects (:func:`effects_cov`), for the
    propagations; the declared params themselves for NORMAL alone.

    Raises:
        ParamsError: an effect the params file has no section for.
    """
    chosen = set(effects)
    if chosen == {EffectName.NORMAL}:
        return params
    return params.with_cov_params(effects_cov(params, chosen, source))


# --- reading the file ---------------------------------------------------------------------

#: A key TOML writes without quotes.
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _name(where: str, key: str) -> str:
    """A dotted key for a message; a key that is not a bare TOML key is quoted."""
    shown = key if _BARE_KEY.fullmatch(key) else json.dumps(key)
    return f"{where}.{shown}" if where else shown


def _refuse_unknown(
    table: Mapping[str, Any], known: Iterable[str], where: str, source: str
) -> None:
    """Refuse keys and tables that are not in ``known``, suggesting the nearest known name.

    Raises:
        ParamsError: naming the first unknown key (``where.key``) or table (``[where.key]``).
    """
    known = list(known)
    for key, value in table.items():
        if key in known:
            continue
        close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
        if isinstance(value, dict):
            what = f"table [{_name(where, key)}]"
            hint = f"did you mean [{_name(where, close[0])}]?" if close else ""
        else:
            what = f"key {_name(where, key)}"
            hint = f"did you mean {_name(where, close[0])}?" if close else ""
        if not hint:
            hint = "known here: " + ", ".join(known)
        raise ParamsError(f"{source}: unknown {what} ({hint})")


def _number(table: Mapping[str, Any], key: str, where: str, source: str) -> float:
    if key not in table:
        raise ParamsError(f"{source}: missing key {where}.{key}")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParamsError(f"{source}: {where}.{key} must be a number, got {value!r}")
    return float(value)


def _optional_table(
    doc: Mapping[str, Any], key: str, where: str, source: str
) -> Mapping[str, Any] | None:
    if key not in doc:
        return None
    value = doc[key]
    if not isinstance(value, dict):
        raise ParamsError(f"{source}: [{where}] must be a table")
    return value


def _table(doc: Mapping[str, Any], key: str, where: str, source: str) -> Mapping[str, Any]:
    table = _optional_table(doc, key, where, source)
    if table is None:
        raise ParamsError(f"{source}: missing table [{where}]")
    return table


def _model(unc: Mapping[str, Any], source: str) -> ModelUncertainty:
    """``[uncertainty.model]``: no table means no model uncertainty; a table needs ``form``."""
    where = "uncertainty.model"
    table = _optional_table(unc, "model", where, source)
    if table is None:
        return ModelUncertainty()
    known_forms = ", ".join(repr(f.value) for f in ModelForm)
    every_key = sorted({k for keys in MODEL_KEYS.values() for k in keys})
    if "form" not in table:
        _refuse_unknown(table, ["form", *every_key], where, source)
        raise ParamsError(
            f"{source}: missing key {where}.form (one of {known_forms}; the paper's is"
            " 'increment_squared')"
        )
    try:
        form = ModelForm(table["form"])
    except (ValueError, TypeError):
        raise ParamsError(
            f"{source}: {where}.form {table['form']!r} is unknown (use one of {known_forms})"
        ) from None
    keys = MODEL_KEYS[form]
    for key in table:
        if key in every_key and key not in keys:
            raise ParamsError(
                f"{source}: {where}.{key} is not a key of form {form.value!r} (its keys are"
                f" {', '.join(keys)})"
            )
    _refuse_unknown(table, ["form", *keys], where, source)
    values = {key: _number(table, key, where, source) for key in keys}
    return ModelUncertainty(form=form, **values)


def _correlation(unc: Mapping[str, Any], source: str) -> FloatArray:
    value = unc.get("correlation")
    if value is None:
        return np.eye(3)
    message = f"{source}: uncertainty.correlation must be a 3x3 matrix of numbers"
    rows = value if isinstance(value, list) else [value]
    cells = [v for row in rows for v in (row if isinstance(row, list) else [row])]
    if any(isinstance(v, bool) or not isinstance(v, int | float) for v in cells):
        raise ParamsError(message)
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParamsError(message) from None


def _effect(doc: Mapping[str, Any], name: str, source: str) -> Effect | None:
    """``[thermal]`` or ``[load]``: None when absent; a missing parameter key means 0."""
    table = _optional_table(doc, name, name, source)
    if table is None:
        return None
    _refuse_unknown(table, ["max_delta", *PARAMETER_KEYS], name, source)
    max_delta = _number(table, "max_delta", name, source)
    variation = [_number(table, k, name, source) if k in table else 0.0 for k in PARAMETER_KEYS]
    return Effect(max_delta=max_delta, variation=np.array(variation))


def params_from_mapping(doc: Mapping[str, Any], source: str = "params") -> RobotParams:
    """Build RobotParams from a parsed params document (the TOML shown in the module docstring).

    Args:
        doc: the parsed TOML as nested dicts.
        source: how to name the document in error messages (usually its path).

    Raises:
        ParamsError: an unknown key or table, a key that is missing or not a number,
            or values that are impossible or implausible.
    """
    _refuse_unknown(doc, ["kinematics", "uncertainty", "thermal", "load"], "", source)
    kin = _table(doc, "kinematics", "kinematics", source)
    unc = _table(doc, "uncertainty", "uncertainty", source)
    _refuse_unknown(kin, ["counts_per_revolution", *PARAMETER_KEYS], "kinematics", source)
    _refuse_unknown(unc, [*PARAMETER_KEYS, "correlation", "model"], "uncertainty", source)
    model = _model(unc, source)
    correlation = _correlation(unc, source)
    thermal = _effect(doc, "thermal", source)
    load = _effect(doc, "load", source)
    values = {
        "counts_per_revolution": _number(kin, "counts_per_revolution", "kinematics", source),
        "right_wheel_radius_m": _number(kin, "right_wheel_radius", "kinematics", source),
        "left_wheel_radius_m": _number(kin, "left_wheel_radius", "kinematics", source),
        "wheelbase_m": _number(kin, "wheelbase", "kinematics", source),
        "sigma_right_wheel_radius_m": _number(unc, "right_wheel_radius", "uncertainty", source),
        "sigma_left_wheel_radius_m": _number(unc, "left_wheel_radius", "uncertainty", source),
        "sigma_wheelbase_m": _number(unc, "wheelbase", "uncertainty", source),
    }
    try:
        return RobotParams(
            **values, correlation=correlation, model=model, thermal=thermal, load=load
        )
    except ParamsError as err:
        raise ParamsError(f"{source}: {err}") from None


def load_params(path: str | Path) -> RobotParams:
    """Read and validate a params file.

    Raises:
        ParamsError: the file is missing, is not a regular file (a FIFO or a device
            would block or never end), is not TOML, or holds unknown keys or impossible
            values; the message names the file and the key.
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ParamsError(f"{path}: params file not found") from None
    except OSError as err:
        raise ParamsError(f"{path}: cannot read params file ({err.strerror})") from err
    kind = file_kind(mode)
    if kind is not None:
        raise ParamsError(f"{path}: cannot read params file (it is {kind})")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ParamsError(f"{path}: cannot read params file ({err.strerror})") from err
    except UnicodeDecodeError as err:
        raise ParamsError(f"{path}: cannot read params file (not UTF-8: {err.reason})") from err
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ParamsError(f"{path}: not valid TOML ({err})") from err
    return params_from_mapping(doc, source=str(path))


def _fmt(value: float) -> str:
    return repr(float(value))


def _count_text(value: float) -> str:
    """A count as the user wrote it: 4000, not 4000.0 (a fractional count stays as it is)."""
    return str(int(value)) if float(value).is_integer() else _fmt(value)


def _effect_toml(name: str, effect: Effect | None, unit: str) -> list[str]:
    if effect is None:
        return []
    lines = ["", f"[{name}]  # variation of each parameter at +max_delta, m"]
    lines.append(f"max_delta = {_fmt(effect.max_delta)}  # {unit}")
    lines += [f"{k} = {_fmt(v)}" for k, v in zip(PARAMETER_KEYS, effect.variation, strict=True)]
    return lines


def params_to_toml(params: RobotParams, header: str = "") -> str:
    """Render params in the params-file format; ``load_params`` reads it back exactly."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += [
        "[kinematics]",
        f"counts_per_revolution = {_count_text(params.counts_per_revolution)}",
        f"right_wheel_radius = {_fmt(params.right_wheel_radius_m)}  # m",
        f"left_wheel_radius = {_fmt(params.left_wheel_radius_m)}  # m",
        f"wheelbase = {_fmt(params.wheelbase_m)}  # m",
        "",
        "[uncertainty]  # standard uncertainties, m",
        f"right_wheel_radius = {_fmt(params.sigma_right_wheel_radius_m)}",
        f"left_wheel_radius = {_fmt(params.sigma_left_wheel_radius_m)}",
        f"wheelbase = {_fmt(params.sigma_wheelbase_m)}",
    ]
    if params.has_correlation:
        rows = ", ".join("[" + ", ".join(_fmt(v) for v in row) + "]" for row in params.correlation)
        lines.append(f"correlation = [{rows}]  # order RR, RL, b")
    m = params.model
    lines += ["", "[uncertainty.model]", f'form = "{m.form.value}"']
    if m.form is ModelForm.WHEEL:
        lines += [f"right = {_fmt(m.right)}  # m^2/m", f"left = {_fmt(m.left)}  # m^2/m"]
    else:
        lines += [f"xy = {_fmt(m.xy)}", f"heading = {_fmt(m.heading)}"]
    lines += _effect_toml("thermal", params.thermal, "K")
    lines += _effect_toml("load", params.load, "kg")
    return "\n".join(lines) + "\n"
