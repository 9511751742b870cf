"""Bad input gets a one-line error naming the problem, a non-zero exit, and changes nothing.

Each case runs a real CLI in a subprocess. docs/bad_input.md lists them, written by

    python -m pytest tests/test_bad_input.py --bad-input-table docs/bad_input.md
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import torch

from evo_opt.policy.checkpoint import save_policy
from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig
from evo_opt.policy.schedule import Schedule

ROOT = Path(__file__).resolve().parents[1]  # commands run from the project root, as in the docs
# small filesystems the cases write to (tmpfs, mounted by the `filesystems` fixture where this machine allows it):
# "ro" read-only, "full" with no space left; a case that needs one is skipped where it could not be mounted
MOUNTS: dict[str, Path] = {}


@pytest.fixture(scope="module")
def filesystems(tmp_path_factory):
    root = tmp_path_factory.mktemp("mounts")
    for name, options in (("ro", "ro,size=64k"), ("full", "size=64k")):
        (root / name).mkdir()
        if subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(root / name)], capture_output=True).returncode == 0:
            MOUNTS[name] = root / name
    if "full" in MOUNTS:
        subprocess.run(["dd", "if=/dev/zero", f"of={MOUNTS['full'] / 'fill'}", "bs=4k", "count=64"], capture_output=True)
    yield MOUNTS
    for path in list(MOUNTS.values()):
        subprocess.run(["umount", str(path)], capture_output=True)
    MOUNTS.clear()


def on(mount: str, name: str) -> str:
    """``name`` on the small filesystem ``mount`` (the case is skipped where it is not mounted)."""
    if mount not in MOUNTS:
        pytest.skip(f"no {mount} tmpfs here (mount needs root)")
    return str(MOUNTS[mount] / name)


def schedule_json(root: Path, name: str, edit) -> None:
    """A schedule file written by hand: the good one's fields edited by ``edit(fields)`` (its signature dropped)."""
    data = Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=2).to_dict()
    data.pop("signature")
    edit(data)
    (root / name).write_text(json.dumps(data))


def policy_config(root: Path, name: str, **policy) -> None:
    """A copy of the workspace's policy whose config.json says ``policy``."""
    shutil.copytree(root / "ckpt", root / name)
    cfg = json.loads((root / name / "config.json").read_text())
    cfg["policy"].update(policy)
    (root / name / "config.json").write_text(json.dumps(cfg))


