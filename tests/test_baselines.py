import json
from pathlib import Path

import numpy as np
import pytest

from conftest import SHORT_STEPS
from evo_opt.analysis.baselines import bac, bac_segments, efficientvla, unit_similarity
from evo_opt.search.redundancy import dissimilarity
from evo_opt.policy.schedule import Schedule

SHORT = ["--max-episode-steps", str(SHORT_STEPS)]  # the untrained policies' episodes, cut (tests/conftest.py)


def brute_force_segments(sim, m):
    from itertools import combinations

    T = sim.shape[0]
    best, arg = -np.inf, None
    for cuts in combinations(range(1, T), m - 1):
        starts = [0, *cuts]
        ends = [*cuts, T]
        value = sum(sim[s, s:e].sum() for s, e in zip(starts, ends))
        if value > best:
            best, arg = value, starts
    return arg


def test_bac_segmentation_is_optimal_on_known_matrices():
    sim = np.zeros((12, 12))
    for lo, hi in ((0, 3), (3, 8), (8, 12)):  # three regimes of mutually similar steps
        sim[lo:hi, lo:hi] = 1.0
    assert bac_segments(sim, 3) == [0, 3, 8]
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.normal(size=(9, 4))
        s = a @ a.T
        for m in (1, 2, 4):
            assert bac_segments(s, m) == brute_force_segments(s, m)


def test_bac_schedule_budget_and_bubbling():
    rng = np.random.default_rng(1)
    acts = rng.normal(size=(2, 6, 10, 8)).cumsum(axis=2)  # 2 queries, 6 units (2 layers), 10 steps
    sim = unit_similarity(acts)
    assert sim.shape == (6, 10, 10) and np.allclose(np.diagonal(sim, axis1=1, axis2=2), 1.0)
    plain = bac(sim, refreshes_per_unit=3)
    assert plain.k == 18 and set(plain.unit_counts().values()) == {3}
    bubbled = bac(sim, refreshes_per_unit=3, bubble_units=2)
    assert bubbled.k > plain.k and set(plain.positions) <= set(bubbled.positions)
    assert np.allclose(1.0 - sim.mean(-1) * 10 / 9 + 1 / 9, dissimilarity(acts, "cosine"))  # same measure as the prior


def test_efficientvla_is_uniform_interval():
    s = efficientvla(8, 100, 8)
    assert s.k == 192 and s.steps_of(5) == s.steps_of(17) == [0, 12, 25, 37, 50, 62, 75, 87]
    with pytest.raises(ValueError):
        bac_segments(np.ones((4, 4)), 5)


def test_ddim_peer_matches_flops_and_shares_weights(tiny_policy):
    import torch
    from torch.nn.attention import SDPBackend, sdpa_kernel
    from torch.utils.flop_counter import FlopCounterMode

    from evo_opt.analysis.baselines import ddim_steps_matching
    from evo_opt.policy.flops import reference_flops
    from evo_opt.policy.diffusion import PolicyConfig
    from evo_opt.policy.schedule import Schedule

    paper = PolicyConfig(obs_dim=18, action_dim=2)
    assert ddim_steps_matching(paper, Schedule.uniform(refreshes_per_unit=8)) == 8  # 1.91 GFLOP ~ 8 full steps
    peer = tiny_policy.with_ddim(3)
    assert peer.model is tiny_policy.model and peer.config.num_inference_steps == 3
    obs = {"obs": torch.randn(2, 2, 18)}
    with sdpa_kernel(SDPBackend.MATH), FlopCounterMode(display=False) as counter:
        out = peer.predict_action(obs, generator=torch.Generator().manual_seed(0))
    assert counter.get_total_flops() == reference_flops(peer.config, 2)
    assert out["action"].shape == (2, 8, 2) and torch.isfinite(out["action"]).all()
    assert tiny_policy.noise_scheduler.__class__.__name__ == "DDPMScheduler"  # the original is untouched


