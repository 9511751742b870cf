"""The latency CLI runs its protocol in fresh processes (here shortened: 1 process, 2 timed calls)."""

import json

from evo_opt.policy.checkpoint import save_policy
from evo_opt.latency import main as latency_main
from evo_opt.policy.schedule import Schedule


def test_latency_of_a_schedule_and_of_ddim(tiny_policy, tmp_path):
    save_policy(tiny_policy, tmp_path / "policy")
    Schedule.uniform(2, 10, 2).save(tmp_path / "s.json")
    common = ["--checkpoint", str(tmp_path / "policy"), "--processes", "1", "--warmup", "1", "--iters", "2", "--threads", "1"]
    assert latency_main(common + ["--schedule", str(tmp_path / "s.json"), "--json", str(tmp_path / "a.json")]) == 0
    a = json.loads((tmp_path / "a.json").read_text())
    assert a["k"] == 12 and len(a["cached"]["per_process_mean_ms"]) == 1 and a["cached"]["mean_ms"] > 0
    assert latency_main(common + ["--ddim-steps", "3", "--json", str(tmp_path / "b.json")]) == 0
    b = json.loads((tmp_path / "b.json").read_text())
    assert b["ddim_steps"] == 3 and b["flops_ratio"] > 3 and b["schedule_signature"] is None
    # a schedule on the DDIM-5 lattice: timed and counted against full precision
    Schedule.uniform(2, 5, 2).save(tmp_path / "lattice.json")
    assert latency_main(common + ["--ddim-steps", "5", "--schedule", str(tmp_path / "lattice.json"), "--json", str(tmp_path / "c.json")]) == 0
    c = json.loads((tmp_path / "c.json").read_text())
    assert c["ddim_steps"] == 5 and c["k"] == 12 and c["gflops_uncached"] == a["gflops_uncached"]
    assert c["flops_ratio"] > a["flops_ratio"]  # the same 2 refreshes per unit, on a lattice half as long
    # the schedule carries its lattice: without --ddim-steps it runs as it is; a solver's lattice likewise
    assert latency_main(common + ["--schedule", str(tmp_path / "lattice.json"), "--json", str(tmp_path / "d.json")]) == 0
    d = json.loads((tmp_path / "d.json").read_text())
    assert d["flops_ratio"] == c["flops_ratio"] and d["lattice"] == "ddim 5 steps"
    assert latency_main(common + ["--schedule", "uniform:2@dpm++2m:5", "--json", str(tmp_path / "e.json")]) == 0
    e = json.loads((tmp_path / "e.json").read_text())
    assert e["flops_ratio"] == c["flops_ratio"] and e["lattice"] == "dpm++2m 5 steps"
    assert latency_main(common + ["--ddim-steps", "4", "--schedule", str(tmp_path / "lattice.json")]) == 2
    # the report's wall-clock table reads both files
    from evo_opt.report import main as report_main

    assert report_main(["--latency", f"uniform M=2={tmp_path / 'a.json'}", "--latency", f"DDIM 3={tmp_path / 'b.json'}",
                        "--skip-methods", "--out", str(tmp_path / "r")]) == 0
    table = (tmp_path / "r" / "latency.md").read_text()
    assert f"| uniform M=2 | {a['gflops_cached']:.3f} |" in table and f"{b['speedup_mean']:.2f}× |" in table
    assert "1 fresh processes" in table


def test_latency_of_a_hybrid_image_policy_times_and_counts_its_encoder_in_both(tmp_path):
    import torch

    from evo_opt.policy.flops import encoder_flops, schedule_flops
    from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig
    from evo_opt.policy.vision import hybrid_fields

    torch.manual_seed(0)
    shapes = {"image": (3, 96, 96), "agent_pos": (2,)}
    config = PolicyConfig(**hybrid_fields(shapes, 0), action_dim=2, n_layer=2, n_emb=32, num_inference_steps=10)
    assert config.crop_shape == (84, 84)  # Diffusion Policy's crop of a 96 x 96 image
    save_policy(DiffusionPolicy.build(config).eval(), tmp_path / "image")
    assert latency_main(["--checkpoint", str(tmp_path / "image"), "--schedule", "uniform:2", "--processes", "1", "--warmup", "0",
                         "--iters", "1", "--threads", "1", "--json", str(tmp_path / "i.json")]) == 0
    result = json.loads((tmp_path / "i.json").read_text())
    encoder = encoder_flops(config) / 1e9
    assert result["gflops_encoder"] == encoder > 1.0  # two 84 x 84 crops through ResNet-18
    assert result["gflops_cached"] == schedule_flops(config, Schedule.uniform(2, 10, 2)) / 1e9 > encoder
    assert latency_main(["--task", "no_such_task"]) == 2
