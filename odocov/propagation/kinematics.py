"""Differential-drive kinematics (the paper's eq. 1, with the heading's lost /n0 restored) and
the three ways of integrating one control cycle.

Per control cycle k the encoders give signed counts nR_k, nL_k::

    sR = 2 pi RR nR / n0          sL = 2 pi RL nL / n0
    ds = (sR + sL) / 2            dtheta = (sR - sL) / b

and the pose moves by Phi_k, X_{k+1} = X_k + Phi_k, with one of (``Integration``)::

    euler     Phi = [ds cos d,          ds sin d,          dtheta]   (the paper's eq. 1)
    midpoint  Phi = [ds cos(d + dt/2),  ds sin(d + dt/2),  dtheta]   (RK2)
    arc       Phi = [c  cos(d + dt/2),  c  sin(d + dt/2),  dtheta],  c = ds sin(dt/2) / (dt/2)

where d = theta_k is the heading before the step and dt = dtheta. Within a cycle the
wheels turn at nearly constant speed, so the vehicle rolls on a circular arc: ``arc``
is that motion exactly (c is the chord), ``euler`` misses it by about ds dtheta / 2
sideways per step. Splitting a step into parts with proportional counts leaves the arc
(and so the pose and its derivatives) unchanged; it changes the Euler answer.

In every scheme the heading only rotates a local increment, so
d[dx, dy]/d theta = [-dy, dx]. Written as Phi_xy = L [cos h, sin h] with L the length
of the move (ds, or the chord c), h = theta + phi its direction (phi = 0 or dtheta/2),
the derivatives the propagations need follow from (ds, dtheta) by the chain rule::

    d Phi_xy / d ds      = f e,                 f = L / ds  (1, or sin(u)/u, u = dtheta/2)
    d Phi_xy / d dtheta  = D = g e + phi' [-dy, dx],   g = dL/d dtheta, phi' = d phi/d dtheta
    e = [cos h, sin h]

with ds = (sR + sL)/2 and dtheta = (sR - sL)/b. The heading is kept unwrapped and is
taken from the cumulative counts since the start of the run (theta_k = theta_0 +
(RR aR_cum - RL aL_cum) / b, aR_cum = 2 pi sum nR / n0), so it carries no rounding
that grows with the number of steps: integer counts sum exactly. The helpers work
element-wise on Python floats and on numpy arrays alike, so the streaming propagators
(one step at a time) and the batch ones (whole arrays) share one formula.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Generic, NamedTuple, TypeVar, overload

import numpy as np
import numpy.typing as npt

from odocov.angles import wrap_angle
from odocov.params import ModelForm, ModelUncertainty

if TYPE_CHECKING:
    from odocov.propagation._background import InOrder

__all__ = [
    "BlockReckoning",
    "Increment",
    "Integration",
    "chord_factor",
    "chord_factor_slope",
    "chord_series_terms",
    "dead_reckon",
    "displacement",
    "endpoints",
    "increment",
    "integrate",
    "model_noise",
    "row_moves",
    "series_terms",
    "turn_derivative",
    "wheel_columns",
    "wheel_travel",
    "wrap_angle",
]

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]
#: A Python float (streaming) or a float array (batch).
Num = TypeVar("Num", float, FloatArray)

TWO_PI = 2.0 * math.pi


class Integration(enum.Enum):
    """How one control cycle's wheel travel becomes a pose increment."""

    EULER = "euler"  # along the heading before the step (the paper's eq. 1)
    MIDPOINT = "midpoint"  # ds along the heading at mid-step (RK2)
    ARC = "arc"  # the chord of the arc the wheels roll on: exact for constant wheel speeds


def wheel_travel(n_right: Num, n_left: Num, rr: float, rl: float, n0: float) -> tuple[Num, Num]:
    """Right and left wheel travel [m] of steps with nR, nL counts."""
    return TWO_PI * rr * n_right / n0, TWO_PI * rl * n_left / n0


@overload
def heading_at(  # type: ignore[overload-overlap]  # floats in, a float out; any array: arrays
    heading0: float, rr: float, rl: float, b: float, turn_r: float, turn_l: float
) -> float: ...
@overload
def heading_at(
    heading0: float | FloatArray,
    rr: float | FloatArray,
    rl: float | FloatArray,
    b: float | FloatArray,
    turn_r: float | FloatArray,
    turn_l: float | FloatArray,
) -> FloatArray: ...
def heading_at(
    heading0: float | FloatArray,
    rr: float | FloatArray,
    rl: float | FloatArray,
    b: float | FloatArray,
    turn_r: float | FloatArray,
    turn_l: float | FloatArray,
) -> float | FloatArray:
    """theta = theta_0 + (RR aR_cum - RL aL_cum) / b from the cumulative wheel rotations [rad].

    One expression for every caller, so the batch and the streaming forms round alike
    (parameters may be (M, 1) columns of M parameter sets against (n,) rotations, and
    theta_0 an (L, 1) column of a stack of runs against (L, n) rotations).
    """
    return heading0 + (rr * turn_r - rl * turn_l) / b


