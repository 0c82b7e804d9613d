"""The few distribution functions verification needs, without scipy.

Verification needs chi-square quantiles (the ellipse limits chi2_2(p) and chi2_3(p), and
the ANEES bounds chi2_{2n}(alpha/2) / n), the binomial tail of the set test and the
Clopper-Pearson interval of the inside rate. ``scipy.stats`` would give them but costs
a second to import, longer than a one-log verify takes. The routines here agree with
scipy to about 1e-12 relative over the ranges verification uses (the tests say so):

- chi-square: the regularized lower incomplete gamma function P(a, x) by its power
  series for x < a + 1 and by Lentz's continued fraction for Q(a, x) otherwise
  (Press et al., *Numerical Recipes*, 3rd ed., sec. 6.2), evaluated in log space so
  that thousands of degrees of freedom do not underflow; 2 degrees of freedom have the
  closed form chi2_2(p) = -2 ln(1 - p);
- binomial tail and Clopper-Pearson: the regularized incomplete beta function
  I_x(a, b) by its continued fraction (ibid. sec. 6.4);
- quantiles by bisection on the distribution function, refined by Newton steps.
"""

from __future__ import annotations

import functools
import math

__all__ = [
    "beta_cdf",
    "beta_quantile",
    "binomial_sf",
    "chi2_cdf",
    "chi2_quantile",
    "chi2_sf",
    "clopper_pearson",
]

_EPS = 1e-16
_TINY = 1e-300
_MAX_ITER = 10_000


def _check_probability(name: str, p: float) -> None:
    if not (math.isfinite(p) and 0.0 < p < 1.0):
        raise ValueError(f"{name} must lie strictly between 0 and 1, got {p!r}")


def _lentz_step(d: float, c: float, a: float, b: float) -> tuple[float, float, float]:
    """One step of the modified Lentz method for a continued fraction b0 + a1/(b1 + a2/(b2 ...)).

    Returns the new (d, c) and the factor delta = c d by which the running value changes.
    """
    d = b + a * d
    d = 1.0 / (_TINY if abs(d) < _TINY else d)
    c = b + a / c
    c = _TINY if abs(c) < _TINY else c
    return d, c, c * d


def _gamma_series(a: float, x: float) -> float:
    """P(a, x) by its series, for x < a + 1."""
    term = total = 1.0 / a
    ap = a
    for _ in range(_MAX_ITER):
        ap += 1.0
        term *= x / ap
        total += term
        if abs(term) < abs(total) * _EPS:
            break
    return total * math.exp(-x + a * math.log(x) - math.lgamma(a))


def _gamma_fraction(a: float, x: float) -> float:
    """Q(a, x) = 1 - P(a, x) by its continued fraction (modified Lentz), for x >= a + 1."""
    b = x + 1.0 - a
    c = 1.0 / _TINY
    d = 1.0 / b
    h = d
    for i in range(1, _MAX_ITER):
        b += 2.0
        d, c, delta = _lentz_step(d, c, -i * (i - a), b)
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return math.exp(-x + a * math.log(x) - math.lgamma(a)) * h


def _chi2_tails(x: float, dof: int) -> tuple[float, float]:
    """(P(X <= x), P(X >= x)) for X ~ chi2_dof: the series gives the lower tail, the
    continued fraction the upper, and the other is one minus it, so that each tail is
    accurate where it is small."""
    if dof < 1:
        raise ValueError(f"degrees of freedom must be at least 1, got {dof}")
    if math.isnan(x):
        return math.nan, math.nan
    if x <= 0.0:
        return 0.0, 1.0
    if math.isinf(x):
        return 1.0, 0.0
    a, half = 0.5 * dof, 0.5 * x
    if half < a + 1.0:
        p = min(1.0, _gamma_series(a, half))
        return p, max(0.0, 1.0 - p)
    q = min(1.0, _gamma_fraction(a, half))
    return max(0.0, 1.0 - q), q


def chi2_cdf(x: float, dof: int) -> float:
    """P(X <= x) for X ~ chi-square with ``dof`` degrees of freedom."""
    return _chi2_tails(x, dof)[0]


