"""Train a DP-T policy on demonstrations with Diffusion Policy's recipe (on an image task's demos: its hybrid
image DP-T, encoder trained with it).

AdamW (betas 0.9/0.95; weight decay on linear weights only), cosine learning rate with linear
warm-up, EMA weights (power 0.75, max decay 0.9999) used for evaluation and export. Resumable:
the run folder keeps ``state.pt`` (model, EMA, optimizer, LR schedule, step, RNG), a JSONL log
and the exported EMA policy (safetensors + config) after every evaluation.

    python -m evo_opt.train --demos data/pusht_demos.npz --out runs/train/pusht --steps 20000
    # rerun the same command to resume; --export checkpoints/pusht copies the final EMA policy
    python -m evo_opt.train --recipe scratch_cpu --demos data/lift_demos.npz --out runs/train/lift_cpu --steps 8000

A recipe (``--recipe NAME``: ``evo_opt/conf/train/NAME.yaml``) sets the defaults of the options it names,
so the shipped policies' training is one command each; options given on the command line win.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import pickle
import shutil
import time
from pathlib import Path

import numpy as np
import torch
from diffusers.optimization import get_cosine_schedule_with_warmup
from diffusers.training_utils import EMAModel
from tqdm.auto import tqdm

from evo_opt.common.workers import use_threads
from evo_opt.policy.checkpoint import load_policy, save_policy
from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig
from evo_opt.policy.vision import hybrid_fields
from evo_opt.sim.data import EpisodeWindows
from evo_opt.sim.demos import load_many
from evo_opt.sim.evaluate import evaluate
from evo_opt.sim.tasks import get_task

# Sizes for CPU training: the paper's architecture (8 layers x SA/CA/FFN, 100 DDPM steps) at
# quarter width (0.57M parameters), which trains in about an hour on one core (docs/pusht.md).
PRESETS = {
    "paper": dict(n_layer=8, n_head=4, n_emb=256),
    "cpu": dict(n_layer=8, n_head=4, n_emb=64),
    "cpu-wide": dict(n_layer=8, n_head=4, n_emb=128),
    "tiny": dict(n_layer=2, n_head=2, n_emb=32),
}


ENCODER_WEIGHT_DECAY = 1e-6  # Diffusion Policy's obs_encoder_weight_decay
def optim_groups(model: torch.nn.Module, weight_decay: float) -> list[dict]:
    """Diffusion Policy's split: decay linear/attention weights; not biases, norms, embeddings."""
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        if not p.numel():
            continue
        wants_decay = name.endswith("weight") and p.ndim == 2 and "norm" not in name and "ln_f" not in name
        (decay if wants_decay else no_decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]


