"""The paired sequential acceptance test (evo_opt.common.paired) on simulated episodes of known truth.

Each simulation draws per-episode pairs (full precision, candidate) whose true retained ratio is set exactly, plays
the sequential decision on them episode by episode up to a cap, and counts the outcomes. Error rates are compared
with the stated alpha through a Clopper-Pearson interval, so a test that is invalid (e.g. a fixed-sample interval
looked at after every batch) fails here: ``test_the_harness_catches_a_test_that_peeks``.
"""

import math

import numpy as np
import pytest
from scipy.stats import beta, norm

from evo_opt.common import paired

DECISIONS = 2000
CAP = 1000


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    a = (1 - level) / 2
    return (0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1)), 1.0 if k == n else float(beta.ppf(1 - a, k + 1, n - k)))


def bernoulli_pairs(rng, n_sims: int, n: int, p_full: float, retained: float, flip_up: float = 0.05):
    """Success/failure pairs: the candidate copies full precision's episode except that it fails a success with
    probability q1 and succeeds a failure with probability ``flip_up``; q1 sets E[c] = retained * p_full exactly."""
    q1 = 1 - (retained * p_full - (1 - p_full) * flip_up) / p_full
    assert 0 <= q1 <= 1
    f = rng.random((n_sims, n)) < p_full
    u = rng.random((n_sims, n))
    c = np.where(f, u >= q1, u < flip_up)
    return c.astype(float), f.astype(float)


def continuous_pairs(rng, n_sims: int, n: int, retained: float):
    """Push-T-like coverage scores: full precision uniform in [0.1, 0.9], the candidate ``retained * f + e`` with
    e uniform in [-0.09, 0.09] (mean 0): correlated pairs in [0, 1] whose ratio of means is ``retained``."""
    f = rng.uniform(0.1, 0.9, (n_sims, n))
    return retained * f + rng.uniform(-0.09, 0.09, (n_sims, n)), f


def sequential_outcomes(c, f, margin, alpha):
    """Per simulated decision: accepted?, rejected?, episodes used (the cap if undecided)."""
    y, m = paired._ratio_terms(c, f, 1 - margin)
    up, down = paired._crossed(y, np.full(c.shape[0], m), alpha)
    first_up = np.where(up.any(axis=1), up.argmax(axis=1), CAP + 1)
    first_down = np.where(down.any(axis=1), down.argmax(axis=1), CAP + 1)
    accepted = first_up < np.minimum(first_down, CAP + 1)
    rejected = (first_down < first_up) & (first_down <= CAP)
    used = np.minimum(np.minimum(first_up, first_down) + 1, c.shape[1])
    return accepted, rejected, used


@pytest.mark.parametrize("kind", ["bernoulli", "continuous"])
@pytest.mark.parametrize("alpha", [0.1, 0.05])
def test_false_accept_rate_at_the_margin_is_at_most_alpha(kind, alpha):
    rng = np.random.default_rng(42)
    margin = 0.03
    pairs = (bernoulli_pairs(rng, DECISIONS, CAP, 0.8, 1 - margin) if kind == "bernoulli"
             else continuous_pairs(rng, DECISIONS, CAP, 1 - margin))
    accepted, _, _ = sequential_outcomes(*pairs, margin, alpha)
    k = int(accepted.sum())
    lo, hi = clopper_pearson(k, DECISIONS)
    print(f"{kind} alpha={alpha}: false accepts {k}/{DECISIONS} = {k / DECISIONS:.4f} (95% CI [{lo:.4f}, {hi:.4f}])")
    assert k / DECISIONS <= alpha


@pytest.mark.parametrize("kind", ["bernoulli", "continuous"])
def test_power_at_no_loss_and_episodes_per_decision(kind):
    rng = np.random.default_rng(7)
    margin, alpha = 0.03, 0.1
    pairs = (bernoulli_pairs(rng, 500, CAP, 0.8, 1.0, flip_up=0.1) if kind == "bernoulli"
             else continuous_pairs(rng, 500, CAP, 1.0))
    accepted, rejected, used = sequential_outcomes(*pairs, margin, alpha)
    print(f"{kind}: power {accepted.mean():.3f}, wrongly rejected {rejected.mean():.3f}, "
          f"episodes median {np.median(used):.0f} [p10 {np.percentile(used, 10):.0f}, p90 {np.percentile(used, 90):.0f}]")
    assert accepted.mean() >= 0.8
    assert rejected.mean() <= alpha


def test_a_clearly_worse_candidate_is_rejected_in_few_episodes():
    rng = np.random.default_rng(3)
    c, f = bernoulli_pairs(rng, 500, CAP, 0.8, 0.6)
    accepted, rejected, used = sequential_outcomes(c, f, 0.03, 0.1)
    assert not accepted.any() and rejected.mean() >= 0.99
    assert np.median(used) <= 60