@pytest.fixture(scope="module")
def workspace(tmp_path_factory, filesystems):
    root = tmp_path_factory.mktemp("bad")
    torch.manual_seed(0)
    policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2, n_layer=2, n_emb=32, num_inference_steps=10))
    save_policy(policy.eval(), root / "ckpt", metadata={"task": "pusht"})
    save_policy(policy.eval(), root / "mismatch", metadata={"task": "pusht"})
    cfg = json.loads((root / "mismatch" / "config.json").read_text())
    cfg["policy"]["n_emb"] = 64
    (root / "mismatch" / "config.json").write_text(json.dumps(cfg))
    good = Schedule.uniform(n_layers=2, n_steps=10, refreshes_per_unit=2)
    good.save(root / "good.json")
    text = (root / "good.json").read_text()
    (root / "truncated.json").write_text(text[: len(text) // 2])
    (root / "malformed.json").write_text("{'units': nope}")
    data = good.to_dict()
    data["units"]["layers.0.SA"].append(10)
    data.pop("signature")
    (root / "step_range.json").write_text(json.dumps(data))
    data = good.to_dict()
    data["units"]["layers.0.SA"] = [0, 5, 5]
    data.pop("signature")
    (root / "duplicate.json").write_text(json.dumps(data))
    data = good.to_dict()
    data["units"]["layers.1.FFN"] = [3]
    data.pop("signature")
    (root / "no_step0.json").write_text(json.dumps(data))
    data = good.to_dict()
    data["units"]["layers.0.SA"].append(7)
    data["k"] += 1
    (root / "edited.json").write_text(json.dumps(data))
    (root / "unit.txt").write_text("layers.0.MLP: 0, 3\n")
    (root / "latin1.txt").write_bytes("layers.0.SA: 0, 3  # r\xe9sum\xe9\n".encode("latin-1"))
    (root / "empty.txt").write_text("# nothing but a comment\n\n")
    (root / "wrong_k.json").write_text(json.dumps(good.to_dict() | {"k": 99}))
    Schedule.uniform(n_layers=8, n_steps=100).save(root / "paper_lattice.json")
    Schedule.uniform(n_layers=2, n_steps=20).save(root / "long_lattice.json")
    torch.save({"cfg": {}, "state_dicts": {}}, root / "dp.ckpt")
    (root / "runs").mkdir()
    schedule_json(root, "no_layers.json", lambda d: d.pop("n_layers"))
    schedule_json(root, "units_list.json", lambda d: d.update(units=list(d["units"].values())))
    schedule_json(root, "steps_number.json", lambda d: d["units"].update({"layers.0.SA": 0}))
    schedule_json(root, "fractional_step.json", lambda d: d["units"].update({"layers.0.SA": [0, 7.9]}))
    schedule_json(root, "huge_lattice.json", lambda d: d.update(n_steps=10 ** 9))
    (root / "pairs.json").write_text(json.dumps({"selected_block_timestep_pairs": [[0], [1, 0]]}))
    Schedule.uniform(n_layers=2, n_steps=20, refreshes_per_unit=2).save(root / "same_k_other_lattice.json")
    policy_config(root, "zero_steps", num_inference_steps=0)
    policy_config(root, "untrained_steps", num_inference_steps=1000)
    rng = np.random.default_rng(0)  # a demonstration file, and a training run whose state file was cut short
    np.savez(root / "demos.npz", obs=rng.uniform(0, 512, (60, 18)).astype(np.float32),
             action=rng.uniform(0, 512, (60, 2)).astype(np.float32), episode_ends=np.array([30, 60]), seeds=np.arange(2),
             meta=json.dumps({"task": "pusht"}))
    (root / "trainrun").mkdir()
    torch.save({"step": 3, "policy": policy.state_dict()}, root / "trainrun" / "state.pt")
    state = (root / "trainrun" / "state.pt").read_bytes()
    (root / "trainrun" / "state.pt").write_bytes(state[: len(state) // 2])
    return root


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()}


def evaluate_cli(ws, schedule=None, checkpoint="ckpt", *extra):
    args = ["-m", "evo_opt.evaluate", "--checkpoint", str(ws / checkpoint), "--episodes", "1", "--groups", "1", *extra]
    return args + (["--schedule", str(ws / schedule) if schedule.endswith((".json", ".txt")) else schedule] if schedule else [])


def run_cli(ws, *overrides, acceptance="paper"):
    return ["-m", "evo_opt.run", "study=pusht_m8", f"runs_dir={ws / 'runs'}", f"study.checkpoint={ws / 'ckpt'}",
            f"acceptance={acceptance}", *overrides]


CASES = [
    ("malformed schedule JSON", lambda ws: evaluate_cli(ws, "malformed.json"), "malformed JSON"),
    ("truncated schedule file", lambda ws: evaluate_cli(ws, "truncated.json"), "malformed JSON"),
    ("K outside its valid range", lambda ws: evaluate_cli(ws, "random:3"), "K=3 outside its valid range [6, 60]"),
    ("evaluate episodes longer than the task's", lambda ws: evaluate_cli(ws, None, "ckpt", "--max-episode-steps", "400"),
     "max_episode_steps=400: expected null or 1 to pusht's 300 steps"),
    ("steps that are not integers", lambda ws: evaluate_cli(ws, "steps:0,a"), "steps:0,a: expected comma-separated step indices"),
    ("steps beyond the last step", lambda ws: evaluate_cli(ws, "steps:0,10"), "step 10 of unit layers.0.SA out of range [0, 10)"),
    ("schedule K differs from its 'k' field", lambda ws: evaluate_cli(ws, "wrong_k.json"), "expected K=99"),
    ("unknown unit name", lambda ws: evaluate_cli(ws, "unit.txt"), "unknown unit name 'layers.0.MLP'"),
    ("step out of range", lambda ws: evaluate_cli(ws, "step_range.json"), "step 10 of unit layers.0.SA out of range [0, 10)"),
    ("duplicate position", lambda ws: evaluate_cli(ws, "duplicate.json"), "duplicate position layers.0.SA step 5"),
    ("unit without step 0", lambda ws: evaluate_cli(ws, "no_step0.json"), "step 0 missing for 1 unit(s), e.g. layers.1.FFN"),
    ("edited schedule (signature mismatch)", lambda ws: evaluate_cli(ws, "edited.json"), "signature does not match"),
    ("schedule for another lattice", lambda ws: evaluate_cli(ws, "paper_lattice.json"), "does not match the policy (2 layers)"),
    ("schedule with more steps than the policy, no solver", lambda ws: evaluate_cli(ws, "long_lattice.json"),
     "2 layers x 20 steps names no solver and has more steps than the policy samples (10)"),
    ("unknown solver of a generated schedule", lambda ws: evaluate_cli(ws, "uniform:2@euler:4"),
     "@euler:4: expected @<solver>:<steps> with a solver of ddpm, ddim, dpm++2m, dpm++3m, unipc"),
    ("missing schedule file", lambda ws: evaluate_cli(ws, "absent.json"), "cannot read schedule"),
    ("schedule file not UTF-8", lambda ws: evaluate_cli(ws, "latin1.txt"), "latin1.txt: not UTF-8 text"),
    ("schedule table with no line", lambda ws: evaluate_cli(ws, "empty.txt"), "empty.txt: no schedule in it"),
    ("checkpoint not matching its config", lambda ws: evaluate_cli(ws, None, "mismatch"), "does not match its config"),
    ("missing checkpoint", lambda ws: evaluate_cli(ws, None, "nowhere"), "no config.json"),
    ("untrusted pickle checkpoint", lambda ws: evaluate_cli(ws, None, "dp.ckpt"), "pass trust_pickle=True (CLI: --trust-pickle)"),
    ("pickle that is not a DP workspace", lambda ws: evaluate_cli(ws, None, "dp.ckpt", "--trust-pickle"), "not a Diffusion Policy workspace checkpoint"),
    ("policy of another observation than the task's", lambda ws: evaluate_cli(ws, None, "ckpt", "--task", "pusht_keypoints"),
     "the policy observes 18 numbers and acts with 2; task 'pusht_keypoints' observes 20 numbers and acts with 2 (task pusht fits it)"),
    ("search of a task the policy does not fit", lambda ws: run_cli(ws, "study.task=pusht_keypoints"),
     "the policy observes 18 numbers and acts with 2; task 'pusht_keypoints' observes 20"),
    ("unknown study preset", lambda ws: run_cli(ws, "study=pusht_m99"), "unknown study 'pusht_m99'; choose one of"),
    ("unknown sampler", lambda ws: run_cli(ws, "sampler=cmaes"), "unknown sampler 'cmaes'; choose one of"),
    ("unknown acceptance", lambda ws: run_cli(ws, acceptance="nosuch"), "unknown acceptance 'nosuch'; choose one of: paired, paper"),
    ("paired margin of 100%", lambda ws: run_cli(ws, "acceptance.margin=1.0", acceptance="paired"),
     "acceptance.margin=1.0: expected a number in [0, 1)"),
    ("paired confidence of 1", lambda ws: run_cli(ws, "acceptance.confidence=1", acceptance="paired"),
     "acceptance.confidence=1: expected a number in (0, 1)"),
    ("paired certificate cap 0", lambda ws: run_cli(ws, "acceptance.cap=0", acceptance="paired"),
     "acceptance.cap=0: expected a positive integer"),
    ("paired acceptance with batch noise", lambda ws: run_cli(ws, "study.protocol.noise=batch", acceptance="paired"),
     "acceptance=paired needs study.protocol.noise=episode"),
    ("unknown noise kind", lambda ws: run_cli(ws, "study.protocol.noise=shared"), "study.protocol.noise='shared': expected batch or episode"),
    ("certify a schedule without a checkpoint", lambda ws: ["-m", "evo_opt.certify", "--schedule", "uniform:2"],
     "--schedule needs --checkpoint"),
    ("certify a missing frontier file", lambda ws: ["-m", "evo_opt.certify", "--frontier", str(ws / "absent.json")],
     "absent.json"),
    ("certify a margin of 100%", lambda ws: ["-m", "evo_opt.certify", "--checkpoint", str(ws / "ckpt"), "--schedule", "uniform:2",
                                             "--margin", "1"], "acceptance.margin=1.0: expected a number in [0, 1)"),
    ("unreachable storage URL", lambda ws: run_cli(ws, "storage=postgresql://postgres@127.0.0.1:1/test"), "cannot open storage 'postgresql://postgres@127.0.0.1:1/test': connection failed"),
    ("unknown storage scheme", lambda ws: run_cli(ws, "storage=nosuchdb://x"), "cannot open storage 'nosuchdb://x'"),
    ("gRPC proxy URL without a port", lambda ws: run_cli(ws, "storage=grpc://localhost"),
     "cannot open storage 'grpc://localhost': expected grpc://<host>:<port>"),
    ("refreshes per unit out of range", lambda ws: run_cli(ws, "study.refreshes_per_unit=11"), "study.refreshes_per_unit=11 is outside its valid range [1, 10]"),
    ("seed schedule with another K", lambda ws: run_cli(ws, "study.seed_schedules=[uniform:3]"), "seed schedule 'uniform:3' has K=18, the study has K=48"),
    ("run checkpoint missing", lambda ws: run_cli(ws, f"study.checkpoint={ws / 'nowhere'}"), "no config.json"),
    ("full-precision result of another policy", lambda ws: run_cli(ws, "full_result=docs/results/pusht_full.json"),
     "docs/results/pusht_full.json is not a full-precision evaluation of"),
    ("dagger checkpoint missing", lambda ws: ["-m", "evo_opt.dagger", "--checkpoint", str(ws / "nowhere"), "--out", str(ws / "d.npz")],
     "no config.json"),
    ("dagger with another task than the policy's", lambda ws: ["-m", "evo_opt.dagger", "--checkpoint", "checkpoints/lift", "--task", "square",
                                                               "--out", str(ws / "d.npz")],
     "checkpoints/lift is a lift policy, not a square one"),
    ("missing full-precision result", lambda ws: run_cli(ws, f"full_result={ws / 'absent.json'}"), "cannot read it (No such file or directory)"),
    # counts, sizes, thread settings and output files: refused before any work (shared by every CLI: evo_opt/common/arguments.py)
    ("no episodes", lambda ws: evaluate_cli(ws, None, "ckpt", "--episodes", "0"), "argument --episodes: expected a positive integer, got 0"),
    ("negative env workers", lambda ws: evaluate_cli(ws, None, "ckpt", "--workers", "-1"), "argument --workers: expected an integer >= 0, got -1"),
    ("zero batch size", lambda ws: evaluate_cli(ws, None, "ckpt", "--batch-size", "0"), "argument --batch-size: expected a positive integer, got 0"),
    ("zero threads", lambda ws: evaluate_cli(ws, None, "ckpt", "--threads", "0"), "argument --threads: expected a positive integer, got 0"),
    ("output folder missing", lambda ws: evaluate_cli(ws, None, "ckpt", "--out", "/nonexistent/dir/r.json"),
     "argument --out: folder /nonexistent/dir does not exist"),
    ("output path is a folder", lambda ws: evaluate_cli(ws, None, "ckpt", "--out", str(ws / "runs")), "is a folder, not a file"),
    ("checkpoint file of a policy folder", lambda ws: evaluate_cli(ws, None, "ckpt/model.safetensors"), "is a file of a policy folder; pass the folder"),
    ("flops checkpoint that is a file", lambda ws: ["-m", "evo_opt.flops", "--checkpoint", str(ws / "good.json")], "is a file, not a policy folder"),
    ("flops schedule for another lattice", lambda ws: ["-m", "evo_opt.flops", "--checkpoint", str(ws / "ckpt"), "--schedule", str(ws / "paper_lattice.json")],
     "does not match the policy (2 layers)"),
    ("flops batch of zero", lambda ws: ["-m", "evo_opt.flops", "--batch", "0"], "argument --batch: expected a positive integer, got 0"),
    ("latency iterations not a number", lambda ws: ["-m", "evo_opt.latency", "--iters", "x"], "argument --iters: expected a positive integer, got 'x'"),
    ("latency JSON in a missing folder", lambda ws: ["-m", "evo_opt.latency", "--json", str(ws / "no" / "l.json")], "argument --json: folder"),
    ("redundancy output in a missing folder", lambda ws: ["-m", "evo_opt.redundancy", "--checkpoint", str(ws / "ckpt"), "--out", str(ws / "no" / "p.json")],
     "argument --out: folder"),
    ("report output folder that is a file", lambda ws: ["-m", "evo_opt.report", "--skip-methods", "--out", str(ws / "good.json")],
     "argument --out: "),
    ("report with no episodes", lambda ws: ["-m", "evo_opt.report", "--episodes", "0", "--out", str(ws / "r")], "argument --episodes: expected a positive integer"),
    ("train with zero steps", lambda ws: ["-m", "evo_opt.train", "--steps", "0"], "argument --steps: expected a positive integer, got 0"),
    ("demos with negative workers", lambda ws: ["-m", "evo_opt.demos", "--workers", "-2"], "argument --workers: expected an integer >= 0, got -2"),
    ("redundancy with zero queries", lambda ws: ["-m", "evo_opt.redundancy", "--checkpoint", str(ws / "ckpt"), "--max-queries", "0", "--out", str(ws / "p.json")],
     "argument --max-queries: expected a positive integer, got 0"),
    ("dagger threads not a number", lambda ws: ["-m", "evo_opt.dagger", "--threads", "many"], "argument --threads: expected a positive integer, got 'many'"),
    ("run cap not a number", lambda ws: run_cli(ws, "study.max_evaluations=abc"), "study.max_evaluations='abc': expected a positive integer or null"),
    ("run negative cap", lambda ws: run_cli(ws, "study.max_evaluations=-5"), "study.max_evaluations=-5: expected a positive integer or null"),
    ("run no quick episodes", lambda ws: run_cli(ws, "study.protocol.quick_episodes=0"), "study.protocol.quick_episodes=0: expected a positive integer"),
    ("run episodes longer than the task's", lambda ws: run_cli(ws, "+study.protocol.max_episode_steps=301"),
     "study.protocol.max_episode_steps=301: expected null or 1 to pusht's 300 steps"),
    ("run an unknown task", lambda ws: run_cli(ws, "study.task=nosuch"), "error: unknown task 'nosuch'; known: blockpush, can,"),
    ("run threads not a number", lambda ws: run_cli(ws, "threads=abc"), "threads='abc': expected a positive integer or auto"),
    ("frontier negative cap", lambda ws: ["-m", "evo_opt.frontier", "study=pusht_m8", f"runs_dir={ws / 'runs'}", "study.max_evaluations=-1"],
     "study.max_evaluations=-1: expected a positive integer or null"),
    # schedule files: one schema (fields, types, integer steps, lattice bounds) before any use
    ("schedule JSON without n_layers", lambda ws: evaluate_cli(ws, "no_layers.json"), "no_layers.json: schedule JSON has no 'n_layers'"),
    ("schedule units as a list", lambda ws: ["-m", "evo_opt.score_table", "--checkpoint", str(ws / "ckpt"), "--schedule",
                                             str(ws / "units_list.json"), "--episodes", "1"],
     "units_list.json: 'units': expected an object of unit name -> list of steps, got list"),
    ("a unit's steps as a number", lambda ws: evaluate_cli(ws, "steps_number.json"), "unit layers.0.SA: expected a list of steps, got 0"),
    ("fractional schedule step", lambda ws: evaluate_cli(ws, "fractional_step.json"), "unit layers.0.SA step: expected an integer, got 7.9"),
    ("schedule lattice of a billion steps", lambda ws: evaluate_cli(ws, "huge_lattice.json"), "n_steps=1000000000: expected 1 to 10000"),
    ("reference pairs that are not pairs", lambda ws: evaluate_cli(ws, "pairs.json"),
     "selected_block_timestep_pairs: expected a list of [block, step] pairs"),
    ("fractional step in a flops schedule", lambda ws: ["-m", "evo_opt.flops", "--checkpoint", str(ws / "ckpt"), "--schedule",
                                                        str(ws / "fractional_step.json")], "expected an integer, got 7.9"),
    # policy configs and devices
    ("policy config with no inference steps", lambda ws: evaluate_cli(ws, None, "zero_steps"),
     "invalid policy config (num_inference_steps=0: expected a positive integer)"),
    ("policy config sampling more steps than it was trained on", lambda ws: evaluate_cli(ws, None, "untrained_steps"),
     "num_inference_steps=1000: above the 100 steps it was trained on"),
    ("latency on a CUDA device not here", lambda ws: ["-m", "evo_opt.latency", "--device", "cuda:99"],
     "argument --device: cuda:99: no such CUDA device here"),
    ("latency on a device torch does not know", lambda ws: ["-m", "evo_opt.latency", "--device", "tpu-ish"],
     "argument --device: expected a torch device such as cpu or cuda, got 'tpu-ish'"),
    ("latency DDIM steps above the policy's", lambda ws: ["-m", "evo_opt.latency", "--checkpoint", str(ws / "ckpt"), "--ddim-steps", "50"],
     "--ddim-steps 50: expected 0 to the policy's 10 steps"),
    ("train on a device torch does not know", lambda ws: ["-m", "evo_opt.train", "--demos", str(ws / "demos.npz"), "--out",
                                                           str(ws / "newrun"), "--device", "gpu0"],
     "argument --device: expected a torch device such as cpu or cuda, got 'gpu0'"),
    ("train resumed from a truncated state file", lambda ws: ["-m", "evo_opt.train", "--demos", str(ws / "demos.npz"), "--out",
                                                               str(ws / "trainrun"), "--preset", "tiny", "--steps", "5"],
     "trainrun/state.pt: unreadable training state ("),
    ("redundancy of an unknown task", lambda ws: ["-m", "evo_opt.redundancy", "--checkpoint", str(ws / "ckpt"), "--task", "nosuch",
                                                   "--out", str(ws / "p.json")], "unknown task 'nosuch'; known: blockpush, can,"),
    ("redundancy of a task the policy does not fit", lambda ws: ["-m", "evo_opt.redundancy", "--checkpoint", str(ws / "ckpt"),
                                                                  "--task", "lift", "--out", str(ws / "p.json")],
     "the policy observes 18 numbers and acts with 2; task 'lift'"),
    # run and frontier options refused before q_base, the prior or study.db are written
    ("run zero parallel jobs", lambda ws: run_cli(ws, "n_jobs=0"), "n_jobs=0: expected a positive integer or -1"),
    ("run negative seed", lambda ws: run_cli(ws, "seed=-1"), "seed=-1: expected an integer >= 0"),
    ("run GA population of zero", lambda ws: run_cli(ws, "sampler.population_size=0"),
     "sampler=evo: population_size=0, n_elites=10, tournament_size=3: need 1 <= n_elites <= population_size"),
    ("run prior of zero episodes", lambda ws: run_cli(ws, "study.prior.episodes=0"), "study.prior.episodes=0: expected a positive integer"),
    ("run unknown prior metric", lambda ws: run_cli(ws, "study.prior.metric=nosuch"),
     "study.prior.metric='nosuch': expected one of cosine, mse, l1, wasserstein"),
    ("run NaN acceptance margin", lambda ws: run_cli(ws, "study.delta_acc=nan"), "study.delta_acc=nan: expected a finite number"),
    ("run a million quick episodes", lambda ws: run_cli(ws, "study.protocol.quick_episodes=1000000"),
     "study.protocol.quick_episodes=1000000: expected a positive integer up to 100000"),
    ("seed schedule of another lattice with the same K", lambda ws: run_cli(ws, "study.refreshes_per_unit=2",
                                                                             f"study.seed_schedules=[{ws / 'same_k_other_lattice.json'}]"),
     "is on the lattice 2 layers x 20 steps, the search on 2 layers x 10 steps"),
    ("run in a read-only folder", lambda ws: run_cli(ws, f"runs_dir={on('ro', 'runs')}"), "cannot be written (read-only filesystem)"),
    ("frontier DDIM steps above the policy's", lambda ws: ["-m", "evo_opt.frontier", "study=pusht_m8", f"runs_dir={ws / 'runs'}",
                                                           f"study.checkpoint={ws / 'ckpt'}", "frontier.methods=[ddim]",
                                                           "frontier.ddim_steps=[20,8]"],
     "frontier.ddim_steps=[20, 8]: above the policy's 10 steps"),
    ("frontier DDIM lattice above the policy's steps", lambda ws: ["-m", "evo_opt.frontier", "study=pusht_m8", f"runs_dir={ws / 'runs'}",
                                                                   f"study.checkpoint={ws / 'ckpt'}", "frontier.methods=[evo_ddim]",
                                                                   "frontier.lattice_steps=16"],
     "frontier.lattice_steps=16: above the policy's 10 steps"),
    ("frontier rung above the policy's steps", lambda ws: ["-m", "evo_opt.frontier", "study=pusht_m8", f"runs_dir={ws / 'runs'}",
                                                           f"study.checkpoint={ws / 'ckpt'}", "frontier.methods=[evo]", "frontier.rungs=[12,4]"],
     "frontier.rungs=[12, 4]: above the policy's 10 steps"),
    ("frontier lattice choice's steps above the policy's", lambda ws: ["-m", "evo_opt.frontier", "study=pusht_m8", f"runs_dir={ws / 'runs'}",
                                                                      f"study.checkpoint={ws / 'ckpt'}", "frontier.methods=[evo_auto]"],
     "frontier.auto.steps=[16, 8, 4]: above the policy's 10 steps"),
    ("frontier in a read-only folder", lambda ws: ["-m", "evo_opt.frontier", "study=pusht_m8", f"runs_dir={on('ro', 'runs')}",
                                                   f"study.checkpoint={ws / 'ckpt'}"], "cannot be written (read-only filesystem)"),
    # sizes and output places
    ("evaluate a hundred million episodes", lambda ws: evaluate_cli(ws, None, "ckpt", "--episodes", "100000000"),
     "argument --episodes: expected at most 100000 episodes, got 100000000"),
    ("evaluate zero seed groups", lambda ws: evaluate_cli(ws, None, "ckpt", "--groups", "0"), "argument --groups: expected a positive integer, got 0"),
    ("demos of a million episodes", lambda ws: ["-m", "evo_opt.demos", "--episodes", "1000000", "--out", str(ws / "d.npz")],
     "argument --episodes: expected at most 100000 episodes"),
    ("evaluate output onto a device file", lambda ws: evaluate_cli(ws, None, "ckpt", "--out", "/dev/full"),
     "argument --out: /dev/full is not a regular file"),
    ("demos into a read-only folder", lambda ws: ["-m", "evo_opt.demos", "--episodes", "1", "--out", on("ro", "d.npz")],
     "argument --out: "),
    ("dagger into a read-only folder", lambda ws: ["-m", "evo_opt.dagger", "--episodes", "1", "--out", on("ro", "d.npz")],
     "argument --out: "),
    ("demos into a folder below a file", lambda ws: ["-m", "evo_opt.demos", "--episodes", "1", "--out", str(ws / "good.json" / "d.npz")],
     "good.json is a file, not a folder"),
    ("evaluate GIF into a read-only folder", lambda ws: evaluate_cli(ws, None, "ckpt", "--gif", on("ro", "e.gif")),
     "argument --gif: "),
]

# a finished result the target cannot take (a full disk): kept in the temporary folder, said in one warning line
KEPT = [
    ("demos onto a full disk", lambda ws: ["-m", "evo_opt.demos", "--episodes", "1", "--out", on("full", "d.npz")], "d.npz"),
    ("evaluate GIF onto a full disk", lambda ws: evaluate_cli(ws, None, "ckpt", "--max-episode-steps", "10", "--gif", on("full", "e.gif")),
     "e.gif"),
    ("evaluate result onto a full disk", lambda ws: evaluate_cli(ws, None, "ckpt", "--max-episode-steps", "10", "--out",
                                                                on("full", "r.json")), "r.json"),
]


def run_case(workspace: Path, folder: Path, argv):
    """Run one case in its own copy of the workspace: (the finished process, the files it changed there)."""
    shutil.copytree(workspace, folder)
    before = snapshot(folder)
    proc = subprocess.run([sys.executable, *argv(folder)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    after = snapshot(folder)
    return proc, sorted(f for f in before.keys() | after.keys() if before.get(f) != after.get(f))


@pytest.fixture(scope="module")
def outcomes(request, workspace, tmp_path_factory):
    """The selected cases, started at once (each is mostly interpreter start-up): name -> future of run_case."""
    selected = {item.callspec.params["name"] for item in request.session.items
                if getattr(item, "originalname", None) in ("test_bad_input_one_line_error", "test_a_result_the_target_cannot_take_is_kept")}
    root = tmp_path_factory.mktemp("cases")
    with ThreadPoolExecutor(max_workers=2 * (os.cpu_count() or 1)) as pool:
        futures = {name: pool.submit(run_case, workspace, root / f"case{i}", argv)
                   for i, (name, argv, _) in enumerate(CASES + KEPT) if name in selected}
        yield futures
    table = request.config.getoption("--bad-input-table")
    if table:  # (a case skipped here, e.g. without its tmpfs, is left out)
        Path(table).write_text(bad_input_table({name: (root / f"case{i}", futures[name].result()[0])
                                                for i, (name, _, _) in enumerate(CASES + KEPT)
                                                if name in futures and futures[name].exception() is None}))


def bad_input_table(runs: dict) -> str:
    """docs/bad_input.md: per case, the command (work folder as <ws>), exit code and message."""
    lines = ["# Bad input and the error it gets", "",
             "Each row is a case of `tests/test_bad_input.py` (the test checks the exit code, that stderr is",
             "exactly one line, and that no file in the work folder changed). A finished result its target cannot",
             "take (a full disk) is kept in the temporary folder instead, exit 0, with one warning line (the last rows).",
             "The read-only and full folders are 64 KiB tmpfs mounts (`<ro>`, `<full>`). Regenerate with",
             "`python -m pytest tests/test_bad_input.py --bad-input-table docs/bad_input.md`.", "",
             "| bad input | command | exit | message |", "|---|---|---|---|"]
    for name, (folder, proc) in runs.items():
        message = _placeholders(proc.stderr.strip().splitlines()[-1], folder).replace("|", "\\|")
        command = _placeholders("python " + " ".join(map(str, proc.args[1:])), folder)
        lines.append(f"| {name} | `{command}` | {proc.returncode} | `{message}` |")
    return "\n".join(lines) + "\n"


def _placeholders(text: str, folder: Path) -> str:
    """``text`` with the case's work folder, the mounts and a fallback file's time stamp as placeholders."""
    import re
    import tempfile

    text = text.replace(str(folder), "<ws>")
    for name, path in MOUNTS.items():
        text = text.replace(str(path), f"<{name}>")
    return re.sub(rf"{re.escape(tempfile.gettempdir())}/(\w+)-\d{{8}}-\d{{6}}-\d+", r"<tmp>/\1-<time>-<pid>", text)


@pytest.mark.parametrize("name, argv, message", CASES, ids=[c[0] for c in CASES])
def test_bad_input_one_line_error(outcomes, name, argv, message):
    proc, changed = outcomes[name].result()
    assert proc.returncode != 0
    lines = [l for l in proc.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1, proc.stderr  # one line, no traceback
    assert lines[0].startswith("error: ") and message in lines[0], lines[0]
    assert not changed  # nothing written, changed or lost


def test_changed_settings_under_the_same_study_name_are_refused(workspace, tmp_path):
    import optuna

    storage = f"sqlite:///{tmp_path}/s.db"
    study = optuna.create_study(study_name="pusht_m8-evo", storage=storage, direction="maximize")
    study.set_user_attr("settings", {"study": {"name": "other"}})
    before = snapshot(tmp_path)
    proc = subprocess.run([sys.executable, *run_cli(workspace, f"storage={storage}", "study.refreshes_per_unit=2")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    [line] = proc.stderr.strip().splitlines()
    assert line.startswith(f"error: study 'pusht_m8-evo' in {storage} was created with other settings (study.name: 'other' then, "
                           "'pusht_m8' now; "), line  # the first differences, named
    assert line.endswith("; ...); use another study_name or the original options"), line
    assert snapshot(tmp_path) == before


def test_a_study_resumes_only_with_its_own_weights():
    from evo_opt.search.storage import check_resumable

    made = {"study": {"name": "pusht_m8", "max_evaluations": 300}, "sampler": {"name": "tpe"}, "seed": 0, "k": 192,
            "weights_sha256": "a" * 64}
    check_resumable(made, {**made, "study": {"name": "pusht_m8", "max_evaluations": 600}}, "study s", "ckpt")  # a new cap
    check_resumable({k: v for k, v in made.items() if k != "weights_sha256"}, made, "study s", "ckpt")  # made before digests
    with pytest.raises(ValueError, match=r"^study s was created with other weights in ckpt \(SHA-256 aaaaaaaaaaaa\.\.\., now bbbbbbbbbbbb\.\.\.\)"):
        check_resumable(made, {**made, "weights_sha256": "b" * 64}, "study s", "ckpt")
    with pytest.raises(ValueError, match=r"^study s was created with other settings \(k: 192 then, 240 now\); use another"):
        check_resumable(made, {**made, "k": 240, "weights_sha256": "b" * 64}, "study s", "ckpt")


def test_a_study_of_the_former_evo_preset_resumes_as_evo_paper_and_is_told_apart_from_evo():
    """Before 2026-12-22 sampler=evo meant the paper's operators (no aligned_* keys in its stored settings)."""
    from evo_opt.search.storage import check_resumable

    ga = {"population_size": 30, "random_fraction": 0.3}
    made = {"study": {"name": "lift_m8"}, "sampler": {"name": "evo", **ga}, "seed": 0, "k": 288, "weights_sha256": "a" * 64}
    paper = {**made, "sampler": {"name": "evo_paper", **ga, "aligned_rate": 0.0, "aligned_fraction": 0.0}}
    check_resumable(made, paper, "study s", "ckpt")
    now = {**made, "sampler": {"name": "evo", **ga, "aligned_rate": 0.5, "aligned_fraction": 0.3}}
    with pytest.raises(ValueError, match=r"\(sampler.name: 'evo_paper' then, 'evo' now; sampler.aligned_rate: 0.0 then, 0.5 now; "
                                         r"sampler.aligned_fraction: 0.0 then, 0.3 now\)"):
        check_resumable(made, now, "study s", "ckpt")
    check_resumable(now, now, "study s", "ckpt")  # a study of today's evo resumes as itself


@pytest.mark.parametrize("name, argv, kept", KEPT, ids=[c[0] for c in KEPT])
def test_a_result_the_target_cannot_take_is_kept(outcomes, name, argv, kept):
    """The work done, its output is written to the temporary folder, said in one warning line naming both places."""
    import re

    proc, changed = outcomes[name].result()
    assert proc.returncode == 0, proc.stderr
    lines = [l for l in proc.stderr.strip().splitlines() if l.strip() and not l.startswith(" ")]
    warnings = [l for l in lines if l.startswith("warning: ")]
    assert len(warnings) == 1, proc.stderr
    match = re.fullmatch(rf"warning: cannot write (\S+/{re.escape(kept)}) \(No space left on device\); the result is in (\S+)", warnings[0])
    assert match, warnings[0]
    fallback = Path(match.group(2))
    assert fallback.is_file() and fallback.stat().st_size > 0 and fallback.suffix == Path(kept).suffix
    assert not Path(match.group(1)).exists() and not changed
    fallback.unlink()


def test_a_run_folder_whose_name_has_url_characters_keeps_its_study_in_it(tmp_path):
    """A ``?`` or ``#`` in a folder's name is part of the SQLite file's path, not the URL's query or fragment: the
    study lands in that folder's study.db, and a second folder does not resume it."""
    import optuna

    from evo_opt.search.run_folder import default_storage
    from evo_opt.search.storage import open_storage

    for name in ("runs?mode=ro", "runs#1"):
        folder = tmp_path / name
        folder.mkdir()
        optuna.create_study(study_name="s", storage=open_storage(default_storage(folder)))
        assert (folder / "study.db").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs#1", "runs?mode=ro"]  # nothing spliced elsewhere
