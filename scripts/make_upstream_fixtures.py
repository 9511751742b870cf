"""Reference outputs of Diffusion Policy's own low-dim DP-T, kept as test fixtures (tests/test_upstream_fixture.py).

Runs Diffusion Policy's code (real-stanford/diffusion_policy, exported at ``--dp-root``; nothing of it is copied
here) as its training script and workspace do: its low-dim Push-T transformer config
(``train_diffusion_transformer_lowdim_pusht_workspace.yaml``) made tiny, resolved as ``train.py`` resolves it,
the policy built from ``cfg.policy`` with ``hydra.utils.instantiate``, its weights perturbed so nothing is trivial,
a ``LinearNormalizer`` fitted on random data, saved as a workspace ``.ckpt`` (``cfg`` and
``state_dicts.ema_model``), and its ``predict_action`` in eval mode on 3 random observations after
``torch.manual_seed(123)``. Writes ``policy.ckpt`` and ``reference.json`` (inputs, outputs, provenance) to ``--out``.

    git --git-dir=<mirror> archive 5ba07ac6661db573af695b419a7947ecb704690f -- diffusion_policy/policy \
        diffusion_policy/model diffusion_policy/common diffusion_policy/config | tar -x -C /tmp/dp_upstream
    python scripts/make_upstream_fixtures.py --dp-root /tmp/dp_upstream --out tests/fixtures/dp_lowdim

Diffusion Policy imports ``einops`` and ``zarr`` on the way to its low-dim transformer policy but uses neither at
inference (``einops.reduce`` in ``compute_loss``, ``zarr.Array`` in an ``isinstance`` of ``LinearNormalizer.fit``):
where they are not installed, this script puts a stub in their place. Diffusion Policy saves with
``pickle_module=dill``; this script saves with torch's default pickle (what ``torch.load`` reads alike).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import shlex
import sys
import types
from pathlib import Path

import torch

DP_COMMIT = "5ba07ac6661db573af695b419a7947ecb704690f"
CONFIG = "diffusion_policy/config/train_diffusion_transformer_lowdim_pusht_workspace.yaml"
# the tiny sizes (the rest is the config's own: DDPM, 100 train steps, squaredcos_cap_v2, clip_sample, epsilon)
TINY = {"task": {"name": "pusht_lowdim", "obs_dim": 20, "action_dim": 2}, "horizon": 10, "n_obs_steps": 2,
        "n_action_steps": 8, "policy.model.n_layer": 2, "policy.model.n_head": 2, "policy.model.n_emb": 32,
        "policy.num_inference_steps": 10}
SEED, NOISE_SEED, BATCH = 0, 123, 3


def stub_unused_imports() -> list[str]:
    """Stand-ins for the modules Diffusion Policy imports but its low-dim DP-T never calls at inference."""
    stubbed = []

    def unused(name):
        def call(*args, **kwargs):
            raise NotImplementedError(f"{name} is stubbed by make_upstream_fixtures.py")
        return call

    try:
        import einops  # noqa: F401
    except ImportError:
        einops = types.ModuleType("einops")
        einops.rearrange, einops.reduce = unused("einops.rearrange"), unused("einops.reduce")
        sys.modules["einops"] = einops
        stubbed.append("einops")
    try:
        import zarr  # noqa: F401
    except ImportError:
        zarr = types.ModuleType("zarr")
        zarr.Array = type("Array", (), {})  # nothing here is one
        sys.modules["zarr"] = zarr
        stubbed.append("zarr")
    return stubbed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dp-root", default="/tmp/dp_upstream", help="Diffusion Policy's code, exported at --dp-commit")
    parser.add_argument("--dp-commit", default=DP_COMMIT, help="the commit --dp-root holds (recorded)")
    parser.add_argument("--out", default="tests/fixtures/dp_lowdim")
    parser.add_argument("--date", default=datetime.date.today().isoformat(), help="recorded")
    args = parser.parse_args()
    torch.set_num_threads(1)
    root = Path(args.dp_root).resolve()
    if not (root / CONFIG).is_file():
        sys.exit(f"error: {root} holds no {CONFIG} (export Diffusion Policy's code there)")
    stubbed = stub_unused_imports()
    sys.path.insert(0, str(root))

    import hydra
    import hydra.core.utils
    from omegaconf import OmegaConf

    from diffusion_policy.model.common.normalizer import LinearNormalizer

    # the cfg as Diffusion Policy's train.py holds it: its config (the task reduced to its sizes; no hydra section,
    # which Hydra keeps apart), the eval resolver train.py registers, Hydra's ${now:}, resolved at once
    cfg = OmegaConf.load(root / CONFIG)
    for key in ("defaults", "hydra"):
        cfg.pop(key)
    for key, value in TINY.items():
        OmegaConf.update(cfg, key, value, merge=False)
    OmegaConf.register_new_resolver("eval", eval, replace=True)
    hydra.core.utils.setup_globals()
    OmegaConf.resolve(cfg)

    # the policy as its workspace builds it, its weights perturbed, its normalizer fitted as its datasets fit one
    torch.manual_seed(SEED)
    policy = hydra.utils.instantiate(cfg.policy)
    g = torch.Generator().manual_seed(SEED + 1)
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.02 * torch.randn(p.shape, generator=g))
    # observations in Push-T's pixel range; actions in a range of a few units, so that an absolute tolerance of 1e-5
    # is some 20 float32 roundings of the actions (in Push-T's 0-512 one rounding is 3e-5: the summation
    # order of another thread count moves the actions that much, here and in Diffusion Policy alike)
    data = {"obs": 512 * torch.rand(500, cfg.obs_dim, generator=g), "action": 8 * torch.rand(500, cfg.action_dim, generator=g) - 2}
    normalizer = LinearNormalizer()
    normalizer.fit(data=data, last_n_dims=1, mode="limits")
    policy.set_normalizer(normalizer)
    policy.eval()

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "policy.ckpt"
    state = {k: v.detach().clone() for k, v in policy.state_dict().items()}
    torch.save({"cfg": cfg, "state_dicts": {"ema_model": state}, "pickles": {}}, ckpt)

    # Diffusion Policy's actions, as its env runners query it (float32 observations, no_grad, eval mode)
    obs = 512 * torch.rand(BATCH, cfg.n_obs_steps, cfg.obs_dim, generator=g)
    with torch.no_grad():
        torch.manual_seed(NOISE_SEED)
        result = policy.predict_action({"obs": obs})
        # the file is that policy: Diffusion Policy's own policy loaded from it acts the same
        payload = torch.load(ckpt, map_location="cpu", weights_only=False)
        again = hydra.utils.instantiate(payload["cfg"].policy)
        again.load_state_dict(payload["state_dicts"]["ema_model"])
        again.eval()
        torch.manual_seed(NOISE_SEED)
        same = again.predict_action({"obs": obs})
        assert all(torch.equal(v, same[k]) for k, v in result.items())

    reference = {
        "source": "real-stanford/diffusion_policy",
        "dp_commit": args.dp_commit,
        "command": shlex.join(["python", "scripts/make_upstream_fixtures.py", *sys.argv[1:]]),
        "date": args.date,
        "stubbed_imports": stubbed,
        "versions": {"torch": torch.__version__, "diffusers": __import__("diffusers").__version__},
        "checkpoint": ckpt.name,
        "checkpoint_sha256": hashlib.sha256(ckpt.read_bytes()).hexdigest(),
        "policy": {k: OmegaConf.select(cfg, k) for k in ("obs_dim", "action_dim", "horizon", "n_obs_steps", "n_action_steps",
                                                         "policy.num_inference_steps", "policy.model.n_layer",
                                                         "policy.model.n_head", "policy.model.n_emb")},
        "noise": f"torch.manual_seed({NOISE_SEED}) right before predict_action (the global generator)",
        "noise_seed": NOISE_SEED,
        "obs": obs.tolist(),
        **{k: result[k].tolist() for k in ("action", "action_pred")},
    }
    (out / "reference.json").write_text(json.dumps(reference, indent=1) + "\n")
    sizes = ", ".join(f"{p.name} {p.stat().st_size} B" for p in (ckpt, out / "reference.json"))
    print(f"wrote {out}: {sizes}; action_pred {tuple(result['action_pred'].shape)}")


if __name__ == "__main__":
    main()
