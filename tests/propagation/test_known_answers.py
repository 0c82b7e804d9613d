"""Known answers: hand-computed steps of every scheme and the per-wheel closed form of
Kleeman (1995)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from odocov.params import ModelForm, ModelUncertainty, RobotParams
from odocov.propagation import Integration, Method, make_propagator, propagate

PI = math.pi
#: The methods these hand computations are about (sigma points add second-order terms).
FIRST_ORDER = (Method.EXACT, Method.PAPER)


def test_one_straight_revolution_by_hand(seed_params: RobotParams) -> None:
    # nR = nL = n0: each wheel turns once, a_R = a_L = 2 pi, heading 0; the paper's eq. 1 (Euler):
    # G = [[pi, pi, 0], [0, 0, 0], [2pi/b, -2pi/b, 0]]  ->  C_1 = G diag(s^2) G^T.
    p = seed_params
    n0, b, r = p.counts_per_revolution, p.wheelbase_m, p.right_wheel_radius_m
    s_r, s_l = p.sigma_right_wheel_radius_m, p.sigma_left_wheel_radius_m
    expected = np.zeros((3, 3))
    expected[0, 0] = PI**2 * (s_r**2 + s_l**2)
    expected[0, 2] = expected[2, 0] = PI * 2 * PI / b * (s_r**2 - s_l**2)
    expected[2, 2] = (2 * PI / b) ** 2 * (s_r**2 + s_l**2)
    for method in FIRST_ORDER:
        result = propagate([n0], [n0], p, method=method, integration=Integration.EULER)
        np.testing.assert_allclose(result.pose[0], [2 * PI * r, 0.0, 0.0], rtol=1e-15)
        np.testing.assert_allclose(result.cov[0], expected, rtol=1e-14, atol=1e-15 * expected.max())


@pytest.mark.parametrize("integration", [Integration.MIDPOINT, Integration.ARC])
def test_one_straight_revolution_mid_step_heading(
    seed_params: RobotParams, integration: Integration
) -> None:
    # The same step moving along the heading at mid-step, theta + dtheta/2: a radius error
    # turns the vehicle within the step, by d dtheta / d RR = 2 pi / b, and half of that
    # turn already tilts this step's move dx = 2 pi R:
    #   G_y = [pi dx / b, -pi dx / b, 0]  (zero with Euler); G_x and G_t as before.
    p = seed_params
    n0, b, r = p.counts_per_revolution, p.wheelbase_m, p.right_wheel_radius_m
    dx = 2 * PI * r
    g = np.array([[PI, PI, 0.0], [PI * dx / b, -PI * dx / b, 0.0], [2 * PI / b, -2 * PI / b, 0.0]])
    expected = g @ p.cov_params @ g.T
    for method in (Method.EXACT, Method.PAPER):
        result = propagate([n0], [n0], p, method=method, integration=integration)
        np.testing.assert_allclose(result.pose[0], [dx, 0.0, 0.0], rtol=1e-15)
        np.testing.assert_allclose(result.cov[0], expected, rtol=1e-14, atol=1e-15 * expected.max())
        assert result.sensitivity is None or np.allclose(result.sensitivity[0], g, rtol=1e-14)


def test_two_straight_revolutions_by_hand(seed_params: RobotParams) -> None:
    # Step 2 sees the heading error of step 1 through dx = 2 pi R:
    #   exact: A_2 = F_1 G + G, y row = dx * G_theta  ->  C_yy = dx^2 (2pi/b)^2 (sR^2 + sL^2)
    #   paper: s_theta_1^2 = C_1[2,2], theta column of M_1 = [0, dx, 0] s_theta_1 -> same C_yy.
    p = seed_params
    n0, b, r = p.counts_per_revolution, p.wheelbase_m, p.right_wheel_radius_m
    var = p.sigma_right_wheel_radius_m**2 + p.sigma_left_wheel_radius_m**2
    dx = 2 * PI * r
    euler = Integration.EULER
    for method in FIRST_ORDER:
        c = propagate([n0, n0], [n0, n0], p, method=method, integration=euler).cov[0]
        assert c[0, 0] == pytest.approx((2 * PI) ** 2 * var, rel=1e-14)
        assert c[1, 1] == pytest.approx(dx**2 * (2 * PI / b) ** 2 * var, rel=1e-14)
        assert c[2, 2] == pytest.approx(4 * (2 * PI / b) ** 2 * var, rel=1e-14)
        assert c[0, 1] == pytest.approx(0.0, abs=1e-15 * c[0, 0])
    exact = propagate([n0, n0], [n0, n0], p, method=Method.EXACT, integration=euler).cov[0]
    paper = propagate([n0, n0], [n0, n0], p, method=Method.PAPER, integration=euler).cov[0]
    # y-theta: exact correlates them (A_y = dx G_t, A_t = 2 G_t); the paper method's
    # theta column has no heading entry, so its y-theta term is zero (the paper's eq. 7).
    assert exact[1, 2] == pytest.approx(2 * dx * (2 * PI / b) ** 2 * var, rel=1e-14)
    assert paper[1, 2] == pytest.approx(0.0, abs=1e-15 * paper[1, 1])


def _phi_and_jacobian(
    integration: Integration, ds: float, dth: float, heading: float
) -> tuple[np.ndarray, np.ndarray]:
    """Phi and d Phi / d(ds, dtheta, heading) of one step, written out from the formulas
    of each scheme (closed forms, no series), independently of odocov's kinematics."""
    if integration is Integration.EULER:
        h, length, dl_dds, dl_dth, dh_dth = heading, ds, 1.0, 0.0, 0.0
    elif integration is Integration.MIDPOINT:
        h, length, dl_dds, dl_dth, dh_dth = heading + dth / 2, ds, 1.0, 0.0, 0.5
    else:
        u = dth / 2
        sinc, dsinc = math.sin(u) / u, (u * math.cos(u) - math.sin(u)) / u**2
        h, length, dl_dds, dl_dth, dh_dth = heading + u, ds * sinc, sinc, ds * dsinc / 2, 0.5
    c, s = math.cos(h), math.sin(h)
    phi = np.array([length * c, length * s, dth])
    jac = np.array(
        [
            [dl_dds * c, dl_dth * c - length * s * dh_dth, -length * s],
            [dl_dds * s, dl_dth * s + length * c * dh_dth, length * c],
            [0.0, 1.0, 0.0],
        ]
    )
    return phi, jac


