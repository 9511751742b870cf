"""What optuna-dashboard shows of a search while it runs, through the dashboard's own API: the
objective's name, a study note (policy, lattice, protocol, q_base, target, status), the redundancy
prior as a figure, two live figures (the best schedule so far as a unit × step heatmap, the search
trajectory with the formal checks and the target), refreshed when a generation ends (every ``every``
trials for samplers without generations) and when the search stops, and a note per trial with its
schedule in a person's form (per unit: refreshes and steps)."""

from __future__ import annotations

import optuna
from optuna.trial import FrozenTrial, TrialState

from evo_opt.common.paired import percent_bounds
from evo_opt.objectives.early_stopping import Q_BASE, stop_record, verifications
from evo_opt.objectives.trial_schedule import schedule_of
from evo_opt.samplers.fixed_cardinality import trial_generation
from evo_opt.search.figures import schedule_heatmap

METRIC = "quick score"
PAIRED_METRIC = "retained (paired screen)"  # acceptance=paired: mean(schedule) / mean(full precision), same episodes


class LiveDashboard:
    """An Optuna callback; ``describe`` once before the search."""

    def __init__(self, *, title: str, policy: str, weights_sha256: str, task: str, n_layers: int, n_steps: int,
                 k: int, protocol, delta_acc: float, cap: int | None, every: int = 10, paired=None):
        """``paired``: the PairedSettings of acceptance=paired (None: the paper's acceptance)."""
        self.title, self.policy, self.weights, self.task = title, policy, weights_sha256, task
        self.n_layers, self.n_steps, self.k, self.protocol = n_layers, n_steps, k, protocol
        self.delta_acc, self.cap, self.every, self.paired = delta_acc, cap, every, paired
        self._generation = None

    def describe(self, study: optuna.Study) -> None:
        from optuna_dashboard import save_plotly_graph_object

        # imported here: dashboard loads without torch, so the commands importing it start fast
        from evo_opt.search.redundancy import prior_heatmap, study_prior

        study.set_metric_names([METRIC if self.paired is None else PAIRED_METRIC])
        prior = study_prior(study)
        if prior is not None:
            save_plotly_graph_object(study, prior_heatmap(*prior), graph_object_id="prior")
        self.refresh(study)

    def __call__(self, study: optuna.Study, trial: FrozenTrial) -> None:
        generation = trial_generation(trial)
        ended = generation is not None and self._generation is not None and generation != self._generation
        self._generation = generation
        if ended or stop_record(study) is not None or (generation is None and trial.number % self.every == 0):
            self.refresh(study)

    def refresh(self, study: optuna.Study) -> None:
        from optuna_dashboard import save_note, save_plotly_graph_object

        # imported here: dashboard loads without torch, so the commands importing it start fast
        from evo_opt.search.study_report import trajectory_figure

        done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        save_note(study, self.note(study, done))
        proposed = [t for t in done if schedule_of(t) is not None]
        if proposed:
            best = max(proposed, key=lambda t: t.value)
            schedule = schedule_of(best)
            save_plotly_graph_object(study, schedule_heatmap(schedule, f"Best schedule so far (trial {best.number}, "
                                                                       f"{'quick' if self.paired is None else 'retained'} {best.value:.3f}, K={schedule.k})"),
                                     graph_object_id="best-schedule")
            save_plotly_graph_object(study, trajectory_figure(study), graph_object_id="trajectory")

    def note(self, study: optuna.Study, done: list[FrozenTrial]) -> str:
        """The study's note; ``done``: its completed trials."""
        p, attrs = self.protocol, study.user_attrs
        q_base = attrs.get(Q_BASE)
        best = max(done, key=lambda t: t.value) if done else None
        checks = [f"trial {v['trial']}: {v['formal']:.3f} ({'accepted' if v['accepted'] else 'rejected'})"
                  for v in verifications(study)]
        stop = stop_record(study)
        if self.paired is not None:
            return self._paired_note(study, done, best, stop)
        return "\n".join([
            f"## {self.title}",
            f"- policy `{self.policy}` (SHA-256 {self.weights[:12]}…), task {self.task}; lattice "
            f"{3 * self.n_layers} units × {self.n_steps} steps; K = {self.k} refreshes",
            f"- protocol: quick {p.quick_episodes} episodes (seeds from {p.quick_seed_start}), formal "
            f"{p.formal_episodes} (from {p.formal_seed_start}), final {p.final_groups} × {p.final_episodes} (test seeds)",
            f"- q_base {q_base:.3f} (formal, uncached); target {q_base - self.delta_acc:.3f} (δ_acc {self.delta_acc}); "
            "a quick score ≥ q_base is verified formally" if q_base is not None else "- q_base: not computed yet",
            f"- status: {len(done)}/{self.cap if self.cap is not None else '-'} evaluated schedules"
            + (f", best quick {best.value:.3f} (trial {best.number})" if best else "")
            + f"; formal checks: {', '.join(checks) or 'none'}"
            + (f"; stopped ({stop['reason']})" if stop else "; searching"),
        ]) + "\n"

    def _paired_note(self, study: optuna.Study, done: list[FrozenTrial], best, stop) -> str:
        a, p = self.paired, self.protocol
        decisions = [f"trial {v['trial']}: retained {percent_bounds(d['retained'], d['lo'], d['hi'])} over {d['episodes']} "
                     f"paired episodes, {d['verdict']}" for v in verifications(study) for d in [v["decision"]]]
        return "\n".join([
            f"## {self.title}",
            f"- policy `{self.policy}` (SHA-256 {self.weights[:12]}…), task {self.task}; lattice "
            f"{3 * self.n_layers} units × {self.n_steps} steps; K = {self.k} refreshes",
            f"- acceptance: paired. Certified = keeps ≥ {100 * (1 - a.margin):.0f}% of full precision's score, at "
            f"{100 * a.confidence:.0f}% confidence across the study; each schedule is screened on ≤ {a.screen_episodes} "
            f"paired episodes (seeds from {p.quick_seed_start}), a passed one certified on ≤ {a.cap} (seeds from "
            f"{p.formal_seed_start}), {a.chunk} per look; final {p.final_groups} × {p.final_episodes} paired (test seeds, held out)",
            f"- status: {len(done)}/{self.cap if self.cap is not None else '-'} screened schedules"
            + (f", best retained {best.value:.3f} (trial {best.number})" if best else "")
            + f"; certificates: {'; '.join(decisions) or 'none'}"
            + (f"; stopped ({stop['reason']})" if stop else "; searching"),
        ]) + "\n"
