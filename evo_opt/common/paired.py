"""Paired, sequential, anytime-valid non-inferiority: does a schedule keep full precision's score?

A candidate schedule and full precision play the same episodes (same reset seed, same diffusion noise:
``evaluate(noise="episode")``), so each episode gives a pair ``(c_i, f_i)`` of scores in [0, 1]. The quantity
decided is the **retained fraction** ``r* = E[c] / E[f]``; "keeps 97%" is ``r* >= 0.97`` (a relative margin of
0.03). For a hypothesised ratio ``r`` the pair maps to ``y_i(r) = (c_i + r (1 - f_i)) / (1 + r)`` in [0, 1], whose
mean is ``r / (1 + r)`` exactly when ``r = r*``, so a test of a bounded mean serves every ``r``.

The test is **testing by betting** (Waudby-Smith & Ramdas, "Estimating means of bounded random variables by
betting", JRSS-B 2024): the capital ``K_n(r) = prod_i (1 + lam_i (y_i(r) - m(r)))`` with a predictable plug-in bet
``lam_i`` (their Eq. 26, truncated at ``TRUNCATION / m`` so the capital stays positive) is a non-negative
supermartingale under ``r* <= r``, so by Ville's inequality ``P(sup_n K_n(r) >= 1/alpha) <= alpha``: the lower
bound ``lo_n = min{r : sup_{t<=n} K_t(r) < 1/alpha}`` holds for all ``n`` at once with probability ``>= 1 - alpha``,
however often it is looked at and whenever the episodes stop. The upper bound bets the other way (``1 - lam``),
likewise. A candidate is **accepted** when its lower bound clears the margin, **rejected** when its upper bound
falls below it, and **undecided** if neither happens by the episode cap. The false-accept rate at a true ratio
at or below the margin is at most ``alpha`` (measured in tests/test_paired.py).

    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> full = (rng.random(400) < 0.8).astype(float)
    >>> same = np.where(rng.random(400) < 0.95, full, 1 - full)  # agrees with full precision on 95% of episodes
    >>> d = decide(same, full, margin=0.2, alpha=0.1)
    >>> d.verdict, d.episodes
    ('accept', 13)
    >>> decide(np.zeros(400), full, margin=0.03, alpha=0.1).verdict
    'reject'
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

TRUNCATION = 0.5  # the largest bet, as a fraction of what keeps the capital positive (WSR's c)
RATIO_GRID = np.round(np.arange(0.0, 2.0005, 0.001), 3)  # the ratios the bounds are read off (0.1% steps)


def _bets(y: np.ndarray, alpha: float) -> np.ndarray:
    """WSR's predictable plug-in bets for observations ``y`` (..., n) in [0, 1]: bet i uses y_1..y_{i-1} only."""
    n = y.shape[-1]
    t = np.arange(1, n + 1)
    mean = (0.5 + np.cumsum(y, axis=-1)) / (t + 1)  # mu_hat_t
    var = (0.25 + np.cumsum((y - mean) ** 2, axis=-1)) / (t + 1)  # sigma_hat^2_t
    prev_var = np.concatenate([np.full(y.shape[:-1] + (1,), 0.25), var[..., :-1]], axis=-1)
    return np.sqrt(2 * math.log(1 / alpha) / (prev_var * t * np.log(t + 1)))


