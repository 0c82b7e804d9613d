"""Re-integrating the same recorded counts with many parameter sets, fast (the paper's eq. 6).

Every Monte Carlo run keeps the log's counts and changes the parameters p_i =
[RR_i, RL_i, b_i] (and, optionally, its start pose). Dead reckoning each run step by
step (:func:`odocov.propagation.kinematics.dead_reckon`) costs a sine and a cosine per
run and step; this module gets the same endpoints from a few matrix products.

With the wheel rotations aR_k = 2 pi nR_k / n0 and their sums CR_k before step k
(likewise aL, CL), alpha = RR/b and beta = RL/b, the heading before step k and the
step's turn are linear in (alpha, beta)::

    theta_k = theta_0 + alpha CR_k - beta CL_k          dtheta_k = alpha aR_k - beta aL_k

and every scheme moves the pose by ds_k e^{i psi_k} c(dtheta_k) (x + i y as a complex
number), with ds_k = (RR aR_k + RL aL_k) / 2, the direction psi_k = theta_k + phi dtheta_k
and the factor c::

    euler     phi = 0     c = 1
    midpoint  phi = 1/2   c = 1
    arc       phi = 1/2   c(t) = sin(t/2) / (t/2)       (the chord over the arc)

A run differs from the nominal one (hat) by x = alpha - alpha_hat, y = beta - beta_hat.
Over a block of steps s..e-1 its direction is the nominal one turned by the run's
offset at the block start, eps_s = x CR_s - y CL_s, and by a small offset that grows
inside the block, x dR_k - y dL_k with dR_k = CR_k - CR_s + phi aR_k. So the block's
move is::

    e^{i eps_s} sum_{a+c<=D} x^a y^c (RR/2 MR[a,c] + RL/2 ML[a,c])

where the moments MR[a,c] = sum_k aR_k e^{i psi_hat_k} G_k[a,c] (ML with aL_k) hold the
Taylor coefficients G_k of e^{i (x dR_k - y dL_k)} c(dtheta_hat_k + x aR_k - y aL_k) in
(x, y): products of (i dR_k)^a / a! (-i dL_k)^c / c! and, for ``arc``, of the chord
factor's derivatives. The moments depend on the log only, the monomials x^a y^c on the
run only: one small matrix product per block instead of a sine and a cosine per step.

The series is cut at total degree D, and the blocks are cut so that the rest is below
:data:`SERIES_TOLERANCE` of each step's travel: every coefficient of both factors is
bounded by that of an exponential (|c^(m)| <= 1/(m+1) for each scheme, as c is an
average of e^{i t s} over s in [0, 1] or a point of it), so what the cut leaves out is
at most sum_{n>D} R^n / n! of the travel, with R = max_k ((|dR_k| + |aR_k|) |x| +
(|dL_k| + |aL_k|) |y|) over the block and the runs of a chunk. Nothing is left out
statistically: each run's pose equals its direct re-integration to about 1e-15 of the
path length (the tests compare with :func:`~odocov.propagation.kinematics.dead_reckon`,
all three schemes, to 1e-12).

:func:`direct_deviations` is the direct re-integration in blocks, with model noise
drawn on every step (the noise of :mod:`odocov.propagation` made real): the heading
noise of one step turns every later step, which no series in the parameters can
follow.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.params import ModelForm, ModelUncertainty
from odocov.propagation.kinematics import (
    TWO_PI,
    Integration,
    displacement,
    heading_at,
    increment,
)

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
IndexArray = npt.NDArray[np.intp]

__all__ = [
    "SERIES_TOLERANCE",
    "BlockPlan",
    "ModelNoise",
    "RunPath",
    "direct_deviations",
    "make_plan",
    "series_deviations",
]

#: What the cut series may leave out, relative to each step's travel: below the
#: rounding of one addition.
SERIES_TOLERANCE = 1e-16
#: The highest total degree of the series (C(D+2, 2) = 153 monomials). A block longer
#: than the tolerance allows at this degree is split; a single step beyond it (a
#: parameter error of tens of per cent) is dead-reckoned directly.
MAX_DEGREE = 16
#: Steps summed into a block's moments at a time (bounds the (terms x steps) array).
MOMENT_STEPS = 2048
#: Steps of one block of the direct re-integration (bounds its (runs x steps) arrays).
DIRECT_STEPS = 64


def _tail(radius: float, degree: int) -> float:
    """sum_{n > degree} R^n / n! <= R^(D+1) / (D+1)! e^R."""
    return radius ** (degree + 1) / math.factorial(degree + 1) * math.exp(radius)


def _radius_for(degree: int) -> float:
    """The largest R whose series tail beyond ``degree`` stays within the tolerance."""
    lo, hi = 0.0, 8.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _tail(mid, degree) <= SERIES_TOLERANCE else (lo, mid)
    return lo


#: R allowed at each degree 0..MAX_DEGREE (increasing).
_RADIUS = np.array([_radius_for(d) for d in range(MAX_DEGREE + 1)])


def _degree_for(radius: float) -> int | None:
    """The smallest degree whose tail at ``radius`` is within the tolerance, or None."""
    if radius <= 0.0:
        return 0
    d = int(np.searchsorted(_RADIUS, radius, side="left"))
    return d if d <= MAX_DEGREE else None


def _terms(degree: int) -> list[tuple[int, int]]:
    """Exponents (a, c) of x^a y^c by total degree, so that every degree is a prefix."""
    return [(n - c, c) for n in range(degree + 1) for c in range(n + 1)]


def _term_count(degree: int) -> int:
    return (degree + 1) * (degree + 2) // 2


def _chord_derivatives(half_turn: FloatArray, degree: int) -> FloatArray:
    """f^(m)(u) / m! for f(u) = sin(u)/u, m = 0..degree, at each u: (degree + 1, n).

    From the series f = sum_j (-1)^j u^2j / (2j+1)!, whose m-th derivative over m! is
    sum_j (-1)^j C(2j, m) u^(2j-m) / (2j+1)!, summed until its terms are below 1e-18.
    """
    u = half_turn
    largest = float(np.max(np.abs(u))) if u.size else 0.0
    out = np.zeros((degree + 1, u.shape[0]))
    powers = [np.ones_like(u)]
    j = 0
    while True:
        while len(powers) <= 2 * j:
            powers.append(powers[-1] * u)
        coefficient = (-1.0) ** j / math.factorial(2 * j + 1)
        for m in range(min(degree, 2 * j) + 1):
            out[m] += coefficient * math.comb(2 * j, m) * powers[2 * j - m]
        size = largest ** (2 * j) / math.factorial(2 * j + 1) * math.comb(2 * j, min(degree, j))
        if 2 * j >= degree and size < 1e-18:
            return out
        j += 1


@dataclass(frozen=True)
class RunPath:
    """The recorded counts of a run and what every re-integration of them shares.

    Attributes:
        integration: the scheme of each step.
        nominal: (3,) p_hat = [RR, RL, b] [m].
        heading0: theta_0, the nominal start heading [rad].
        a_r, a_l: (N,) wheel rotation of each step [rad].
        turn_r, turn_l: (N+1,) wheel rotation summed before each step and at the end [rad].
        direction: (N,) e^{i psi_k} of the nominal run's moves.
        turn: (N,) the nominal heading change of each step [rad].
        travel: (N+1,) prefix sums of |aR_k| and |aL_k| (for cutting blocks), (2, N+1).
    """

    integration: Integration
    nominal: FloatArray
    heading0: float
    a_r: FloatArray
    a_l: FloatArray
    turn_r: FloatArray
    turn_l: FloatArray
    direction: ComplexArray
    turn: FloatArray
    travel: FloatArray

    @property
    def steps(self) -> int:
        """N, the number of steps."""
        return int(self.a_r.shape[0])

    @property
    def phi(self) -> float:
        """phi: the move's direction is the heading plus phi times the step's turn."""
        return 0.0 if self.integration is Integration.EULER else 0.5

    @staticmethod
    def of(
        n_right: npt.ArrayLike,
        n_left: npt.ArrayLike,
        nominal: npt.ArrayLike,
        counts_per_revolution: float,
        integration: Integration,
        heading0: float = 0.0,
    ) -> RunPath:
        """The shared part of re-integrating these counts.

        Args:
            n_right, n_left: (N,) counts per step.
            nominal: [RR, RL, b] [m].
            counts_per_revolution: n0.
            integration: the scheme of each step.
            heading0: theta_0, the nominal start heading [rad].
        """
        nr = np.asarray(n_right, dtype=np.float64).reshape(-1)
        nl = np.asarray(n_left, dtype=np.float64).reshape(-1)
        scale = TWO_PI / counts_per_revolution
        # Summed in order, as dead_reckon does: exact for integer counts.
        turn_r = scale * np.cumsum(np.concatenate(([0.0], nr)))
        turn_l = scale * np.cumsum(np.concatenate(([0.0], nl)))
        a_r, a_l = scale * nr, scale * nl
        p = np.asarray(nominal, dtype=np.float64).reshape(3)
        rr, rl, b = (float(v) for v in p)
        heading = heading_at(heading0, rr, rl, b, turn_r[:-1], turn_l[:-1])
        turn = (rr * a_r - rl * a_l) / b
        psi = heading + (0.0 if integration is Integration.EULER else 0.5) * turn
        travel = np.cumsum(np.stack((np.abs(a_r), np.abs(a_l))), axis=1)
        travel = np.concatenate((np.zeros((2, 1)), travel), axis=1)
        return RunPath(
            integration=integration,
            nominal=p,
            heading0=float(heading0),
            a_r=a_r,
            a_l=a_l,
            turn_r=turn_r,
            turn_l=turn_l,
            direction=np.cos(psi) + 1j * np.sin(psi),
            turn=turn,
            travel=travel,
        )


@dataclass(frozen=True)
class _Block:
    """Steps start..stop-1, their series degree and moments (terms, 4): Re, Im of MR, ML."""

    start: int
    stop: int
    degree: int
    moments: FloatArray


def _moments(path: RunPath, start: int, stop: int, degree: int, w_radius: float) -> FloatArray:
    """MR and ML of steps start..stop-1 to total degree ``degree`` (module docstring)."""
    terms = _terms(degree)
    total = np.zeros((len(terms), 2), dtype=np.complex128)
    phi = path.phi
    for lo in range(start, stop, MOMENT_STEPS):
        hi = min(lo + MOMENT_STEPS, stop)
        a_r, a_l = path.a_r[lo:hi], path.a_l[lo:hi]
        d_r = path.turn_r[lo:hi] - path.turn_r[start] + phi * a_r
        d_l = path.turn_l[lo:hi] - path.turn_l[start] + phi * a_l
        # e^{i(x dR - y dL)} = sum_a (i dR)^a / a! x^a  sum_c (-i dL)^c / c! y^c
        e_x = [np.ones(hi - lo, dtype=np.complex128)]
        e_y = [np.ones(hi - lo, dtype=np.complex128)]
        for k in range(1, degree + 1):
            e_x.append(e_x[-1] * (1j * d_r) / k)
            e_y.append(e_y[-1] * (-1j * d_l) / k)
        if path.integration is Integration.ARC:
            coefficients = _arc_coefficients(path, lo, hi, degree, w_radius, e_x, e_y)
        else:
            coefficients = [e_x[a] * e_y[c] for a, c in terms]
        g = np.array(coefficients)  # (terms, steps)
        weights = path.direction[lo:hi]
        total[:, 0] += g @ (a_r * weights)
        total[:, 1] += g @ (a_l * weights)
    return np.stack((total[:, 0].real, total[:, 0].imag, total[:, 1].real, total[:, 1].imag), 1)


def _arc_coefficients(
    path: RunPath,
    lo: int,
    hi: int,
    degree: int,
    w_radius: float,
    e_x: list[ComplexArray],
    e_y: list[ComplexArray],
) -> list[ComplexArray]:
    """The coefficients of e^{i(x dR - y dL)} f((dtheta_hat + w)/2), w = x aR - y aL.

    The chord factor's series in w is cut where its terms, bounded by (|w|/2)^m / m!,
    fall below a thousandth of the tolerance (two or three terms at a typical step).
    """
    chord_degree = 0
    while (
        chord_degree < degree
        and (0.5 * w_radius) ** (chord_degree + 1) / math.factorial(chord_degree + 1)
        > 1e-3 * SERIES_TOLERANCE
    ):
        chord_degree += 1
    a_r, a_l = path.a_r[lo:hi], path.a_l[lo:hi]
    derivative = _chord_derivatives(0.5 * path.turn[lo:hi], chord_degree)
    # f((T + w)/2) = sum_m f^(m)(T/2)/m! (w/2)^m, w^m = sum_p C(m,p) (x aR)^p (-y aL)^(m-p)
    chord: dict[tuple[int, int], FloatArray] = {}
    for m in range(chord_degree + 1):
        for p in range(m + 1):
            chord[(p, m - p)] = (
                derivative[m] * 0.5**m * math.comb(m, p) * a_r**p * (-a_l) ** (m - p)
            )
    out = []
    for a, c in _terms(degree):
        acc = np.zeros(hi - lo, dtype=np.complex128)
        for (p, q), value in chord.items():
            if p <= a and q <= c:
                acc += e_x[a - p] * e_y[c - q] * value
        out.append(acc)
    return out


class BlockPlan:
    """The blocks of one chunk's bound (x_max, y_max) and their moments, made once.

    Chunks whose bounds round up to the same power of two share a plan, so the moments
    are computed a few times per run at most.
    """

    def __init__(self, path: RunPath, cuts: IndexArray) -> None:
        self.path = path
        self.cuts = cuts
        self._plans: dict[tuple[float, float], list[_Block] | None] = {}
        self._lock = threading.Lock()

    def blocks(self, x_max: float, y_max: float) -> list[_Block] | None:
        """The blocks for runs with |x| <= x_max, |y| <= y_max; None when a single step
        needs more than MAX_DEGREE (then the chunk is re-integrated directly)."""
        key = (_round_up(x_max), _round_up(y_max))
        with self._lock:
            if key in self._plans:
                return self._plans[key]
        plan = self._make(*key)
        with self._lock:
            self._plans[key] = plan
        return plan

    def _make(self, x_max: float, y_max: float) -> list[_Block] | None:
        path = self.path
        # R <= (travel_R(s, e) + max|aR|) x_max + (travel_L(s, e) + max|aL|) y_max: the
        # in-block offset |dR_k| never exceeds the wheel travel since the block start.
        reach = path.travel[0] * x_max + path.travel[1] * y_max
        step_r = float(np.max(np.abs(path.a_r))) if path.steps else 0.0
        step_l = float(np.max(np.abs(path.a_l))) if path.steps else 0.0
        own = step_r * x_max + step_l * y_max
        w_radius = own
        blocks: list[_Block] = []
        for first, last in zip(self.cuts[:-1], self.cuts[1:], strict=True):
            start = int(first)
            while start < last:
                budget = _RADIUS[-1] - own
                stop = int(np.searchsorted(reach, reach[start] + budget, side="right")) - 1
                stop = min(max(stop, start + 1), int(last))
                radius = float(reach[stop] - reach[start]) + own
                degree = _degree_for(radius)
                if degree is None:
                    return None
                blocks.append(
                    _Block(start, stop, degree, _moments(path, start, stop, degree, w_radius))
                )
                start = stop
        return blocks


def _round_up(value: float) -> float:
    """The next power of two at or above ``value`` (0 stays 0)."""
    if value <= 0.0 or not math.isfinite(value):
        return value
    return float(2.0 ** math.ceil(math.log2(value)))


def _monomials(x: FloatArray, y: FloatArray, degree: int) -> FloatArray:
    """(terms, m) x^a y^c in the order of :func:`_terms`."""
    m = x.shape[0]
    px = np.empty((degree + 1, m))
    py = np.empty((degree + 1, m))
    px[0] = 1.0
    py[0] = 1.0
    for k in range(1, degree + 1):
        np.multiply(px[k - 1], x, out=px[k])
        np.multiply(py[k - 1], y, out=py[k])
    z = np.empty((_term_count(degree), m))
    for t, (a, c) in enumerate(_terms(degree)):
        np.multiply(px[a], py[c], out=z[t])
    return z


def _turn_rates(path: RunPath, rows: FloatArray) -> tuple[FloatArray, FloatArray]:
    """x = RR/b - RR_hat/b_hat and y = RL/b - RL_hat/b_hat of each run, without cancellation."""
    rr0, rl0, b0 = (float(v) for v in path.nominal)
    d_rr, d_rl, d_b = rows[:, 0] - rr0, rows[:, 1] - rl0, rows[:, 2] - b0
    b = rows[:, 2]
    return (d_rr * b0 - rr0 * d_b) / (b * b0), (d_rl * b0 - rl0 * d_b) / (b * b0)


def _heading_deviation(
    x: FloatArray, y: FloatArray, path: RunPath, index: IndexArray
) -> FloatArray:
    """(m, K) theta_k - theta_hat_k = x CR_k - y CL_k at the wanted steps."""
    return x[:, None] * path.turn_r[index] - y[:, None] * path.turn_l[index]


def series_deviations(
    path: RunPath,
    plan: BlockPlan,
    rows: FloatArray,
    start: FloatArray | None,
    index: IndexArray,
) -> FloatArray:
    """Poses of the runs minus the nominal poses at the wanted steps, by the series.

    Args:
        path: the counts.
        plan: the blocks of this path, cut at ``index`` (:func:`make_plan`).
        rows: (m, 3) [RR, RL, b] of each run [m].
        start: (m, 3) each run's start pose minus the nominal start, or None (all zero).
        index: (K,) step indices 0..N, increasing, the plan's cuts among them.

    Returns:
        (m, K, 3) deviations [m, m, rad] from the nominal run of the same start.
    """
    m = rows.shape[0]
    x, y = _turn_rates(path, rows)
    x_max = float(np.max(np.abs(x))) if m else 0.0
    y_max = float(np.max(np.abs(y))) if m else 0.0
    blocks = plan.blocks(x_max, y_max)
    if blocks is None:  # a parameter error too large for the series: step by step
        return direct_deviations(path, rows, start, index)
    degree = max((blk.degree for blk in blocks), default=0)
    z = _monomials(x, y, degree)
    half_rr, half_rl = 0.5 * rows[:, 0], 0.5 * rows[:, 1]
    rr0, rl0 = 0.5 * float(path.nominal[0]), 0.5 * float(path.nominal[1])
    h_start = np.zeros(m) if start is None else start[:, 2]
    out = np.zeros((m, index.shape[0], 3))
    move = np.zeros(m, dtype=np.complex128)  # deviation of x + i y so far
    at = {int(k): j for j, k in enumerate(index)}
    for blk in blocks:
        count = _term_count(blk.degree)
        # einsum, not matmul: a threaded BLAS costs more to wake than this product takes.
        v = np.einsum("tj,tm->jm", blk.moments, z[:count])
        nominal_r = complex(blk.moments[0, 0], blk.moments[0, 1])
        nominal_l = complex(blk.moments[0, 2], blk.moments[0, 3])
        offset = h_start + x * path.turn_r[blk.start] - y * path.turn_l[blk.start]
        rotation = np.cos(offset) + 1j * np.sin(offset)
        ours = half_rr * (v[0] + 1j * v[1]) + half_rl * (v[2] + 1j * v[3])
        move += rotation * ours - (rr0 * nominal_r + rl0 * nominal_l)
        if blk.stop in at:
            j = at[blk.stop]
            out[:, j, 0], out[:, j, 1] = move.real, move.imag
    out[:, :, 2] = _heading_deviation(x, y, path, index) + h_start[:, None]
    if start is not None:
        out[:, :, :2] += start[:, None, :2]
    return out


def make_plan(path: RunPath, index: IndexArray) -> BlockPlan:
    """The block plan of ``path`` with cuts at the wanted steps."""
    cuts = np.unique(np.concatenate(([0], index, [path.steps]))).astype(np.intp)
    return BlockPlan(path, cuts)


@dataclass(frozen=True)
class ModelNoise:
    """The model uncertainty drawn on every step (the noise the propagations' P_k describes).

    Attributes:
        model: the form and its variances (params ``[uncertainty.model]``).
        wheelbase_m: nominal b, for the wheel form's heading noise [m].
    """

    model: ModelUncertainty
    wheelbase_m: float

    @property
    def is_zero(self) -> bool:
        """True when the model adds nothing."""
        return self.model.is_zero


def _step_noise_scales(
    noise: ModelNoise, path: RunPath, lo: int, hi: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per-step standard deviations of the noise of steps lo..hi-1.

    Returns (sd_a, sd_b, sd_xy): for the increment forms sd_a is the heading noise
    sqrt(q_k xi_heading) and sd_xy the x, y noise sqrt(q_k xi_xy); for the wheel form
    sd_a, sd_b are the right and left wheel travel noise sqrt(k |s|) [m].
    """
    rr, rl, b = (float(v) for v in path.nominal)
    s_r, s_l = rr * path.a_r[lo:hi], rl * path.a_l[lo:hi]
    m = noise.model
    if m.form is ModelForm.WHEEL:
        zero = np.zeros(hi - lo)
        return np.sqrt(m.right * np.abs(s_r)), np.sqrt(m.left * np.abs(s_l)), zero
    ds, dtheta = 0.5 * (s_r + s_l), (s_r - s_l) / b
    heading = heading_at(path.heading0, rr, rl, b, path.turn_r[lo:hi], path.turn_l[lo:hi])
    inc = increment(ds, dtheta, heading, path.integration)
    norm_sq = inc.length * inc.length + dtheta * dtheta  # |Phi_k|^2, as the propagation
    q = norm_sq if m.form is ModelForm.INCREMENT_SQUARED else np.sqrt(norm_sq)
    return np.sqrt(q * m.heading), np.zeros(hi - lo), np.sqrt(q * m.xy)


def direct_deviations(
    path: RunPath,
    rows: FloatArray,
    start: FloatArray | None,
    index: IndexArray,
    noise: ModelNoise | None = None,
    normal: Callable[[tuple[int, int]], FloatArray] | None = None,
) -> FloatArray:
    """Poses of the runs minus the nominal poses, re-integrated step by step.

    Each step is the scheme's own (:func:`odocov.propagation.kinematics.displacement`),
    the heading taken from the counts summed since the start, as in
    :func:`~odocov.propagation.kinematics.dead_reckon`. With ``noise`` every step also
    draws its model noise: for the increment forms a heading error of variance
    q_k xi_heading after the step (it turns all later steps) and x, y errors of q_k xi_xy
    (which only add up, so their sum between wanted steps is drawn at once); for the
    wheel form errors of variance k |s| on each wheel's travel (which change the step
    and its turn).

    Args:
        path: the counts.
        rows: (m, 3) [RR, RL, b] of each run [m].
        start: (m, 3) each run's start pose minus the nominal start, or None.
        index: (K,) step indices 0..N, increasing.
        noise: the model noise to draw, or None.
        normal: draws standard normal numbers of a shape (the runs' generator), in the
            order: per block of DIRECT_STEPS steps the (m, steps) heading or right-wheel
            noise [and the left-wheel noise], then per wanted step the (m, 2) x, y sums.

    Returns:
        (m, K, 3) deviations [m, m, rad].
    """
    m = rows.shape[0]
    n = path.steps
    noisy = noise is not None and not noise.is_zero
    if noisy and normal is None:
        raise ValueError("drawing model noise needs a generator of normal numbers")
    rr, rl, b = rows[:, 0:1], rows[:, 1:2], rows[:, 2:3]
    rr0, rl0, b0 = (float(v) for v in path.nominal)
    h0 = path.heading0
    h_start = np.zeros((m, 1)) if start is None else start[:, 2:3]
    wheel = noisy and noise is not None and noise.model.form is ModelForm.WHEEL
    out = np.zeros((m, index.shape[0], 3))
    move = np.zeros((m, 2))  # deviation of x, y before the block
    drift = np.zeros((m, 1))  # heading noise summed before the block
    xy_var = np.zeros(index.shape[0])  # x, y noise variance summed up to each wanted step
    done = 0
    for lo in range(0, n, DIRECT_STEPS):
        hi = min(lo + DIRECT_STEPS, n)
        a_r, a_l = path.a_r[lo:hi], path.a_l[lo:hi]
        s_r, s_l = rr * a_r, rl * a_l
        extra = np.zeros((m, hi - lo))  # heading noise of each step (after it)
        if noisy and noise is not None and normal is not None:
            sd_a, sd_b, sd_xy = _step_noise_scales(noise, path, lo, hi)
            if wheel:
                n_r = sd_a * normal((m, hi - lo))
                n_l = sd_b * normal((m, hi - lo))
                s_r, s_l = s_r + n_r, s_l + n_l
                extra = (n_r - n_l) / b
            else:
                extra = sd_a * normal((m, hi - lo))
                var_steps = np.cumsum(sd_xy * sd_xy)
                inside = (index > lo) & (index <= hi)
                xy_var[inside] += var_steps[index[inside] - lo - 1]
                xy_var[index > hi] += var_steps[-1] if var_steps.size else 0.0
        dtheta = (s_r - s_l) / b  # with wheel noise, the noisy turn of the step itself
        # heading before each step: the run's counts, its start error, and the heading
        # noise of all earlier steps
        before = drift + np.cumsum(extra, axis=1) - extra
        heading = heading_at(h0, rr, rl, b, path.turn_r[lo:hi], path.turn_l[lo:hi])
        heading = heading + h_start + before
        dx, dy = displacement(0.5 * (s_r + s_l), dtheta, heading, path.integration)
        # the nominal run's moves, subtracted step by step (small differences keep digits)
        s_r0, s_l0 = rr0 * a_r, rl0 * a_l
        nominal = heading_at(h0, rr0, rl0, b0, path.turn_r[lo:hi], path.turn_l[lo:hi])
        dx0, dy0 = displacement(0.5 * (s_r0 + s_l0), (s_r0 - s_l0) / b0, nominal, path.integration)
        dx, dy = dx - dx0, dy - dy0
        upto = int(np.searchsorted(index, hi, side="right"))
        if upto > done:
            steps = index[done:upto] - lo - 1  # -1: the pose before the block itself
            inside = steps >= 0
            for j, inc in enumerate((dx, dy)):
                out[:, done:upto, j] = move[:, j : j + 1]
                out[:, done:upto, j][:, inside] += np.cumsum(inc, axis=1)[:, steps[inside]]
            heading_noise = drift + np.cumsum(extra, axis=1)
            out[:, done:upto, 2] = drift
            out[:, done:upto, 2][:, inside] = heading_noise[:, steps[inside]]
            done = upto
        move[:, 0] += dx.sum(axis=1)
        move[:, 1] += dy.sum(axis=1)
        drift = drift + extra.sum(axis=1, keepdims=True)
    # poses at step 0 (the start) and any wanted step not yet reached (n = 0)
    out[:, :, 2] += _heading_deviation(*_turn_rates(path, rows), path, index) + h_start
    if noisy and not wheel and normal is not None:
        # the x, y noise summed up to each wanted step, one draw per stretch between them
        stretch = np.sqrt(np.maximum(np.diff(np.concatenate(([0.0], xy_var))), 0.0))
        draws = normal((m, 2 * index.shape[0])).reshape(m, index.shape[0], 2)
        out[:, :, :2] += np.cumsum(draws * stretch[None, :, None], axis=1)
    if start is not None:
        out[:, :, :2] += start[:, None, :2]
    return out
