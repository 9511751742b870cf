"""The speed–quality frontier: the ladder's descent, the CLI end to end, resume, the frontier JSON's schema.

The CLI runs on a tiny untrained Push-T policy with 2-episode protocols; the searches themselves
(real policies, real protocols) are in docs/results_frontiers.md, not here.
"""

import json
import subprocess
import sys

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from conftest import SHORT_EPISODES, SHORT_STEPS
from evo_opt.analysis.frontier import FORMAT
from evo_opt.analysis.frontier_outputs import METHODS
from evo_opt.objectives.early_stopping import stop_record, verifications
from evo_opt.objectives.rollout import INTERRUPTED_KEY
from evo_opt.policy.schedule import Schedule, ScheduleError
from evo_opt.objectives.trial_schedule import ITEMS_KEY, ORIGIN_KEY


@pytest.mark.parametrize("weights", [None, "prior"])
def test_descent_keeps_exactly_k_unique_valid_positions_of_the_rung_above(weights):
    rng = np.random.default_rng(0)
    prior = rng.random((24, 100)) if weights else None
    above = Schedule.random(768, rng)
    for k in (576, 384, 288, 240, 192, 24):
        below = above.cut_to(k, prior)  # the constructor validates: unique positions, step 0 of every unit, K
        assert below.k == k and set(below.positions) <= set(above.positions)
        assert all((b, 0) in below.positions for b in range(24))
        if weights is None:  # each unit keeps its share of the refreshes beyond step 0
            share = (above.mask().sum(1) - 1) * (k - 24) / (above.k - 24)
            assert np.abs((below.mask().sum(1) - 1) - share).max() < 1
        else:  # the least informative positions go first
            dropped = set(above.positions) - set(below.positions)
            kept_later = [p for p in below.positions if p[1] > 0]
            if dropped and kept_later:
                assert max(prior[p] for p in dropped) <= min(prior[p] for p in kept_later)
        above = below
    with pytest.raises(ScheduleError, match="cannot cut a K=24 schedule to K=48"):
        above.cut_to(48)


def test_thin_descent_keeps_a_units_steps_evenly_spread():
    s = Schedule.together(range(0, 100, 5), n_layers=1)  # 20 steps per unit
    assert s.cut_to(3 * 5).steps_of(0) == [0, 15, 40, 60, 85]


def frontier_args(runs, ckpt, *overrides):
    return [sys.executable, "-m", "evo_opt.frontier", "study=pusht_m8", f"runs_dir={runs}", f"study.checkpoint={ckpt}",
            "frontier.rungs=[4,2]", "frontier.cap=3", "frontier.ddim_steps=[2]", "frontier.lattice_steps=5",
            "frontier.lattice_rungs=[3,2]", "study.protocol.quick_episodes=1", "study.protocol.formal_episodes=1",
            "study.protocol.final_groups=2", "study.protocol.final_episodes=1", "study.prior.episodes=1",
            "study.prior.max_queries=2", "sampler.population_size=3", "sampler.n_elites=1", "frontier.descent_seeds=2", SHORT_EPISODES, *overrides]


def frontier_cli(runs, ckpt, *overrides):
    return subprocess.run(frontier_args(runs, ckpt, *overrides), capture_output=True, text=True, timeout=600)


def given_q_base(folder, ckpt, q_base, quick_episodes=1):
    """Stands in for the uncached formal evaluation: a study in the frontier's storage that holds
    ``q_base`` for these weights and this protocol, which every study of the ladder then adopts, so
    the test decides whether schedules trigger (quick >= q_base) instead of the untrained policy."""
    from omegaconf import OmegaConf

    from evo_opt.policy.checkpoint import weights_digest
    from evo_opt.search.settings import study_preset

    protocol = OmegaConf.to_container(study_preset("pusht_m8").protocol)
    protocol.update(quick_episodes=quick_episodes, formal_episodes=1, final_groups=2, final_episodes=1, max_episode_steps=SHORT_STEPS)
    folder.mkdir(parents=True)
    study = optuna.create_study(study_name="given-q_base", storage=f"sqlite:///{folder / 'study.db'}")
    study.set_user_attr("settings", {"weights_sha256": weights_digest(ckpt), "study": {"task": "pusht", "protocol": protocol}})
    study.set_user_attr("q_base", q_base)
    study.set_user_attr("q_base_eval", {"mean_score": q_base})


