"""The open-loop fidelity of a schedule (evo_opt.fidelity, evo_opt.openloop): a bank of uncached rollouts' observations, the error of a
schedule's actions on it under the same noise, and its probe against the quick score."""

import json

import numpy as np
import pytest

from evo_opt.fidelity import ObservationBank
from evo_opt.openloop import draw, main
from evo_opt import selection
from evo_opt.schedule import Schedule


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
                 "--threads", "1", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["n"] == {"all": 3, "random": 1, "guided": 1, "aligned": 1} and len(result["rows"]) == 3
    assert all(r["openloop_error"] > 0 and 0 <= r["quick"] <= 1 for r in result["rows"])
    assert "| all | 3 |" in capsys.readouterr().out
    assert main(["--checkpoint", str(tiny_checkpoint), "--m", "11", "--json", str(tmp_path / "x.json")]) == 2
    assert capsys.readouterr().err.startswith("error: --m 11 is outside [1, 10]") and not (tmp_path / "x.json").exists()


def test_the_winners_curse_is_measured_on_the_probe_s_schedules(tiny_checkpoint, tmp_path, capsys):
    """evo_opt.selection: the best quick score of an open-loop run's pool and the best confirmed of its top few,
    each against its formal score."""
    probe, out = tmp_path / "probe.json", tmp_path / "selection.json"
    assert main(["--checkpoint", str(tiny_checkpoint), "--m", "2", "--schedules", "3", "--bank-episodes", "1",
                 "--threads", "1", "--json", str(probe)]) == 0
    assert selection.main(["--openloop", str(probe), "--top", "2", "--confirm-top", "2", "--formal-episodes", "2",
                           "--confirm-episodes", "2", "--pool", "2", "--draws", "4", "--threads", "1", "--json", str(out)]) == 0
    result, rows = json.loads(out.read_text()), json.loads(probe.read_text())["rows"]
    quick_rule, confirmed = result["whole_pool"]["quick_rule"], result["whole_pool"]["confirmed_rule"]
    assert quick_rule["score"] == max(r["quick"] for r in rows) and quick_rule["row"] == int(np.argmax([r["quick"] for r in rows]))
    evaluated = {e["row"]: e for e in result["evaluated"]}
    assert len(evaluated) == 2 and confirmed["row"] in evaluated
    e = evaluated[confirmed["row"]]
    assert confirmed["score"] == pytest.approx((20 * e["quick"] + 2 * e["confirm"]) / 22)  # the probe's 20 quick episodes
    assert confirmed["overstatement"] == pytest.approx(confirmed["score"] - e["formal"])
    assert "| quick score alone |" in capsys.readouterr().out
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps({"rows": [{"quick": 0.5}]}))
    assert selection.main(["--openloop", str(bare), "--json", str(tmp_path / "x.json")]) == 2
    assert "hold no schedules" in capsys.readouterr().err and not (tmp_path / "x.json").exists()
