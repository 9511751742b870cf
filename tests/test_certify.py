"""``python -m evo_opt.certify``: a schedule's and a frontier's paired certificates, their held-out checks, resume."""

import json
import subprocess
import sys

import pytest

from evo_opt.policy.checkpoint import weights_digest
from evo_opt.policy.schedule import Schedule

from conftest import SHORT_STEPS

# the untrained policy's 48-step episodes score the same under any schedule (it does not reach the T), so every
# schedule keeps 100% on every paired episode; at a 90% margin that is certified within the cap
SMALL = ["--margin", "0.9", "--chunk", "8", "--cap", "48", "--held-out", "8", "--max-episode-steps", str(SHORT_STEPS),
         "--threads", "1"]


def certify(*args):
    return subprocess.run([sys.executable, "-m", "evo_opt.certify", *args, *SMALL], capture_output=True, text=True, timeout=600)


def test_a_schedule_is_certified_checked_on_held_out_episodes_and_not_played_again(tmp_path, tiny_checkpoint):
    store, out = tmp_path / "store.json", tmp_path / "certified.json"
    proc = certify("--checkpoint", str(tiny_checkpoint), "--schedule", "uniform:2", "--store", str(store), "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    [r] = result["decisions"]
    assert r["decision"]["verdict"] == "accept" and r["decision"]["lo"] > 0.1 and r["flops_ratio"] > 1
    assert r["held_out"]["episodes"] == 8 and r["held_out"]["seed_start"] == 100000
    assert result["alpha_per_decision"] == pytest.approx(0.1) and result["weights_sha256"] == weights_digest(tiny_checkpoint)
    kept = json.loads(store.read_text())
    assert any(":uncached:700000:8" in k for k in kept)  # decisions on seeds no protocol selects on
    assert any(":uncached:100000:8" in k for k in kept)
    again = certify("--checkpoint", str(tiny_checkpoint), "--schedule", "uniform:2", "--store", str(store), "--out", str(out))
    assert again.returncode == 0 and json.loads(store.read_text()) == kept  # nothing played again
    assert json.loads(out.read_text())["decisions"] == result["decisions"]


def test_a_frontier_s_plan_spends_alpha_equally_and_stops_a_method_at_its_first_certified_point(tmp_path, tiny_checkpoint):
    uniform = {m: Schedule.uniform(2, 10, m) for m in (2, 3)}
    points = [{"key": f"efficientvla:M{m}", "method": "efficientvla", "gflops": 0.001 * m, "accepted": True,
               "formal": 0.1, "schedule": s.to_dict()} for m, s in uniform.items()]
    points += [{"key": "ddim:N5", "method": "ddim", "n": 5, "gflops": 0.0015, "accepted": True, "formal": 0.1},
               {"key": "bac:M2", "method": "bac", "gflops": 0.002, "accepted": False, "formal": 0.0}]
    frontier = tmp_path / "frontier.json"
    frontier.write_text(json.dumps({"format": "evo_opt.frontier/1", "task": "pusht", "checkpoint": str(tiny_checkpoint),
                                    "weights_sha256": weights_digest(tiny_checkpoint), "points": points}))
    out = tmp_path / "certified.json"
    proc = certify("--frontier", str(frontier), "--store", str(tmp_path / "store.json"), "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    assert result["alpha_per_decision"] == pytest.approx(0.1 / 3)  # efficientvla M2 and M3, ddim N5: bac accepted nothing
    assert [r["key"] for r in result["decisions"]] == ["ddim:N5", "efficientvla:M2"]  # M3 not needed
    assert result["cheapest_certified"] == {"ddim": "ddim:N5", "efficientvla": "efficientvla:M2"}
    # the generated table of RESULTS.md
    document = tmp_path / "RESULTS.md"
    document.write_text("# Results\n<!-- certified:begin -->\nold\n<!-- certified:end -->\nrest\n")
    table = subprocess.run([sys.executable, "-m", "evo_opt.certify", "--table", str(out), "--document", str(document)],
                           capture_output=True, text=True, timeout=120)
    assert table.returncode == 0, table.stderr
    text = document.read_text()
    assert "old" not in text and text.endswith("rest\n") and "| efficientvla | efficientvla:M2 |" in text
    assert "accept at 96.67%" in text and "| 700000 |" in text
    assert (tmp_path / "certified.html").exists()  # the figure, drawn with the JSON and again with the table