# Below this |u| the chord factor and its derivative come from their Taylor series, whose
# first omitted terms (u^16/17!, 16 u^15/17!) are below 1e-17 relative there, while the
# closed form (u cos u - sin u) / u^2 of the derivative would lose digits to cancellation
# (it keeps about 1e-15 relative at |u| = 0.5, and more above).
_SERIES_BELOW = 0.5
#: Terms of the series below this, relative to its first, are left out.
_SERIES_TOLERANCE = 1e-17
#: Ratios of successive terms: f = sum_k (-1)^k u^2k / (2k+1)! has term_{k+1} / term_k =
#: -u^2 / ((2k+2)(2k+3)); f' = -u/3 sum_{k>=0} ... has -u^2 / ((2k+2)(2k+5)). Seven
#: reach the tolerance at |u| = 0.5.
_F_RATIOS = (6.0, 20.0, 42.0, 72.0, 110.0, 156.0, 210.0)
_DF_RATIOS = (10.0, 28.0, 54.0, 88.0, 130.0, 180.0, 238.0)


def series_terms(largest: float, ratios: tuple[float, ...]) -> int:
    """The terms :func:`_series` takes when the largest u^2 of its argument is ``largest``."""
    largest = min(largest, _SERIES_BELOW * _SERIES_BELOW)
    terms, size = 0, 1.0
    while terms < len(ratios):
        size *= largest / ratios[terms]
        if size < _SERIES_TOLERANCE:
            break
        terms += 1
    return terms


def chord_series_terms(largest: float) -> tuple[int, int]:
    """The terms of the series of :func:`chord_factor` and :func:`chord_factor_slope` for
    an array of half heading changes u whose largest u^2 is ``largest``: arrays whose
    terms agree round alike, wherever they are stacked."""
    return series_terms(largest, _F_RATIOS), series_terms(largest, _DF_RATIOS)


def _series(u: Num, ratios: tuple[float, ...]) -> Num:
    """1 - v/r_0 (1 - v/r_1 (1 - ...)), v = u^2, by Horner's rule, with only as many terms
    as the largest |u| below _SERIES_BELOW needs (two at a typical 1e-3 rad)."""
    v = u * u
    largest = float(np.max(v)) if isinstance(v, np.ndarray) and v.size else float(v)
    terms = series_terms(largest, ratios)
    acc = 1.0 - v / ratios[terms - 1] if terms else v * 0.0 + 1.0
    for r in reversed(ratios[: terms - 1]):
        acc = 1.0 - v / r * acc
    return acc


def _closed_form_where_large(
    u: Num, series: Num, closed: Callable[[FloatArray], FloatArray]
) -> Num:
    """The series value, replaced by ``closed(u)`` where |u| >= _SERIES_BELOW."""
    if isinstance(u, np.ndarray):
        big = np.abs(u) >= _SERIES_BELOW
        if np.any(big):
            series = np.where(big, 0.0, series)
            series[big] = closed(u[big])
        return series
    if abs(u) >= _SERIES_BELOW:
        return float(closed(np.array([u]))[0])
    return series


def chord_factor(u: Num) -> Num:
    """f(u) = sin(u)/u, to a few ulp: the chord of an arc over its length, u = dtheta/2.

    sin(u)/u loses nothing to cancellation, so one step takes it directly; for arrays the
    series below is cheaper than numpy's sine.

    Args:
        u: half the heading change of a step [rad], a float or an array.
    """
    if not isinstance(u, np.ndarray):
        return math.sin(u) / u if u != 0.0 else 1.0
    f = _series(u, _F_RATIOS)  # sum_k (-1)^k u^2k / (2k+1)!
    return _closed_form_where_large(u, f, lambda x: np.sin(x) / x)


def chord_factor_slope(u: Num) -> Num:
    """f'(u) = (u cos u - sin u)/u^2, the derivative of :func:`chord_factor`, to a few ulp."""
    df = -u / 3.0 * _series(u, _DF_RATIOS)  # sum_{k>=1} (-1)^k 2k u^(2k-1) / (2k+1)!
    return _closed_form_where_large(u, df, lambda x: (x * np.cos(x) - np.sin(x)) / (x * x))


