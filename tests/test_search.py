"""The search pieces around the sampler: rollout objective, early stopping, the run CLI, the dashboard."""

import json
import pathlib
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import optuna
import pytest

from conftest import SHORT_EPISODES, SHORT_STEPS, interrupt_when, trial_running
from evo_opt.search.redundancy import study_prior
from evo_opt.search.settings import choices, study_preset
from evo_opt.policy.schedule import Schedule
from evo_opt.objectives.early_stopping import Q_BASE, TargetEarlyStopping, stop_record, verifications
from evo_opt.objectives.rollout import Protocol, RolloutObjective
from evo_opt.objectives.trial_schedule import ITEMS_KEY, ORIGIN_KEY, VERIFY_KEY, schedule_of, seed_attrs

optuna.logging.set_verbosity(optuna.logging.WARNING)
TINY_PROTOCOL = Protocol(quick_episodes=2, formal_episodes=2, final_groups=2, final_episodes=2, max_episode_steps=SHORT_STEPS)


def test_objective_records_schedule_and_prunes_duplicates(tiny_policy):
    objective = RolloutObjective(tiny_policy, "pusht", k=12, protocol=TINY_PROTOCOL)
    items = Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=2).items()
    study = optuna.create_study(direction="maximize")
    study.enqueue_trial({}, user_attrs={ITEMS_KEY: items})
    study.enqueue_trial({}, user_attrs={ITEMS_KEY: items})
    study.optimize(objective, n_trials=2)
    first, second = study.trials
    assert first.state == optuna.trial.TrialState.COMPLETE and 0 <= first.value <= 1
    assert first.user_attrs["k"] == 12 and len(first.user_attrs["episode_scores"]) == 2
    assert first.user_attrs["unit_counts"] == [2] * 6 and first.user_attrs["gflops"] > 0
    assert second.state == optuna.trial.TrialState.PRUNED and second.user_attrs["duplicate_of"] == 0


class StandInObjective:
    """Stands in for RolloutObjective: quick score = trial value given by the test, formal and confirmation
    scores = table lookups."""

    n_layers, n_steps = 2, 10

    def __init__(self, formal_by_signature, confirm_by_signature=None, protocol=Protocol()):
        self.formal_by_signature, self.confirm_by_signature = formal_by_signature, confirm_by_signature or {}
        self.protocol = protocol
        self.formal_calls, self.confirm_calls = [], []

    def confirm(self, schedule):
        self.confirm_calls.append(schedule.signature())
        return {"mean_score": self.confirm_by_signature[schedule.signature()]}

    def formal(self, schedule, study=None):
        key = None if schedule is None else schedule.signature()
        self.formal_calls.append(key)
        return {"mean_score": self.formal_by_signature[key], "success_rate": 0.0, "n_episodes": 50, "seed_start": 0}

    def kept(self, kind, schedule, study):
        return 0  # nothing kept: its evaluations are lookups


def add_trial(study, value, seed):
    s = Schedule.random(12, np.random.default_rng(seed), n_layers=2, n_steps=10)
    study.add_trial(optuna.trial.create_trial(value=value, user_attrs={**seed_attrs(s, "mutation"), "signature": s.signature()}))
    return s.signature(), study.trials[-1]


def test_early_stopping_verifies_accepts_and_stops_every_worker(tmp_path):
    storage = f"sqlite:///{tmp_path}/es.db"
    study = optuna.create_study(study_name="es", storage=storage, direction="maximize")
    sig_low, t_low = add_trial(study, 0.5, 0)
    sig_hit, t_hit = add_trial(study, 0.85, 1)
    sig_ok, t_ok = add_trial(study, 0.9, 2)
    objective = StandInObjective({None: 0.8, sig_hit: 0.7, sig_ok: 0.79})
    stopper = TargetEarlyStopping(objective, delta_acc=0.02)
    stopper(study, t_low)  # below q_base: no formal evaluation
    assert study.user_attrs[Q_BASE] == 0.8 and objective.formal_calls == [None]
    stopper(study, t_hit)  # triggers, formal 0.70 < 0.78: rejected, search goes on
    assert [v["accepted"] for v in verifications(study)] == [False] and stop_record(study) is None
    stopper(study, t_hit)  # never verified twice
    assert objective.formal_calls.count(sig_hit) == 1
    stopper(study, t_ok)  # formal 0.79 >= 0.78: accepted
    assert stop_record(study) == {"reason": "accepted", "trial": 2, "formal": 0.79}
    # another worker on the same storage stops at its next trial, without evaluating anything
    other = optuna.load_study(study_name="es", storage=storage)
    calls = []
    other.optimize(lambda t: calls.append(t.number) or 0.0, n_trials=5,
                   callbacks=[TargetEarlyStopping(StandInObjective({}), 0.02)])
    assert len(calls) == 1  # the one trial already running when the flag was seen
    assert len(verifications(study)) == 2


def test_seed_schedules_are_verified_whatever_their_quick_score_when_asked(tmp_path):
    from evo_opt.search.seeds import enqueue_seeds

    study = optuna.create_study(storage=f"sqlite:///{tmp_path}/seeds.db", direction="maximize")
    marked, plain, later = (Schedule.random(12, np.random.default_rng(i), n_layers=2, n_steps=10) for i in range(3))
    said = []
    enqueue_seeds(study, [("descended.json", marked), ("uniform", plain), ("uniform", plain)], verify=1, log=said.append)
    assert said == []  # a new study's seeds are not news
    waiting = study.get_trials(states=(optuna.trial.TrialState.WAITING,))
    assert [schedule_of(t) for t in waiting] == [marked, plain]  # a seed twice is enqueued once
    assert [bool(t.user_attrs.get(VERIFY_KEY)) for t in waiting] == [True, False]
    enqueue_seeds(study, [("descended.json", later), ("uniform", plain)], verify=1, log=said.append)  # resumed, changed
    assert [schedule_of(t) for t in study.get_trials(states=(optuna.trial.TrialState.WAITING,))] == [marked, plain, later]
    assert study.trials[-1].user_attrs[VERIFY_KEY] and "1 seed schedule(s) new to it" in said[0]
    assert study.user_attrs["seed_schedules"] == ["descended.json", "uniform", "descended.json"]
    scored = optuna.create_study(storage=f"sqlite:///{tmp_path}/seeds.db", study_name="scored", direction="maximize")
    for s, attrs in ((marked, {VERIFY_KEY: True}), (plain, {})):
        scored.add_trial(optuna.trial.create_trial(value=0.1, user_attrs={**seed_attrs(s, "seed", **attrs), "signature": s.signature()}))
    sig_low, low = add_trial(scored, 0.2, 1)  # a sampled schedule below q_base: never verified
    objective = StandInObjective({None: 0.8, marked.signature(): 0.79, plain.signature(): 0.79})
    stopper = TargetEarlyStopping(objective, delta_acc=0.02)
    stopper(scored, scored.trials[1])  # the paper's rule for an unmarked seed: 0.1 < q_base, no check
    stopper(scored, low)
    assert objective.formal_calls == [None] and not verifications(scored)
    stopper.verify_pending(scored)  # the marked seed is verified (formal 0.79 >= 0.78) and accepted
    assert objective.formal_calls == [None, marked.signature()] and stop_record(scored)["trial"] == 0


def test_crash_during_formal_evaluation_is_verified_again_and_cap(tmp_path):
    study = optuna.create_study(direction="maximize")
    sig, trial = add_trial(study, 0.9, 0)

    class Crashing(StandInObjective):
        def formal(self, schedule, study=None):
            if schedule is not None:
                raise KeyboardInterrupt  # the worker dies mid-verification
            return super().formal(schedule, study)

    with pytest.raises(KeyboardInterrupt):
        TargetEarlyStopping(Crashing({None: 0.8}), 0.02)(study, trial)
    assert stop_record(study) is None and not verifications(study)  # not counted as accepted
    TargetEarlyStopping(StandInObjective({None: 0.8, sig: 0.81}), 0.02).verify_pending(study)
    assert stop_record(study)["reason"] == "accepted"
    capped = optuna.create_study(direction="maximize")
    for i in range(3):
        _, last = add_trial(capped, 0.1, 10 + i)
    TargetEarlyStopping(StandInObjective({None: 0.8}), 0.02, max_evaluations=3)(capped, last)
    assert stop_record(capped) == {"reason": "cap", "evaluations": 3}


