"""UMBmark (Borenstein & Feng 1996): systematic odometry errors from squares driven both ways.

J. Borenstein and L. Feng, "Measurement and correction of systematic odometry errors in
mobile robots", IEEE Trans. Robotics and Automation 12(6), 1996. A vehicle drives a
square of side L clockwise and counter-clockwise (the paper: 4 m, five runs each way,
turning on the spot at the corners) and the position it returns to is measured. Two
errors dominate a differential drive: a wrong effective wheelbase turns every corner
by the same wrong amount in both directions (type A), unequal wheel diameters curve
every leg the same way (type B); their effects add in one direction and cancel in the
other, which is why both directions are driven. The centres of gravity of the return
errors of each direction separate them and give closed-form corrections (:class:`Umbmark`
has the formulas). :mod:`odocov.calibrate` reports them beside its least-squares fit of
all fixes, which uses every run's information with its uncertainty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov._arrays import readonly_copy
from odocov.params import RobotParams

FloatArray = npt.NDArray[np.float64]

__all__ = ["SquareRun", "Umbmark", "square_run", "umbmark"]

#: A run counts as a UMBmark square when it turns by 360 degrees to within this, ...
_SQUARE_TURN_RAD = math.radians(10.0)
#: ... its straight legs (heading within this of the leg's) cover this much of the path, ...
_SQUARE_LEG_RAD = math.radians(10.0)
_SQUARE_STRAIGHT_SHARE = 0.9
#: ... its four legs are of one length to within this fraction, and its odometry returns to
#: within this fraction of the side from its start.
_SQUARE_SIDE_SPREAD = 0.15
_SQUARE_CLOSURE = 0.1


@dataclass(frozen=True)
class SquareRun:
    """A run that drove a square and returned to its start (UMBmark).

    Attributes:
        source: the log.
        clockwise: turned right at the corners.
        side_m: L, the mean length of its four legs by the input's odometry [m].
        error: (2,) the return-position error reference - odometry at the end, in the frame
            of the start pose (x along the start heading, y to its left) [m].
    """

    source: str
    clockwise: bool
    side_m: float
    error: FloatArray


def square_run(
    source: str,
    n_right: npt.ArrayLike,
    n_left: npt.ArrayLike,
    start_pose: npt.ArrayLike,
    odometry_end: npt.ArrayLike,
    reference_end: npt.ArrayLike,
    params: RobotParams,
) -> SquareRun | None:
    """A run as a UMBmark square, or None when it is not one.

    A square turns by 360 degrees (to within 10), drives straight (heading within 10
    degrees of a multiple of 90 from the start's) over at least 90 % of its path, in four
    legs of one length to within 15 %, and its odometry returns to within a tenth of
    the side from its start.

    Args:
        source: the log.
        n_right, n_left: (N,) counts of the steps from the start to the last fix.
        start_pose: (3,) the start (the first fix).
        odometry_end: (3,) the dead-reckoned pose at the last fix with ``params``.
        reference_end: (2,) or (3,) the last fix.
        params: the geometry the odometry is judged with.
    """
    scale = 2.0 * math.pi / params.counts_per_revolution
    s_r = params.right_wheel_radius_m * scale * np.asarray(n_right, dtype=np.float64)
    s_l = params.left_wheel_radius_m * scale * np.asarray(n_left, dtype=np.float64)
    if s_r.shape[0] == 0:
        return None
    ds = 0.5 * (s_r + s_l)
    dtheta = (s_r - s_l) / params.wheelbase_m
    turn = float(np.sum(dtheta))
    if abs(abs(turn) - 2.0 * math.pi) > _SQUARE_TURN_RAD:
        return None
    sign = 1.0 if turn > 0.0 else -1.0
    heading = sign * (np.cumsum(dtheta) - 0.5 * dtheta)  # turned so far, at mid-step
    leg = np.round(heading / (0.5 * math.pi))
    straight = (np.abs(heading - 0.5 * math.pi * leg) < _SQUARE_LEG_RAD) & (ds > 0.0)
    travel = float(np.sum(np.abs(ds)))
    legs = np.array([float(np.sum(ds[straight & (leg == j)])) for j in range(4)])
    if travel <= 0.0 or float(np.sum(legs)) < _SQUARE_STRAIGHT_SHARE * travel:
        return None
    side = float(np.mean(legs))
    if side <= 0.0 or float(np.max(np.abs(legs - side))) > _SQUARE_SIDE_SPREAD * side:
        return None
    x0 = np.asarray(start_pose, dtype=np.float64)
    end = np.asarray(odometry_end, dtype=np.float64)
    ref = np.asarray(reference_end, dtype=np.float64)
    if not bool(np.all(np.isfinite(ref[:2]))):
        return None
    if math.hypot(*(end[:2] - x0[:2])) > _SQUARE_CLOSURE * side:
        return None
    e = ref[:2] - end[:2]
    c, s = math.cos(x0[2]), math.sin(x0[2])
    error = np.array([c * e[0] + s * e[1], -s * e[0] + c * e[1]])  # into the start frame
    return SquareRun(source, sign < 0.0, side, readonly_copy(error))


@dataclass(frozen=True)
class Umbmark:
    """UMBmark (Borenstein & Feng, IEEE T-RA 12(6), 1996) of the square runs.

    Return errors e = x_abs - x_calc (reference minus odometry) in the start frame and
    their centres of gravity x_cg, y_cg for each direction; the measure of systematic
    odometry error E_max,syst = max(r_cg,cw, r_cg,ccw). The corrections, with the
    equation numbers of the same formulas in Borenstein, Everett & Feng, "Where am I?
    Sensors and methods for mobile robot positioning" (University of Michigan, 1996),
    ch. 5, which gives them in degrees: the centres of gravity (eq. 5.4), E_max,syst
    (eq. 5.6), the type A (wheelbase) angle alpha = (x_cg,cw + x_cg,ccw) / (-4 L)
    (eq. 5.9) and the type B (wheel diameters) angle beta = (x_cg,cw - x_cg,ccw) / (-4 L)
    (eq. 5.10) [rad], the radius of the curved legs R = (L / 2) / sin(beta / 2)
    (eq. 5.11), the diameter ratio E_d = D_R / D_L = (R + b/2) / (R - b/2) (eq. 5.12) and
    the wheelbase factor E_b = b_actual / b_nominal = (pi/2) / (pi/2 - alpha) (eq. 5.14,
    5.15). The same two angles follow from the y coordinates, alpha = (y_cg,cw -
    y_cg,ccw) / (-4 L) and beta = (y_cg,cw + y_cg,ccw) / (-4 L), a cross-check. The
    signs hold for x along the start heading and y to its left; the tests check them on
    simulated vehicles with a known wheelbase error and a known diameter ratio.

    Attributes:
        side_m: L, the mean side of the squares [m].
        clockwise: the clockwise squares.
        counter_clockwise: the counter-clockwise squares.
        centre_cw: (2,) x_cg, y_cg of the clockwise return errors [m], None without any.
        centre_ccw: (2,) the same counter-clockwise.
        alpha_rad, beta_rad: from x (None without both directions).
        alpha_y_rad, beta_y_rad: from y.
        e_d: E_d = D_R / D_L (1 when beta = 0).
        e_b: E_b = b_actual / b_nominal.
        nominal: (3,) the corrected [RR, RL, b] [m]: b times E_b, the radius ratio times
            E_d, the mean radius kept (the paper's correction factors c_L = 2 / (E_d + 1),
            c_R = 2 / (1/E_d + 1) for equal nominal radii).
    """

    side_m: float
    clockwise: tuple[SquareRun, ...]
    counter_clockwise: tuple[SquareRun, ...]
    centre_cw: FloatArray | None
    centre_ccw: FloatArray | None
    alpha_rad: float | None
    beta_rad: float | None
    alpha_y_rad: float | None
    beta_y_rad: float | None
    e_d: float | None
    e_b: float | None
    nominal: FloatArray | None

    @property
    def e_max_syst_m(self) -> float:
        """E_max,syst = max(r_cg,cw, r_cg,ccw) [m] (over the directions driven)."""
        return max(float(np.hypot(*c)) for c in (self.centre_cw, self.centre_ccw) if c is not None)


def umbmark(squares: Sequence[SquareRun], params: RobotParams) -> Umbmark | None:
    """The UMBmark summary of square runs (None without any).

    Args:
        squares: the runs that are squares (:func:`square_run`).
        params: the input's geometry, which the corrections apply to.
    """
    if not squares:
        return None
    cw = tuple(s for s in squares if s.clockwise)
    ccw = tuple(s for s in squares if not s.clockwise)
    side = float(np.mean([s.side_m for s in squares]))

    def centre(runs: tuple[SquareRun, ...]) -> FloatArray | None:
        return readonly_copy(np.mean([s.error for s in runs], axis=0)) if runs else None

    c_cw, c_ccw = centre(cw), centre(ccw)
    if c_cw is None or c_ccw is None:
        return Umbmark(side, cw, ccw, c_cw, c_ccw, None, None, None, None, None, None, None)
    alpha = float(c_cw[0] + c_ccw[0]) / (-4.0 * side)
    beta = float(c_cw[0] - c_ccw[0]) / (-4.0 * side)
    alpha_y = float(c_cw[1] - c_ccw[1]) / (-4.0 * side)
    beta_y = float(c_cw[1] + c_ccw[1]) / (-4.0 * side)
    b = params.wheelbase_m
    if beta == 0.0:
        e_d = 1.0
    else:
        radius = (0.5 * side) / math.sin(0.5 * beta)
        e_d = (radius + 0.5 * b) / (radius - 0.5 * b)
    e_b = (0.5 * math.pi) / (0.5 * math.pi - alpha)
    rr, rl = params.right_wheel_radius_m, params.left_wheel_radius_m
    ratio = e_d * rr / rl
    mean = 0.5 * (rr + rl)
    nominal = np.array([2.0 * mean / (1.0 / ratio + 1.0), 2.0 * mean / (ratio + 1.0), e_b * b])
    return Umbmark(
        side, cw, ccw, c_cw, c_ccw, alpha, beta, alpha_y, beta_y, e_d, e_b, readonly_copy(nominal)
    )