def test_report_compares_methods_end_to_end(tiny_policy, tmp_path):
    from evo_opt.policy.checkpoint import save_policy
    from evo_opt.report import main as report_main

    save_policy(tiny_policy, tmp_path / "policy", metadata={"task": "pusht"})
    searched = Schedule.random(12, np.random.default_rng(1), 2, 10)
    searched.save(tmp_path / "evo.json")
    out = tmp_path / "report"
    argv = ["--checkpoint", str(tmp_path / "policy"), "--m", "2", "--schedule", f"EVO={tmp_path / 'evo.json'}",
            "--episodes", "2", "--groups", "2", "--bubble-units", "1", "--stress-episodes", "1", *SHORT, "--out", str(out)]
    assert report_main(argv) == 0
    result = json.loads((out / "methods.json").read_text())
    names = [r["method"] for r in result["rows"]]
    assert result["max_episode_steps"] == SHORT_STEPS
    assert names[0] == "Full precision" and "EVO" in names and any(n.startswith("DDIM") for n in names)
    by_name = {r["method"]: r for r in result["rows"]}
    assert by_name["EVO"]["k"] == 12 and by_name["EfficientVLA (M=2)"]["k"] == 12
    assert by_name["BAC (M=2, bubbling 1)"]["k"] > 12  # the bubbling union adds FFN refreshes
    assert by_name["Full precision"]["flops_speedup"] == 1.0
    assert len(result["stress"]["drops"]) == 6 and (result["stress"]["spearman"] is None or -1 <= result["stress"]["spearman"] <= 1)
    assert (out / "stress_test.html").exists() and (out / "schedule_evo.html").exists()
    # PNG beside each HTML figure (kaleido), and drawn again from methods.json alone
    assert (out / "stress_test.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (out / "schedule_evo.png").unlink()
    assert report_main(["--redraw", "--out", str(out)]) == 0
    assert (out / "schedule_evo.png").stat().st_size > 1000
    md = (out / "methods.md").read_text()
    assert "| EVO | 12 |" in md and "layers.1.FFN" in md
    # the latency protocol of every cached method and DDIM (report --time-latency), shortened to 1 process, 1 call
    from evo_opt.analysis.methods import time_methods
    from evo_opt.analysis.report import latency_markdown

    files = time_methods(out, str(tmp_path / "policy"), protocol=(1, 0, 1))
    assert set(files) == {"efficientvla", "bac", "evo", "ddim"}
    assert json.loads(Path(files["evo"]).read_text())["k"] == 12 and json.loads(Path(files["ddim"]).read_text())["ddim_steps"] > 0
    assert "| evo | " in latency_markdown(files)


def test_report_reuses_a_matching_full_precision_evaluation(tiny_policy, tmp_path, capsys, monkeypatch):
    import evo_opt.report as report
    import evo_opt.sim.evaluate as evaluate_module
    from evo_opt.evaluate import main as evaluate_main
    from evo_opt.policy.checkpoint import save_policy

    save_policy(tiny_policy, tmp_path / "policy", metadata={"task": "pusht"})
    full = tmp_path / "full.json"
    assert evaluate_main(["--checkpoint", str(tmp_path / "policy"), "--episodes", "2", "--groups", "2", *SHORT, "--out", str(full)]) == 0
    original, evaluated = evaluate_module.evaluate, []

    def counting(policy, task, *args, schedule=None, **kwargs):  # the real evaluate, noting what it ran
        evaluated.append((type(policy.noise_scheduler).__name__, schedule))
        return original(policy, task, *args, schedule=schedule, **kwargs)

    monkeypatch.setattr(evaluate_module, "evaluate", counting)
    Schedule.uniform(2, 10, 2).save(tmp_path / "seed.json")  # a search that kept its EfficientVLA seed
    argv = ["--checkpoint", str(tmp_path / "policy"), "--m", "2", "--episodes", "2", "--groups", "2", *SHORT,
            "--bubble-units", "1", "--schedule", f"EVO={tmp_path / 'seed.json'}", "--full-result", str(full),
            "--out", str(tmp_path / "r")]
    assert report.main(argv) == 0
    rows = {r["method"]: r for r in json.loads((tmp_path / "r" / "methods.json").read_text())["rows"]}
    assert rows["Full precision"]["group_mean_scores"] == json.loads(full.read_text())["group_mean_scores"]
    assert ("DDPMScheduler", None) not in evaluated  # full precision was not evaluated again
    assert rows["EVO"]["group_mean_scores"] == rows["EfficientVLA (M=2)"]["group_mean_scores"]
    assert len(evaluated) == len(rows) - 2  # nor EVO's schedule, EfficientVLA's
    # another protocol (3 episodes a group) or another policy's weights: a one-line error, nothing written
    capsys.readouterr()
    assert report.main(argv[:-2] + ["--episodes", "3", "--out", str(tmp_path / "r3")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "n_episodes 4 (here 6)" in err and not (tmp_path / "r3").exists()
    other = json.loads(full.read_text()) | {"weights_sha256": "0" * 64}
    full.write_text(json.dumps(other))
    assert report.main(argv[:-2] + ["--out", str(tmp_path / "r4")]) == 2
    assert "weights_sha256" in capsys.readouterr().err


def test_report_rejects_bad_schedule_argument(tiny_policy, tmp_path, capsys):
    from evo_opt.policy.checkpoint import save_policy
    from evo_opt.report import main as report_main

    save_policy(tiny_policy, tmp_path / "policy")
    assert report_main(["--checkpoint", str(tmp_path / "policy"), "--schedule", "no-equals-sign", "--out", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err.startswith("error:")
    assert not (tmp_path / "r").exists()


def test_rank_correlation_helpers():
    from evo_opt.analysis.methods import pearson, ranks

    assert ranks([3.0, 1.0, 3.0, 2.0]).tolist() == [2.5, 0.0, 2.5, 1.0]
    assert pearson([1, 2, 3], [2, 4, 7]) == pytest.approx(np.corrcoef([1, 2, 3], [2, 4, 7])[0, 1])
    assert pearson(ranks([1, 5, 9]), ranks([0.1, 0.2, 30])) == pytest.approx(1.0)
    assert pearson([1, 1, 1], [1, 2, 3]) is None


def test_summary_table_averages_over_tasks(tmp_path):
    from evo_opt.analysis.methods import FULL_PRECISION
    from evo_opt.report import main

    def row(method, score, std, gflops, speedup):
        return {"method": method, "mean_score": score, "std_across_groups": std, "gflops": gflops, "flops_speedup": speedup}

    (tmp_path / "a.json").write_text(json.dumps({"rows": [row(FULL_PRECISION, 0.8, 0.01, 1.6, 1.0), row("EVO", 0.6, 0.02, 0.1, 16.0)]}))
    (tmp_path / "b.json").write_text(json.dumps({"rows": [row(FULL_PRECISION, 0.5, 0.03, 1.6, 1.0), row("EVO", 0.5, 0.04, 0.3, 8.0),
                                                          row("BAC", 0.4, 0.05, 0.2, 8.0)]}))
    assert main(["--summary", f"A={tmp_path / 'a.json'}", "--summary", f"B={tmp_path / 'b.json'}",
                 "--skip-methods", "--out", str(tmp_path / "out")]) == 0
    lines = (tmp_path / "out" / "summary.md").read_text().splitlines()
    assert lines[0] == "| method | A | B | AVG | AVG % of full | GFLOP / query | FLOPs speed-up |"
    assert lines[3] == "| EVO | 0.600 ± 0.020 | 0.500 ± 0.040 | 0.550 | 87.5% | 0.200 | 12.00× |"  # (75% + 100%) / 2
    assert lines[4] == "| BAC | - | 0.400 ± 0.050 | 0.400 | 80.0% | 0.200 | 8.00× |"


def test_stress_only_adds_the_stress_test_to_a_finished_comparison(tiny_policy, tmp_path, capsys, monkeypatch):
    import evo_opt.sim.evaluate as evaluate_module
    import evo_opt.report as report
    from evo_opt.policy.checkpoint import save_policy

    save_policy(tiny_policy, tmp_path / "policy", metadata={"task": "pusht"})
    out = tmp_path / "r"
    argv = ["--checkpoint", str(tmp_path / "policy"), "--m", "2", "--episodes", "2", "--groups", "2", "--bubble-units", "1", *SHORT]
    assert report.main(argv + ["--out", str(out)]) == 0
    before = json.loads((out / "methods.json").read_text())
    assert "stress" not in before and "stress test" not in (out / "methods.md").read_text()
    original, evaluated = evaluate_module.evaluate, []

    def counting(policy, task, *args, schedule=None, **kwargs):  # the real evaluate, noting what it ran
        evaluated.append(schedule)
        assert kwargs["max_episode_steps"] == SHORT_STEPS  # the comparison's episode length
        return original(policy, task, *args, schedule=schedule, **kwargs)

    monkeypatch.setattr(evaluate_module, "evaluate", counting)
    stress = ["--checkpoint", str(tmp_path / "policy"), "--stress-only", "--stress-episodes", "1", "--out", str(out)]
    assert report.main(stress) == 0
    after = json.loads((out / "methods.json").read_text())
    assert after["rows"] == before["rows"] and after["schedules"] == before["schedules"]  # methods not evaluated again
    assert len(evaluated) == 1 + 6 and len(after["stress"]["drops"]) == 6  # the base, then one per unit
    assert "Single-unit stress test (1 episodes" in (out / "methods.md").read_text()
    assert (out / "stress_test.html").exists()
    # another checkpoint, no comparison yet, or no episode count: a one-line error, nothing changed
    capsys.readouterr()
    other = tmp_path / "other"
    save_policy(tiny_policy, other, metadata={"task": "pusht"})
    assert report.main(["--checkpoint", str(other)] + stress[2:]) == 2
    assert "compares" in capsys.readouterr().err
    assert report.main(stress[:-1] + [str(tmp_path / "none")]) == 2
    assert "run the comparison first" in capsys.readouterr().err
    assert report.main(stress[:3] + ["--out", str(out)]) == 2
    assert "--stress-episodes" in capsys.readouterr().err
    assert json.loads((out / "methods.json").read_text()) == after


def test_redraw_draws_a_frontier_and_a_prior_from_their_committed_json(tmp_path):
    """The committed figures are PNG only; their HTML is drawn again from the JSON beside them, the same figure."""
    import shutil

    from evo_opt.report import main as report_main

    results = Path(__file__).resolve().parents[1] / "docs" / "results"
    shutil.copy(results / "lift_frontier" / "frontier.json", tmp_path)
    shutil.copy(results / "pusht_redundancy.json", tmp_path)
    assert report_main(["--redraw", "--out", str(tmp_path)]) == 0
    for stem in ("frontier", "pusht_redundancy"):
        html = (tmp_path / f"{stem}.html").read_text()
        assert '"type":"heatmap"' in html if stem.endswith("redundancy") else '"type":"scatter"' in html
    assert report_main(["--redraw", "--out", str(tmp_path / "none")]) == 2


def test_the_methods_table_gives_a_multi_stage_tasks_p_x_their_own_columns():
    from evo_opt.analysis.methods import methods_markdown

    def row(method, score, values=None):
        return {"method": method, "k": None, "gflops": 1.0, "flops_speedup": 1.0, "mean_score": score, "std_across_groups": 0.0,
                "success_rate": score, "group_mean_scores": [score] * 3, "n_episodes": 150} | ({"values": values} if values else {})

    staged = methods_markdown([row("Full precision", 0.9, {"p1": 0.97, "p2": 0.83}), row("EVO", 0.5, {"p1": 0.6, "p2": 0.4})], "blockpush")
    header, _, full, evo = staged.splitlines()
    assert header.endswith("| success | p1 | p2 |") and full.endswith("| 0.97 | 0.83 |") and evo.endswith("| 0.60 | 0.40 |")
    plain = methods_markdown([row("Full precision", 0.9)], "lift").splitlines()[0]
    assert plain.endswith("| success |")