def test_honest_selection_confirms_a_high_quick_score_on_fresh_episodes(tmp_path):
    """confirm_episodes > 0: a quick score that reaches q_base triggers the formal evaluation only if its mean
    over the quick and the fresh episodes still does; a schedule is confirmed once; with nothing accepted, the
    best is the best confirmed of the top confirm_top quick scores, not the luckiest quick score."""
    study = optuna.create_study(storage=f"sqlite:///{tmp_path}/confirm.db", direction="maximize")
    sig_lucky, lucky = add_trial(study, 0.9, 0)
    sig_good, good = add_trial(study, 0.85, 1)
    sig_low, low = add_trial(study, 0.5, 2)
    objective = StandInObjective({None: 0.8, sig_good: 0.7}, {sig_lucky: 0.6, sig_good: 0.85, sig_low: 0.5},
                                 Protocol(quick_episodes=20, confirm_episodes=20, confirm_top=3))
    stopper = TargetEarlyStopping(objective, delta_acc=0.02)
    stopper(study, lucky)  # (0.9 + 0.6) / 2 = 0.75 < q_base 0.8: no formal evaluation
    assert objective.formal_calls == [None] and not verifications(study)
    stopper(study, good)  # 0.85 holds: formal 0.70 < 0.78, rejected
    assert objective.formal_calls == [None, sig_good]
    assert verifications(study)[0]["confirmed"] == pytest.approx(0.85)
    stopper(study, low)  # below q_base: not even confirmed
    stopper.verify_pending(study)  # nothing played again
    assert objective.confirm_calls == [sig_lucky, sig_good] and objective.formal_calls == [None, sig_good]
    assert study.best_trial.number == lucky.number  # the paper's rule would report the lucky one
    assert stopper.honest_best(study).number == good.number and objective.confirm_calls == [sig_lucky, sig_good, sig_low]
    assert TargetEarlyStopping(StandInObjective({})).honest_best(study).number == lucky.number  # off: the quick score


def test_open_loop_error_comes_first_and_a_clearly_worse_schedule_is_pruned_without_rollouts(tiny_policy):
    from evo_opt.search.fidelity import ObservationBank
    from evo_opt.objectives.openloop_pruner import OpenLoopPruner

    bank = ObservationBank.record(tiny_policy, "pusht", n_episodes=1, seed_start=400000)
    objective = RolloutObjective(tiny_policy, "pusht", k=None, protocol=TINY_PROTOCOL, fidelity=bank)
    study = optuna.create_study(direction="maximize", pruner=OpenLoopPruner(parents=1, ratio=1.0))
    dense = Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=8)
    sparse = Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=2)
    for s in (dense, sparse):
        study.enqueue_trial({}, user_attrs={ITEMS_KEY: s.items()})
    study.optimize(objective, n_trials=2)
    first, second = study.trials
    assert first.state == optuna.trial.TrialState.COMPLETE and first.intermediate_values[0] == bank.error(tiny_policy, dense)
    assert second.intermediate_values[0] == bank.error(tiny_policy, sparse) > first.intermediate_values[0]
    assert second.state == optuna.trial.TrialState.PRUNED and "episode_scores" not in second.user_attrs  # no rollout
    assert second.user_attrs["openloop_error"] == second.intermediate_values[0]


def test_confirmation_plays_fresh_seeds(tiny_policy):
    protocol = Protocol(quick_episodes=2, confirm_episodes=3, confirm_seed_start=600000)
    objective = RolloutObjective(tiny_policy, "pusht", k=12, protocol=protocol)
    result = objective.confirm(Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=2))
    assert result["seed_start"] == 600000 and result["n_episodes"] == 3 and 0 <= result["mean_score"] <= 1


def run_cli(runs, ckpt, *overrides):
    args = [sys.executable, "-m", "evo_opt.run", "study=pusht_m8", "acceptance=paper", f"runs_dir={runs}", f"study.checkpoint={ckpt}",
            "study.refreshes_per_unit=2", "study.max_evaluations=6", "study.protocol.quick_episodes=2",
            "study.protocol.formal_episodes=2", "study.protocol.final_groups=2", "study.protocol.final_episodes=2",
            "study.prior.episodes=1", "study.prior.max_queries=2",
            "study.delta_acc=-1", SHORT_EPISODES, *overrides]  # delta_acc < 0: formal checks never accept, the cap stops the run
    return subprocess.run(args, capture_output=True, text=True, timeout=600)


EVO_SMALL = ("sampler.population_size=3", "sampler.n_elites=1")


