"""The open-loop fidelity of a schedule (evo_opt.search.fidelity, evo_opt.analysis.openloop): a bank of uncached rollouts' observations, the error of a
schedule's actions on it under the same noise, and its probe against the quick score."""

import json

import numpy as np
import pytest

from evo_opt.search.fidelity import ObservationBank
from evo_opt.analysis.openloop import draw
from evo_opt.openloop import main
from evo_opt import selection
from evo_opt.policy.schedule import Schedule


def test_a_bank_of_uncached_rollouts_and_the_error_of_a_schedule_on_it(tiny_policy, tmp_path):
    bank = ObservationBank.record(tiny_policy, "pusht", n_episodes=2, seed_start=400000)
    queries = -(-300 // tiny_policy.config.n_action_steps)  # an untrained policy never succeeds: 300 steps each
    assert bank.obs.shape == (2 * queries, 2, 18)
    assert bank.obs[0, 0].tolist() == bank.obs[0, 1].tolist()  # the first query's history repeats its observation
    full, sparse = Schedule.full(2, 10), Schedule.uniform(2, 10, 2)
    assert bank.error(tiny_policy, full) < 1e-12 and bank.error(tiny_policy, sparse) > 1e-6
    assert bank.error(tiny_policy, sparse) == bank.error(tiny_policy, sparse)  # the same noise every time
    assert tiny_policy.cache is None  # the schedule is detached after each error
    bank.to_npz(tmp_path / "bank.npz")
    again = ObservationBank.from_npz(tmp_path / "bank.npz")
    assert np.array_equal(again.obs.numpy(), bank.obs.numpy()) and again.error(tiny_policy, sparse) == bank.error(tiny_policy, sparse)


def test_the_probe_draws_each_kind_at_the_budget(tiny_policy):
    rng, prior = np.random.default_rng(0), np.random.default_rng(1).random((6, 10))
    for kind in ("random", "guided", "aligned"):
        s = draw(kind, tiny_policy, 3, prior, rng)
        assert s.k == 18 and all(0 in s.steps_of(b) for b in range(6))
    aligned = draw("aligned", tiny_policy, 3, prior, rng)
    assert len({tuple(aligned.steps_of(b)) for b in range(6)}) == 1  # every unit at the same steps


def test_the_probe_writes_its_table(tiny_checkpoint, tmp_path, capsys):
    out = tmp_path / "probe.json"
    assert main(["--checkpoint", str(tiny_checkpoint), "--m", "2", "--schedules", "3", "--bank-episodes", "1",
                 "--quick-episodes", "2", "--threads", "1", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["n"] == {"all": 3, "random": 1, "guided": 1, "aligned": 1} and len(result["rows"]) == 3
    assert result["quick"]["n_episodes"] == 2 and result["quick"]["seed_start"] == 300000
    assert all(r["openloop_error"] > 0 and 0 <= r["quick"] <= 1 for r in result["rows"])
    assert "| all | 3 |" in capsys.readouterr().out
    assert (tmp_path / "probe.html").is_file()  # the figure beside the JSON
    # a rerun with more schedules goes on: the three kept as they are, the fourth drawn from the same stream
    assert main(["--checkpoint", str(tiny_checkpoint), "--m", "2", "--schedules", "4", "--bank-episodes", "1",
                 "--quick-episodes", "2", "--threads", "1", "--json", str(out)]) == 0
    longer = json.loads(out.read_text())
    assert "3 of 4 schedules kept" in capsys.readouterr().out
    assert longer["rows"][:3] == result["rows"] and longer["rows"][3]["kind"] == "random" and longer["n"]["all"] == 4
    assert longer["rows"][3]["signature"] not in {r["signature"] for r in result["rows"]}
    # another probe's file is neither taken over nor overwritten
    assert main(["--checkpoint", str(tiny_checkpoint), "--m", "3", "--bank-episodes", "1", "--quick-episodes", "2",
                 "--json", str(out)]) == 2
    assert capsys.readouterr().err.startswith(f"error: --json {out} holds a probe with other m;")
    assert json.loads(out.read_text()) == longer
    assert main(["--checkpoint", str(tiny_checkpoint), "--m", "11", "--json", str(tmp_path / "x.json")]) == 2
    assert capsys.readouterr().err.startswith("error: --m 11 is outside [1, 10]") and not (tmp_path / "x.json").exists()


def test_the_figure_shows_each_kind_s_schedules_and_is_drawn_again_from_the_json_alone(tmp_path, capsys):
    from evo_opt.search.figures import openloop_figure

    rows = [{"kind": k, "signature": f"{i:040x}", "openloop_error": e, "quick": q}
            for i, (k, e, q) in enumerate([("random", 0.1, 0.2), ("aligned", 0.02, 0.7), ("random", 0.3, 0.0)])]
    result = {"task": "square", "n": {"all": 3, "random": 2, "aligned": 1}, "spearman": {"all": -1.0, "random": -1.0, "aligned": None},
              "rows": rows}
    fig = openloop_figure(result)
    assert [(t.name.split(" ")[0], list(t.x), list(t.y)) for t in fig.data] == [("random", [0.1, 0.3], [0.2, 0.0]),
                                                                                ("aligned", [0.02], [0.7])]
    assert "Spearman -1.00" in fig.layout.title.text and "undefined" in fig.data[1].name
    probe = tmp_path / "probe.json"
    probe.write_text(json.dumps(result))
    assert main(["--json", str(probe), "--figure-only"]) == 0  # no checkpoint: nothing loaded, nothing rolled out
    assert (tmp_path / "probe.html").is_file() and "| random | 2 | -1.000 |" in capsys.readouterr().out
    for bad in ("", "[]", json.dumps({"rows": []})):
        probe.write_text(bad)
        assert main(["--json", str(probe), "--figure-only"]) == 2
        assert capsys.readouterr().err.startswith(f"error: --json {probe} is not an open-loop probe")
    assert main(["--json", str(tmp_path / "none.json"), "--figure-only"]) == 2
    assert "is not an open-loop probe" in capsys.readouterr().err


def test_the_winners_curse_is_measured_on_the_probe_s_schedules(tiny_checkpoint, tmp_path, capsys):
    """evo_opt.analysis.selection: the best quick score of an open-loop run's pool and the best confirmed of its top few,
    each against its formal score."""
    probe, out = tmp_path / "probe.json", tmp_path / "selection.json"
    assert main(["--checkpoint", str(tiny_checkpoint), "--m", "2", "--schedules", "3", "--bank-episodes", "1",
                 "--quick-episodes", "2", "--threads", "1", "--json", str(probe)]) == 0
    assert selection.main(["--openloop", str(probe), "--top", "2", "--confirm-top", "2", "--formal-episodes", "2",
                           "--confirm-episodes", "2", "--pool", "2", "--draws", "4", "--threads", "1", "--json", str(out)]) == 0
    result, rows = json.loads(out.read_text()), json.loads(probe.read_text())["rows"]
    quick_rule, confirmed = result["whole_pool"]["quick_rule"], result["whole_pool"]["confirmed_rule"]
    assert quick_rule["score"] == max(r["quick"] for r in rows) and quick_rule["row"] == int(np.argmax([r["quick"] for r in rows]))
    evaluated = {e["row"]: e for e in result["evaluated"]}
    assert len(evaluated) == 2 and confirmed["row"] in evaluated
    e = evaluated[confirmed["row"]]
    assert confirmed["score"] == pytest.approx((2 * e["quick"] + 2 * e["confirm"]) / 4)  # the probe's 2 quick episodes
    assert confirmed["overstatement"] == pytest.approx(confirmed["score"] - e["formal"])
    assert "| quick score alone |" in capsys.readouterr().out
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps({"rows": [{"quick": 0.5}]}))
    assert selection.main(["--openloop", str(bare), "--json", str(tmp_path / "x.json")]) == 2
    assert "hold no schedules" in capsys.readouterr().err and not (tmp_path / "x.json").exists()


def test_the_probe_scores_the_schedules_a_search_evaluated_without_rollouts(tiny_checkpoint, tmp_path, capsys):
    """--from-study: the rows are a search's evaluated schedules (each once) with their quick scores; only the
    open-loop errors are computed. The run folder here is a real Optuna study built by hand, as evo_opt.search.runner writes it,
    in a journal file (the storage of scripts/to_target.sh's searches)."""
    import optuna

    from evo_opt.policy.checkpoint import weights_digest
    from evo_opt.search.run_folder import write_run_record
    from evo_opt.search.storage import open_storage
    from evo_opt.objectives.trial_schedule import seed_attrs

    run = tmp_path / "search"
    run.mkdir()
    storage = f"journal:{tmp_path}/studies.journal"
    write_run_record(run, study="s", storage=storage, preset="p", sampler="evo", checkpoint=str(tiny_checkpoint),
                     weights_sha256=weights_digest(tiny_checkpoint), command="python -m evo_opt.run")
    study = optuna.create_study(study_name="s", storage=open_storage(storage), direction="maximize")
    study.set_user_attr("settings", {"study": {"protocol": {"quick_episodes": 3}, "ddim_steps": None}})
    scored = [(Schedule.uniform(2, 10, 2), 0.5), (Schedule.uniform(2, 10, 3), 0.7), (Schedule.uniform(2, 10, 2), 0.1),
              (Schedule.full(2, 10), 0.9)]
    for schedule, quick in scored:
        study.add_trial(optuna.trial.create_trial(value=quick, user_attrs=seed_attrs(schedule, "seed")))
    out = tmp_path / "searched.json"
    assert main(["--checkpoint", str(tiny_checkpoint), "--from-study", str(run), "--bank-episodes", "1",
                 "--threads", "1", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    rows = result["rows"]
    assert [(r["trial"], r["quick"], r["kind"]) for r in rows] == [(0, 0.5, "evo"), (1, 0.7, "evo"), (3, 0.9, "evo")]
    assert result["n"] == {"all": 3, "evo": 3} and result["from_studies"] == [str(run)]
    assert rows[2]["openloop_error"] < 1e-12 < rows[0]["openloop_error"]  # the full schedule is the uncached policy
    assert result["spearman"]["all"] == pytest.approx(-1.0)  # less error, higher score, on these three
    assert "| all | 3 | -1.000 |" in capsys.readouterr().out
    # a schedule of a search on a DDIM lattice runs on its own: its error is DDIM-5's against full precision
    study.add_trial(optuna.trial.create_trial(value=0.3, user_attrs=seed_attrs(Schedule.full(2, 5), "seed")))
    assert main(["--checkpoint", str(tiny_checkpoint), "--from-study", str(run), "--bank-episodes", "1",
                 "--threads", "1", "--json", str(out)]) == 0
    ddim = json.loads(out.read_text())["rows"][3]
    assert (ddim["trial"], ddim["n_steps"]) == (4, 5) and ddim["openloop_error"] > 1e-6
    # a search of other weights, or none at all, is refused in one line before any rollout
    record = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**record, "weights_sha256": "0" * 64}))
    assert main(["--checkpoint", str(tiny_checkpoint), "--from-study", str(run), "--json", str(tmp_path / "x.json")]) == 2
    assert "of other weights" in capsys.readouterr().err and not (tmp_path / "x.json").exists()
    assert main(["--checkpoint", str(tiny_checkpoint), "--from-study", str(tmp_path), "--json", str(tmp_path / "x.json")]) == 2
    assert "not a run folder" in capsys.readouterr().err