def _cos_sin(angle: Num) -> tuple[Num, Num]:
    if isinstance(angle, np.ndarray):
        return np.cos(angle), np.sin(angle)
    return math.cos(angle), math.sin(angle)


def _direction(dtheta: Num, heading: Num, integration: Integration) -> tuple[Num, Num, Num | float]:
    """(cos h, sin h, f) of the move of a step: its direction h and f = L / ds."""
    if integration is Integration.EULER:
        c, s = _cos_sin(heading)
        return c, s, 1.0
    half = 0.5 * dtheta
    c, s = _cos_sin(heading + half)
    if integration is Integration.MIDPOINT:
        return c, s, 1.0
    return c, s, chord_factor(half)


def displacement(ds: Num, dtheta: Num, heading: Num, integration: Integration) -> tuple[Num, Num]:
    """Phi_xy = [dx, dy] of steps (no derivatives): what a dead reckoning needs."""
    c, s, f = _direction(dtheta, heading, integration)
    length = ds * f if integration is Integration.ARC else ds
    return length * c, length * s


class Increment(NamedTuple, Generic[Num]):
    """The pose increment Phi_k of steps and what its derivatives are made of.

    Attributes (floats, or arrays of shape (n,) in the batch form):
        cos, sin: of the direction h of the move (theta, or theta + dtheta/2).
        length: L, the length of the move (ds, or the chord for ``arc``) [m].
        dx, dy: Phi_xy = L [cos h, sin h] [m].
        forward: f = dL/d ds = L/ds (1 except for ``arc``).
        bend: g = dL/d dtheta (0 except for ``arc``) [m/rad].
        turn_share: phi' = d h / d dtheta (0 for ``euler``, 1/2 otherwise).
    """

    cos: Num
    sin: Num
    length: Num
    dx: Num
    dy: Num
    forward: Num | float
    bend: Num | float
    turn_share: float


def increment(ds: Num, dtheta: Num, heading: Num, integration: Integration) -> Increment[Num]:
    """Phi_xy of steps of travel ``ds`` [m] turning by ``dtheta`` [rad] from ``heading``,
    with the parts of its derivatives.

    Args:
        ds: travelled distance of each step [m].
        dtheta: heading change of each step [rad].
        heading: heading before each step [rad].
        integration: the scheme (module docstring).
    """
    c, s, f = _direction(dtheta, heading, integration)
    if integration is Integration.EULER:
        return Increment(c, s, ds, ds * c, ds * s, 1.0, 0.0, 0.0)
    if integration is Integration.MIDPOINT:
        return Increment(c, s, ds, ds * c, ds * s, 1.0, 0.0, 0.5)
    chord = ds * f
    # L = ds f(dtheta/2): dL/d dtheta = ds f'(dtheta/2) / 2
    bend = 0.5 * ds * chord_factor_slope(0.5 * dtheta)
    return Increment(c, s, chord, chord * c, chord * s, f, bend, 0.5)


def turn_derivative(inc: Increment[Num]) -> tuple[Num | float, Num | float]:
    """D = d Phi_xy / d dtheta = g e + phi' [-dy, dx] (zero for ``euler``)."""
    if inc.turn_share == 0.0:
        return 0.0, 0.0
    return (
        inc.bend * inc.cos - inc.turn_share * inc.dy,
        inc.bend * inc.sin + inc.turn_share * inc.dx,
    )


def wheel_columns(
    inc: Increment[Num], wheelbase_m: float
) -> tuple[Num | float, Num | float, Num | float, Num | float, Num | float, Num | float]:
    """The x-y rows of B = d Phi / d(sR, sL) and D: (B_xR, B_yR, B_xL, B_yL, D_x, D_y).

    d/d sR = 1/2 d/d ds + 1/b d/d dtheta and d/d sL = 1/2 d/d ds - 1/b d/d dtheta, so
    B_R = f/2 e + D/b and B_L = f/2 e - D/b (the heading row is [1/b, -1/b]). The x-y
    rows of G_k = d Phi / d [RR, RL, b] are aR B_R, aL B_L and -(dtheta / b) D.
    """
    d_x, d_y = turn_derivative(inc)
    half_x, half_y = 0.5 * inc.forward * inc.cos, 0.5 * inc.forward * inc.sin
    return (
        half_x + d_x / wheelbase_m,
        half_y + d_y / wheelbase_m,
        half_x - d_x / wheelbase_m,
        half_y - d_y / wheelbase_m,
        d_x,
        d_y,
    )