def test_run_cli_end_to_end_and_resume(tmp_path, tiny_checkpoint):
    proc = run_cli(tmp_path, tiny_checkpoint, *EVO_SMALL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    run_dir = tmp_path / "pusht_m8-evo"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stop"] == {"reason": "cap", "evaluations": 6} and summary["k"] == 12
    assert "any schedule meets the target" not in proc.stdout  # q_base above delta_acc (-1 here)
    assert Schedule.load(run_dir / "best_schedule.json").k == 12
    assert {"schedule.html", "trajectory.html", "redundancy.html"} <= {p.name for p in run_dir.iterdir()}
    study = optuna.load_study(study_name="pusht_m8-evo", storage=f"sqlite:///{run_dir}/study.db")
    # run.json says where the study lives, for every reader of the folder
    record = json.loads((run_dir / "run.json").read_text())
    assert record["storage"] == f"sqlite:///{run_dir}/study.db" and record["study"] == "pusht_m8-evo"
    assert record["preset"] == "pusht_m8" and record["sampler"] == "evo" and len(record["weights_sha256"]) == 64
    assert record["command"].startswith("python -m evo_opt.run study=pusht_m8 ")
    from evo_opt.search.run_folder import load_run_study

    assert len(load_run_study(run_dir).trials) == 6
    signatures = [t.user_attrs["signature"] for t in study.trials]
    assert len(signatures) == 6 and len(set(signatures)) == 6
    prior, metric = study_prior(study)
    assert prior.shape == (6, 10) and metric == "cosine" and "prior" not in study.user_attrs  # not in the attribute table
    # the preset's seed schedule (EfficientVLA at the study's M) is the first trial
    assert study.trials[0].user_attrs[ITEMS_KEY] == Schedule.uniform(2, 10, 2).items()
    assert study.trials[0].user_attrs[ORIGIN_KEY] == "seed uniform" and study.user_attrs["seed_schedules"] == ["uniform"]
    # the same command again: resumes the finished study, evaluates nothing new
    again = run_cli(tmp_path, tiny_checkpoint, *EVO_SMALL)
    assert again.returncode == 0, again.stderr[-2000:]
    assert len(optuna.load_study(study_name="pusht_m8-evo", storage=f"sqlite:///{run_dir}/study.db").trials) == 6
    # resumed with a higher cap (the only setting that may change), it goes on to the new cap
    more = run_cli(tmp_path, tiny_checkpoint, *EVO_SMALL, "study.max_evaluations=7")
    assert more.returncode == 0, more.stderr[-2000:]
    assert "cap raised from 6 to 7" in more.stdout
    study = optuna.load_study(study_name="pusht_m8-evo", storage=f"sqlite:///{run_dir}/study.db")
    assert [t.user_attrs["signature"] for t in study.trials[:6]] == signatures and len(study.trials) == 7
    assert len({t.user_attrs["signature"] for t in study.trials}) == 7
    assert stop_record(study) == {"reason": "cap", "evaluations": 7}
    summary = json.loads((run_dir / "summary.json").read_text())
    # the method comparison at the search's budget, on its checkpoint, its best schedule as EVO (report --run)
    from evo_opt.report import main as report_main

    small = ["--episodes", "1", "--groups", "1", "--bubble-units", "1", "--max-episode-steps", str(SHORT_STEPS)]
    assert report_main(["--run", str(run_dir), "--m", "3", *small, "--out", str(tmp_path / "m3")]) == 2
    assert not (tmp_path / "m3").exists()  # another budget than the run's: refused before any rollout
    assert report_main(["--run", str(run_dir), *small, "--out", str(tmp_path / "methods")]) == 0
    compared = json.loads((tmp_path / "methods" / "methods.json").read_text())
    assert compared["checkpoint"] == str(tiny_checkpoint) and compared["m"] == 2
    assert compared["schedules"]["EVO"] == Schedule.load(run_dir / "best_schedule.json").to_dict()
    # a stock sampler searches the same space through the encoding
    tpe = run_cli(tmp_path, tiny_checkpoint, "sampler=tpe", "sampler.n_startup_trials=2", "final_eval=false")
    assert tpe.returncode == 0, tpe.stderr[-2000:]
    t = optuna.load_study(study_name="pusht_m8-tpe", storage=f"sqlite:///{tmp_path}/pusht_m8-tpe/study.db").trials
    assert len(t) == 6 and all(len(x.user_attrs[ITEMS_KEY]) == 12 for x in t)
    assert t[0].user_attrs[ITEMS_KEY] == Schedule.uniform(2, 10, 2).items()  # seeded whatever the sampler
    # the step-set space: CMA-ES over the warp, every unit at the same steps
    warp = run_cli(tmp_path, tiny_checkpoint, "sampler=warp_cmaes", "sampler.n_startup_trials=2", "final_eval=false")
    assert warp.returncode == 0, warp.stderr[-2000:]
    t = optuna.load_study(study_name="pusht_m8-warp_cmaes", storage=f"sqlite:///{tmp_path}/pusht_m8-warp_cmaes/study.db").trials
    shared = [schedule_of(x) for x in t[1:] if "warp_a" in x.params]
    assert shared and all(s.k == 12 and len({tuple(s.steps_of(u)) for u in range(6)}) == 1 for s in shared)
    # the dashboard tells the story: the metric's name, the note (protocol, q_base, target, status), live figures
    for name, folder, n in (("pusht_m8-evo", run_dir, 7), ("pusht_m8-tpe", tmp_path / "pusht_m8-tpe", 6)):
        with Dashboard(f"sqlite:///{folder}/study.db", artifact_dir=folder / "artifacts") as dashboard:
            detail, artifacts = dashboard.study_page()  # every request the study page makes answers 200
            assert detail["name"] == name and detail["objective_names"] == ["quick score"]
            note = detail["note"]["body"]
            assert f"## {name}" in note and "K = 12 refreshes" in note and "quick 2 episodes (seeds from 300000)" in note
            assert "target 1." in note and f"status: {n}/{n} evaluated schedules" in note and "stopped (cap)" in note
            # the prior: a figure and an artifact from the start (EVO's studies; TPE uses none)
            with_prior = name.endswith("evo")
            assert {g["id"] for g in detail["plotly_graph_objects"]} == {"best-schedule", "trajectory"} | ({"prior"} if with_prior else set())
            assert "schedule.html" in artifacts and ("redundancy.html" in artifacts) == ("prior.json" in artifacts) == with_prior
            if with_prior:  # the prior's numbers, as an artifact
                stored = json.loads(artifacts["prior.json"])
                assert stored["units"][0] == "layers.0.SA" and np.allclose(stored["weights"], prior)
            # each trial reports its refreshes per unit as params, the same for every sampler, so the
            # parameter-importance card has params to show (without any it answers HTTP 500)
            evaluated = [t for t in detail["trials"] if t["state"] == "Complete"]
            assert all({p["name"] for p in t["params"]} >= {"refreshes layers.0.SA", "refreshes layers.1.FFN"} for t in evaluated)
            # and its schedule as a note a person reads (and a .txt schedule file): per unit, its steps
            for t in evaluated:
                schedule = schedule_of(study_of(folder, name).trials[t["number"]])
                block = t["note"]["body"].split("```")[1]
                assert Schedule.from_table(block, 2, 10) == schedule
                assert all(int(line.split("#")[1]) == len(line.split(":")[1].split("#")[0].split(","))
                           for line in block.strip().splitlines())  # each line ends with its unit's refreshes
    # the ablation table of the report reads both finished searches
    from evo_opt.report import main as report_main

    out = tmp_path / "ablation"
    assert report_main(["--study", f"EVO={run_dir}", "--study", f"TPE={tmp_path / 'pusht_m8-tpe'}",
                        "--skip-methods", "--out", str(out)]) == 0
    rows = json.loads((out / "ablation.json").read_text())
    assert [(r["name"], r["evaluations"], r["accepted"]) for r in rows] == [("EVO", 7, False), ("TPE", 6, False)]
    assert rows[0]["final"] == summary["final"]["mean_score"] and rows[1]["final"] is None
    table = (out / "ablation.md").read_text()
    assert "| TPE | not reached (cap 6) | 6 |" in table
    # searches with different caps are also compared at the smaller budget
    assert "| best quick in the first 6 |" in table.splitlines()[0]
    assert f"| {rows[0]['best_quick']:.3f} | {rows[0]['best_so_far'][5]:.3f} |" in table
    assert (out / "trajectories.html").exists() and (out / "trajectories.png").exists()
    assert len(rows[0]["best_so_far"]) == 7 and rows[0]["best_so_far"][-1] == pytest.approx(rows[0]["best_quick"], abs=1e-4)
    (out / "trajectories.png").unlink()
    assert report_main(["--redraw", "--out", str(out)]) == 0 and (out / "trajectories.png").exists()
    assert report_main(["--study", f"X={tmp_path / 'missing'}", "--skip-methods", "--out", str(tmp_path / "r")]) == 2
    assert not (out / "to_target.md").exists()  # one search per name: no summary over searches
    # searches of one name (as search seeds): evaluations to target over them, a search at its cap counting as the cap
    both = ["--study", f"S={run_dir}", "--study", f"S={tmp_path / 'pusht_m8-tpe'}", "--skip-methods"]
    assert report_main([*both, "--out", str(tmp_path / "seeds")]) == 0
    assert "| S | 2 | 0 | 6.5 [6, 7] | 0: 7 (cap), 0: 6 (cap) |" in (tmp_path / "seeds" / "to_target.md").read_text()
    # a search reported before (its row, its run folder gone) joins a new one; the same search twice is refused
    (tmp_path / "recorded.json").write_text(json.dumps([dict(rows[1], name="S")]))
    assert report_main(["--rows", str(tmp_path / "recorded.json"), "--study", f"S={run_dir}", "--skip-methods",
                        "--out", str(tmp_path / "joined")]) == 0
    assert "| S | 2 | 0 | 6.5 [6, 7] | 0: 6 (cap), 0: 7 (cap) |" in (tmp_path / "joined" / "to_target.md").read_text()
    assert report_main(["--rows", str(out / "ablation.json"), "--study", f"EVO={run_dir}", "--skip-methods",
                        "--out", str(tmp_path / "twice")]) == 2
    assert report_main(["--rows", str(tmp_path / "none.json"), "--skip-methods", "--out", str(tmp_path / "none")]) == 2


def test_run_with_open_loop_pruning_records_its_bank_once_and_skips_rollouts(tmp_path, tiny_checkpoint):
    options = (*EVO_SMALL, "final_eval=false", "openloop.prune=true", "openloop.bank_episodes=1",
               "openloop.parents=2", "openloop.ratio=1.0")
    proc = run_cli(tmp_path, tiny_checkpoint, *options)
    assert proc.returncode == 0, proc.stderr[-2000:]
    run_dir = tmp_path / "pusht_m8-evo"
    assert (run_dir / "openloop_bank_1.npz").exists() and proc.stdout.count("recording the open-loop bank") == 1
    study = optuna.load_study(study_name="pusht_m8-evo", storage=f"sqlite:///{run_dir}/study.db")
    from optuna.artifacts import get_all_artifact_meta

    assert "openloop_bank_1.npz" in {m.filename for m in get_all_artifact_meta(study)}
    done = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert len(done) == 6 and all(0 in t.intermediate_values for t in study.trials)
    skipped = [t for t in study.trials if t.state == optuna.trial.TrialState.PRUNED and "duplicate_of" not in t.user_attrs]
    assert all("episode_scores" not in t.user_attrs for t in skipped)
    bad = run_cli(tmp_path / "bad", tiny_checkpoint, "openloop.prune=true", "openloop.parents=0")
    assert bad.returncode == 2 and bad.stderr == "error: openloop.parents=0: expected a positive integer\n"


def test_the_open_loop_screen_seeds_the_search_with_its_lowest_errors_once(tmp_path, tiny_checkpoint):
    """openloop.screen: schedules drawn from the step spaces, ranked by open-loop error; the best are the search's
    first trials, their errors those the bank gives them again; a resumed search draws and scores nothing again."""
    from evo_opt.policy.checkpoint import load_policy
    from evo_opt.search.fidelity import ObservationBank

    options = ("sampler=random", "final_eval=false", "openloop.screen=12", "openloop.screen_keep=3", "openloop.bank_episodes=1")
    proc = run_cli(tmp_path, tiny_checkpoint, *options)
    assert proc.returncode == 0, proc.stderr[-2000:]
    study = study_of(tmp_path / "pusht_m8-random", "pusht_m8-random")
    screen = study.user_attrs["openloop_screen"]
    assert screen["drawn"] == 12 and len(screen["errors"]) == screen["distinct"] <= 12
    assert [e for e, _ in screen["best"]] == screen["errors"][:3]
    # the first trials after the preset's uniform seed (a screened schedule equal to it is not enqueued twice)
    screened = [t for t in study.trials if "openloop screen" in t.user_attrs.get(ORIGIN_KEY, "")]
    assert [t.number for t in screened] == list(range(1, 1 + len(screened))) and screened
    assert {tuple(items) for _, items in screen["best"]} <= {tuple(t.user_attrs[ITEMS_KEY]) for t in study.trials[:4]}
    bank = ObservationBank.from_npz(tmp_path / "pusht_m8-random" / "openloop_bank_1.npz")
    policy = load_policy(tiny_checkpoint)
    for error, items in screen["best"]:
        schedule = Schedule.from_items(items, 2, 10)
        assert len({tuple(schedule.steps_of(u)) for u in range(6)}) == 1  # a shared step set
        assert bank.error(policy, schedule) == pytest.approx(error, rel=1e-5)
    again = run_cli(tmp_path, tiny_checkpoint, *options, "study.max_evaluations=7")
    assert again.returncode == 0 and "open-loop screen:" not in again.stdout
    bad = run_cli(tmp_path / "bad", tiny_checkpoint, "openloop.screen=-1")
    assert bad.returncode == 2 and bad.stderr.startswith("error: openloop.screen=-1") and not (tmp_path / "bad").exists()


def test_a_search_on_a_solvers_lattice_gives_schedules_that_carry_it(tmp_path, tiny_checkpoint):
    """study.ddim_steps with study.lattice_solver: the search runs on DPM-Solver++'s 5 steps; every trial's schedule
    and best_schedule.json name the solver, so the schedule runs as searched on the policy as loaded."""
    import torch

    from evo_opt.policy.cache import apply_schedule
    from evo_opt.policy.checkpoint import load_policy

    options = (*EVO_SMALL, "final_eval=false", "study.ddim_steps=5", "+study.lattice_solver=dpm++2m",
               "study.refreshes_per_unit=3", "study.seed_schedules=[uniform]")
    proc = run_cli(tmp_path, tiny_checkpoint, *options)
    assert proc.returncode == 0, proc.stderr[-2000:]
    study = study_of(tmp_path / "pusht_m8-evo", "pusht_m8-evo")
    schedules = [schedule_of(t) for t in study.trials]
    assert all(s.solver == "dpm++2m" and s.n_steps == 5 and s.k == 18 for s in schedules)
    assert schedules[0] == Schedule.uniform(2, 5, 3, solver="dpm++2m")  # the preset's seed, on the search's lattice
    best = Schedule.load(tmp_path / "pusht_m8-evo" / "best_schedule.json")
    assert best.solver == "dpm++2m" and best in schedules
    policy, obs = load_policy(tiny_checkpoint), {"obs": torch.randn(2, 2, 18)}
    peer = policy.with_solver("dpm++2m", 5)

    def act(p):
        return p.predict_action(obs, generator=torch.Generator().manual_seed(0))["action"]

    with apply_schedule(peer, best):
        searched = act(peer)
    with apply_schedule(policy, best):
        assert (act(policy) - searched).abs().max().item() <= 1e-6
    bad = run_cli(tmp_path / "bad", tiny_checkpoint, "study.ddim_steps=5", "+study.lattice_solver=euler")
    assert bad.returncode == 2 and bad.stderr.startswith("error: study.lattice_solver='euler'") and not (tmp_path / "bad").exists()


def test_run_takes_the_uncached_final_evaluation_from_a_matching_file(tmp_path, tiny_checkpoint):
    from evo_opt.evaluate import main as evaluate_main

    full = tmp_path / "full.json"  # the final protocol of run_cli: 2 groups x 2 episodes on the test seeds
    assert evaluate_main(["--checkpoint", str(tiny_checkpoint), "--episodes", "2", "--groups", "2",
                          "--max-episode-steps", str(SHORT_STEPS), "--out", str(full)]) == 0
    # delta_acc 1: any formal score meets the target, which the run says
    proc = run_cli(tmp_path, tiny_checkpoint, "sampler=random", f"full_result={full}", "study.delta_acc=1.0")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "final evaluation of the uncached policy" not in proc.stdout
    assert "so any schedule meets the target" in proc.stdout
    summary = json.loads((tmp_path / "pusht_m8-random" / "summary.json").read_text())
    assert summary["final_uncached"]["group_mean_scores"] == json.loads(full.read_text())["group_mean_scores"]
    # a file from another protocol: one line naming the difference, before any study is created
    bad = run_cli(tmp_path / "bad", tiny_checkpoint, "sampler=random", f"full_result={full}", "study.protocol.final_episodes=3")
    assert bad.returncode == 2 and bad.stderr.strip().splitlines()[-1].startswith("error:")
    assert "n_episodes 4 (here 6)" in bad.stderr and not (tmp_path / "bad").exists()
    # nor is one of another episode length (here: the benchmark's)
    from evo_opt.policy.checkpoint import load_policy
    from evo_opt.search.results import matching_evaluation

    source = load_policy(tiny_checkpoint).source
    benchmark = tmp_path / "benchmark.json"
    benchmark.write_text(json.dumps(json.loads(full.read_text()) | {"max_episode_steps": None}))
    with pytest.raises(ValueError, match=f"max_episode_steps None \\(here {SHORT_STEPS}\\)"):
        matching_evaluation(benchmark, source, "pusht", TINY_PROTOCOL)
    assert matching_evaluation(full, source, "pusht", TINY_PROTOCOL)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def study_of(folder, name):
    return optuna.load_study(study_name=name, storage=f"sqlite:///{folder}/study.db")


class Dashboard:
    """optuna-dashboard serving ``storage`` on a free port, for as long as the ``with`` block."""

    # the server-side plots of the study page (its "Matplotlib" plot backend)
    PLOTS = ("contour", "slice", "parallel_coordinate", "rank", "edf", "timeline")

    def __init__(self, storage, artifact_dir=None):
        self.port = free_port()
        dashboard = str(pathlib.Path(sys.executable).parent / "optuna-dashboard")
        extra = ["--artifact-dir", str(artifact_dir)] if artifact_dir else []
        self.proc = subprocess.Popen([dashboard, storage, "--host", "127.0.0.1", "--port", str(self.port), *extra],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def get(self, path, raw=False):
        with urllib.request.urlopen(f"http://127.0.0.1:{self.port}{path}", timeout=60) as response:
            assert response.status == 200, path  # (urlopen raises on 4xx/5xx)
            return response.read() if raw else json.load(response)

    def study_page(self):
        """Make every GET request of the study page of the only study: the page, the meta data, the study list,
        the study (as first and as later polled), the parameter importances, the server-side plots and each
        study artifact. Returns the study's detail and {artifact file name: bytes}."""
        [summary] = self.get("/api/studies")["study_summaries"]
        sid = summary["study_id"]
        assert b"<html" in self.get(f"/dashboard/studies/{sid}", raw=True).lower()
        self.get("/api/meta")
        detail = self.get(f"/api/studies/{sid}")
        assert self.get(f"/api/studies/{sid}?after={len(detail['trials'])}")["trials"] == []
        assert self.get(f"/api/studies/{sid}/param_importances")["param_importances"]
        for plot in self.PLOTS:
            assert self.get(f"/api/studies/{sid}/plot/{plot}")
        artifacts = {a["filename"]: self.get(f"/artifacts/{sid}/{a['artifact_id']}", raw=True) for a in detail["artifacts"]}
        return detail, artifacts

    def __enter__(self):
        deadline = time.time() + 60
        while True:
            try:
                self.get("/api/studies")
                return self
            except OSError:
                if time.time() > deadline or self.proc.poll() is not None:
                    raise
                time.sleep(0.5)

    def __exit__(self, *exc):
        self.proc.terminate()
        self.proc.wait(timeout=30)


def test_dashboard_serves_the_study(tmp_path):
    storage = f"sqlite:///{tmp_path}/dash.db"
    study = optuna.create_study(study_name="dash", storage=storage, direction="maximize")
    for seed in range(3):
        add_trial(study, 0.1 * seed, seed)
    with Dashboard(storage) as dashboard:
        study_id = dashboard.get("/api/studies")["study_summaries"][0]["study_id"]
        assert len(dashboard.get(f"/api/studies/{study_id}")["trials"]) == 3


@pytest.mark.parametrize("storage_kind", ["sqlite", "postgresql"])
def test_killed_run_resumes_without_re_evaluating(tmp_path, tiny_checkpoint, storage_kind):
    """SIGKILL mid-trial, rerun at once (well inside the heartbeat's grace period): the rerun fails the dead
    process's trial and evaluates its schedule exactly once more; nothing completed is lost or redone."""
    import signal

    from conftest import fresh_database

    if storage_kind == "sqlite":
        storage, drop = f"sqlite:///{tmp_path}/study.db", lambda: None
    else:
        storage, drop = fresh_database(storage_kind)
    args = [sys.executable, "-m", "evo_opt.run", "study=pusht_m8", "acceptance=paper", f"runs_dir={tmp_path}", f"study.checkpoint={tiny_checkpoint}",
            f"storage={storage}", "study.refreshes_per_unit=2", "study.max_evaluations=8", "study.protocol.quick_episodes=2",
            "study.protocol.formal_episodes=2", "study.delta_acc=-1", "study.prior.episodes=1",
            "study.prior.max_queries=2", "sampler.population_size=3", "sampler.n_elites=1", "final_eval=false", SHORT_EPISODES]
    try:
        # the storage opened once, before the run: a poll must stay much shorter than a trial (2 episodes), also on
        # PostgreSQL, and a storage per poll holds a connection until garbage collection (100 filled the server)
        polled = optuna.storages.RDBStorage(storage)
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.time() + 300
        completed, killed, study = [], None, None
        while time.time() < deadline and proc.poll() is None:
            try:
                study = study or optuna.load_study(study_name="pusht_m8-evo", storage=polled)
                completed = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
                running = [t for t in study.get_trials(states=(optuna.trial.TrialState.RUNNING,)) if ITEMS_KEY in t.user_attrs]
            except Exception:  # study not created yet
                completed, running = [], []
            if len(completed) >= 3 and running:  # mid-trial: its schedule drawn, its rollouts under way
                proc.send_signal(signal.SIGKILL)
                killed = running[0]
                break
            time.sleep(0.05)
        proc.wait()
        assert killed is not None, "no trial was running after the third"
        before = {t.number: (t.user_attrs["signature"], t.value) for t in completed}
        again = subprocess.run(args, capture_output=True, text=True, timeout=600)
        assert again.returncode == 0, again.stderr[-2000:]
        assert f"trial {killed.number} was left running by a process that has ended" in again.stdout
        study = optuna.load_study(study_name="pusht_m8-evo", storage=storage)
        assert not study.get_trials(states=(optuna.trial.TrialState.RUNNING,))  # none stays RUNNING
        assert study.trials[killed.number].state == optuna.trial.TrialState.FAIL
        done = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
        after = {t.number: (t.user_attrs["signature"], t.value) for t in done}
        assert all(after[n] == v for n, v in before.items())  # nothing completed was lost or redone
        assert len(done) == 8 and len({sig for sig, _ in after.values()}) == 8  # no schedule evaluated twice
        retries = [t for t in done if t.user_attrs.get("retry_of") == killed.number]
        assert len(retries) == 1 and retries[0].user_attrs[ITEMS_KEY] == killed.user_attrs[ITEMS_KEY]  # exactly once more
    finally:
        drop()


def test_a_trial_stopped_once_its_positions_are_recorded_is_evaluated_again_on_resume(tiny_policy):
    """Stopped right after the objective took the sampler's positions (a SIGKILL there made the kill test above
    flaky): the sampler wrote them to the storage in before_trial, so the resumed search evaluates them again."""
    from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler
    from evo_opt.search.storage import recover_trials
    from evo_opt.objectives.trial_schedule import SAMPLER_KEYS

    class StoppedBeforeRollouts(RolloutObjective):
        def _evaluate(self, trial, schedule):
            raise KeyboardInterrupt

    sampler = FixedCardinalityGASampler(n_items=6 * 10, k=12, required=Schedule.required_items(2, 10), population_size=3,
                                        n_elites=1, seed=0, **SAMPLER_KEYS)
    study = optuna.create_study(direction="maximize", sampler=sampler)
    with pytest.raises(KeyboardInterrupt):
        study.optimize(StoppedBeforeRollouts(tiny_policy, "pusht", k=12, protocol=TINY_PROTOCOL), n_trials=1)
    stopped = study.trials[0]
    assert stopped.state == optuna.trial.TrialState.FAIL and ITEMS_KEY in stopped.user_attrs
    recover_trials(study, log=lambda line: None)
    retry, = study.get_trials(states=(optuna.trial.TrialState.WAITING,))
    assert schedule_of(retry) == Schedule.from_items(stopped.user_attrs[ITEMS_KEY], 2, 10)


def test_a_trial_whose_sampler_failed_before_the_objective_is_failed_after_its_grace():
    """Optuna's ask leaves the trial RUNNING when the sampler raises in before_trial (no worker ever claims it, no
    heartbeat goes stale): recover_trials fails it once unclaimed for longer than a draw takes, so the report's
    wait for other workers ends."""
    from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler
    from evo_opt.search.storage import recover_trials, wait_for_running

    class FailingToDraw(FixedCardinalityGASampler):
        def before_trial(self, study, trial):
            raise RuntimeError("no unseen candidate")

    study = optuna.create_study(direction="maximize", sampler=FailingToDraw(n_items=60, k=12, population_size=3, n_elites=1))
    with pytest.raises(RuntimeError, match="no unseen candidate"):
        study.optimize(lambda trial: 0.0, n_trials=1)
    recover_trials(study, log=lambda line: None)  # within the grace: a live worker may still be drawing it
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.RUNNING]
    said = []
    wait_for_running(study, log=said.append, poll_s=0.01, unclaimed_after_s=0.0)
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.FAIL] and "never claimed" in said[0]