def train(args) -> Path:
    use_threads(args.threads)
    device = torch.device(args.device)  # checked by parse_args (evo_opt.common.arguments.device)
    cuda = device.type == "cuda"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    demos = load_many(args.demos)
    task = args.task or demos["meta"].get("task")
    shapes = get_task(task).obs_shapes if task else None  # an image task: the hybrid policy
    config = PolicyConfig(**hybrid_fields(shapes, demos["obs"].shape[1], args.crop), action_dim=demos["action"].shape[1],
                          p_drop_attn=args.p_drop_attn, n_action_steps=args.n_action_steps, **PRESETS[args.preset])
    config = config.with_prediction_type(args.prediction_type)

    torch.manual_seed(args.seed)
    if args.init_from:
        # fine-tuning: the weights and the normalizers of a trained policy (the normalizers are
        # kept, since the weights were learned in their coordinates)
        trained = load_policy(args.init_from)
        if (trained.config.obs_dim, trained.config.action_dim) != (config.obs_dim, config.action_dim):
            raise ValueError(f"--init-from {args.init_from}: its obs/action dims do not match the demos")
        config = dataclasses.replace(trained.config, p_drop_attn=args.p_drop_attn).with_prediction_type(args.prediction_type)
        policy = DiffusionPolicy.build(config)
        policy.load_state_dict(trained.state_dict())
    else:
        policy = DiffusionPolicy.build(config).fit_normalizers(torch.from_numpy(demos["obs"]), torch.from_numpy(demos["action"]))
    windows = EpisodeWindows(demos, config.horizon, config.n_obs_steps - 1, config.n_action_steps - 1)
    policy.to(device)
    # fused AdamW and foreach EMA updates cut kernel launches on a GPU; the CPU keeps the plain loops
    groups = optim_groups(policy.model, args.weight_decay)
    if config.obs_shapes:  # Diffusion Policy's hybrid policy: its encoder's own, small weight decay
        groups.append({"params": list(policy.obs_encoder.parameters()), "weight_decay": ENCODER_WEIGHT_DECAY})
    optimizer = torch.optim.AdamW(groups, lr=args.lr, betas=(0.9, 0.95), fused=cuda or None)
    lr_schedule = get_cosine_schedule_with_warmup(optimizer, args.warmup, args.steps)
    ema = EMAModel(policy.trained_parameters(), decay=0.9999, use_ema_warmup=True, inv_gamma=1.0, power=0.75, foreach=cuda)
    rng = np.random.default_rng(args.seed)
    step = 0
    state_path = out / "state.pt"
    if state_path.exists():
        try:
            state = torch.load(state_path, map_location="cpu", weights_only=True)
        except (RuntimeError, EOFError, pickle.UnpicklingError) as exc:  # e.g. a copy cut short
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ValueError(f"{state_path}: unreadable training state ({reason}); move it away to start over") from None
        policy.load_state_dict(state["policy"])
        optimizer.load_state_dict(state["optimizer"])
        lr_schedule.load_state_dict(state["lr_schedule"])
        ema.load_state_dict(state["ema"])
        ema.to(device)
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        if cuda and "cuda_rng" in state:
            torch.cuda.set_rng_state(state["cuda_rng"])
        step = state["step"]
        print(f"resumed {out} at step {step}/{args.steps}", flush=True)
    meta = {"task": task, "demos": args.demos, "preset": args.preset, "train_args": vars(args)}

    def checkpoint(eval_result=None):
        state = {"policy": policy.state_dict(), "optimizer": optimizer.state_dict(), "lr_schedule": lr_schedule.state_dict(),
                 "ema": ema.state_dict(), "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "step": step}
        if cuda:
            state["cuda_rng"] = torch.cuda.get_rng_state()
        torch.save(state, out / "state.pt.tmp")
        (out / "state.pt.tmp").replace(state_path)  # atomic: a kill never leaves a half-written state
        ema_policy = copy.deepcopy(policy)
        ema.copy_to(ema_policy.trained_parameters())
        ema_policy = ema_policy.cpu().eval()  # exported and evaluated on the CPU
        if cuda:  # diffusers' add_noise moved the scheduler's tables to the GPU
            ema_policy.noise_scheduler = type(policy.noise_scheduler).from_config(policy.noise_scheduler.config)
        save_policy(ema_policy, out / "ema", metadata=meta | {"step": step, "eval": eval_result})
        return ema_policy

    log = open(out / "log.jsonl", "a")
    policy.train()
    bar = tqdm(total=args.steps, initial=step, desc="train", dynamic_ncols=True)
    losses, tick = [], time.perf_counter()
    while step < args.steps:
        obs, action = windows.batch(rng.integers(0, len(windows), size=args.batch_size))
        loss = policy.compute_loss(obs.to(device, non_blocking=True), action.to(device, non_blocking=True))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        lr_schedule.step()
        ema.step(policy.trained_parameters())
        step += 1
        losses.append(loss.item())
        bar.update(1)
        if step % args.log_every == 0 or step == args.steps:
            record = {"step": step, "loss": float(np.mean(losses)), "lr": lr_schedule.get_last_lr()[0],
                      "s_per_step": (time.perf_counter() - tick) / len(losses)}
            bar.set_postfix(loss=f"{record['loss']:.4f}")
            log.write(json.dumps(record) + "\n")
            log.flush()
            losses, tick = [], time.perf_counter()
        if step % args.eval_every == 0 or step == args.steps:
            eval_result = None
            ema_policy = checkpoint()
            if args.eval_episodes and task:
                res = evaluate(ema_policy, task, n_episodes=args.eval_episodes, progress=False)
                eval_result = {k: res[k] for k in ("mean_score", "success_rate", "wall_time_s")}
                log.write(json.dumps({"step": step, "eval": eval_result}) + "\n")
                log.flush()
                bar.write(f"step {step}: EMA policy mean score {eval_result['mean_score']:.3f}, "
                          f"success {eval_result['success_rate']:.2f} ({args.eval_episodes} episodes)")
                checkpoint(eval_result)
            tick = time.perf_counter()
    bar.close()
    if args.export:
        shutil.copytree(out / "ema", args.export, dirs_exist_ok=True)
    return out / "ema"


RECIPES = Path(__file__).parents[1] / "conf" / "train"


def budget_steps(probe_log: str | Path, seconds: float, min_steps: int) -> int:
    """Training steps that take ``seconds`` at the step time of a probe run's last log line: a multiple of 500,
    at least ``min_steps``."""
    s_per_step = json.loads(Path(probe_log).read_text().splitlines()[-1])["s_per_step"]
    return max(min_steps, int(seconds / s_per_step) // 500 * 500)