def _crossed(y: np.ndarray, m: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """For observations ``y`` (..., n) and null means ``m`` (...): whether the capital betting on a mean above ``m``
    (below ``m``) has reached ``1/alpha`` by each episode, as (..., n) booleans (once crossed, crossed for good)."""
    lam = _bets(y, alpha)
    m = np.asarray(m, dtype=float)[..., None]
    up = np.minimum(lam, TRUNCATION / np.maximum(m, 1e-12))
    down = np.minimum(lam, TRUNCATION / np.maximum(1 - m, 1e-12))
    threshold = math.log(1 / alpha)
    log_up = np.cumsum(np.log1p(up * (y - m)), axis=-1)
    log_down = np.cumsum(np.log1p(-down * (y - m)), axis=-1)
    return np.maximum.accumulate(log_up >= threshold, axis=-1), np.maximum.accumulate(log_down >= threshold, axis=-1)


def _ratio_terms(candidate: np.ndarray, full: np.ndarray, ratio) -> tuple[np.ndarray, np.ndarray]:
    """``y(r)`` and its null mean ``m(r)`` for ratios ``ratio`` (a number or an array over a leading axis)."""
    r = np.asarray(ratio, dtype=float)[..., None]
    return (candidate + r * (1 - full)) / (1 + r), (r / (1 + r))[..., 0]


@dataclass(frozen=True)
class Decision:
    """One paired decision: ``verdict`` accept / reject / undecided (at the cap) / continue (more episodes may
    decide it); ``retained`` = mean(candidate) / mean(full) and its anytime-valid bounds ``lo``, ``hi`` (each
    holding with probability >= 1 - alpha), over ``episodes`` paired episodes."""

    verdict: str
    episodes: int
    retained: float
    lo: float
    hi: float
    margin: float
    alpha: float
    candidate_mean: float
    full_mean: float

    def to_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        """One line, e.g. ``retained 98.2% [95.1, 101.0] (95% bounds, 240 paired episodes)``."""
        return (f"retained {percent_bounds(self.retained, self.lo, self.hi)} "
                f"({confidence_text(self.alpha)} bounds, {self.episodes} paired episodes)")


def percent_bounds(value: float, lo: float, hi: float | None) -> str:
    """``98.2% [95.1, 101.0]``: a retained fraction and its bounds in percent (an open upper bound, stored in JSON as
    null, reads ``inf``)."""
    return f"{100 * value:.1f}% [{100 * lo:.1f}, {'inf' if hi is None or hi == math.inf else f'{100 * hi:.1f}'}]"


def confidence_text(alpha: float) -> str:
    """``1 - alpha`` as a percentage with the digits that tell it from 100%: 90%, 97.5%, 99.67%."""
    return f"{100 * (1 - alpha):.4g}%"


def retained_bounds(candidate, full, alpha: float) -> tuple[float, float]:
    """Anytime-valid lower and upper bounds on ``E[c] / E[f]`` after all the episodes given, read off
    :data:`RATIO_GRID` (each bound holds with probability >= 1 - alpha)."""
    c, f = _pair(candidate, full)
    if not len(c):
        return 0.0, math.inf
    y, m = _ratio_terms(c, f, RATIO_GRID)
    up, down = _crossed(y, m, alpha)
    plausible_low, plausible_high = ~up[:, -1], ~down[:, -1]
    lo = RATIO_GRID[plausible_low].min() if plausible_low.any() else RATIO_GRID[-1]
    hi = RATIO_GRID[plausible_high].max() if plausible_high.any() else RATIO_GRID[0]
    return float(lo), (math.inf if hi >= RATIO_GRID[-1] else float(hi))


def decide(candidate, full, *, margin: float = 0.03, alpha: float = 0.1, cap: int | None = None) -> Decision:
    """Decide non-inferiority at ``retained >= 1 - margin`` on the paired episodes given, in their order (the order
    the episodes were played in: the decision is read at the first episode where it is clear, so episodes after it
    are not used). ``cap``: the episode cap; reached undecided -> ``undecided``, else ``continue``."""
    check_margin(margin, alpha)
    c, f = _pair(candidate, full)
    n = len(c)
    verdict, used = ("continue" if cap is None or n < cap else "undecided"), n
    if n:
        y, m = _ratio_terms(c, f, 1 - margin)
        up, down = _crossed(y, m, alpha)
        first_up = int(np.argmax(up)) if up.any() else None
        first_down = int(np.argmax(down)) if down.any() else None
        if first_up is not None and (first_down is None or first_up <= first_down):
            verdict, used = "accept", first_up + 1
        elif first_down is not None:
            verdict, used = "reject", first_down + 1
    c, f = c[:used], f[:used]
    lo, hi = retained_bounds(c, f, alpha)
    return Decision(verdict=verdict, episodes=used, retained=ratio(c, f), lo=lo, hi=hi, margin=margin, alpha=alpha,
                    candidate_mean=float(c.mean()) if used else math.nan, full_mean=float(f.mean()) if used else math.nan)


def ratio(candidate, full) -> float:
    """mean(candidate) / mean(full) (nan where full precision scores nothing)."""
    c, f = _pair(candidate, full)
    return float(c.mean() / f.mean()) if len(c) and f.mean() > 0 else math.nan


def fixed_ratio_interval(candidate, full, alpha: float) -> tuple[float, float]:
    """A fixed-sample two-sided (1 - 2 alpha) interval on the retained ratio by the delta method on paired episodes,
    for a held-out check of a fixed number of episodes (no sequential looks)."""
    from scipy.stats import norm

    c, f = _pair(candidate, full)
    r = ratio(c, f)
    residual = c - r * f  # the ratio estimator's influence, up to 1 / mean(f)
    se = float(residual.std(ddof=1) / math.sqrt(len(c)) / f.mean())
    z = float(norm.ppf(1 - alpha))
    return r - z * se, r + z * se


def held_out(candidate, full) -> dict:
    """A held-out check on paired episodes no decision used: retained and its fixed-sample 95% interval."""
    lo, hi = fixed_ratio_interval(candidate, full, 0.025)
    return {"episodes": len(candidate), "retained": ratio(candidate, full), "lo": lo, "hi": hi, "level": 0.95,
            "method": "paired delta method, fixed sample"}


def check_fraction(name: str, value, *, zero_ok: bool = False, hint: str = "") -> None:
    """Raise unless ``value`` is a number in ``[0, 1)`` (``zero_ok``) or ``(0, 1)``; the message names it ``name``."""
    low_ok = isinstance(value, (int, float)) and not isinstance(value, bool) and (value >= 0 if zero_ok else value > 0)
    if not (low_ok and value < 1):
        raise ValueError(f"{name}={value!r}: expected a number in {'[0, 1)' if zero_ok else '(0, 1)'}{hint}")


def check_margin(margin: float, alpha: float) -> None:
    check_fraction("margin", margin, zero_ok=True, hint=" (0.03 = keeps 97% of full precision)")
    check_fraction("alpha", alpha, hint=" (0.1 = 90% confidence)")


def study_alpha(alpha: float, index: int) -> float:
    """The confidence spent on a study's ``index``-th decision (1, 2, ...): ``alpha / (index (index + 1))``, which
    sums to ``alpha`` over any number of decisions, so the chance that any decision of a study accepts a schedule
    that does not keep the margin is at most ``alpha`` (a union bound)."""
    if index < 1:
        raise ValueError(f"decision index {index}: counts from 1")
    return alpha / (index * (index + 1))


def _pair(candidate, full) -> tuple[np.ndarray, np.ndarray]:
    c, f = np.asarray(candidate, dtype=float), np.asarray(full, dtype=float)
    if c.shape != f.shape or c.ndim != 1:
        raise ValueError(f"paired scores need two equal-length lists, got {c.shape} and {f.shape}")
    if len(c) and (c.min() < 0 or c.max() > 1 or f.min() < 0 or f.max() > 1):
        raise ValueError("paired scores must lie in [0, 1]")
    return c, f