def test_objective_is_thread_safe_with_n_jobs_2(tiny_policy):
    schedules = [Schedule.random(12, np.random.default_rng(s), n_layers=2, n_steps=10) for s in range(4)]

    def scores(n_jobs):
        objective = RolloutObjective(tiny_policy, "pusht", k=12, protocol=TINY_PROTOCOL)
        study = optuna.create_study(direction="maximize")
        for s in schedules:
            study.enqueue_trial({}, user_attrs={ITEMS_KEY: s.items()})
        study.optimize(objective, n_trials=4, n_jobs=n_jobs)
        return {t.user_attrs["signature"]: t.value for t in study.trials}

    assert scores(2) == scores(1)  # each schedule scores the same whichever thread rolls it out


def test_journal_storage_keeps_a_ga_study_across_processes(tmp_path):
    """storage=journal:<file>: the GA study survives its process; a second process continues it.
    The objective is a cheap stand-in (sum of the chosen items) for the rollout objective."""
    from evo_opt.search.storage import open_storage

    code = """
import sys, optuna
from evo_opt.search.storage import open_storage
from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler
optuna.logging.set_verbosity(optuna.logging.WARNING)
storage = open_storage(sys.argv[1])
sampler = FixedCardinalityGASampler(n_items=30, k=5, required=[0], population_size=4, n_elites=2, seed=0)
study = optuna.create_study(study_name="j", storage=storage, direction="maximize", sampler=sampler, load_if_exists=True)
study.optimize(lambda t: float(sum(t.user_attrs[sampler.items_attr])), n_trials=6)
"""
    url = f"journal:{tmp_path / 'study.journal'}"
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-c", code, url], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
    trials = optuna.load_study(study_name="j", storage=open_storage(url)).trials
    items = [tuple(t.user_attrs["FixedCardinalityGASampler:items"]) for t in trials]  # the sampler's own key
    assert len(trials) == 12 and len(set(items)) == 12 and all(len(i) == 5 and i[0] == 0 for i in items)
    with pytest.raises(ValueError, match="cannot open storage"):
        open_storage(f"journal:{tmp_path / 'no' / 'such' / 'dir' / 'x.journal'}")


