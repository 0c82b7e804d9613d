"""Synthetic runs with known truth: for tests, demos and the sample logs.

A run is a path made of segments (straight runs, arcs, spins on the spot). The
controller commands wheel angles worked out with the *nominal* parameters; the
real vehicle turns its wheels by those angles but rolls with its *true*
parameters (drawn once per run from the declared uncertainty, or fixed), moving
on an exact arc within each control step, and each step's motion is disturbed
by model noise of the declared form. The
encoders report the cumulative wheel angles rounded to whole counts (angle
times n0 / 2 pi). Reference fixes are the true pose plus the
paper's reference noise (+-1 mm, +-47 arc-seconds at 2 sigma) at the start, the
end and optionally along the path.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.errors import OdocovError
from odocov.log import EncoderSamples, Fixes, Log
from odocov.params import ModelForm, RobotParams

FloatArray = npt.NDArray[np.float64]

#: The paper's reference system: +-1 mm and +-47 arc-seconds at 2 sigma -> sigma x, y, theta.
SEED_REFERENCE_SIGMA = (0.5e-3, 0.5e-3, math.radians(47.0 / 3600.0) / 2.0)


class PathSpecError(OdocovError):
    """A path description cannot be parsed."""


@dataclass(frozen=True)
class Segment:
    """One piece of a path, in the vehicle frame.

    Attributes:
        length_m: distance along the path (negative: driving backwards).
        angle_rad: heading change (positive: counter-clockwise).
    The curvature is angle/length; length 0 is a spin on the spot, angle 0 a straight.
    """

    length_m: float
    angle_rad: float


def straight(length_m: float) -> Segment:
    """A straight run; negative length drives backwards."""
    return Segment(float(length_m), 0.0)


def arc(radius_m: float, angle_rad: float) -> Segment:
    """An arc of the given radius; positive angle turns left (counter-clockwise)."""
    return Segment(abs(float(radius_m)) * abs(float(angle_rad)), float(angle_rad))


def spin(angle_rad: float) -> Segment:
    """A turn on the spot."""
    return Segment(0.0, float(angle_rad))


def forward_and_back(length_m: float) -> list[Segment]:
    """The paper's calibration path: straight out and straight back in reverse."""
    return [straight(length_m), straight(-length_m)]


def square(side_m: float, counter_clockwise: bool = True) -> list[Segment]:
    """Four sides with a 90 degree spin after each."""
    turn = math.pi / 2 if counter_clockwise else -math.pi / 2
    return [s for _ in range(4) for s in (straight(side_m), spin(turn))]


def random_path(rng: np.random.Generator, count: int) -> list[Segment]:
    """A random sequence of ``count`` straights, arcs and spins."""
    segments = []
    for kind in rng.integers(0, 3, size=count):
        sign = 1.0 if rng.random() < 0.5 else -1.0
        if kind == 0:
            segments.append(straight(rng.uniform(0.5, 3.0)))
        elif kind == 1:
            segments.append(arc(rng.uniform(0.5, 3.0), sign * math.radians(rng.uniform(30, 180))))
        else:
            segments.append(spin(sign * math.radians(rng.uniform(45, 180))))
    return segments


_PATH_HELP = (
    "straight:L | arc:R:DEG | spin:DEG | fb:L | square:SIDE[:cw|ccw] | random:N,"
    " comma-separated (e.g. straight:2,arc:1:90,straight:2)"
)