def model_noise(
    model: ModelUncertainty,
    inc: Increment[Num],
    dtheta: Num,
    s_right: Num,
    s_left: Num,
    wheelbase_m: float,
) -> tuple[Num | float, Num | float, Num | float, Num | float, Num | float, Num | float]:
    """Q_k, the model-uncertainty covariance added by one step (the last term of the paper's eq. 4).

    Args:
        model: the form and its variances.
        inc: the step's increment (its scheme decides |Phi_k| and B).
        dtheta: heading change of the step [rad].
        s_right, s_left: wheel travel of the step [m].
        wheelbase_m: nominal wheelbase b [m].

    Returns:
        (q_xx, q_xy, q_xt, q_yy, q_yt, q_tt), the six distinct entries of Q_k.
    """
    if model.form is ModelForm.WHEEL:
        # Q = B diag(kR|sR|, kL|sL|) B^T with B = d Phi / d(sR, sL) of the scheme
        w_r = model.right * abs(s_right)
        w_l = model.left * abs(s_left)
        b_xr, b_yr, b_xl, b_yl, _, _ = wheel_columns(inc, wheelbase_m)
        return (
            w_r * b_xr * b_xr + w_l * b_xl * b_xl,
            w_r * b_xr * b_yr + w_l * b_xl * b_yl,
            (w_r * b_xr - w_l * b_xl) / wheelbase_m,
            w_r * b_yr * b_yr + w_l * b_yl * b_yl,
            (w_r * b_yr - w_l * b_yl) / wheelbase_m,
            (w_r + w_l) / (wheelbase_m * wheelbase_m),
        )
    # |Phi_k|^2 = L^2 + dtheta^2, L the scheme's own move (metres and radians mixed: the paper)
    norm_sq = inc.length * inc.length + dtheta * dtheta
    if model.form is ModelForm.INCREMENT_SQUARED:
        q = norm_sq
    else:  # np.sqrt for arrays; math.sqrt keeps the streaming form in plain floats
        q = np.sqrt(norm_sq) if isinstance(norm_sq, np.ndarray) else math.sqrt(norm_sq)
    q_xy = q * model.xy  # one array for both x and y
    return (q_xy, 0.0, 0.0, q_xy, 0.0, q * model.heading)


# --- dead reckoning of many parameter sets at once ------------------------------------

#: Elements (parameter sets x steps) of one block of :func:`dead_reckon`: arrays of this
#: size stay in the processor's cache, which more than pays for the extra blocks.
RECKON_ELEMENTS = 1 << 16
#: Steps a block of :func:`dead_reckon` holds at least (many parameter sets are split).
_MIN_BLOCK_STEPS = 1024
#: Blocks of at least this many steps take the differences of a relative reckoning with
#: one cosine and sine a step (:func:`_relative_moves`); shorter ones row by row, where
#: the anchored form's twice as many numpy calls cost more than its passes save (ten
#: rows: 84 us against 62 us for a block of 169 steps, 220 us against 230 us for 1000,
#: 1.0 ms against 1.3 ms for 6553; /work/notes/s7/crossover.py).
ANCHORED_FROM_STEPS = 1024