STUDIES = pathlib.Path(__file__).parents[1] / "studies"


@pytest.mark.parametrize("name", choices(STUDIES))
def test_study_presets_are_complete(name):
    from omegaconf import OmegaConf

    from evo_opt.sim.tasks import TASKS

    preset = OmegaConf.to_container(study_preset(name), throw_on_missing=True)  # a name, task or checkpoint unsaid fails
    assert preset["name"] == name and preset["task"] in TASKS
    Protocol(**preset["protocol"])  # every protocol key is one the objective knows
    assert name.endswith(f"_m{preset['refreshes_per_unit']}")
    assert len((STUDIES / f"{name}.yaml").read_text().splitlines()) <= 10  # it states only what differs from _base


def test_a_preset_that_leaves_its_policy_unsaid_is_refused(tmp_path):
    """The base's ``???`` fields are mandatory: a preset composed without a checkpoint does not compose silently."""
    from omegaconf import OmegaConf
    from omegaconf.errors import MissingMandatoryValue

    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(group="study", name="no_checkpoint", node=OmegaConf.create(
        {"defaults": ["_base", "_self_"], "name": "no_checkpoint", "task": "pusht"}))
    with pytest.raises(MissingMandatoryValue, match="checkpoint"):
        OmegaConf.to_container(study_preset("no_checkpoint"), throw_on_missing=True)