def parse_path(spec: str, rng: np.random.Generator | None = None) -> list[Segment]:
    """Segments from a path description such as ``straight:2,arc:1:90,straight:2``.

    Forms (lengths in metres, angles in degrees): ``straight:L``, ``arc:R:DEG``,
    ``spin:DEG``, ``fb:L`` (forward and back), ``square:SIDE[:cw|ccw]``,
    ``random:N`` (needs ``rng``).

    Raises:
        PathSpecError: the description cannot be parsed.
    """
    segments: list[Segment] = []
    for item in (part.strip() for part in spec.split(",")):
        name, *args = item.split(":")
        try:
            if name == "straight" and len(args) == 1:
                segments.append(straight(float(args[0])))
            elif name == "arc" and len(args) == 2:
                segments.append(arc(float(args[0]), math.radians(float(args[1]))))
            elif name == "spin" and len(args) == 1:
                segments.append(spin(math.radians(float(args[0]))))
            elif name == "fb" and len(args) == 1:
                segments += forward_and_back(float(args[0]))
            elif name == "square" and len(args) in (1, 2):
                direction = args[1] if len(args) == 2 else "ccw"
                if direction not in ("cw", "ccw"):
                    raise ValueError(direction)
                segments += square(float(args[0]), counter_clockwise=direction == "ccw")
            elif name == "random" and len(args) == 1 and re.fullmatch(r"\d+", args[0]):
                if rng is None:
                    raise ValueError("random paths need a random generator")
                segments += random_path(rng, int(args[0]))
            else:
                raise ValueError(item)
        except ValueError:
            raise PathSpecError(f"cannot read path piece {item!r} (use {_PATH_HELP})") from None
    if not segments or any(
        not (math.isfinite(s.length_m) and math.isfinite(s.angle_rad)) for s in segments
    ):
        raise PathSpecError(f"path {spec!r} has no usable segments (use {_PATH_HELP})")
    return segments


@dataclass(frozen=True)
class SimulatedRun:
    """A synthetic run and its truth.

    Attributes:
        log: encoder samples and reference fixes, as a reader would give them.
        encoders: the encoder counts (the log's wheel data).
        truth_t_s: (N+1,) times of the true poses (the encoder sample times).
        truth_pose: (N+1, 3) true [x, y, theta].
        true_parameters: (3,) the vehicle's true [RR, RL, b].
    """

    log: Log
    encoders: EncoderSamples
    truth_t_s: FloatArray
    truth_pose: FloatArray
    true_parameters: FloatArray


def _wheel_angles(
    segments: list[Segment],
    params: RobotParams,
    rate_hz: float,
    speed_mps: float,
    turn_rate_radps: float,
) -> tuple[FloatArray, FloatArray]:
    """Commanded wheel-angle increments [rad] per control step, from nominal geometry."""
    b = params.wheelbase_m
    right, left = [], []
    for seg in segments:
        # Wheel travel of a segment: s = length +- b/2 * angle (arc and spin alike).
        s_r = seg.length_m + 0.5 * b * seg.angle_rad
        s_l = seg.length_m - 0.5 * b * seg.angle_rad
        duration = max(abs(seg.length_m) / speed_mps, abs(seg.angle_rad) / turn_rate_radps)
        n = max(1, math.ceil(duration * rate_hz))
        right.append(np.full(n, s_r / params.right_wheel_radius_m / n))
        left.append(np.full(n, s_l / params.left_wheel_radius_m / n))
    return np.concatenate(right), np.concatenate(left)