class BlockReckoning:
    """Dead reckoning of a few parameter sets over the same counts, fed block by block.

    What :func:`dead_reckon` does for each group of parameter sets, for steps that arrive
    in blocks (a log read in pieces): the steps are cut into the same blocks of
    ``max_elements // R`` steps from the start of the run (:class:`Reblocker`), so the
    numbers are the same however the steps arrive.

    Args:
        rows: (R, 3) parameter sets [RR, RL, b] [m].
        counts_per_revolution: n0.
        integration: the scheme of each step.
        heading0: theta_0 [rad] (the positions start at 0, 0).
        relative: give the differences of rows 1.. from row 0 (summed step by step, so
            the small differences keep their digits) instead of the poses.
        max_elements: parameter sets x steps of one block.
        threads: once the run is long (THREAD_AFTER_STEPS) and a second processor is
            there, work the blocks on worker threads (:mod:`odocov.propagation._background`;
            the same numbers). Off where the caller runs threads of its own.
    """

    def __init__(
        self,
        rows: FloatArray,
        counts_per_revolution: float,
        integration: Integration,
        heading0: float,
        *,
        relative: bool = False,
        max_elements: int = RECKON_ELEMENTS,
        threads: bool = False,
    ) -> None:
        from odocov.propagation._reblock import Reblocker  # (it imports nothing of this module)

        self.rr, self.rl, self.b = rows[:, 0:1], rows[:, 1:2], rows[:, 2:3]
        self.scale = TWO_PI / counts_per_revolution
        self.integration = integration
        self.h0 = heading0
        self.relative = relative
        self._cum = (0.0, 0.0)  # counts summed over the steps so far (in order)
        self._xy = np.zeros((2, rows.shape[0], 1))  # x, y after the steps so far
        self._index: list[IndexArray] = []
        self._poses: list[FloatArray] = []  # (R, k, 3) at the kept poses
        block = max(1, max_elements // rows.shape[0])
        self._reblock = Reblocker(block, self._block)
        self._threads = threads
        self._workers: InOrder | None = None

    def add(self, n_right: FloatArray, n_left: FloatArray, keep: npt.ArrayLike = ()) -> None:
        """The next steps' counts, and the poses among them to keep (increasing k)."""
        if self._threads and self._workers is None:
            from odocov.propagation import _background as bg

            if self._reblock.steps + n_right.shape[0] > bg.THREAD_AFTER_STEPS:
                self._threads = bg.second_core()
                self._workers = (
                    bg.InOrder(bg.worker_threads(), "odocov-reckoning") if self._threads else None
                )
        self._reblock.add(n_right, n_left, keep)

    def finish(self, keep: npt.ArrayLike = ()) -> tuple[IndexArray, FloatArray]:
        """(k (K,), poses or differences (R or R - 1, K, 3)) at the kept poses, in order."""
        left = self._reblock.finish(keep)
        if self._workers is not None:
            self._workers.drain()
            self._workers = None
        if left.size:  # X_0 of a run without steps
            self._keep_poses(left, np.zeros((2, self.rr.shape[0], left.shape[0])), 0.0, 0.0)
        index = np.concatenate(self._index) if self._index else np.zeros(0, dtype=np.intp)
        rows = self.rr.shape[0]
        out = np.concatenate(self._poses, axis=1) if self._poses else np.zeros((rows, 0, 3))
        if self.relative:
            out[1:, :, 2] -= out[0, :, 2]
            return index, out[1:]
        return index, out

    def _keep_poses(
        self,
        index: IndexArray,
        xy: FloatArray,
        cum_r: FloatArray | float,
        cum_l: FloatArray | float,
    ) -> None:
        poses = np.empty((self.rr.shape[0], index.shape[0], 3))
        poses[:, :, 0], poses[:, :, 1] = xy[0], xy[1]
        scale = self.scale
        poses[:, :, 2] = heading_at(
            self.h0, self.rr, self.rl, self.b, scale * np.asarray(cum_r), scale * np.asarray(cum_l)
        )
        self._index.append(index)
        self._poses.append(poses)

    def close(self) -> None:
        """Stop the worker threads of a run given up (no results); harmless otherwise."""
        if self._workers is not None:
            self._workers.close()
            self._workers = None

    def _block(self, start: int, nr: FloatArray, nl: FloatArray, keep: IndexArray) -> None:
        # Cumulative counts before each step, summed in order (exact for integer counts).
        cum_r = np.cumsum(np.concatenate(([self._cum[0]], nr)))
        cum_l = np.cumsum(np.concatenate(([self._cum[1]], nl)))
        self._cum = (float(cum_r[-1]), float(cum_l[-1]))
        steps = keep - start - 1  # -1: X_start itself, before the block

        def done(moves: _Moves) -> None:
            self._sum_in(moves, keep, steps, cum_r[keep - start], cum_l[keep - start])

        if self._workers is None:
            done(self._moves(nr, nl, cum_r, cum_l, steps))
        else:
            self._workers.put(self._moves, (nr, nl, cum_r, cum_l, steps), done)

    def _moves(
        self,
        nr: FloatArray,
        nl: FloatArray,
        cum_r: FloatArray,
        cum_l: FloatArray,
        steps: IndexArray,
    ) -> _Moves:
        """A block's moves: its x and y sums, and the sums up to each kept step inside it
        (``steps``: the kept poses' steps from the block's first, -1 for its start).

        Depends on its arguments only (it runs on a worker thread on a long run)."""
        if self.relative and self.rr.shape[0] > 1 and nr.shape[0] >= ANCHORED_FROM_STEPS:
            return _relative_moves(self, nr, nl, cum_r, cum_l, steps)
        dx, dy = row_moves(
            (self.rr, self.rl, self.b), self.scale, self.h0, nr, nl, cum_r, cum_l,
            self.integration, relative=self.relative,
        )  # fmt: skip
        inside = steps[steps >= 0]
        upto = [np.cumsum(inc, axis=1)[:, inside] for inc in (dx, dy)] if steps.size else []
        return _Moves(dx.sum(axis=1, keepdims=True), dy.sum(axis=1, keepdims=True), upto)

    def _sum_in(
        self,
        moves: _Moves,
        keep: IndexArray,
        steps: IndexArray,
        cum_r: FloatArray,
        cum_l: FloatArray,
    ) -> None:
        """Add a block's moves to the run's, in the order of the blocks."""
        if keep.size:
            inside = steps >= 0
            xy = np.repeat(self._xy, keep.shape[0], axis=2)
            for j, upto in enumerate(moves.upto):
                xy[j][:, inside] += upto
            self._keep_poses(keep, xy, cum_r, cum_l)
        self._xy[0] += moves.x
        self._xy[1] += moves.y


def row_moves(
    rows: tuple[FloatArray, FloatArray, FloatArray],
    scale: float,
    heading0: float | FloatArray,
    nr: FloatArray,
    nl: FloatArray,
    cum_r: FloatArray,
    cum_l: FloatArray,
    integration: Integration,
    *,
    relative: bool,
) -> tuple[FloatArray, FloatArray]:
    """The moves [dx, dy] of each parameter set and step, a cosine and sine each.

    Args:
        rows: RR, RL, b of the parameter sets, (R, 1) columns; (R, 1, 1) for a stack of
            runs (:mod:`odocov.propagation.stacked`).
        scale: 2 pi / n0.
        heading0: theta_0; (L, 1) for a stack.
        nr, nl: (n,) counts of the steps; (L, n) for a stack.
        cum_r, cum_l: (n + 1,) counts summed before each step and after the last; (L, n + 1).
        integration: the scheme of each step.
        relative: the differences of rows 1.. from row 0 (row 0 then moves by nothing).

    Returns:
        dx, dy: (R, n) or (R, L, n).
    """
    rr, rl, b = rows
    a_r, a_l = scale * nr, scale * nl
    heading = heading_at(heading0, rr, rl, b, scale * cum_r[..., :-1], scale * cum_l[..., :-1])
    s_r, s_l = rr * a_r, rl * a_l
    dx, dy = displacement(0.5 * (s_r + s_l), (s_r - s_l) / b, heading, integration)
    if relative:
        dx, dy = dx - dx[0], dy - dy[0]
    return dx, dy


#: Taylor coefficients, in v = x^2, of sin(x)/x and of (1 - cos x) / x^2.
_SINC = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(9))
_VERSC = tuple((-1.0) ** k / math.factorial(2 * k + 2) for k in range(9))
#: The series above are summed for v up to this (|x| <= 0.5, where nine terms reach the
#: tolerance); beyond it the closed forms are taken.
_POLY_BELOW = _SERIES_BELOW * _SERIES_BELOW