def no_nan(constant):
    raise ValueError(f"non-standard JSON constant {constant}")


def test_frontier_end_to_end_resume_and_schema(tmp_path, tiny_checkpoint):
    # q_base 0, delta_acc 1: every schedule triggers and is accepted, so every ladder descends to its last rung
    folder = tmp_path / "pusht_m8-evo-frontier"
    storage = f"sqlite:///{folder / 'study.db'}"
    given_q_base(folder, tiny_checkpoint, 0.0)
    first = frontier_cli(tmp_path, tiny_checkpoint, "study.delta_acc=1", "frontier.rungs=[4]", "frontier.lattice_rungs=[3]")
    assert first.returncode == 0, first.stderr[-3000:]
    assert "computing q_base" not in first.stdout and "q_base taken from study given-q_base" in first.stdout
    assert first.stdout.count("computing the redundancy prior") == 2  # one per lattice
    # the ladder goes on one rung lower: the finished rungs are not evaluated again
    proc = frontier_cli(tmp_path, tiny_checkpoint, "study.delta_acc=1")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "computing q_base" not in proc.stdout and "computing the redundancy prior" not in proc.stdout
    assert "efficientvla:M4: formal" not in proc.stdout and "efficientvla:M2: formal" in proc.stdout
    # on the 10-step lattice the cut M4 -> M2 is the preset's uniform M = 2 schedule, so it is enqueued once
    for name, above, k, uniform in (("pusht_m8-evo-M2", "pusht_m8-evo-M4", 12, False), ("pusht_m8-evo-ddim5-M2", "pusht_m8-evo-ddim5-M3", 12, True)):
        study, upper = (optuna.load_study(study_name=n, storage=storage) for n in (name, above))
        # the descended seed is the first trial, verified at once and accepted (the preset's uniform seed never ran)
        assert stop_record(upper) == {"reason": "accepted", "trial": 0, "formal": verifications(upper)[0]["formal"]}
        assert [t.number for t in upper.trials if t.state == optuna.trial.TrialState.COMPLETE] == [0]
        assert upper.trials[0].user_attrs[ORIGIN_KEY].endswith("descended_thin.json")
        # the rung is seeded with the accepted schedule above, cut down to its K
        lattice = (2, 10) if "ddim" not in name else (2, 5)
        accepted = Schedule.from_items(upper.trials[stop_record(upper)["trial"]].user_attrs[ITEMS_KEY], *lattice)
        seeded = [t for t in study.trials if "descended" in t.user_attrs.get(ORIGIN_KEY, "")]
        assert [t.number for t in seeded] == ([0, 2] if uniform else [0, 1]) and seeded[0].user_attrs[ITEMS_KEY] == accepted.cut_to(k).items()
        assert [t.user_attrs[ORIGIN_KEY] == "seed uniform" for t in study.trials[1:2]] == [uniform]  # the preset's seed, also verified at once
        assert len({tuple(t.user_attrs[ITEMS_KEY]) for t in study.trials}) == len(study.trials)
        assert "descended_random1" in seeded[1].user_attrs[ORIGIN_KEY]  # a random cut of the same schedule
        assert set(seeded[1].user_attrs[ITEMS_KEY]) <= set(accepted.items()) and len(seeded[1].user_attrs[ITEMS_KEY]) == k
        assert all(len(set(t.user_attrs[ITEMS_KEY])) == k for t in study.trials)
    result = json.loads((folder / "frontier.json").read_text(), parse_constant=no_nan)
    assert result["format"] == FORMAT and result["task"] == "pusht"
    assert result["q_base"] == 0.0 and result["target"] == -1.0
    keys = {p["key"] for p in result["points"]}
    solvers = ("ddim", "dpm++2m", "dpm++3m", "unipc")
    assert keys == {"efficientvla:M4", "efficientvla:M2", "bac:M4", "bac:M2", *(f"{s}:N2" for s in solvers), "evo:M4",
                    "evo:M2", "evo_ddim:M3", "evo_ddim:M2"}
    for p in result["points"]:
        assert p["method"] in METHODS and p["accepted"] is True and p["gflops"] > 0 and 0 <= p["formal"] <= 1
        assert (p["k"] is None) == (p["method"] in solvers)
    assert result["cheapest_accepted"] == {"efficientvla": "efficientvla:M2", "bac": "bac:M2", "evo": "evo:M2",
                                           "evo_ddim": "evo_ddim:M2", **{s: f"{s}:N2" for s in solvers}}
    cheapest = {p["key"]: p for p in result["points"]}
    assert all(cheapest[key]["final"]["n_episodes"] == 2 for key in result["cheapest_accepted"].values())
    assert result["full"]["formal"] == 0.0 and result["full"]["final"]["n_episodes"] == 2
    assert {"frontier.html", "frontier.png"} <= {p.name for p in folder.iterdir()}
    points_study = optuna.load_study(study_name="pusht_m8-evo-frontier", storage=storage)
    assert "frontier.html" in {m.filename for m in optuna.artifacts.get_all_artifact_meta(points_study)}
    # the same command once more evaluates nothing and writes the same frontier
    trials = {s.study_name: s.n_trials for s in optuna.get_all_study_summaries(storage)}
    again = frontier_cli(tmp_path, tiny_checkpoint, "study.delta_acc=1")
    assert again.returncode == 0, again.stderr[-3000:]
    assert "formal evaluation" not in again.stdout and "computing" not in again.stdout
    assert "final evaluation" not in again.stdout and ": formal " not in again.stdout
    assert {s.study_name: s.n_trials for s in optuna.get_all_study_summaries(storage)} == trials
    assert json.loads((folder / "frontier.json").read_text())["points"] == result["points"]
    # its stored points hold for this protocol and target only
    other = frontier_cli(tmp_path, tiny_checkpoint, "study.delta_acc=0.5")
    assert other.returncode == 2 and "was made with other weights, task, protocol or delta_acc" in other.stderr