def test_the_harness_catches_a_test_that_peeks():
    """A fixed-sample one-sided z interval on the paired ratio, looked at after every 10 episodes: its false-accept
    rate at the margin is well above alpha, and the harness that passes the betting test measures that."""
    rng = np.random.default_rng(42)
    margin, alpha = 0.03, 0.1
    c, f = bernoulli_pairs(rng, 500, CAP, 0.8, 1 - margin)
    z = norm.ppf(1 - alpha)
    accepted = np.zeros(len(c), dtype=bool)
    for n in range(10, CAP + 1, 10):
        cm, fm = c[:, :n].mean(axis=1), f[:, :n].mean(axis=1)
        r = cm / fm
        se = (c[:, :n] - r[:, None] * f[:, :n]).std(axis=1, ddof=1) / math.sqrt(n) / fm
        accepted |= r - z * se > 1 - margin
    lo, _ = clopper_pearson(int(accepted.sum()), len(c))
    assert lo > alpha


def test_a_study_of_many_candidates_at_the_margin_false_accepts_at_most_alpha():
    """Ten candidates per study, all exactly at the margin, on the same episodes (the same full precision),
    decided in turn at the study's spent alphas: the chance that any of them is accepted is at most alpha."""
    rng = np.random.default_rng(11)
    studies, per_study, margin, alpha = 400, 10, 0.03, 0.1
    any_accepted = np.zeros(studies, dtype=bool)
    f = (rng.random((studies, CAP)) < 0.8).astype(float)
    for j in range(1, per_study + 1):
        u = rng.random((studies, CAP))
        q1 = 1 - (0.97 * 0.8 - 0.2 * 0.05) / 0.8
        c = np.where(f == 1, u >= q1, u < 0.05).astype(float)
        accepted, _, _ = sequential_outcomes(c, f, margin, paired.study_alpha(alpha, j))
        any_accepted |= accepted
    assert any_accepted.mean() <= alpha


def test_bounds_cover_the_truth_and_agree_with_the_decision():
    rng = np.random.default_rng(5)
    c, f = continuous_pairs(rng, 1, 300, 0.9)
    d = paired.decide(c[0], f[0], margin=0.03, alpha=0.1)
    assert d.verdict == "reject" and d.hi < 0.97
    lo, hi = paired.retained_bounds(c[0], f[0], 0.1)
    assert lo <= 0.9 <= hi
    assert paired.decide(c[0][:5], f[0][:5], margin=0.03, alpha=0.1, cap=5).verdict == "undecided"
    assert paired.decide(c[0][:5], f[0][:5], margin=0.03, alpha=0.1).verdict == "continue"


def test_the_study_alphas_sum_to_alpha():
    assert math.isclose(sum(paired.study_alpha(0.1, j) for j in range(1, 100001)), 0.1, rel_tol=1e-4)


@pytest.mark.parametrize("bad", [dict(margin=1.0), dict(margin=-0.1), dict(alpha=0), dict(alpha=1.5)])
def test_bad_margin_or_alpha_is_one_line(bad):
    with pytest.raises(ValueError, match="expected a number"):
        paired.decide([0.5], [0.5], **({"margin": 0.03, "alpha": 0.1} | bad))


def test_scores_outside_zero_one_are_refused():
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        paired.decide([1.5], [0.5])


def test_uncached_solvers_at_one_step_count_keep_their_episodes_apart(tiny_policy):
    """Two solvers sampled uncached at the same N are different policies: their kept finals and paired episodes have
    different keys (once they shared one, and a frontier gave DPM-Solver++ 3M and UniPC the 2M's final); the policy's
    own sampler and DDIM keep the keys the committed stores hold."""
    import optuna

    from evo_opt.objectives.paired_acceptance import EpisodeStore
    from evo_opt.objectives.rollout import Protocol, RolloutObjective

    objectives = [RolloutObjective(tiny_policy.with_solver(s, 5), "pusht", 0, Protocol()) for s in ("ddim", "dpm++2m", "unipc")]
    store = EpisodeStore(optuna.create_study(), chunk=25)
    assert len({o._kept_key("final", None) for o in objectives}) == 3
    assert len({store.key(o, None, 700000) for o in objectives}) == 3
    own = RolloutObjective(tiny_policy, "pusht", 0, Protocol())
    assert own._kept_key("final", None) == f"final:{own.n_steps}:uncached"
    assert objectives[0]._kept_key("final", None) == "final:5:uncached"  # DDIM's, as before
