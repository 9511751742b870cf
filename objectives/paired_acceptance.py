"""Paired acceptance (``acceptance=paired``): a schedule is compared with full precision on the same episodes.

Every episode's noise comes from its own seed (``protocol.noise=episode``), so a schedule and full precision play
the same episode and each episode gives a pair of scores. Full precision's per-episode scores are played once per
study and kept in it, chunk by chunk, as are every schedule's (:class:`EpisodeStore`), so nothing is played twice
and an interrupted decision goes on at its next chunk.

- **Screen** (the trial's value): paired episodes on the quick seeds, ``chunk`` at a time up to
  ``screen_episodes``. The trial's value is its retained estimate, mean(schedule) / mean(full precision). It is
  dropped as soon as its upper bound at ``screen_confidence`` falls below ``1 - margin`` (clearly worse: a few
  episodes), and passed on to the certificate if its estimate at the end reaches ``1 - margin``.
- **Certificate** (:class:`PairedAcceptance`, a study callback like the paper's early stopping; every schedule the
  screen passes, seeds included): paired episodes
  on the formal seeds, ``chunk`` at a time, decided after each chunk by :func:`evo_opt.common.paired.decide` until it
  accepts, rejects or reaches ``cap`` undecided. The j-th decision of a study runs at ``alpha / (j (j + 1))``
  (:func:`evo_opt.common.paired.study_alpha`), so across the whole study the chance of accepting any schedule that keeps
  less than ``1 - margin`` is at most ``alpha = 1 - confidence``. An acceptance stops the search.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from evo_opt.common.paired import Decision, check_fraction, decide, study_alpha
from evo_opt.objectives.early_stopping import Q_BASE, TargetEarlyStopping, decision_index, record_verification, verifications
from evo_opt.objectives.rollout import uncached_name
from evo_opt.objectives.trial_schedule import schedule_of

SCREEN_KEY = "screen"  # trial user attribute: the screen's decision (a Decision's dict, verdict pass / drop)
EPISODES_PREFIX = "episodes"  # study user attributes: one chunk of one schedule's (or full precision's) scores


@dataclass(frozen=True)
class PairedSettings:
    margin: float = 0.03
    confidence: float = 0.9
    chunk: int = 25
    cap: int = 300
    screen_episodes: int = 50
    screen_confidence: float = 0.7

    def __post_init__(self):
        for name in ("margin", "confidence", "screen_confidence"):
            check_fraction(f"acceptance.{name}", getattr(self, name), zero_ok=name == "margin")
        for name in ("chunk", "cap", "screen_episodes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"acceptance.{name}={value!r}: expected a positive integer")

    @property
    def alpha(self) -> float:
        return 1 - self.confidence


class EpisodeStore:
    """Per-episode scores, one record per chunk of ``chunk`` consecutive seeds of one schedule (``None``: the
    objective's policy uncached) on one lattice: by default in a study's user attributes (``study``), else in any
    ``get(key)`` / ``put(key, scores)`` pair (``evo_opt.analysis.certify`` keeps a JSON file). A chunk is written once, whole,
    by whoever plays it first, so concurrent workers never overwrite each other's records (at worst two play the
    same chunk and write the same scores)."""

    def __init__(self, study: optuna.Study | None, chunk: int, get=None, put=None, prefix: str = EPISODES_PREFIX):
        self.chunk, self.prefix = chunk, prefix
        self.get = get or (lambda key: study.user_attrs.get(key))
        self.put = put or study.set_user_attr

    def key(self, objective, schedule, first_seed: int) -> str:
        # the lattice's steps: the uncached policy's, or the schedule's own (whichever policy it is applied to)
        steps, who = ((objective.n_steps, uncached_name(objective.solver)) if schedule is None
                      else (schedule.n_steps, schedule.signature()))
        return f"{self.prefix}:{steps}:{objective.protocol.noise_seed}:{who}:{first_seed}:{self.chunk}"

    def chunk_scores(self, objective, schedule, first_seed: int, desc: str) -> list[float]:
        """One chunk's scores from ``first_seed`` on, played (and kept) if not kept yet."""
        key = self.key(objective, schedule, first_seed)
        kept = self.get(key)
        if kept is None:
            kept = [round(s, 6) for s in objective.play(schedule, first_seed, self.chunk, desc)]
            self.put(key, kept)
        return kept

    def scores(self, objective, schedule, seed_start: int, n: int, desc: str) -> np.ndarray:
        """The first ``n`` episodes' scores from ``seed_start`` on, playing the chunks not kept yet."""
        out = [score for first in range(seed_start, seed_start + n, self.chunk)
               for score in self.chunk_scores(objective, schedule, first, desc)]
        return np.asarray(out[:n], dtype=float)