def test_evo_presets_differ_only_where_they_say():
    """evo is the step-aligned GA (issue 26's default), evo_paper the paper's operators alone, evo_aligned evo under
    the ablation's name: the same GA otherwise."""
    from omegaconf import OmegaConf

    folder = pathlib.Path(__file__).parents[1] / "samplers"
    evo, paper, aligned = (OmegaConf.to_container(OmegaConf.load(folder / f"{n}.yaml")) for n in ("evo", "evo_paper", "evo_aligned"))
    assert evo["aligned_rate"] > 0 and evo["aligned_fraction"] > 0
    assert paper == evo | {"name": "evo_paper", "aligned_rate": 0.0, "aligned_fraction": 0.0}
    assert aligned == evo | {"name": "evo_aligned"}


def test_ctrl_c_says_one_line_and_the_interrupted_schedule_is_evaluated_on_resume(tmp_path, tiny_checkpoint):
    args = [sys.executable, "-m", "evo_opt.run", "study=pusht_m8", "acceptance=paper", f"runs_dir={tmp_path}", f"study.checkpoint={tiny_checkpoint}",
            "study.refreshes_per_unit=2", "study.max_evaluations=1", "study.protocol.quick_episodes=100", "study.verify_seeds=1",
            "study.protocol.formal_episodes=20", "threads=1", "study.delta_acc=-1", "study.prior.episodes=1",
            "study.prior.max_queries=2", "sampler.population_size=3", "sampler.n_elites=1", "final_eval=false", SHORT_EPISODES]
    # during q_base (its formal evaluation of the uncached policy)
    rc, out, err = interrupt_when(args, lambda out: "computing q_base" in out)
    assert rc == 130 and err.strip() == "interrupted: rerun the same command to resume", err
    assert "Traceback" not in out + err
    # during the first trial's rollouts
    storage = f"sqlite:///{tmp_path}/pusht_m8-evo/study.db"
    rc, out, err = interrupt_when(args, lambda out: "q_base = " in out and trial_running(storage, "pusht_m8-evo"), delay=0.5)
    assert "computing q_base" in out  # the interrupted q_base was not kept: by default one noise stream (docs/search.md)
    assert rc == 130 and "Traceback" not in out + err, err
    assert err.strip() == ("interrupted: stopped after 0 evaluated schedules of study pusht_m8-evo; "
                           "rerun the same command to resume")
    [interrupted] = optuna.load_study(study_name="pusht_m8-evo", storage=storage).trials
    assert interrupted.state == optuna.trial.TrialState.FAIL and interrupted.user_attrs["interrupted"] is True
    # the rerun evaluates that schedule (the cap: 1 evaluated schedule)
    again = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "trial 0 was interrupted: its schedule is evaluated again" in again.stdout
    trials = optuna.load_study(study_name="pusht_m8-evo", storage=storage).trials
    assert [t.state for t in trials[1:]] == [optuna.trial.TrialState.COMPLETE]
    assert trials[1].user_attrs["retry_of"] == 0 and trials[1].user_attrs[ITEMS_KEY] == interrupted.user_attrs[ITEMS_KEY]
    assert trials[1].user_attrs[ORIGIN_KEY] == "seed uniform"  # still the preset's seed: verified at once (verify_seeds=1)
    assert [v["trial"] for v in verifications(optuna.load_study(study_name="pusht_m8-evo", storage=storage))] == [1]


def test_a_second_sampler_in_the_same_storage_reuses_q_base_and_the_uncached_final(tmp_path, tiny_checkpoint):
    storage = f"sqlite:///{tmp_path}/shared.db"
    first = run_cli(tmp_path, tiny_checkpoint, *EVO_SMALL, f"storage={storage}", "study.max_evaluations=2")
    assert first.returncode == 0, first.stderr[-2000:]
    second = run_cli(tmp_path, tiny_checkpoint, "sampler=random", f"storage={storage}", "study.max_evaluations=2")
    assert second.returncode == 0, second.stderr[-2000:]
    assert "computing q_base" in first.stdout and "computing q_base" not in second.stdout
    assert "q_base taken from study pusht_m8-evo" in second.stdout
    assert "final_uncached taken from study pusht_m8-evo" in second.stdout
    studies = {s.study_name: s.user_attrs for s in optuna.get_all_study_summaries(storage)}
    assert studies["pusht_m8-random"]["q_base"] == studies["pusht_m8-evo"]["q_base"]


