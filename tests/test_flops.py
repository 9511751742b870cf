import numpy as np
import pytest
import torch
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.utils.flop_counter import FlopCounterMode

from evo_opt.policy.cache import CachedDenoiser, apply_schedule
from evo_opt.policy.flops import flops_report, reference_flops, schedule_flops, schedule_setup_flops, unit_flops
from evo_opt.policy.diffusion import PolicyConfig
from evo_opt.policy.schedule import Schedule


def counted(fn) -> int:
    # the math backend decomposes attention into matmuls, which FlopCounterMode counts on CPU
    with sdpa_kernel(SDPBackend.MATH), FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


@pytest.mark.parametrize("batch", [1, 3])
def test_analytic_flops_match_flop_counter(tiny_policy, batch):
    obs = {"obs": torch.randn(batch, 2, 18)}
    cfg = tiny_policy.config
    assert counted(lambda: tiny_policy.predict_action(obs)) == reference_flops(cfg, batch)
    for k in (6, 17, 60):
        schedule = Schedule.random(k, np.random.default_rng(k), n_layers=2, n_steps=10)
        assert counted(lambda: CachedDenoiser(tiny_policy, schedule)) == schedule_setup_flops(cfg, schedule)
        apply_schedule(tiny_policy, schedule)
        assert counted(lambda: tiny_policy.predict_action(obs)) == schedule_flops(cfg, schedule, batch)


def test_flops_on_a_ddim_lattice_match_flop_counter(tiny_policy):
    """A DDIM-N policy: uncached it costs N steps of the reference loop; a schedule counts on B x N."""
    from dataclasses import replace

    policy, obs = tiny_policy.with_ddim(4), {"obs": torch.randn(2, 2, 18)}
    assert counted(lambda: policy.predict_action(obs)) == reference_flops(replace(tiny_policy.config, num_inference_steps=4), 2)
    for schedule in (Schedule.full(n_layers=2, n_steps=4), Schedule.random(11, np.random.default_rng(0), n_layers=2, n_steps=4)):
        apply_schedule(policy, schedule)
        assert counted(lambda: policy.predict_action(obs)) == schedule_flops(policy.config, schedule, 2)


@pytest.mark.parametrize("solver", ["dpm++2m", "dpm++3m", "unipc"])
def test_flops_on_a_solver_lattice_match_flop_counter(tiny_policy, solver):
    """A multistep solver in N steps costs N steps of the reference loop (its update is elementwise, not counted);
    a schedule naming it counts on B x N, applied to the policy as loaded."""
    from dataclasses import replace

    policy, obs = tiny_policy.with_solver(solver, 4), {"obs": torch.randn(2, 2, 18)}
    assert counted(lambda: policy.predict_action(obs)) == reference_flops(replace(tiny_policy.config, num_inference_steps=4), 2)
    for k in (24, 11):
        schedule = Schedule.random(k, np.random.default_rng(k), n_layers=2, n_steps=4, solver=solver)
        apply_schedule(tiny_policy, schedule)
        assert counted(lambda: tiny_policy.predict_action(obs)) == schedule_flops(tiny_policy.config, schedule, 2)


def test_branch_kinds_cost_differently():
    u = unit_flops(PolicyConfig(obs_dim=18, action_dim=2))
    assert u.ffn > u.sa > u.ca > 0


def test_paper_size_k192_is_at_least_11x_cheaper():
    cfg = PolicyConfig(obs_dim=18, action_dim=2)
    for schedule in (Schedule.uniform(refreshes_per_unit=8), Schedule.random(192, np.random.default_rng(0))):
        report = flops_report(cfg, schedule)
        assert report["k"] == 192
        assert report["flops_ratio"] >= 11.0, report
    assert 24 < reference_flops(cfg) / 1e9 < 25.5


def test_the_flops_cli_counts_an_image_tasks_paper_size_hybrid_policy_with_its_encoder(capsys):
    import json

    from evo_opt.flops import main
    from evo_opt.policy.flops import encoder_flops
    from evo_opt.sim.tasks.pusht import IMAGE_SHAPES
    from evo_opt.policy.vision import hybrid_fields

    assert main(["--task", "pusht_image", "--schedule", "uniform:8"]) == 0
    report = json.loads(capsys.readouterr().out)
    cfg = PolicyConfig(**hybrid_fields(IMAGE_SHAPES, 0), action_dim=2)
    assert report["gflops_encoder"] == encoder_flops(cfg) / 1e9 > 1.0
    lowdim = flops_report(PolicyConfig(obs_dim=18, action_dim=2), Schedule.uniform(8))
    # the transformer's cost is the low-dim DP-T's but for its condition width; the encoder is paid in both
    assert report["gflops_cached"] - report["gflops_encoder"] == pytest.approx(lowdim["gflops_cached"], rel=0.01)
    assert report["flops_ratio"] < lowdim["flops_ratio"]
    assert main(["--task", "no_such_task"]) == 2
