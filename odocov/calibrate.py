"""Calibration from runs with reference fixes: the model uncertainty and the kinematic parameters.

The runs are one vehicle's: they share one parameter error. Linearised at the current
nominal parameters p_hat (the exact method, the paper's eq. 3 with constant parameter errors),
the innovations of every compared fix of every run are (:mod:`odocov.joint`)::

    e = fix - X(p_hat) = A (p - p_hat) + w + r

with the prior p ~ N(p0, C0) (the input params' nominal values and uncertainty), w the
random part of the odometry error and r the fixes' error. The random part's covariance
is linear in the model variances theta of the params' form (xi_xy and xi_delta for the
increment forms, k_R and k_L for the wheel form), because P_{k+1} = F_k P_k F_k^T + Q_k
with Q_k linear in them (the paper's eq. 2, 4): propagating unit variances once each gives
basis matrices S_j, and within a run the random parts at two fixes k <= l are
correlated through Phi(l, k) P_k. So::

    e - A (p0 - p_hat) ~ N(0, Sigma(theta))
    Sigma(theta) = blockdiag(V0_i + sum_j theta_j S_ij) + A C0 A^T

- **Model uncertainty** (the paper's sec. IV, the calibration from forward-and-back runs of
  several lengths and headings): theta maximises this marginal likelihood (the
  parameter error integrated out with its prior: the stacked likelihood that
  ``verify --same-robot`` tests), by Fisher scoring on theta >= 0 with the score
  dl/dtheta_j = -1/2 tr(Sigma^-1 S_j) + 1/2 a^T S_j a (a = Sigma^-1 e) and the
  information I_jk = 1/2 tr(Sigma^-1 S_j Sigma^-1 S_k). Intervals are profile
  likelihood: {theta_j : 2 (l_max - l_profile(theta_j)) <= chi2_1(confidence)}, with
  Fisher standard errors beside them.
- **Kinematic parameters** RR, RL, b: Gauss-Newton on every fix of every run with the
  prior as a regulariser. In prior-whitened coordinates p = p0 + L z (C0 = L L^T) the
  update is z = (I + L^T A^T V^-1 A L)^-1 L^T A^T V^-1 (e - A (p0 - p_hat)), iterated
  with re-linearisation (and re-estimated theta) to convergence; the posterior
  covariance C = L (I + L^T A^T V^-1 A L)^-1 L^T becomes the new uncertainty and
  correlation. Directions along which the runs reduce the prior variance by less than
  :data:`LITTLE_INFORMATION` are not identifiable: they keep the prior (mean and
  variance), and the result says which combination of the parameters they are (only
  forward-and-back runs determine none; closed squares without intermediate fixes
  cannot fix the overall scale, RR, RL and b in proportion).
- **UMBmark** (Borenstein & Feng 1996): for squares driven clockwise and
  counter-clockwise, the centres of gravity of the return errors and the wheel-diameter
  ratio and wheelbase corrections derived from them, beside the least-squares result.

Everything here works on in-memory logs and returns frozen dataclasses; reading the
logs and writing the params file is the command's business.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov._arrays import readonly_copy
from odocov.angles import wrap_angle
from odocov.errors import LogFormatError, OdocovError
from odocov.joint import Woodbury, cov_root, group_sizes, run_block, woodbury
from odocov.log import Log, StepSeries, steps_from
from odocov.params import (
    MAX_MODEL_VARIANCE,
    MODEL_KEYS,
    ModelForm,
    ModelUncertainty,
    RobotParams,
)
from odocov.propagation import (
    DEFAULT_METHOD,
    Integration,
    Method,
    default_integration,
    propagate,
)
from odocov.replay import Start, StartSource, StartSpec, run_start
from odocov.stats import chi2_quantile
from odocov.umbmark import SquareRun, Umbmark, square_run, umbmark
from odocov.verify import VerifyResult, check_run, summarize, with_same_robot
from odocov.wheels import encoder_counts

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = [
    "LITTLE_INFORMATION",
    "Calibration",
    "CalibrationError",
    "CalibrationRun",
    "Direction",
    "Fit",
    "KinematicsFit",
    "ModelEstimate",
    "ModelFit",
    "calibrate",
    "describe_direction",
    "prepare_run",
]

#: A direction of the parameters along which the runs reduce the prior variance by less
#: than this fraction (its information is below this in units of the prior's) is not
#: identifiable from them and keeps its prior: 1 %, a reduction of the standard
#: uncertainty by half a percent, is nothing a calibration should claim.
LITTLE_INFORMATION = 0.01

#: The model variance each basis matrix is propagated with (then divided out). A power
#: of two below the params' plausibility limit: the division is exact.
_UNIT_VARIANCE = 0.5

#: Re-linearisations at most, and when they have converged: every parameter moved by
#: less than this fraction of its posterior standard uncertainty, every model variance
#: by less than this fraction of itself.
_MAX_OUTER = 40
_OUTER_TOLERANCE = 1e-6

#: Fisher scoring iterations at most, and the relative change of theta that ends them.
_MAX_SCORING = 200
_SCORING_TOLERANCE = 1e-8


class Fit(enum.Enum):
    """What ``calibrate`` estimates."""

    MODEL = "model"  # the model variances only; the kinematic parameters keep the input's
    KINEMATICS = "kinematics"  # RR, RL, b and their covariance; the model keeps the input's
    ALL = "all"  # both, each with the other's current estimate

    @property
    def model(self) -> bool:
        """Whether the model variances are fitted."""
        return self is not Fit.KINEMATICS

    @property
    def kinematics(self) -> bool:
        """Whether RR, RL and b are fitted."""
        return self is not Fit.MODEL


class CalibrationError(OdocovError):
    """The runs cannot be calibrated on (no fixes to compare, implausible results...)."""


# --- the runs ------------------------------------------------------------------------


@dataclass(frozen=True)
class CalibrationRun:
    """One run prepared for calibration.

    The wheel data become counts once, with the input params (an odometry track is
    rebuilt with the input's nominal geometry, which is what its controller used), and
    stay fixed while the parameters are fitted.

    Attributes:
        source: the log's source.
        start: the run's start (its first fix: pose X_0, covariance C_0).
        series: the step counts from the start, with a mark at every compared fix.
        fix_t_s: (K,) times of the compared fixes (after the first, inside the log) [s].
        fix_pose: (K, 3) the fixes [x, y, theta] (NaN where unknown).
        fix_cov: (K, 3, 3) their covariances.
        known: (K, 3) True where a fix knows the axis.
    """

    source: str
    start: Start
    series: StepSeries
    fix_t_s: FloatArray
    fix_pose: FloatArray
    fix_cov: FloatArray
    known: BoolArray

    @property
    def observations(self) -> int:
        """How many innovations the run contributes (its fixes' known axes)."""
        return int(np.count_nonzero(self.known))


def prepare_run(
    log: Log,
    params: RobotParams,
    *,
    integration: Integration = Integration.ARC,
    start: StartSpec | None = None,
) -> CalibrationRun:
    """The counts, the start and the compared fixes of a log (the rules of ``verify``).

    The run starts at its first fix (``start`` gives a heading it does not know, as the
    start flags of ``verify`` do); every later fix inside the encoder log is compared on
    the axes it knows.

    Raises:
        LogFormatError: the log has no fixes, its first fix cannot start the run, or no
            later fix lies inside the encoder log.
    """
    if len(log.fixes) == 0:
        raise LogFormatError(
            f"{log.source}: no reference fixes; calibration needs a fix at the start and at"
            " least one later fix"
        )
    begin = run_start(log, start=start)
    fix_t = log.fixes.t_s
    t_end = float(log.wheels.t_last_s)
    # After a start at a fix the later fixes are compared; after a given start, every fix.
    later = fix_t > begin.t_s if begin.source is StartSource.FIRST_FIX else fix_t >= begin.t_s
    compared = np.flatnonzero(later & (fix_t <= t_end) & np.any(log.fixes.known, axis=1))
    if compared.size == 0:
        raise LogFormatError(
            f"{log.source}: no reference fix after the first one lies inside the encoder log;"
            " calibration needs a fix at the start and at least one later fix"
        )
    try:
        counts = encoder_counts(log.wheels, params, integration=integration)
        series = steps_from(counts, begin.t_s, fix_t[compared])
    except LogFormatError as err:
        raise LogFormatError(f"{log.source}: {err}") from None
    known = np.array(log.fixes.known[compared], dtype=bool)
    known.setflags(write=False)
    return CalibrationRun(
        source=log.source,
        start=begin,
        series=series,
        fix_t_s=readonly_copy(fix_t[compared]),
        fix_pose=readonly_copy(log.fixes.pose[compared]),
        fix_cov=readonly_copy(log.fixes.cov[compared]),
        known=known,
    )


def _model(form: ModelForm, values: Sequence[float]) -> ModelUncertainty:
    return ModelUncertainty(form=form, **dict(zip(MODEL_KEYS[form], values, strict=True)))


def _model_values(model: ModelUncertainty) -> FloatArray:
    return np.array([getattr(model, key) for key in MODEL_KEYS[model.form]], dtype=np.float64)


@dataclass(frozen=True)
class _Linearised:
    """A run linearised at p_hat: what the stacked model needs of it.

    Attributes:
        pose: (K, 3) dead-reckoned poses at the fixes with p_hat.
        sensitivity: (K, 3, 3) A_k there.
        innovation: (n,) the known axes of fix - pose (heading wrapped).
        rows_sensitivity: (n, 3) the matching rows of A.
        fixed: (n, n) V0: the start covariance carried to the fixes plus C_fix.
        bases: (m, n, n) S_j: the random part of a unit model variance j.
    """

    pose: FloatArray
    sensitivity: FloatArray
    innovation: FloatArray
    rows_sensitivity: FloatArray
    fixed: FloatArray
    bases: FloatArray


def _linearise(
    run: CalibrationRun, params: RobotParams, form: ModelForm, integration: Integration
) -> _Linearised:
    """Propagate the run with ``params``' nominal values: poses, A_k and the P bases."""
    s = run.series

    def at_fixes(model: ModelUncertainty, cov0: FloatArray | None) -> tuple[FloatArray, ...]:
        prop = propagate(
            s.n_right, s.n_left, params.with_uncertainty(model=model), method=Method.EXACT,
            integration=integration, pose0=run.start.pose, cov0=cov0, at=s.marks,
        )  # fmt: skip
        if prop.sensitivity is None or prop.random_cov is None:  # never for the exact method
            raise ValueError("the exact method's propagation carries A_k and P_k")
        return prop.pose, prop.sensitivity, prop.random_cov

    pose, a, p0 = at_fixes(ModelUncertainty(form=form), run.start.cov)
    bases = []
    for j in range(len(MODEL_KEYS[form])):
        unit = [_UNIT_VARIANCE if i == j else 0.0 for i in range(len(MODEL_KEYS[form]))]
        bases.append(at_fixes(_model(form, unit), None)[2] / _UNIT_VARIANCE)
    e = run.fix_pose - pose
    e[:, 2] = wrap_angle(e[:, 2])
    xy = pose[:, :2]
    block = run_block(xy, e, a, p0, run.fix_cov, run.known)
    zero = np.zeros_like(run.fix_cov)
    basis_covs = [run_block(xy, e, a, b, zero, run.known).cov for b in bases]
    return _Linearised(
        pose=pose,
        sensitivity=a,
        innovation=block.residual,
        rows_sensitivity=block.sensitivity,
        fixed=block.cov,
        bases=np.stack(basis_covs),
    )


# --- the stacked likelihood of the model variances ------------------------------------


class _Stacked:
    """The stacked Gaussian of every run's innovations as a function of theta.

    Sigma(theta) = blockdiag(V0_i + sum_j theta_j S_ij) + A C0 A^T, the residual
    e - A (p0 - p_hat); runs of one size are batched.
    """

    def __init__(self, runs: Sequence[_Linearised], offset: FloatArray, root: FloatArray) -> None:
        self.root = root
        self.size = int(sum(r.innovation.shape[0] for r in runs))
        self._groups = []
        for index in group_sizes([r.innovation.shape[0] for r in runs]):
            chosen = [runs[i] for i in index]
            a = np.stack([r.rows_sensitivity for r in chosen])
            residual = np.stack([r.innovation for r in chosen]) - a @ offset
            fixed = np.stack([r.fixed for r in chosen])
            bases = np.stack([r.bases for r in chosen], axis=1)  # (m, G, n, n)
            self._groups.append((residual, a, fixed, bases))
        self.identifiable = np.array(
            [any(bool(np.any(g[3][j] != 0.0)) for g in self._groups) for j in range(self.terms)]
        )

    @property
    def terms(self) -> int:
        """m, the number of model variances."""
        return int(self._groups[0][3].shape[0]) if self._groups else 0

    def pieces(self, theta: FloatArray) -> Woodbury | None:
        """The Woodbury pieces of Sigma(theta), None where some V_i is not positive definite."""
        groups = [(r, a, v0 + np.einsum("j,jgnm->gnm", theta, s)) for r, a, v0, s in self._groups]
        return woodbury(groups, self.root)

    def evaluate(self, theta: FloatArray) -> tuple[float, Woodbury | None]:
        """l(theta) = -1/2 (e^T Sigma^-1 e + log det Sigma + N log 2 pi) and the pieces it
        came from; (-inf, None) where Sigma(theta) is singular."""
        w = self.pieces(theta)
        if w is None:
            return -math.inf, None
        return -0.5 * (w.d2 + w.logdet + self.size * math.log(2.0 * math.pi)), w

    def log_likelihood(self, theta: FloatArray) -> float:
        """l(theta); -inf where Sigma(theta) is singular."""
        return self.evaluate(theta)[0]

    def score(
        self, theta: FloatArray, pieces: Woodbury | None = None
    ) -> tuple[float, FloatArray, FloatArray]:
        """l(theta), its gradient (m,) and the Fisher information (m, m).

        With a = Sigma^-1 e and Sigma^-1 = V^-1 - U K^-1 U^T (U = V^-1 A L)::

            dl/dtheta_j = -1/2 tr(Sigma^-1 S_j) + 1/2 a^T S_j a
            tr(Sigma^-1 S_j) = sum_i tr(V_i^-1 S_ij) - tr(K^-1 W_j),   W_j = U^T S_j U
            I_jk = 1/2 [sum_i tr(V_i^-1 S_ij V_i^-1 S_ik) - 2 tr(K^-1 U^T S_j V^-1 S_k U)
                        + tr(K^-1 W_j K^-1 W_k)]

        Args:
            theta: (m,) the model variances.
            pieces: :meth:`pieces` at theta, when already at hand.

        Raises:
            ValueError: Sigma(theta) is singular.
        """
        w = self.pieces(theta) if pieces is None else pieces
        if w is None:
            raise ValueError("the stacked covariance is singular at this theta")
        m = self.terms
        q = self.root.shape[1]
        k_inv = np.linalg.inv(w.k) if q else np.zeros((0, 0))
        grad = np.zeros(m)
        info = np.zeros((m, m))
        t1 = np.zeros((m, m))
        b = np.zeros((m, m, q, q))
        wj = np.zeros((m, q, q))
        for (_, _, _, s), v_inv, u, a in zip(self._groups, w.v_inv, w.u, w.alpha(), strict=True):
            x = v_inv[None] @ s  # (m, G, n, n): V^-1 S_j
            grad += -0.5 * np.einsum("jgnn->j", x) + 0.5 * np.einsum("gn,jgnm,gm->j", a, s, a)
            t1 += np.einsum("jgab,kgba->jk", x, x)
            if q:
                # In two stages, not as one einsum of four operands, which numpy sums over
                # every index at once (n^3 q^2 m^2 a group: minutes for 35 fixes a run).
                ust = np.einsum("gna,jgnm->jgam", u, s)  # U^T S_j, (m, G, q, n)
                xu = x @ u[None]  # V^-1 S_k U, (m, G, n, q)
                wj += np.einsum("jgam,gmb->jab", ust, u)
                b += np.einsum("jgam,kgmb->jkab", ust, xu)
        if q:
            grad += 0.5 * np.einsum("ab,jba->j", k_inv, wj)
            kw = k_inv[None] @ wj  # (m, q, q)
            info = 0.5 * (
                t1 - 2.0 * np.einsum("ab,jkba->jk", k_inv, b) + np.einsum("jab,kba->jk", kw, kw)
            )
        else:
            info = 0.5 * t1
        ll = -0.5 * (w.d2 + w.logdet + self.size * math.log(2.0 * math.pi))
        return ll, grad, 0.5 * (info + info.T)


def _feasible_start(stacked: _Stacked, theta: FloatArray, free: BoolArray) -> FloatArray:
    """theta itself if Sigma(theta) is regular; else with its ``free`` entries raised until
    it is.

    Raises:
        CalibrationError: no such values.
    """
    start = theta.copy()
    if math.isfinite(stacked.log_likelihood(start)):
        return start
    raise_ = free & stacked.identifiable
    scale = float(np.max(start, initial=0.0)) or 1e-9
    for _ in range(60):
        start = np.where(raise_, np.maximum(start, scale), start)
        if math.isfinite(stacked.log_likelihood(start)):
            return start
        scale *= 10.0
    raise CalibrationError(
        "the stacked covariance of the runs stays singular for every model variance (fixes"
        " without covariance and runs that leave some direction without any error?)"
    )


def _maximise(
    stacked: _Stacked, theta0: FloatArray, free: BoolArray
) -> tuple[FloatArray, float, bool]:
    """Fisher scoring on theta >= 0 over the ``free`` entries (the others stay as given).

    Returns:
        (theta, l(theta), converged).
    """
    theta = theta0.copy()
    ll, w = stacked.evaluate(theta)
    for _ in range(_MAX_SCORING):
        ll, grad, info = stacked.score(theta, w)
        move = free & stacked.identifiable & ~((theta <= 0.0) & (grad <= 0.0))
        if not np.any(move):
            return theta, ll, True
        idx = np.flatnonzero(move)
        step = np.zeros_like(theta)
        try:
            step[idx] = np.linalg.solve(info[np.ix_(idx, idx)], grad[idx])
        except np.linalg.LinAlgError:
            step[idx] = np.linalg.lstsq(info[np.ix_(idx, idx)], grad[idx], rcond=None)[0]
        if float(grad @ step) <= 0.0:  # not an ascent direction: a scaled gradient step
            diag = np.maximum(np.diag(info), 1e-300)
            step[idx] = grad[idx] / diag[idx]
        t = 1.0
        while t > 1e-12:
            trial = np.where(move, np.maximum(theta + t * step, 0.0), theta)
            ll_trial, w_trial = stacked.evaluate(trial)
            if ll_trial >= ll - 1e-12 * abs(ll):
                break
            t *= 0.5
        else:
            return theta, ll, True  # no step improves: at the maximum to rounding
        scale = np.maximum(np.abs(theta), 1e-12 * max(float(np.max(np.abs(theta))), 1e-300))
        done = bool(np.all(np.abs(trial - theta) <= _SCORING_TOLERANCE * scale))
        done = done or abs(ll_trial - ll) <= 1e-10
        theta, ll, w = trial, ll_trial, w_trial
        if done:
            return theta, ll, True
    return theta, ll, False


def _root(f: Callable[[float], float], a: float, b: float, fa: float, fb: float) -> float:
    """A root of f between a and b, where f(a) > 0 >= f(b) (f(b) may be -inf): regula falsi
    with the Illinois modification, bisecting where f is not finite."""
    side = 0
    for _ in range(200):
        c = b - fb * (b - a) / (fb - fa) if math.isfinite(fb) else 0.5 * (a + b)
        if not (min(a, b) < c < max(a, b)):
            c = 0.5 * (a + b)
        fc = f(c)
        if fc > 0.0:
            a, fa = c, fc
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = c, fc
            if side == 1:
                fa *= 0.5
            side = 1
        if abs(b - a) <= 1e-7 * max(abs(a), abs(b)):
            break
    return 0.5 * (a + b)


def _profile(
    stacked: _Stacked, theta: FloatArray, ll_max: float, j: int
) -> Callable[[float], float]:
    """t -> 2 (l_max - l_p(t)), l_p the likelihood maximised over the other variances with
    theta_j = t (inf where Sigma is singular)."""
    others = np.ones(theta.shape[0], dtype=bool)
    others[j] = False

    def deviance(t: float) -> float:
        start = theta.copy()
        start[j] = t
        try:
            start = _feasible_start(stacked, start, others)
        except CalibrationError:
            return math.inf
        return 2.0 * (ll_max - _maximise(stacked, start, others)[1])

    return deviance


def _profile_interval(
    stacked: _Stacked, theta: FloatArray, ll_max: float, j: int, confidence: float, se: float
) -> tuple[float, float]:
    """The profile-likelihood interval of theta_j: {t : 2 (l_max - l_p(t)) <= chi2_1(confidence)},
    l_p(t) the likelihood maximised over the other variances with theta_j = t.

    Args:
        stacked: the likelihood.
        theta: (m,) its maximum.
        ll_max: l(theta).
        j: which variance.
        confidence: of the interval.
        se: a scale for the first step above theta_j (its Fisher standard error).
    """
    limit = chi2_quantile(confidence, 1)
    deviance = _profile(stacked, theta, ll_max, j)

    def excess(t: float) -> float:  # l_p(t) - (l_max - chi2_1 / 2): positive inside
        return 0.5 * (limit - deviance(t))

    t_hat = float(theta[j])
    top = 0.5 * limit  # excess at t_hat
    lower = 0.0
    if t_hat > 0.0 and excess(0.0) <= 0.0:  # halving down towards 0
        below = _bracket(excess, t_hat, top, (t_hat * 0.5**k for k in range(1, 202)))
        lower = _root(excess, *below) if below is not None else 0.0
    step = se if math.isfinite(se) and se > 0.0 else max(t_hat, 1e-12)
    above = _bracket(excess, t_hat, top, (t_hat + step * 2.0**k for k in range(201)))  # doubling
    upper = _root(excess, *above) if above is not None else math.inf
    return lower, upper


def _bracket(
    f: Callable[[float], float], inside: float, f_inside: float, points: Iterable[float]
) -> tuple[float, float, float, float] | None:
    """Walk ``points`` outward from ``inside`` (f > 0 there) to the first where f <= 0:
    (the last point inside, the first outside, their f), the arguments of :func:`_root`;
    None when every point is inside."""
    for t in points:
        f_t = f(t)
        if f_t <= 0.0:
            return inside, t, f_inside, f_t
        inside, f_inside = t, f_t
    return None


# --- the kinematic parameters -------------------------------------------------------


#: Combinations of the relative parameter changes [dRR/RR, dRL/RL, db/b] that have names.
_NAMED_DIRECTIONS = (
    ((1.0, 1.0, 1.0), "the overall scale (RR, RL and b in proportion)"),
    ((1.0, 1.0, 0.0), "the mean wheel radius (RR and RL together)"),
    ((1.0, -1.0, 0.0), "the wheel-radius ratio RR/RL"),
    ((0.0, 0.0, 1.0), "the wheelbase b"),
    ((1.0, 0.0, 0.0), "the right wheel radius RR"),
    ((0.0, 1.0, 0.0), "the left wheel radius RL"),
)

_PARAMETER_NAMES = ("RR", "RL", "b")


def describe_direction(direction: npt.ArrayLike, nominal: npt.ArrayLike) -> str:
    """A change of the parameters in words, e.g. ``the overall scale (RR, RL and b in proportion)``.

    Args:
        direction: (3,) a change of [RR, RL, b] [m] (its sign and length do not matter).
        nominal: (3,) the nominal [RR, RL, b] [m]: the change is described relative to it.

    Returns:
        A named combination when the relative change is within about 8 degrees of one, else
        the relative change itself (``0.8 dRR/RR - 0.6 db/b``).
    """
    rel = np.asarray(direction, dtype=np.float64) / np.asarray(nominal, dtype=np.float64)
    norm = float(np.linalg.norm(rel))
    if norm == 0.0:
        return "no change"
    rel = rel / norm
    for combination, name in _NAMED_DIRECTIONS:
        c = np.array(combination) / np.linalg.norm(combination)
        if abs(float(c @ rel)) >= 0.99:
            return name
    rel = rel if rel[int(np.argmax(np.abs(rel)))] > 0 else -rel
    text = ""
    for v, name in zip(rel, _PARAMETER_NAMES, strict=True):
        if abs(v) < 0.005:
            continue
        term = f"{abs(v):.2g} d{name}/{name}"
        if not text:
            text = term if v > 0 else f"-{term}"
        else:
            text += f" {'+' if v > 0 else '-'} {term}"
    return text


@dataclass(frozen=True)
class Direction:
    """One principal direction of the runs' information on the parameters.

    In prior-whitened coordinates (C0 = L L^T) the information of the runs is
    L^T A^T V^-1 A L = U diag(lambda) U^T; along column u of U the runs reduce the prior
    variance by the factor 1 / (1 + lambda).

    Attributes:
        change: (3,) the change of [RR, RL, b] that u stands for, L u [m] (unit prior sigma).
        information: lambda, the runs' information in units of the prior's.
        identified: lambda >= :data:`LITTLE_INFORMATION`.
        description: the change in words (:func:`describe_direction`).
    """

    change: FloatArray
    information: float
    identified: bool
    description: str

    @property
    def variance_ratio(self) -> float:
        """Posterior over prior variance along this direction (1 when it keeps the prior)."""
        return 1.0 / (1.0 + self.information) if self.identified else 1.0


@dataclass(frozen=True)
class _Posterior:
    nominal: FloatArray
    cov: FloatArray
    directions: tuple[Direction, ...]


def _posterior(w: Woodbury, root: FloatArray, prior_mean: FloatArray) -> _Posterior:
    """The Gauss-Newton step in prior-whitened coordinates, identifiable directions only.

    z = U_id diag(1 / (1 + lambda_id)) U_id^T c with c = L^T A^T V^-1 (e - A (p0 - p_hat)),
    p = p0 + L z; C = L U diag(d) U^T L^T, d = 1 / (1 + lambda) where identified, else 1.
    """
    q = root.shape[1]
    if q == 0:
        return _Posterior(prior_mean.copy(), np.zeros((3, 3)), ())
    values, vectors = np.linalg.eigh(w.k - np.eye(q))
    values = np.maximum(values, 0.0)
    identified = values >= LITTLE_INFORMATION
    coords = vectors.T @ w.c
    z = vectors @ np.where(identified, coords / (1.0 + values), 0.0)
    keep = np.where(identified, 1.0 / (1.0 + values), 1.0)
    lu = root @ vectors
    cov = (lu * keep) @ lu.T
    directions = tuple(
        Direction(
            change=readonly_copy(lu[:, i]),
            information=float(values[i]),
            identified=bool(identified[i]),
            description=describe_direction(lu[:, i], prior_mean),
        )
        for i in range(q)
    )
    return _Posterior(prior_mean + root @ z, 0.5 * (cov + cov.T), directions)


@dataclass(frozen=True)
class KinematicsFit:
    """RR, RL and b fitted on every fix of every run, with the input as the prior.

    Attributes:
        prior_nominal: (3,) the input's [RR, RL, b] [m].
        prior_cov: (3, 3) the input's C_p [m^2].
        nominal: (3,) the fitted [RR, RL, b] [m].
        cov: (3, 3) their covariance [m^2] (the output's uncertainty and correlation).
        directions: the principal directions of the runs' information (ascending), and
            whether each is identifiable.
        fixed: parameters the input declares exactly known (zero uncertainty): not fitted.
        iterations: re-linearisations done.
        converged: whether they converged.
    """

    prior_nominal: FloatArray
    prior_cov: FloatArray
    nominal: FloatArray
    cov: FloatArray
    directions: tuple[Direction, ...]
    fixed: tuple[str, ...]
    iterations: int
    converged: bool

    @property
    def sigma(self) -> FloatArray:
        """(3,) standard uncertainties of the fitted [RR, RL, b] [m]."""
        return np.sqrt(np.maximum(np.diag(self.cov), 0.0))

    @property
    def not_identified(self) -> tuple[Direction, ...]:
        """The directions the runs cannot determine (they keep the prior)."""
        return tuple(d for d in self.directions if not d.identified)

    @property
    def correlation(self) -> FloatArray:
        """(3, 3) correlation of the fitted parameters (identity where a sigma is zero)."""
        s = self.sigma
        corr = np.eye(3)
        ok = s > 0.0
        corr[np.ix_(ok, ok)] = self.cov[np.ix_(ok, ok)] / np.outer(s[ok], s[ok])
        corr = np.clip(0.5 * (corr + corr.T), -1.0, 1.0)
        np.fill_diagonal(corr, 1.0)
        return corr


# --- the model variances --------------------------------------------------------------


@dataclass(frozen=True)
class ModelEstimate:
    """One model variance: its maximum-likelihood value and interval.

    Attributes:
        key: its params-file key (``xy``, ``heading``, ``right``, ``left``).
        value: the estimate (units of the key: m^2 per m^2 or per m, rad^2..., m^2/m).
        lower: lower end of the profile-likelihood interval.
        upper: upper end (inf when the runs do not bound it).
        standard_error: from the Fisher information at the estimate (NaN on the boundary
            or when not identifiable).
        prior: the input's value.
        identifiable: False when no run's innovations depend on it (it keeps the input's).
        profile: (2, P) the profile likelihood around the estimate: values of the
            variance and 2 (l_max - l_profile) there (chi-square with 1 dof), for figures;
            empty unless asked for (``calibrate(profile_points=...)``) and identifiable.
    """

    key: str
    value: float
    lower: float
    upper: float
    standard_error: float
    prior: float
    identifiable: bool
    profile: FloatArray = dataclasses.field(default_factory=lambda: readonly_copy(np.zeros((2, 0))))


@dataclass(frozen=True)
class ModelFit:
    """The model variances of one form fitted by maximum likelihood.

    Attributes:
        form: the model form.
        estimates: one per key of the form.
        confidence: of the intervals.
        log_likelihood: the stacked log likelihood at the estimate.
        log_likelihood_prior: at the input's variances (same linearisation).
        converged: whether Fisher scoring converged.
    """

    form: ModelForm
    estimates: tuple[ModelEstimate, ...]
    confidence: float
    log_likelihood: float
    log_likelihood_prior: float
    converged: bool

    @property
    def model(self) -> ModelUncertainty:
        """The fitted model term."""
        return _model(self.form, [e.value for e in self.estimates])


def _standard_errors(info: FloatArray, theta: FloatArray, usable: BoolArray) -> FloatArray:
    se = np.full(theta.shape[0], math.nan)
    idx = np.flatnonzero(usable & (theta > 0.0))
    if idx.size:
        try:
            cov = np.linalg.inv(info[np.ix_(idx, idx)])
            se[idx] = np.sqrt(np.maximum(np.diag(cov), 0.0))
        except np.linalg.LinAlgError:
            pass
    return se


def _initial_theta(stacked: _Stacked, prior: FloatArray) -> FloatArray:
    """A start for Fisher scoring: the input's variances where positive, else a moment guess."""
    if np.all(prior[stacked.identifiable] > 0.0):
        return prior.copy()
    w = stacked.pieces(np.maximum(prior, 0.0))
    guess = np.maximum(prior, 0.0)
    scale = 1e-6 if w is None else max(w.d2 / max(stacked.size, 1), 1.0) * 1e-6
    guess[(guess <= 0.0) & stacked.identifiable] = scale
    return guess


# --- calibration --------------------------------------------------------------------


@dataclass(frozen=True)
class Calibration:
    """The result of :func:`calibrate`.

    Attributes:
        params_in: the input params (the prior).
        params: the calibrated params: the input with what was fitted replaced.
        fit: what was fitted.
        method: the method of the before/after verification (the fit is first order).
        integration: the scheme of each step.
        confidence: of the intervals and of the verification's ellipses.
        runs: how many runs were used.
        observations: N, the stacked innovations (the known axes of every compared fix).
        model: the model fit (None unless fitted).
        kinematics: the parameter fit (None unless fitted).
        umbmark: the UMBmark summary of the square runs (None without any).
        umbmark_after: the same squares' return errors with the calibrated params (what is
            left of the systematic error), None without squares.
        before: the runs verified with the input params, as one vehicle's.
        after: the same runs verified with the calibrated params (in-sample).
        notes: remarks for the report.
    """

    params_in: RobotParams
    params: RobotParams
    fit: Fit
    method: Method
    integration: Integration
    confidence: float
    runs: int
    observations: int
    model: ModelFit | None
    kinematics: KinematicsFit | None
    umbmark: Umbmark | None
    umbmark_after: Umbmark | None
    before: VerifyResult
    after: VerifyResult
    notes: tuple[str, ...]


def _fit_model(
    stacked: _Stacked, theta: FloatArray, prior: FloatArray
) -> tuple[FloatArray, float, bool]:
    """Maximum likelihood of the model variances, from ``theta`` (the input's where unknown)."""
    free = np.ones(theta.shape[0], dtype=bool)
    start = _feasible_start(stacked, _initial_theta(stacked, theta), free)
    theta, ll, converged = _maximise(stacked, start, free)
    return np.where(stacked.identifiable, theta, prior), ll, converged


def _profile_curve(
    stacked: _Stacked,
    theta: FloatArray,
    ll: float,
    j: int,
    interval: tuple[float, float],
    prior: float,
    points: int,
) -> FloatArray:
    """(2, P): variances from 0 (or half the lower end) to 1.5 times the upper end of the
    interval, widened to take in the input's value when it lies within three times the
    upper end, and the profile deviance 2 (l_max - l_p) at each."""
    lower, upper = interval
    t_hat = float(theta[j])
    top = 1.5 * upper if math.isfinite(upper) else 3.0 * max(t_hat, 1e-12)
    bottom = 0.0 if lower <= 0.0 or not math.isfinite(lower) else 0.5 * lower
    if 0.0 < prior <= 2.0 * top:
        bottom, top = min(bottom, 0.8 * prior), max(top, 1.2 * prior)
    grid = np.unique(np.append(np.linspace(bottom, top, points), t_hat))
    deviance = _profile(stacked, theta, ll, j)
    return np.array([grid, [max(deviance(float(t)), 0.0) for t in grid]])


def _model_result(
    stacked: _Stacked,
    theta: FloatArray,
    ll: float,
    converged: bool,
    form: ModelForm,
    prior: FloatArray,
    confidence: float,
    profile_points: int,
) -> ModelFit:
    """The estimates at the maximum ``theta`` with their profile-likelihood intervals (and
    ``profile_points`` points of each profile, for figures)."""
    _, _, info = stacked.score(theta)
    se = _standard_errors(info, theta, stacked.identifiable)
    estimates = []
    for j, key in enumerate(MODEL_KEYS[form]):
        if stacked.identifiable[j]:
            scale = se[j]
            if not math.isfinite(scale) and info[j, j] > 0.0:
                scale = 1.0 / math.sqrt(info[j, j])
            lower, upper = _profile_interval(stacked, theta, ll, j, confidence, scale)
            profile = (
                _profile_curve(
                    stacked, theta, ll, j, (lower, upper), float(prior[j]), profile_points
                )
                if profile_points
                else np.zeros((2, 0))
            )
        else:
            lower, upper = math.nan, math.nan
            profile = np.zeros((2, 0))
        estimates.append(
            ModelEstimate(
                key=key,
                value=float(theta[j]),
                lower=float(lower),
                upper=float(upper),
                standard_error=float(se[j]),
                prior=float(prior[j]),
                identifiable=bool(stacked.identifiable[j]),
                profile=readonly_copy(profile),
            )
        )
    return ModelFit(
        form=form,
        estimates=tuple(estimates),
        confidence=confidence,
        log_likelihood=ll,
        log_likelihood_prior=stacked.log_likelihood(prior),
        converged=converged,
    )


def _square(run: CalibrationRun, params: RobotParams, lin: _Linearised) -> SquareRun | None:
    """The run as a UMBmark square judged by ``params`` (linearised with them), or None."""
    end = int(run.series.marks[-1])
    return square_run(
        run.source, run.series.n_right[:end], run.series.n_left[:end], run.start.pose,
        lin.pose[-1], run.fix_pose[-1], params,
    )  # fmt: skip


def _verified(
    logs: Sequence[Log],
    params: RobotParams,
    method: Method,
    integration: Integration,
    confidence: float,
    alpha: float,
    start: StartSpec | None,
) -> VerifyResult:
    runs = [
        check_run(
            log, params, method, integration=integration, confidence=confidence, index=i,
            start=start,
        )
        for i, log in enumerate(logs)
    ]  # fmt: skip
    result = summarize(
        runs, method=method, integration=integration, confidence=confidence, alpha=alpha
    )
    return with_same_robot(result, params)


def calibrate(
    logs: Sequence[Log],
    params: RobotParams,
    *,
    fit: Fit = Fit.ALL,
    form: ModelForm | None = None,
    method: Method = DEFAULT_METHOD,
    integration: Integration | None = None,
    confidence: float = 0.95,
    alpha: float = 0.05,
    profile_points: int = 0,
    start: StartSpec | None = None,
) -> Calibration:
    """Calibrate the model uncertainty and the kinematic parameters on runs of one vehicle.

    Args:
        logs: the runs, each with a fix at its start and at least one later fix.
        params: the input params: the prior of RR, RL, b (nominal and uncertainty), the
            model form, and everything that is kept.
        fit: what to estimate.
        form: the model form to fit (default: the input's); its variances start from
            the input's when the form is the same.
        method: EXACT or SIGMA, for the before/after verification (the fit itself is the
            exact method's first-order model; SIGMA has the same A_k and P_k).
        integration: the scheme of each step; default the method's.
        confidence: of the intervals and of the verification's ellipses.
        alpha: significance of the verification's tests.
        profile_points: keep this many points of each model variance's profile likelihood
            (:attr:`ModelEstimate.profile`, for figures); 0 keeps none.
        start: how the runs start (the start flags: a heading their first fixes do not
            know); None: at the first fix, which must know every axis.

    Raises:
        CalibrationError: no runs, the paper's method, or results that are not plausible.
        LogFormatError: a log without usable fixes.
    """
    if method is Method.PAPER:
        raise CalibrationError(
            "calibration needs the sensitivities A_k of the exact method, which the paper's"
            " method (--method paper) does not have: use --method exact or sigma"
        )
    if not logs:
        raise CalibrationError("calibration needs at least one run")
    scheme = default_integration(method) if integration is None else integration
    model_form = params.model.form if form is None else form
    prior_theta = _model_values(params.model) if model_form is params.model.form else np.zeros(2)
    runs = [prepare_run(log, params, integration=scheme, start=start) for log in logs]
    p0 = params.nominal
    c0 = params.cov_params
    root = cov_root(c0)
    zero_sigma = tuple(n for n, s in zip(_PARAMETER_NAMES, params.sigma, strict=True) if s == 0.0)

    p_hat = p0.copy()
    theta = prior_theta.copy()
    ll, model_converged = math.nan, True
    posterior: _Posterior | None = None
    converged = not fit.kinematics
    iterations = 0
    first: list[_Linearised] = []
    for iterations in range(1, _MAX_OUTER + 1):  # noqa: B007 (read after the loop)
        linearised = [_linearise(r, params.with_nominal(p_hat), model_form, scheme) for r in runs]
        first = first or linearised
        stacked = _Stacked(linearised, p0 - p_hat, root)
        theta_before = theta.copy()
        if fit.model:
            theta, ll, model_converged = _fit_model(stacked, theta, prior_theta)
        if not fit.kinematics:
            break
        w = stacked.pieces(theta)
        if w is None:
            raise CalibrationError(
                "the stacked covariance of the runs is singular with the model variances"
                f" {', '.join(f'{v:g}' for v in theta)}: give the fixes a covariance or fit"
                " the model too"
            )
        posterior = _posterior(w, root, p0)
        sigma = np.sqrt(np.maximum(np.diag(posterior.cov), 0.0))
        moved = np.abs(posterior.nominal - p_hat) <= _OUTER_TOLERANCE * np.maximum(
            sigma, 1e-12 * p0
        )
        settled = np.abs(theta - theta_before) <= _OUTER_TOLERANCE * np.maximum(
            np.abs(theta), 1e-300
        )
        p_hat = posterior.nominal
        if bool(np.all(moved)) and bool(np.all(settled)):
            converged = True
            break

    notes: list[str] = []
    out = params
    model_fit: ModelFit | None = None
    if fit.model:
        too_large = [
            (key, v) for key, v in zip(MODEL_KEYS[model_form], theta, strict=True)
            if v >= MAX_MODEL_VARIANCE
        ]  # fmt: skip
        if too_large:
            key, value = too_large[0]
            raise CalibrationError(
                f"the runs imply a model variance {key} = {value:.3g}, which is not plausible"
                " (a standard deviation as large as the motion): are the fixes in the"
                " odometry's frame, and the params those of this vehicle?"
            )
        # The intervals at the last linearisation (the fit has converged there).
        model_fit = _model_result(
            stacked, theta, ll, model_converged, model_form, prior_theta, confidence,
            profile_points,
        )  # fmt: skip
        out = out.with_uncertainty(model=model_fit.model)
        if not model_converged:
            notes.append("the maximum-likelihood iteration of the model variances did not converge")
    kinematics: KinematicsFit | None = None
    if fit.kinematics and posterior is not None:
        kinematics = KinematicsFit(
            prior_nominal=readonly_copy(p0),
            prior_cov=readonly_copy(c0),
            nominal=readonly_copy(posterior.nominal),
            cov=readonly_copy(posterior.cov),
            directions=posterior.directions,
            fixed=zero_sigma,
            iterations=iterations,
            converged=converged,
        )
        out = out.with_nominal(kinematics.nominal).with_uncertainty(
            sigma=kinematics.sigma, correlation=kinematics.correlation
        )
        if not converged:
            notes.append(
                f"the parameter fit did not converge in {iterations} re-linearisations; the"
                " result is the last iterate"
            )
    found = [_square(run, params, lin) for run, lin in zip(runs, first, strict=True)]
    summary = umbmark([s for s in found if s is not None], params)
    summary_after = None
    if summary is not None:  # the same squares' return errors with the calibrated params
        again = [
            _square(run, out, _linearise(run, out, model_form, scheme))
            for run, square in zip(runs, found, strict=True)
            if square is not None
        ]
        summary_after = umbmark([s for s in again if s is not None], out)
    before = _verified(logs, params, method, scheme, confidence, alpha, start)
    after = _verified(logs, out, method, scheme, confidence, alpha, start)
    return Calibration(
        params_in=params,
        params=out,
        fit=fit,
        method=method,
        integration=scheme,
        confidence=confidence,
        runs=len(runs),
        observations=sum(r.observations for r in runs),
        model=model_fit,
        kinematics=kinematics,
        umbmark=summary,
        umbmark_after=summary_after,
        before=before,
        after=after,
        notes=tuple(notes),
    )