@pytest.mark.parametrize("integration", list(Integration))
def test_two_steps_general_by_hand(integration: Integration) -> None:
    # A turning first step, then a step at the new heading, full C_p and model noise;
    # built from the J_k, F_k, G_k matrices of the module docstrings directly, with G_k
    # from d Phi / d(ds, dtheta) and d(ds, dtheta) / d(RR, RL, b) by the chain rule.
    corr = np.array([[1.0, 0.3, -0.2], [0.3, 1.0, 0.1], [-0.2, 0.1, 1.0]])
    model = ModelUncertainty(ModelForm.INCREMENT_SQUARED, xy=1e-4, heading=2e-4)
    p = RobotParams(1000, 0.1, 0.09, 0.5, 1e-3, 2e-3, 3e-3, correlation=corr, model=model)
    counts = [(300.0, 100.0), (-50.0, 200.0)]
    n0 = 1000
    rr, rl, b = 0.1, 0.09, 0.5
    pose = np.zeros(3)
    a = np.zeros((3, 3))
    big_p = np.zeros((3, 3))
    cov_paper = np.zeros((3, 3))
    integral = np.zeros((3, 4))
    for n_r, n_l in counts:
        a_r, a_l = 2 * PI * n_r / n0, 2 * PI * n_l / n0
        s_r, s_l = rr * a_r, rl * a_l
        ds, dth = (s_r + s_l) / 2, (s_r - s_l) / b
        phi, jac = _phi_and_jacobian(integration, ds, dth, pose[2])
        # d(ds, dtheta)/d(RR, RL, b) = [[a_R/2, a_L/2, 0], [a_R/b, -a_L/b, -dtheta/b]]
        chain = np.array([[a_r / 2, a_l / 2, 0.0], [a_r / b, -a_l / b, -dth / b]])
        g = jac[:, :2] @ chain
        j = np.column_stack((g, jac[:, 2]))
        q = (phi[0] ** 2 + phi[1] ** 2 + dth**2) * np.diag([1e-4, 1e-4, 2e-4])
        f = np.eye(3) + np.outer(jac[:, 2], [0.0, 0.0, 1.0])
        a = f @ a + g
        big_p = f @ big_p @ f.T + q
        s_w = np.diag([1e-3, 2e-3, 3e-3, math.sqrt(cov_paper[2, 2])])
        c_w = s_w @ s_w
        cov_paper = cov_paper + j @ c_w @ j.T + j @ s_w @ integral.T + integral @ s_w @ j.T + q
        integral = integral + j @ s_w
        pose = pose + phi
    exact_expected = a @ p.cov_params @ a.T + big_p
    nr, nl = zip(*counts, strict=True)
    for method, expected in ((Method.EXACT, exact_expected), (Method.PAPER, cov_paper)):
        result = propagate(nr, nl, p, method=method, integration=integration)
        np.testing.assert_allclose(result.pose[0], pose, rtol=1e-14)
        np.testing.assert_allclose(result.cov[0], expected, rtol=1e-12, atol=1e-20)
        stream = make_propagator(p, method, integration=integration)
        for n_r, n_l in counts:
            stream.step(n_r, n_l)
        np.testing.assert_allclose(stream.cov, expected, rtol=1e-12, atol=1e-20)