def chi2_sf(x: float, dof: int) -> float:
    """P(X >= x) for X ~ chi-square with ``dof`` degrees of freedom, accurate in the far tail
    (the continued fraction gives Q directly, where 1 - chi2_cdf would round to 0)."""
    return _chi2_tails(x, dof)[1]


def _chi2_pdf(x: float, dof: int) -> float:
    a = 0.5 * dof
    return math.exp((a - 1.0) * math.log(x) - 0.5 * x - a * math.log(2.0) - math.lgamma(a))


@functools.lru_cache(maxsize=64)  # a few (p, dof) pairs per run, each asked for every log
def chi2_quantile(p: float, dof: int) -> float:
    """The x with P(X <= x) = p: 5.991 for (0.95, 2), 7.815 for (0.95, 3).

    Raises:
        ValueError: p outside (0, 1) or dof below 1.
    """
    _check_probability("the probability", p)
    if dof < 1:
        raise ValueError(f"degrees of freedom must be at least 1, got {dof}")
    if dof == 2:
        return -2.0 * math.log1p(-p)  # closed form: the exponential distribution
    lo, hi = 0.0, max(1.0, float(dof))
    while chi2_cdf(hi, dof) < p:
        lo, hi = hi, 2.0 * hi
    x = 0.5 * (lo + hi)
    for _ in range(200):  # bisection keeps the bracket; Newton converges in a few steps
        f = chi2_cdf(x, dof) - p
        if f > 0.0:
            hi = x
        else:
            lo = x
        density = _chi2_pdf(x, dof) if x > 0.0 else 0.0
        step = f / density if density > 0.0 else math.inf
        if abs(step) <= 1e-15 * x:
            return x - step
        newton = x - step
        x = newton if lo < newton < hi else 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * hi:
            break
    return x


def _beta_fraction(a: float, b: float, x: float) -> float:
    """The continued fraction of I_x(a, b) (modified Lentz)."""
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    d = _TINY if abs(d) < _TINY else d
    d = 1.0 / d
    h = d
    for m in range(1, _MAX_ITER):
        m2 = 2 * m
        d, c, even = _lentz_step(d, c, m * (b - m) * x / ((qam + m2) * (a + m2)), 1.0)
        d, c, delta = _lentz_step(d, c, -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)), 1.0)
        h *= even * delta
        if abs(delta - 1.0) < _EPS:
            break
    return h


def beta_cdf(x: float, a: float, b: float) -> float:
    """I_x(a, b): P(X <= x) for X ~ Beta(a, b), a, b > 0."""
    if not (a > 0.0 and b > 0.0):
        raise ValueError(f"beta parameters must be positive, got {a!r}, {b!r}")
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = (
        math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    )
    front = math.exp(log_front)
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _beta_fraction(a, b, x) / a
    return 1.0 - front * _beta_fraction(b, a, 1.0 - x) / b


def beta_quantile(p: float, a: float, b: float) -> float:
    """The x with I_x(a, b) = p, by bisection (60 halvings reach the last bits)."""
    _check_probability("the probability", p)
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if beta_cdf(mid, a, b) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def binomial_sf(m: int, n: int, p: float) -> float:
    """P(X >= m) for X ~ Binomial(n, p): 1 for m <= 0, I_p(m, n - m + 1) otherwise."""
    if n < 0 or not (0.0 <= p <= 1.0):
        raise ValueError(f"binomial needs n >= 0 and p in [0, 1], got {n}, {p!r}")
    if m <= 0:
        return 1.0
    if m > n:
        return 0.0
    return beta_cdf(p, float(m), float(n - m + 1))


def clopper_pearson(successes: int, n: int, level: float) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a binomial proportion at ``level`` (e.g. 0.95)."""
    _check_probability("the level", level)
    if not 0 <= successes <= n or n < 1:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes}, {n}")
    tail = 0.5 * (1.0 - level)
    lower = 0.0 if successes == 0 else beta_quantile(tail, successes, n - successes + 1)
    upper = 1.0 if successes == n else beta_quantile(1.0 - tail, successes + 1, n - successes)
    return lower, upper