def test_ladder_stops_at_the_first_rung_without_an_accepted_schedule(tmp_path, tiny_checkpoint):
    given_q_base(tmp_path / "pusht_m8-evo-frontier", tiny_checkpoint, 2.0)  # no schedule triggers
    proc = frontier_cli(tmp_path, tiny_checkpoint, "frontier.methods=[evo]")
    assert proc.returncode == 0, proc.stderr[-3000:]
    storage = f"sqlite:///{tmp_path / 'pusht_m8-evo-frontier' / 'study.db'}"
    names = {s.study_name for s in optuna.get_all_study_summaries(storage)}
    assert names == {"given-q_base", "pusht_m8-evo-frontier", "pusht_m8-evo-M4"}  # M2 never started
    result = json.loads((tmp_path / "pusht_m8-evo-frontier" / "frontier.json").read_text())
    [rung] = result["points"]
    assert rung["key"] == "evo:M4" and rung["stop"]["reason"] == "cap" and rung["evaluations"] == 3
    assert rung["accepted"] is False and rung["formal"] is not None and result["cheapest_accepted"] == {}
    assert "EVO: no accepted point" in proc.stdout
    # run again with a higher cap: the capped rung's search goes on to it, evaluating none of its schedules again
    study = optuna.load_study(study_name="pusht_m8-evo-M4", storage=storage)
    before = [t.user_attrs["signature"] for t in study.get_trials(states=(TrialState.COMPLETE,))]
    raised = [a if a != "frontier.cap=3" else "frontier.cap=4" for a in frontier_args(tmp_path, tiny_checkpoint, "frontier.methods=[evo]")]
    proc = subprocess.run(raised, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "evo:M4: cap raised from 3 to 4, its search goes on" in proc.stdout
    after = [t.user_attrs["signature"] for t in optuna.load_study(study_name="pusht_m8-evo-M4", storage=storage)
             .get_trials(states=(TrialState.COMPLETE,))]
    assert after[:3] == before and len(after) == 4 and len(set(after)) == 4
    [rung] = json.loads((tmp_path / "pusht_m8-evo-frontier" / "frontier.json").read_text())["points"]
    assert rung["key"] == "evo:M4" and rung["stop"] == {"reason": "cap", "evaluations": 4} and rung["evaluations"] == 4
    assert "pusht_m8-evo-M2" not in {s.study_name for s in optuna.get_all_study_summaries(storage)}


def test_a_rung_below_the_one_the_ladder_stops_at_stays_in_the_report(tmp_path, tiny_checkpoint):
    given_q_base(tmp_path / "pusht_m8-evo-frontier", tiny_checkpoint, 2.0)  # no schedule triggers: every rung caps
    assert frontier_cli(tmp_path, tiny_checkpoint, "frontier.methods=[evo]", "frontier.rungs=[2]").returncode == 0
    proc = frontier_cli(tmp_path, tiny_checkpoint, "frontier.methods=[evo]", "frontier.rungs=[4,2]")  # M = 4 added above
    assert proc.returncode == 0, proc.stderr[-3000:]
    points = json.loads((tmp_path / "pusht_m8-evo-frontier" / "frontier.json").read_text())["points"]
    assert [(p["key"], p["stop"]["reason"], p["evaluations"]) for p in points] == [("evo:M4", "cap", 3), ("evo:M2", "cap", 3)]


def test_a_capped_rung_keeps_its_searchs_verdict_and_formal_score():
    """A schedule its search verified and rejected is not evaluated formally again (on Square a second draw of the
    same 50 episodes gave 0.580 where the search's gave 0.520, past the target 0.560); a best the search never
    verified is evaluated once, and the rung is not accepted whatever that scores: its search did not accept it."""
    from evo_opt.analysis.frontier import search_record, rung_formal
    from evo_opt.analysis.frontier_points import Points

    best = Schedule.uniform(2, 10, 2)
    summary = {"k": best.k, "gflops_cached": 0.1, "evaluated_schedules": 30, "stop": {"reason": "cap", "evaluations": 30},
               "search_wall_time_s": 1.0, "verifications": [{"signature": best.signature(), "formal": 0.52, "accepted": False}]}
    evaluated = []

    def evaluate():
        evaluated.append(best.signature())
        return 0.58

    assert rung_formal(summary, best, evaluate) == 0.52 and evaluated == []
    unverified = summary | {"verifications": [{"signature": "another", "formal": 0.5, "accepted": False}]}
    assert rung_formal(unverified, best, evaluate) == 0.58 and evaluated == [best.signature()]
    points = Points(optuna.create_study(), target=0.56, command="test", log=lambda line: None)
    record = points("evo:M10", lambda: search_record(unverified, points.study, "evo", 10, None, best, 0.58))
    assert record["formal"] == 0.58 and record["accepted"] is False


def test_a_frontier_goes_on_from_an_earlier_frontier_json_without_evaluating_it_again(tmp_path, tiny_checkpoint):
    # machine A: q_base 0, delta_acc 1 (every schedule accepted), the top rung only
    given_q_base(tmp_path / "a" / "pusht_m8-evo-frontier", tiny_checkpoint, 0.0)
    methods = "frontier.methods=[efficientvla,evo]"
    first = frontier_cli(tmp_path / "a", tiny_checkpoint, "study.delta_acc=1", methods, "frontier.rungs=[4]")
    assert first.returncode == 0, first.stderr[-3000:]
    written = json.loads((tmp_path / "a" / "pusht_m8-evo-frontier" / "frontier.json").read_text())
    assert {p["key"]: p["final"]["n_episodes"] for p in written["points"]} == {"efficientvla:M4": 2, "evo:M4": 2}
    # as if machine A had been cut off during the accepted rung's final: its point holds no final yet
    for p in written["points"]:
        p["final"] = None if p["key"] == "evo:M4" else p["final"]
    earlier = tmp_path / "a" / "cut_off.json"
    earlier.write_text(json.dumps(written))
    adopted = {p["key"]: p for p in written["points"]}
    # machine B, a new storage: the earlier points and q_base are taken over, the ladder goes on below them
    proc = frontier_cli(tmp_path / "b", tiny_checkpoint, "study.delta_acc=1", methods, f"frontier.resume_from={earlier}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"adopted from {earlier}: q_base, q_base_eval, final_uncached, efficientvla:M4, evo:M4" in proc.stdout
    assert "computing q_base" not in proc.stdout and "efficientvla:M4: formal" not in proc.stdout
    assert "efficientvla:M2: formal" in proc.stdout and "rung M=4" not in proc.stdout
    assert "final evaluation of evo:M4 (2 x 1)" in proc.stdout  # the cut-off final goes on, the rung is not searched again
    storage = f"sqlite:///{tmp_path / 'b' / 'pusht_m8-evo-frontier' / 'study.db'}"
    assert {s.study_name for s in optuna.get_all_study_summaries(storage)} == {"pusht_m8-evo-frontier", "pusht_m8-evo-M2"}
    rung = optuna.load_study(study_name="pusht_m8-evo-M2", storage=storage)
    above = Schedule.from_dict(adopted["evo:M4"]["schedule"])
    assert rung.trials[0].user_attrs[ITEMS_KEY] == above.cut_to(12).items()  # descended from the adopted schedule
    result = json.loads((tmp_path / "b" / "pusht_m8-evo-frontier" / "frontier.json").read_text())
    points = {p["key"]: p for p in result["points"]}
    for key, p in adopted.items():  # unchanged but for the final, with who evaluated them and where they came from
        final = points[key]["final"] if key == "evo:M4" else p["final"]
        assert points[key] == p | {"adopted_from": str(earlier), "final": final} and p["command"] == points[key]["command"]
    assert points["evo:M4"]["final"]["n_episodes"] == 2
    assert result["q_base"] == 0.0 and result["full"]["final"] == json.loads(earlier.read_text())["full"]["final"]
    # a frontier of another target is refused before any work
    other = frontier_cli(tmp_path / "c", tiny_checkpoint, "study.delta_acc=0.5", f"frontier.resume_from={earlier}")
    assert other.returncode == 2 and other.stderr.strip() == (
        f"error: frontier.resume_from={earlier} was made with other delta_acc; it cannot be continued here")
    assert not (tmp_path / "c").exists()


def test_an_unfinished_rung_search_goes_on_on_another_machine_without_evaluating_its_trials_again(tmp_path, tiny_checkpoint):
    import shutil

    from conftest import interrupt_when, trial_running

    folder = tmp_path / "pusht_m8-evo-frontier"
    given_q_base(folder, tiny_checkpoint, 2.0, quick_episodes=20)  # nothing triggers: the rung searches to its cap
    options = ("frontier.methods=[evo]", "frontier.rungs=[4]", "frontier.cap=4", "study.protocol.quick_episodes=20")
    storage_a = f"sqlite:///{folder / 'study.db'}"
    # machine A: cut off (Ctrl-C) while its rung's third or a later schedule is being evaluated (the one interrupted
    # is read from its storage: a trial may end between the poll that saw it running and the signal); its outputs
    # written afterwards. Should all four have ended before the signal came, machine A runs again from scratch.
    for _ in range(3):
        rc, out, err = interrupt_when(frontier_args(tmp_path, tiny_checkpoint, *options),
                                      lambda out: trial_running(storage_a, "pusht_m8-evo-M4", after=2))
        assert rc == 130 and "Traceback" not in out + err, err
        a = optuna.load_study(study_name="pusht_m8-evo-M4", storage=storage_a)
        interrupted = [t.number for t in a.trials if INTERRUPTED_KEY in t.user_attrs]
        if interrupted:
            break
        shutil.rmtree(folder)
        given_q_base(folder, tiny_checkpoint, 2.0, quick_episodes=20)
    [k] = interrupted
    done = {t.number: (t.user_attrs[ITEMS_KEY], t.value) for t in a.trials if t.state == optuna.trial.TrialState.COMPLETE}
    assert k in (2, 3) and sorted(done) == list(range(k))
    report = frontier_cli(tmp_path, tiny_checkpoint, *options, "frontier.report_only=true")
    assert report.returncode == 0, report.stderr[-3000:]
    # what a session commits: frontier.json and, beside it, the unfinished search
    committed = tmp_path / "docs"
    committed.mkdir()
    for name in ("frontier.json", "searches.journal"):
        shutil.copy(folder / name, committed / name)
    # machine B, a new storage: the search goes on where A stopped, the interrupted schedule evaluated again
    b = frontier_cli(tmp_path, tiny_checkpoint, *options, f"storage=sqlite:///{tmp_path / 'b.db'}",
                     f"frontier.resume_from={committed / 'frontier.json'}")
    assert b.returncode == 0, b.stderr[-3000:]
    assert f"adopted from {committed / 'searches.journal'}: the search pusht_m8-evo-M4 ({k + 1} trials), to go on with" in b.stdout
    assert f"trial {k} was interrupted: its schedule is evaluated again" in b.stdout
    resumed = optuna.load_study(study_name="pusht_m8-evo-M4", storage=f"sqlite:///{tmp_path / 'b.db'}")
    complete = [t for t in resumed.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert {t.number: (t.user_attrs[ITEMS_KEY], t.value) for t in complete if t.number < k} == done  # taken over as they were
    assert len(complete) == 4 and complete[k].user_attrs["retry_of"] == k  # the cap: 4 - k more evaluated here
    assert stop_record(resumed) == {"reason": "cap", "evaluations": 4}
    # the rung stopped at its cap: its search travels on, so a raised frontier.cap reopens it on a third machine
    for name in ("frontier.json", "searches.journal"):
        shutil.copy(folder / name, committed / name)
    c = frontier_cli(tmp_path, tiny_checkpoint, *options[:2], "frontier.cap=5", *options[3:], f"storage=sqlite:///{tmp_path / 'c.db'}",
                     f"frontier.resume_from={committed / 'frontier.json'}")
    assert c.returncode == 0, c.stderr[-3000:]
    assert "evo:M4: cap raised from 4 to 5, its search goes on" in c.stdout
    reopened = optuna.load_study(study_name="pusht_m8-evo-M4", storage=f"sqlite:///{tmp_path / 'c.db'}")
    values = [t.value for t in reopened.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(values) == 5 and values[:4] == [t.value for t in complete]  # one more evaluated, none again


def test_bad_frontier_options_fail_in_one_line_before_any_work(tmp_path, tiny_checkpoint):
    for option, message in (("frontier.methods=[evo,fast]", "frontier.methods=['evo', 'fast']: expected a list of evo, efficientvla, bac, ddim, dpm++2m, dpm++3m, unipc, evo_ddim, evo_auto"),
                            ("frontier.rungs=[8,0]", "frontier.rungs=[8, 0]: expected a list of positive integers"),
                            ("frontier.cap=0", "frontier.cap=0: expected a positive integer"),
                            ("frontier.descent_seeds=0", "frontier.descent_seeds=0: expected a positive integer"),
                            ("frontier.descent=half", "frontier.descent='half': expected thin or prior"),
                            ("frontier.lattice_solver=euler", "frontier.lattice_solver='euler': expected one of ddpm, ddim, dpm++2m, dpm++3m, unipc"),
                            ("frontier.auto.speedups=[8,1]", "frontier.auto.speedups=[8.0, 1.0]: expected a list of numbers above 1"),
                            ("frontier.auto.solvers=[ddpm]", "frontier.auto.solvers=['ddpm']: expected a list of ddim, dpm++2m, dpm++3m, unipc"),
                            ("frontier.auto.steps=[0]", "frontier.auto.steps=[0]: expected a list of positive integers"),
                            ("frontier.auto.screen=0", "frontier.auto.screen=0: expected a positive integer"),
                            ("frontier.resume_from=nowhere.json", "frontier.resume_from=nowhere.json: [Errno 2] No such file or directory: 'nowhere.json'"),
                            ("frontier.resume_from=studies/pusht_m8.yaml", "frontier.resume_from=studies/pusht_m8.yaml: Expecting value: line 1 column 1 (char 0)")):
        proc = frontier_cli(tmp_path, tiny_checkpoint, option)
        assert proc.returncode == 2 and proc.stderr.strip() == f"error: {message}"
        assert not (tmp_path / "pusht_m8-evo-frontier").exists()


def test_the_lattice_chosen_by_the_search_per_budget(tmp_path, tiny_checkpoint):
    # q_base 0, delta_acc 1: every point is accepted, so each budget's choice is what the mode picked, not noise
    folder = tmp_path / "pusht_m8-evo-frontier"
    given_q_base(folder, tiny_checkpoint, 0.0)
    auto = ("study.delta_acc=1", "frontier.methods=[evo_auto]", "frontier.auto.speedups=[1.5,4]", "frontier.auto.solvers=[ddim,unipc]",
            "frontier.auto.steps=[5]", "frontier.auto.lattices=1", "frontier.auto.screen=4", "openloop.bank_episodes=1")
    proc = frontier_cli(tmp_path, tiny_checkpoint, *auto)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((folder / "frontier.json").read_text(), parse_constant=no_nan)
    points = {p["key"]: p for p in result["points"]}
    # the uncached solvers at N = 5 are peer points; at 1.5x the cheapest accepted one fits: the full schedule on its lattice
    assert {"ddim:N5", "unipc:N5"} <= set(points)
    x15 = points["evo_auto:x1.5"]
    assert x15["chosen"] in ("ddim:N5", "unipc:N5") and x15["gflops"] <= result["full"]["gflops"] / 1.5
    assert Schedule.from_dict(x15["schedule"]).k == 6 * 5 and x15["final"]["n_episodes"] == 2
    # at 4x no solver fits: every accepted lattice at its largest M within the budget, ranked by the screen's best error
    x4 = points["evo_auto:x4"]
    choice = x4["lattice_choice"]
    assert sorted(c["lattice"] for c in choice) == ["ddim:N5", "own:N10", "unipc:N5"]
    assert [c["screen_error"] for c in choice] == sorted(c["screen_error"] for c in choice)
    storage = f"sqlite:///{folder / 'study.db'}"
    for c in choice:  # each error is its study's screen's best
        study = optuna.load_study(study_name=c["study"], storage=storage)
        assert study.user_attrs["openloop_screen"]["best"][0][0] == c["screen_error"]
    assert x4["searched"] == [choice[0]["study"]] and x4["study"] == choice[0]["study"]  # auto.lattices=1: the best only
    schedule = Schedule.from_dict(x4["schedule"])
    solver, n = choice[0]["lattice"].split(":N")
    assert (schedule.n_steps, schedule.solver) == (int(n), {"own": None, "ddim": None}.get(solver, solver))
    assert schedule.k == 6 * choice[0]["m"] and x4["gflops"] <= result["full"]["gflops"] / 4 and x4["accepted"]
    summary = json.loads((folder / x4["study"] / "summary.json").read_text())  # its speed-up: against full precision
    assert summary["gflops_uncached"] == pytest.approx(result["full"]["gflops"])
    assert summary["flops_ratio"] == pytest.approx(result["full"]["gflops"] / x4["gflops"])
    assert result["cheapest_accepted"] == {"evo_auto": "evo_auto:x4"}
    # the lattices screened but not searched travel with the frontier (another machine goes on with their screens)
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    journal = JournalStorage(JournalFileBackend(str(folder / "searches.journal")))
    assert set(optuna.get_all_study_names(journal)) == {c["study"] for c in choice[1:]}
    # once more: nothing is evaluated again
    again = frontier_cli(tmp_path, tiny_checkpoint, *auto)
    assert again.returncode == 0, again.stderr[-3000:]
    assert ": formal " not in again.stdout and "final evaluation" not in again.stdout and "open-loop screen:" not in again.stdout
    assert json.loads((folder / "frontier.json").read_text())["points"] == result["points"]
    # a budget beyond the ladder's stop that was measured before stays in the report (x1.5 read as not accepted)
    points_study = optuna.load_study(study_name="pusht_m8-evo-frontier", storage=storage)
    points_study.set_user_attr("point:evo_auto:x1.5", x15 | {"accepted": False})
    shown = frontier_cli(tmp_path, tiny_checkpoint, *auto, "frontier.report_only=true")
    assert shown.returncode == 0, shown.stderr[-3000:]
    assert "evo_auto:x4" in {p["key"] for p in json.loads((folder / "frontier.json").read_text())["points"]}