@pytest.mark.parametrize("steps", [2000, 20000])
def test_kleeman_per_wheel_straight_run(steps: int) -> None:
    # Kleeman (1995): kR = kL = 1e-6 m^2/m, b = 0.5 m, a 2 m straight run ->
    # P = 1e-4 [[0.01, 0, 0], [0, 0.2133, 0.16], [0, 0.16, 0.16]] as the step shrinks.
    # Closed form: P_xx = k L, P_tt = 4 k L / b^2, P_yt = P_tt L / 2, P_yy = P_tt L^2 / 3.
    model = ModelUncertainty(ModelForm.WHEEL, right=1e-6, left=1e-6)
    p = RobotParams(1000, 0.1, 0.1, 0.5, model=model)
    counts_total = 2.0 / (2 * PI * 0.1) * 1000
    n = np.full(steps, counts_total / steps)
    got = propagate(n, n, p).random_cov
    assert got is not None
    expected = 1e-4 * np.array([[0.01, 0, 0], [0, 0.64 / 3, 0.16], [0, 0.16, 0.16]])
    # x and theta are exact at any step size; y converges like 1/steps.
    np.testing.assert_allclose(got[0][[0, 2, 2], [0, 2, 1]], expected[[0, 2, 2], [0, 2, 1]],
                               rtol=2.0 / steps + 1e-12)  # fmt: skip
    assert got[0][1, 1] == pytest.approx(expected[1, 1], rel=3.0 / steps)
    assert got[0][0, 1] == pytest.approx(0.0, abs=1e-20)
    assert got[0][0, 2] == pytest.approx(0.0, abs=1e-20)


def test_increment_forms_scale_with_rate() -> None:
    # |Phi|^2 shrinks with the step (N steps of L/N add to L^2/N); |Phi| does not.
    straight_counts = 2.0 / (2 * PI * 0.1) * 1000
    for form, ratio in ((ModelForm.INCREMENT_SQUARED, 10.0), (ModelForm.INCREMENT, 1.0)):
        p = RobotParams(1000, 0.1, 0.1, 0.5, model=ModelUncertainty(form, xy=1e-4, heading=1e-4))
        coarse = propagate(np.full(10, straight_counts / 10), np.full(10, straight_counts / 10), p)
        fine = propagate(
            np.full(100, straight_counts / 100), np.full(100, straight_counts / 100), p
        )
        assert coarse.cov[0][0, 0] / fine.cov[0][0, 0] == pytest.approx(ratio, rel=1e-12)
    # the increment form on a straight: P_xx = xy * L exactly
    p = RobotParams(1000, 0.1, 0.1, 0.5, model=ModelUncertainty(ModelForm.INCREMENT, 1e-4, 1e-4))
    got = propagate(np.full(7, straight_counts / 7), np.full(7, straight_counts / 7), p)
    assert got.cov[0][0, 0] == pytest.approx(1e-4 * 2.0, rel=1e-12)