def test_an_interrupted_final_evaluation_goes_on_at_its_next_seed_group(tiny_policy, monkeypatch):
    from evo_opt.sim.evaluate import LockstepEvaluator

    objective = RolloutObjective(tiny_policy, "pusht", k=0, protocol=TINY_PROTOCOL)
    whole = optuna.create_study()
    uninterrupted = objective.final(None, whole)
    [key] = [k for k in whole.user_attrs if k.startswith("final_groups:")]
    assert len(whole.user_attrs[key]) == 2  # each finished group kept
    resumed = optuna.create_study()
    resumed.set_user_attr(key, whole.user_attrs[key][:1])  # stopped after its first group
    played = []
    run = LockstepEvaluator.run
    monkeypatch.setattr(LockstepEvaluator, "run", lambda self, policy, seeds, **kw: played.append(list(seeds)) or run(self, policy, seeds, **kw))
    result = objective.final(None, resumed)
    assert played == [list(range(100002, 100004))]  # only the second group (Push-T's test seeds from 100000)
    assert objective.kept("final_groups", None, resumed) == 2 and objective.kept("final_groups", None, optuna.create_study()) == 0
    assert result["per_episode"] == uninterrupted["per_episode"] and result["mean_score"] == uninterrupted["mean_score"]


def test_a_chunked_formal_evaluation_goes_on_at_its_next_chunk(tiny_policy, monkeypatch):
    """formal_chunks > 1: q_base's and each verification's chunks are kept as they end, so an interrupted one goes
    on at its next chunk, with the scores it would have had (formal_chunks 1, the default: one noise stream)."""
    from dataclasses import replace

    from evo_opt.sim.evaluate import LockstepEvaluator

    chunked = RolloutObjective(tiny_policy, "pusht", k=0, protocol=replace(TINY_PROTOCOL, formal_episodes=4, formal_chunks=2))
    whole = optuna.create_study()
    uninterrupted = chunked.formal(None, whole)
    assert chunked.kept("formal_chunks", None, whole) == 2 and uninterrupted["n_episodes"] == 4
    assert [e["seed"] for e in uninterrupted["per_episode"]] == list(range(200000, 200004))  # the formal seeds, in order
    resumed = optuna.create_study()
    key = next(k for k in whole.user_attrs if k.startswith("formal_chunks:"))
    resumed.set_user_attr(key, whole.user_attrs[key][:1])  # stopped after its first chunk
    played = []
    run = LockstepEvaluator.run
    monkeypatch.setattr(LockstepEvaluator, "run", lambda self, policy, seeds, **kw: played.append(list(seeds)) or run(self, policy, seeds, **kw))
    assert chunked.formal(None, resumed)["per_episode"] == uninterrupted["per_episode"]
    assert played == [[200002, 200003]]  # only the second chunk was played
    one_stream = RolloutObjective(tiny_policy, "pusht", k=0, protocol=replace(TINY_PROTOCOL, formal_episodes=4))
    study = optuna.create_study()
    one_stream.formal(None, study)
    assert not study.user_attrs  # the default keeps nothing: one noise stream cannot go on half-way


def test_ctrl_c_during_a_chunked_q_base_resumes_from_its_kept_chunks(tmp_path, tiny_checkpoint):
    args = [sys.executable, "-m", "evo_opt.run", "study=pusht_m8", "acceptance=paper", f"runs_dir={tmp_path}", f"study.checkpoint={tiny_checkpoint}",
            "study.refreshes_per_unit=2", "study.protocol.formal_episodes=40", "+study.protocol.formal_chunks=4", "threads=1",
            "study.prior.episodes=1", "study.prior.max_queries=2", "init_only=true"]
    storage = f"sqlite:///{tmp_path}/pusht_m8-evo/study.db"

    def a_chunk_kept(out):
        try:
            attrs = optuna.load_study(study_name="pusht_m8-evo", storage=storage).user_attrs
        except Exception:  # not created yet
            return False
        return any(k.startswith("formal_chunks:") for k in attrs)

    rc, out, err = interrupt_when(args, a_chunk_kept)
    assert rc == 130 and err.strip() == "interrupted: rerun the same command to resume", err
    kept = len(next(v for k, v in optuna.load_study(study_name="pusht_m8-evo", storage=storage).user_attrs.items()
                    if k.startswith("formal_chunks:")))
    again = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"({kept} of 4 chunks kept from an interrupted run)" in again.stdout and 1 <= kept < 4
    study = optuna.load_study(study_name="pusht_m8-evo", storage=storage)
    assert study.user_attrs["q_base_eval"]["n_episodes"] == 40


def test_paired_acceptance_end_to_end_certifies_reports_and_resumes(tmp_path, tiny_checkpoint):
    """The default acceptance on the CLI. The untrained policy's 48-step episodes score the same under any schedule
    (it does not reach the T), so every schedule keeps 100% of full precision on every paired episode: at a margin of
    90% the first screened schedule is certified within the cap, and the held-out final agrees."""
    args = [sys.executable, "-m", "evo_opt.run", "study=pusht_m8", f"runs_dir={tmp_path}", f"study.checkpoint={tiny_checkpoint}",
            "study.refreshes_per_unit=2", "study.max_evaluations=3", "study.protocol.final_groups=2",
            "study.protocol.final_episodes=3", "study.prior.episodes=1", "study.prior.max_queries=2", *EVO_SMALL,
            "acceptance.margin=0.9", "acceptance.chunk=8", "acceptance.cap=48", "acceptance.screen_episodes=8",
            SHORT_EPISODES]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith("certified: trial 0's schedule keeps >= 10% of full precision (retained 100.0% [") and \
        "held-out 6 paired episodes: retained 100.0%" in last, last
    run_dir = tmp_path / "pusht_m8-evo"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["acceptance"]["name"] == "paired" and summary["acceptance"]["margin"] == 0.9
    [v] = summary["verifications"]
    assert v["accepted"] and v["decision"]["verdict"] == "accept" and v["decision_index"] == 1
    assert v["decision"]["lo"] > 0.1 and v["decision"]["alpha"] == pytest.approx(0.05)
    assert summary["held_out"]["episodes"] == 6 and summary["held_out"]["retained"] == pytest.approx(1.0, abs=1e-3)
    assert "paired certificate trial 0 (decision 1, alpha 0.0500)" in (run_dir / "summary.md").read_text()
    study = optuna.load_study(study_name="pusht_m8-evo", storage=f"sqlite:///{run_dir}/study.db")
    assert study.trials[0].user_attrs["screen"]["verdict"] == "pass" and study.trials[0].intermediate_values
    kept = {k for k in study.user_attrs if k.startswith("episodes:")}
    assert any(":uncached:300000:8" in k for k in kept) and any(":uncached:200000:8" in k for k in kept)
    # the same command again: nothing is played again, the same line
    again = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and again.stdout.strip().splitlines()[-1] == last
    study = optuna.load_study(study_name="pusht_m8-evo", storage=f"sqlite:///{run_dir}/study.db")
    assert {k for k in study.user_attrs if k.startswith("episodes:")} == kept and len(study.trials) == 1
    # the paper's acceptance on the same study name is another protocol: refused in one line
    paper = subprocess.run([a for a in args if not a.startswith("acceptance.")] + ["acceptance=paper"],
                           capture_output=True, text=True, timeout=600)
    assert paper.returncode == 2 and "created with other settings" in paper.stderr and "Traceback" not in paper.stderr


class PlayedScores:
    """Stands for a rollout objective in the certificate's unit tests: ``play`` returns fixed per-seed scores (full
    precision's when the schedule is None, else ``scale`` times them) and counts what it played."""

    def __init__(self, scale, protocol=Protocol(noise="episode"), n_steps=100):
        self.scale, self.protocol, self.n_steps, self.played = scale, protocol, n_steps, []
        self.solver = None  # on the policy's own lattice

    def play(self, schedule, first, n, desc):
        self.played.append((schedule is None, first))
        rng = np.random.default_rng(first)
        full = rng.uniform(0.3, 0.9, n)
        return list(full if schedule is None else np.clip(self.scale * full, 0, 1))