def _poly(v: FloatArray, largest: float, coefficients: tuple[float, ...]) -> FloatArray:
    """sum_k c_k v^k (0 <= v <= largest <= _POLY_BELOW) by Horner's rule in place, with
    the terms down to _SERIES_TOLERANCE of the first at v = largest."""
    terms = 1
    while terms < len(coefficients):
        if abs(coefficients[terms]) * largest**terms < _SERIES_TOLERANCE:
            break
        terms += 1
    if terms == 1:
        return np.full_like(v, coefficients[0])
    acc = v * coefficients[terms - 1]
    acc += coefficients[terms - 2]
    for c in reversed(coefficients[: terms - 2]):
        acc *= v
        acc += c
    return acc


def _relative_moves(
    reck: BlockReckoning,
    nr: FloatArray,
    nl: FloatArray,
    cum_r: FloatArray,
    cum_l: FloatArray,
    steps: IndexArray,
) -> _Moves:
    """:meth:`BlockReckoning._moves` of the differences of rows 1.. from row 0, with one
    sine and cosine per step (row 0's) instead of one per row and step.

    Row r moves along phi_r = phi_0 + delta_r, and delta_r = kR_r MR - kL_r ML is linear
    in the cumulative wheel rotations up to the step's direction (MR = turn_r + a_r / 2
    for ``midpoint`` and ``arc``, turn_r for ``euler``), with kR_r = RR_r / b_r -
    RR_0 / b_0 taken from the rows' differences so that it keeps its digits. Within a
    block delta_r = delta_r(start) + e_r, and e_r, which grows with the wheels' rotation
    in the block, stays small (the paper's vehicle at 20 counts a step: |e_r| <= 0.15
    rad over 6553 steps): cos and sin of delta_r follow from those of its value at the
    block's start and Taylor series of e_r, with as many terms as the block's largest
    e_r needs (closed forms beyond |e_r| = 0.5). With L_r the move's length, the
    difference is then rotated once by phi_0::

        Phi_r - Phi_0 = R(phi_0) [L_r cos delta_r - L_0, L_r sin delta_r]

    with cos delta_r - 1 and L_r - L_0 kept apart. The differences are as accurate as
    those of the rows' own moves (against long double, a few 1e-15 of the largest on the
    paper's vehicle either way), for 0.42-0.45 of the instructions (callgrind).
    """
    scale, rr, rl, b = reck.scale, reck.rr, reck.rl, reck.b
    rr0, rl0, b0 = float(rr[0, 0]), float(rl[0, 0]), float(b[0, 0])
    a_r, a_l = scale * nr, scale * nl
    s_r, s_l = rr * a_r, rl * a_l
    length = 0.5 * (s_r + s_l)
    if reck.integration is Integration.EULER:
        m_r, m_l = cum_r[:-1], cum_l[:-1]
    else:
        m_r, m_l = cum_r[:-1] + 0.5 * nr, cum_l[:-1] + 0.5 * nl
        if reck.integration is Integration.ARC:  # L = ds sin(u)/u, u = dtheta / 2
            u = s_r - s_l
            u *= 0.5 / b
            v = u * u
            largest = float(v.max())
            length *= _poly(v, largest, _SINC) if largest <= _POLY_BELOW else chord_factor(u)
    turn_r, turn_l = scale * m_r, scale * m_l
    phi0 = (rr0 * turn_r - rl0 * turn_l) / b0 + reck.h0
    c0, s0 = np.cos(phi0), np.sin(phi0)
    # delta_r = kR_r turn_r - kL_r turn_l: delta at the block's start, e_r the rest
    db = b[1:] - b0
    k_r = ((rr[1:] - rr0) * b0 - rr0 * db) / (b[1:] * b0)
    k_l = ((rl[1:] - rl0) * b0 - rl0 * db) / (b[1:] * b0)
    start = k_r * float(turn_r[0]) - k_l * float(turn_l[0])  # (R - 1, 1)
    e = k_r * (scale * (m_r - m_r[0]))
    e -= k_l * (scale * (m_l - m_l[0]))
    v = e * e
    largest = float(v.max())
    if largest <= _POLY_BELOW:
        c_start, s_start = np.cos(start), np.sin(start)
        versed = 2.0 * np.sin(0.5 * start) ** 2  # 1 - cos(start), without cancellation
        minus = _poly(v, largest, _VERSC)  # 1 - cos e
        minus *= v
        sin_e = _poly(v, largest, _SINC)
        sin_e *= e
        # cos(start + e) - 1 = -(1 - cos start) - cos(start) (1 - cos e) - sin(start) sin e
        cos_m1 = -c_start * minus
        cos_m1 -= s_start * sin_e
        cos_m1 -= versed
        # sin(start + e) = sin start (1 - (1 - cos e)) + cos(start) sin e
        sin_d = c_start * sin_e
        sin_d -= s_start * minus
        sin_d += s_start
    else:  # beyond the series: large deviations, or a block of much wheel rotation
        delta = start + e
        cos_m1 = np.sin(0.5 * delta)
        cos_m1 *= cos_m1
        cos_m1 *= -2.0
        sin_d = np.sin(delta)
    moved = length[1:]
    along = moved * cos_m1  # L_r cos delta - L_0
    along += moved - length[0]
    across = moved * sin_d  # L_r sin delta
    inside = steps[steps >= 0]
    if inside.size:
        dx = c0 * along
        dx -= s0 * across
        dy = s0 * along
        dy += c0 * across
        kept = np.unique(inside)
        column = np.searchsorted(kept, inside)  # each kept step's column of the sums
        sums = [_upto(part, kept) for part in (dx, dy)]
        x, y = sums[0][:, -1:], sums[1][:, -1:]
        row0 = np.zeros((1, column.shape[0]))  # row 0 differs from itself by nothing
        upto = [np.vstack((row0, part[:, column])) for part in sums]
    else:
        # einsum, not matmul: a threaded BLAS costs more to wake than this product takes.
        x = (np.einsum("ij,j->i", along, c0) - np.einsum("ij,j->i", across, s0))[:, None]
        y = (np.einsum("ij,j->i", along, s0) + np.einsum("ij,j->i", across, c0))[:, None]
        upto = []
    zero = np.zeros((1, 1))
    return _Moves(np.vstack((zero, x)), np.vstack((zero, y)), upto)