def simulate_run(
    segments: list[Segment],
    params: RobotParams,
    rng: np.random.Generator,
    *,
    rate_hz: float = 50.0,
    speed_mps: float = 0.3,
    turn_rate_radps: float = 0.5,
    draw_parameters: bool = True,
    model_noise: bool = True,
    fix_interval_s: float | None = None,
    reference_sigma: tuple[float, float, float] = SEED_REFERENCE_SIGMA,
    start_pose: npt.ArrayLike = (0.0, 0.0, 0.0),
    true_parameters: npt.ArrayLike | None = None,
) -> SimulatedRun:
    """Simulate one run with known truth.

    Args:
        segments: the path.
        params: declared parameters; their uncertainty drives the draws and the noise.
        rng: the random generator (the run is reproducible from its state).
        rate_hz: control rate (encoder samples per second).
        speed_mps: cruise speed along straights and arcs.
        turn_rate_radps: the largest heading rate (limits spins and tight arcs).
        draw_parameters: draw the true [RR, RL, b] once from N(p_hat, C_p).
        model_noise: disturb every step with the declared model uncertainty.
        fix_interval_s: also take fixes every this many seconds along the path.
        reference_sigma: standard deviations (x, y, theta) of the reference fixes.
        start_pose: the true start pose.
        true_parameters: use these true [RR, RL, b] (overrides ``draw_parameters``).

    Returns:
        The log (encoder samples at every control step, fixes with covariance
        diag(reference_sigma^2)) and the truth.
    """
    if not (rate_hz > 0 and speed_mps > 0 and turn_rate_radps > 0):
        raise ValueError("rate, speed and turn rate must be positive")
    d_right, d_left = _wheel_angles(segments, params, rate_hz, speed_mps, turn_rate_radps)
    n = d_right.shape[0]
    t = np.arange(n + 1) / rate_hz

    if true_parameters is not None:
        truth_p = np.asarray(true_parameters, dtype=np.float64).reshape(3)
    elif draw_parameters:
        truth_p = rng.multivariate_normal(params.nominal, params.cov_params, method="eigh")
    else:
        truth_p = params.nominal.copy()
    rr, rl, b = truth_p
    s_r, s_l = rr * d_right, rl * d_left
    model = params.model
    if model_noise and model.form is ModelForm.WHEEL and not model.is_zero:
        # Chong & Kleeman: each wheel's travel has variance k |s|.
        s_r = s_r + rng.standard_normal(n) * np.sqrt(model.right * np.abs(s_r))
        s_l = s_l + rng.standard_normal(n) * np.sqrt(model.left * np.abs(s_l))
    ds = 0.5 * (s_r + s_l)
    dtheta = (s_r - s_l) / b
    noise = np.zeros((n, 3))
    if model_noise and model.form is not ModelForm.WHEEL and not model.is_zero:
        # X_{k+1} = X_k + Phi_k + xi_k with cov(xi_k) = q_k C_xi (the paper's eq. 2); a disturbed
        # heading increment carries into the following steps. |Phi_k| is the length of the
        # step's own move, the chord of its arc (as the arc scheme of the propagation has it).
        chord0 = ds * np.sinc(dtheta / (2.0 * math.pi))
        norm_sq = chord0 * chord0 + dtheta * dtheta
        q = norm_sq if model.form is ModelForm.INCREMENT_SQUARED else np.sqrt(norm_sq)
        sd = np.sqrt(q[:, None] * np.array([model.xy, model.xy, model.heading]))
        noise = sd * rng.standard_normal((n, 3))
    x0, y0, h0 = (float(v) for v in np.asarray(start_pose, dtype=np.float64))
    turn = dtheta + noise[:, 2]
    heading = h0 + np.concatenate(([0.0], np.cumsum(turn)))
    # The vehicle itself moves on an arc within each step (constant wheel speeds):
    # chord = ds * sinc(turn / 2) along the mean heading. Odometry integrated with eq. 1
    # (Euler: the heading before the step) carries its own integration error; the arc
    # scheme of the propagation is this motion.
    chord = ds * np.sinc(turn / (2.0 * math.pi))
    mean_heading = heading[:-1] + 0.5 * turn
    inc = np.stack((chord * np.cos(mean_heading), chord * np.sin(mean_heading), turn), axis=1)
    inc[:, :2] += noise[:, :2]
    truth = np.empty((n + 1, 3))
    truth[0] = (x0, y0, h0)
    truth[1:] = truth[0] + np.cumsum(inc, axis=0)

    # Encoders: whole counts of the cumulative wheel angle.
    scale = params.counts_per_revolution / (2.0 * math.pi)
    counts_r = np.floor(np.concatenate(([0.0], np.cumsum(d_right))) * scale + 0.5)
    counts_l = np.floor(np.concatenate(([0.0], np.cumsum(d_left))) * scale + 0.5)
    encoders = EncoderSamples(t_s=t, left=counts_l, right=counts_r)

    fix_t = [0.0]
    if fix_interval_s is not None:
        if fix_interval_s <= 0:
            raise ValueError("fix interval must be positive")
        fix_t += list(np.arange(fix_interval_s, t[-1], fix_interval_s))
    fix_t.append(float(t[-1]))
    fix_times = np.unique(np.asarray(fix_t))
    true_at_fix = np.stack([np.interp(fix_times, t, truth[:, i]) for i in range(3)], axis=1)
    sigma = np.asarray(reference_sigma, dtype=np.float64)
    fixes = Fixes(
        t_s=fix_times,
        pose=true_at_fix + sigma * rng.standard_normal(true_at_fix.shape),
        cov=np.broadcast_to(np.diag(sigma**2), (fix_times.shape[0], 3, 3)),
        has_cov=np.full(fix_times.shape[0], bool(np.any(sigma > 0))),
    )
    log = Log(source="simulated", wheels=encoders, fixes=fixes)
    return SimulatedRun(
        log=log, encoders=encoders, truth_t_s=t, truth_pose=truth, true_parameters=truth_p
    )