def test_the_certificate_accepts_rejects_spends_alpha_and_keeps_its_episodes():
    from evo_opt.objectives.paired_acceptance import EpisodeStore, PairedAcceptance, PairedSettings

    settings = PairedSettings(margin=0.1, confidence=0.9, chunk=10, cap=300)
    study = optuna.create_study(direction="maximize")
    worse, same = PlayedScores(0.85), PlayedScores(1.0)
    full = PlayedScores(1.0)
    store = EpisodeStore(study, settings.chunk)
    for seed, objective in enumerate((worse, same)):
        s = Schedule.random(12, np.random.default_rng(seed), n_layers=2, n_steps=10)
        study.add_trial(optuna.trial.create_trial(value=0.99, user_attrs={
            **seed_attrs(s, "mutation"), "signature": s.signature(), "screen": {"verdict": "pass"}}))
        stopper = PairedAcceptance(objective, full, settings, store, log=lambda *_: None)
        assert stopper._triggers(study, study.trials[-1], 0.0)
        stopper._verify(study, study.trials[-1])
    first, second = verifications(study)
    assert first["decision"]["verdict"] == "reject" and first["decision_index"] == 1
    assert first["decision"]["alpha"] == pytest.approx(0.05) and first["decision"]["hi"] < 0.9
    assert second["decision"]["verdict"] == "accept" and second["decision_index"] == 2
    assert second["decision"]["alpha"] == pytest.approx(0.1 / 6) and second["decision"]["lo"] > 0.9
    assert stop_record(study)["reason"] == "accepted" and stop_record(study)["trial"] == 1
    # full precision's episodes were played once, for both decisions
    played_full = [first_seed for is_full, first_seed in full.played if is_full]
    assert len(played_full) == len(set(played_full)) and played_full[0] == Protocol().formal_seed_start


def test_the_acceptance_threshold_on_real_rollouts_of_a_trained_policy():
    """The paper's rule on the shipped Push-T policy's own rollouts, no stand-in score: the full schedule plays what
    the uncached policy plays (the cache is exact), so its formal score is q_base's and it is accepted at a margin
    below q_base and rejected at a target above it; a schedule that computes each unit at step 0 only falls far
    below and is rejected."""
    from evo_opt.policy.checkpoint import load_policy

    policy = load_policy("checkpoints/pusht_v")
    c = policy.config
    protocol = Protocol(quick_episodes=2, formal_episodes=2, max_episode_steps=150)  # (48 steps: too short to tell)
    full, once = Schedule.full(c.n_layer, c.num_inference_steps), Schedule.uniform(c.n_layer, c.num_inference_steps, 1)
    decided = {}
    for delta_acc in (0.01, -0.01):
        objective = RolloutObjective(policy, "pusht", k=None, protocol=protocol)
        study = optuna.create_study(direction="maximize")
        for schedule in (once, full):  # (an acceptance stops the study: the full schedule last)
            study.enqueue_trial({}, user_attrs={ITEMS_KEY: schedule.items(), VERIFY_KEY: True})
        study.optimize(objective, n_trials=2, callbacks=[TargetEarlyStopping(objective, delta_acc=delta_acc, log=lambda *_: None)])
        decided[delta_acc] = [(v["formal"], v["accepted"]) for v in verifications(study)]
        q_base = study.user_attrs[Q_BASE]
        assert q_base > 0.05  # a trained policy: real scores, not zeros
        assert decided[delta_acc][1][0] == pytest.approx(q_base, abs=1e-3)  # the full schedule plays q_base's episodes
        assert decided[delta_acc][0][0] < q_base - 0.01 and not decided[delta_acc][0][1]  # step 0 only: far below
    assert decided[0.01][1][1] and not decided[-0.01][1][1]  # the full schedule: accepted below q_base, not above


SAMPLER_PRESETS = pathlib.Path(__file__).parents[1] / "samplers"


def composed(*overrides: str):
    from hydra import compose, initialize_config_dir

    from evo_opt.search.settings import CONF

    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(config_name="config", overrides=["study=pusht_m8", *overrides])


def first_draws(sampler, encoding, n: int = 6) -> list:
    """The schedules ``sampler`` proposes for ``n`` trials of a fresh study (through ``encoding`` for a stock sampler)."""
    study = optuna.create_study(sampler=sampler)
    drawn = []
    for _ in range(n):
        trial = study.ask()
        items = trial.user_attrs[sampler.items_attr] if encoding is None else encoding.suggest(trial)
        drawn.append(list(items))
        study.tell(trial, float(sum(items)))
    return drawn


@pytest.mark.parametrize("name", choices(SAMPLER_PRESETS))
def test_each_sampler_preset_builds_the_sampler_its_options_say(name):
    """A preset's sampler is built by Hydra's instantiate from its ``build`` block: it draws what the sampler built by
    hand from the preset's options and the run's seed draws, a command-line option reaches it, and a study stores the
    options, not the build."""
    from evo_opt.samplers.encodings import ENCODINGS
    from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler
    from evo_opt.objectives.trial_schedule import SAMPLER_KEYS
    from evo_opt.search.runner import make_sampler, sampler_settings

    cfg = composed(f"sampler={name}", "seed=7")
    s, n_layers, n_steps = cfg.sampler, 2, 10
    k = 3 * n_layers * cfg.study.refreshes_per_unit  # the budget the block-wise quota needs
    prior = np.random.default_rng(0).random((3 * n_layers, n_steps))
    built, encoding = make_sampler(cfg, k, n_layers, n_steps, prior)
    required = Schedule.required_items(n_layers, n_steps)
    if "encoding" in s:  # by hand: the stock Optuna sampler the preset names, with its options
        stock = {"random": optuna.samplers.RandomSampler, "tpe": optuna.samplers.TPESampler,
                 "nsga2": optuna.samplers.NSGAIISampler, "steps_nsga2": optuna.samplers.NSGAIISampler,
                 "unit_warp_tpe": optuna.samplers.TPESampler, "warp_cmaes": optuna.samplers.CmaEsSampler,
                 "warp_tpe": optuna.samplers.TPESampler}[name]
        options = {key: s[key] for key in ("n_startup_trials", "multivariate", "population_size") if key in s}
        by_hand, hand_encoding = stock(seed=7, **options), ENCODINGS[s.encoding](3 * n_layers * n_steps, k, required)
    else:
        options = {key: s[key] for key in ("population_size", "n_elites", "tournament_size", "crossover_prob",
                                           "mutation_prob", "random_fraction", "prior_eps", "prior_gamma")}
        by_hand = FixedCardinalityGASampler(n_items=3 * n_layers * n_steps, k=k, required=required, seed=7, n_steps=n_steps,
                                            prior=prior.ravel(), aligned_rate=s.get("aligned_rate", 0.0),
                                            aligned_fraction=s.get("aligned_fraction", 0.0), **options, **SAMPLER_KEYS,
                                            **({"groups": np.repeat(np.arange(3 * n_layers), n_steps),
                                                "group_quota": {b: cfg.study.refreshes_per_unit for b in range(3 * n_layers)}}
                                               if s.block_wise else {}))
        hand_encoding = None
    assert type(built) is type(by_hand)
    assert first_draws(built, encoding) == first_draws(by_hand, hand_encoding)
    assert "build" not in sampler_settings(s) and sampler_settings(s)["name"] == name
    if "population_size" in s:  # an option given on the command line reaches the built sampler
        elites = ["sampler.n_elites=2"] if "n_elites" in s else []
        smaller, _ = make_sampler(composed(f"sampler={name}", "sampler.population_size=4", *elites), k, n_layers, n_steps, prior)
        assert getattr(smaller, "_population_size", None) == 4 or getattr(smaller, "population_size", None) == 4


def test_a_study_stored_when_stock_samplers_named_their_class_resumes():
    from evo_opt.search.runner import sampler_settings
    from evo_opt.search.storage import check_resumable

    now = {"study": {}, "sampler": sampler_settings(composed("sampler=warp_cmaes").sampler), "weights_sha256": "w",
           "acceptance": {"name": "paper"}}
    then = {**now, "sampler": {**now["sampler"], "algorithm": "cmaes"}}  # as stored before 2026-12-24
    check_resumable(then, now, "study s", "checkpoints/pusht")
    with pytest.raises(ValueError, match="n_startup_trials"):
        check_resumable({**then, "sampler": {**then["sampler"], "n_startup_trials": 5}}, now, "study s", "checkpoints/pusht")