def _upto(part: FloatArray, kept: IndexArray) -> FloatArray:
    """(rows, U + 1 or U) sums of ``part`` over steps 0..j for the U steps j of ``kept``
    (increasing, distinct), then over the whole block (the last column is its sum)."""
    n = part.shape[1]
    bounds = np.concatenate(([0], kept + 1))
    bounds = bounds[bounds < n]
    return np.cumsum(np.add.reduceat(part, bounds, axis=1), axis=1)


class _Moves(NamedTuple):
    """A block's dead-reckoned moves (rows: parameter sets): x, y (R, 1) summed over the
    block, and (2, R, K) summed up to each of its K kept steps (none: empty)."""

    x: FloatArray
    y: FloatArray
    upto: list[FloatArray]


def dead_reckon(
    n_right: npt.ArrayLike,
    n_left: npt.ArrayLike,
    parameters: npt.ArrayLike,
    counts_per_revolution: float,
    *,
    integration: Integration = Integration.ARC,
    pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
    at: npt.ArrayLike | None = None,
    relative_to: npt.ArrayLike | None = None,
    max_elements: int = RECKON_ELEMENTS,
) -> FloatArray:
    """Poses of the same counts dead-reckoned with many parameter sets, at chosen steps.

    The Monte Carlo kernel (the paper's eq. 6) and the sigma points' re-integration: each row of
    ``parameters`` is one [RR, RL, b]. Work is split into blocks of about
    ``max_elements`` (parameter sets x steps) so memory stays bounded.

    Args:
        n_right, n_left: (N,) counts per step.
        parameters: (M, 3) parameter sets [RR, RL, b] in metres.
        counts_per_revolution: n0.
        integration: the scheme of each step.
        pose0: X_0 = [x, y, theta].
        at: (K,) step indices in 0..N, increasing; default ``[N]``.
        relative_to: [RR, RL, b]: return each pose minus the pose of this parameter set,
            summed step by step (so the small differences keep their digits).
        max_elements: the block size.

    Returns:
        (M, K, 3) poses [x, y, theta] (theta unwrapped), or their differences.
    """
    nr = np.asarray(n_right, dtype=np.float64).reshape(-1)
    nl = np.asarray(n_left, dtype=np.float64).reshape(-1)
    p = np.atleast_2d(np.asarray(parameters, dtype=np.float64))
    n = nr.shape[0]
    index = np.array([n] if at is None else at, dtype=np.intp).reshape(-1)
    if np.any(np.diff(index) < 0) or (index.size and (index[0] < 0 or index[-1] > n)):
        raise ValueError(f"step indices must increase and lie in 0..{n}")
    x0, y0, h0 = (float(v) for v in np.asarray(pose0, dtype=np.float64))
    chunk = max(1, max_elements // max(1, min(n, _MIN_BLOCK_STEPS)))  # parameter sets at once
    unique, inverse = np.unique(index, return_inverse=True)
    parts = []
    for first in range(0, p.shape[0], chunk):
        rows = p[first : first + chunk]
        if relative_to is not None:
            rows = np.vstack((np.asarray(relative_to, dtype=np.float64).reshape(1, 3), rows))
        reckoning = BlockReckoning(
            rows, counts_per_revolution, integration, h0,
            relative=relative_to is not None, max_elements=max_elements,
        )  # fmt: skip
        reckoning.add(nr, nl, unique)
        parts.append(reckoning.finish()[1][:, inverse])
    out = np.concatenate(parts) if parts else np.zeros((0, index.shape[0], 3))
    if relative_to is None:
        out[:, :, 0] += x0
        out[:, :, 1] += y0
    return out


def integrate(
    n_right: npt.ArrayLike,
    n_left: npt.ArrayLike,
    nominal: npt.ArrayLike,
    counts_per_revolution: float,
    pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
    integration: Integration = Integration.ARC,
) -> FloatArray:
    """Dead-reckoned poses X_0..X_N of a step series, vectorised.

    Args:
        n_right, n_left: (N,) counts per step.
        nominal: [RR, RL, b] in metres.
        counts_per_revolution: n0.
        pose0: X_0 = [x, y, theta].
        integration: the scheme of each step (``euler`` is the paper's eq. 1).

    Returns:
        (N+1, 3) poses [x, y, theta], theta unwrapped.
    """
    n = np.asarray(n_right).reshape(-1).shape[0]
    poses = dead_reckon(
        n_right, n_left, nominal, counts_per_revolution,
        integration=integration, pose0=pose0, at=np.arange(n + 1),
    )  # fmt: skip
    return np.asarray(poses[0])


def endpoints(
    n_right: npt.ArrayLike,
    n_left: npt.ArrayLike,
    parameters: npt.ArrayLike,
    counts_per_revolution: float,
    pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
    max_elements: int = RECKON_ELEMENTS,
    integration: Integration = Integration.ARC,
) -> FloatArray:
    """End poses of the same recorded counts re-integrated with many parameter sets.

    The Monte Carlo kernel (the paper's eq. 6): :func:`dead_reckon` at the last step.

    Returns:
        (M, 3) end poses [x, y, theta].
    """
    poses = dead_reckon(
        n_right, n_left, parameters, counts_per_revolution,
        integration=integration, pose0=pose0, max_elements=max_elements,
    )  # fmt: skip
    return np.asarray(poses[:, 0])