def sequential_decision(store: EpisodeStore, objective, full_objective, schedule, seed_start: int, *, margin: float,
                        alpha: float, cap: int, desc: str, on_look=None) -> tuple[Decision, np.ndarray, np.ndarray]:
    """The paired decision from ``seed_start`` on, one chunk of the store per look, until it accepts, rejects or
    reaches ``cap`` episodes undecided; ``on_look(decision)`` after each look. Returns the decision and the
    schedule's and full precision's scores of the episodes played."""
    cand, full = [], []
    while True:
        first = seed_start + len(cand)
        full += store.chunk_scores(full_objective, None, first, desc)
        cand += store.chunk_scores(objective, schedule, first, desc)
        n = min(len(cand), cap)
        d = decide(cand[:n], full[:n], margin=margin, alpha=alpha, cap=cap)
        if on_look is not None:
            on_look(d)
        if d.verdict != "continue":
            return d, np.asarray(cand[:n], dtype=float), np.asarray(full[:n], dtype=float)


class PairedScreen:
    """The trial's value under ``acceptance=paired`` (set as ``RolloutObjective.screen``)."""

    def __init__(self, objective, full_objective, settings: PairedSettings, store: EpisodeStore):
        self.objective, self.full, self.settings, self.store = objective, full_objective, settings, store

    def __call__(self, trial: optuna.Trial, schedule) -> float:
        s = self.settings

        def report(d: Decision) -> None:  # each look as an intermediate value: the dashboard draws the screen's curve
            if np.isfinite(d.retained):
                trial.report(d.retained, d.episodes)

        d, cand, _ = sequential_decision(self.store, self.objective, self.full, schedule,
                                         self.objective.protocol.quick_seed_start, margin=s.margin,
                                         alpha=1 - s.screen_confidence, cap=s.screen_episodes, desc="screen", on_look=report)
        passed = d.verdict != "reject" and d.retained >= 1 - s.margin
        trial.set_user_attr(SCREEN_KEY, {**d.to_dict(), "verdict": "pass" if passed else "drop", "played": len(cand)})
        trial.set_user_attr("episode_scores", [round(c, 4) for c in cand[:d.episodes]])
        return d.retained if np.isfinite(d.retained) else d.lo  # full precision scored nothing: no ratio, its bound


class PairedAcceptance(TargetEarlyStopping):
    """The paper's early-stopping callback with the paired certificate as its verification: a trial whose screen
    passed (or a seed marked to be verified) is certified on the formal seeds; an acceptance stops the search.
    ``full_objective``: the policy full precision is (for EVO on a DDIM lattice, the policy as trained)."""

    def __init__(self, objective, full_objective, settings: PairedSettings, store: EpisodeStore,
                 max_evaluations: int | None = None, log=print):
        super().__init__(objective, delta_acc=0.0, max_evaluations=max_evaluations, log=log)
        self.full, self.settings, self.store = full_objective, settings, store

    def _triggers(self, study: optuna.Study, trial: FrozenTrial, q_base: float) -> bool:
        """The screen passed it. Seeds marked to be verified at once (``VERIFY_KEY``) are screened like the rest:
        a certificate costs a share of the study's confidence, so none is spent on a schedule clearly worse."""
        return trial.user_attrs.get(SCREEN_KEY, {}).get("verdict") == "pass"

    def honest_best(self, study: optuna.Study) -> FrozenTrial:
        """Nothing accepted: the decided schedule with the highest lower bound, else the best screen estimate."""
        decided = verifications(study)
        if decided:
            return study.trials[max(decided, key=lambda v: (v["decision"]["lo"], v["decision"]["retained"]))["trial"]]
        return study.best_trial

    def q_base(self, study: optuna.Study) -> float:
        """Full precision's mean on the first formal chunk (its episodes are the first of every certificate)."""
        if Q_BASE not in study.user_attrs:
            self.log("full precision on the first formal episodes (kept for every paired decision) ...")
            p = self.objective.protocol
            full = self.store.scores(self.full, None, p.formal_seed_start, self.settings.chunk, "formal")
            study.set_user_attr(Q_BASE, float(full.mean()))
        return study.user_attrs[Q_BASE]

    def _verify(self, study: optuna.Study, trial: FrozenTrial) -> None:
        if any(v["signature"] == trial.user_attrs.get("signature") for v in verifications(study)):
            return
        index = decision_index(study, trial.number)
        alpha = study_alpha(self.settings.alpha, index)
        why = f"screen retained {trial.value:.3f}"
        self.log(f"trial {trial.number}: {why} -> paired certificate (decision {index} of the study, alpha {alpha:.4f})")
        d, _, _ = sequential_decision(self.store, self.objective, self.full, schedule_of(trial),
                                      self.objective.protocol.formal_seed_start, margin=self.settings.margin, alpha=alpha,
                                      cap=self.settings.cap, desc="formal",
                                      on_look=lambda d: self.log(f"trial {trial.number}: {d.describe()} -> {d.verdict}"))
        record = {"trial": trial.number, "signature": trial.user_attrs["signature"], "quick": trial.value,
                  "formal": d.candidate_mean, "q_base": d.full_mean, "delta_acc": None, "accepted": d.verdict == "accept",
                  "decision": d.to_dict(), "decision_index": index,
                  "evaluations_before": len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))}
        record_verification(study, record)
