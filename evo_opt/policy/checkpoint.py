"""Policy checkpoints: ``model.safetensors`` + ``config.json`` in a folder (no pickle).

Diffusion Policy workspace ``.ckpt`` files (torch/dill pickles holding ``cfg`` and
``state_dicts['ema_model']``) load only with ``trust_pickle=True``: unpickling runs arbitrary
code from the file. DP-T loads, low-dim or hybrid image (DDPM or DDIM, with or without EMA); every other policy
class, and anything else that cannot be read, is refused in one line (:class:`CheckpointError`).

Example:
    >>> import tempfile
    >>> from evo_opt.policy.diffusion import SCHEDULERS, DiffusionPolicy, PolicyConfig
    >>> policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2, n_layer=2, n_emb=64))
    >>> folder = tempfile.mkdtemp()
    >>> save_policy(policy, folder, metadata={"task": "pusht"})
    >>> load_policy(folder).config == policy.config
    True
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import io
import json
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load, save_model

from evo_opt.common.files import write_atomically
from evo_opt.policy.diffusion import SCHEDULERS, DiffusionPolicy, PolicyConfig
from evo_opt.policy.vision import encoder_output_dim

WEIGHTS, CONFIG = "model.safetensors", "config.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be read or does not match its config."""


@dataclass(frozen=True)
class PolicySource:
    """Where a loaded policy came from, as the loaders set it on ``policy.source``: the path it was loaded from, the
    SHA-256 of the weights file's bytes as read (what names the policy in results and studies) and the task its
    folder's metadata names (None for a Diffusion Policy ``.ckpt``)."""
    path: str
    weights_sha256: str
    task: str | None = None


def save_policy(policy: DiffusionPolicy, folder: str | Path, metadata: dict | None = None) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # each file whole or not at all (a kill mid-write leaves the folder's earlier file); no fallback: they are a pair;
    # save_model writes a tensor held under two names once
    write_atomically(folder / WEIGHTS, lambda p: save_model(policy, str(p), force_contiguous=True), fallback=False)
    config = json.dumps({"policy": policy.config.to_dict(), "metadata": metadata or {}}, indent=1) + "\n"
    write_atomically(folder / CONFIG, lambda p: p.write_text(config), fallback=False)


def load_policy(folder: str | Path) -> DiffusionPolicy:
    """Load a policy saved by :func:`save_policy`, in eval mode."""
    folder = Path(folder)
    if folder.is_file():
        raise CheckpointError(_a_file(folder))
    try:
        raw = json.loads((folder / CONFIG).read_text())
        config = PolicyConfig.from_dict(raw["policy"])
    except FileNotFoundError:
        raise CheckpointError(f"{folder}: no {CONFIG} (expected a folder written by save_policy)") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{folder / CONFIG}: invalid policy config ({exc})") from None
    try:
        data = (folder / WEIGHTS).read_bytes()  # read once: loaded and digested from the same bytes
        state = load(data)
    except FileNotFoundError:
        raise CheckpointError(f"{folder}: no {WEIGHTS}") from None
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"{folder / WEIGHTS}: unreadable safetensors file ({exc})") from None
    policy = DiffusionPolicy.build(config)
    load_state_strict(policy, state, source=str(folder / WEIGHTS))
    policy.source = PolicySource(str(folder), hashlib.sha256(data).hexdigest(), (raw.get("metadata") or {}).get("task"))
    return policy.eval()


def load_any_policy(path: str | Path, *, trust_pickle: bool = False) -> DiffusionPolicy:
    """A ``save_policy`` folder, or a Diffusion Policy ``.ckpt`` file (needs ``trust_pickle``)."""
    path = Path(path)
    if path.suffix == ".ckpt":
        return load_diffusion_policy_ckpt(path, trust_pickle=trust_pickle)
    return load_policy(path)


def _a_file(path: Path) -> str:
    if path.name in (CONFIG, WEIGHTS):
        return f"{path} is a file of a policy folder; pass the folder, {path.parent}"
    return f"{path} is a file, not a policy folder (config.json + model.safetensors) or a Diffusion Policy .ckpt"


def load_state_strict(module: torch.nn.Module, state: dict, source: str) -> None:
    """``load_state_dict`` with one clear error naming missing, unexpected or mis-shaped keys. A tensor the module
    holds under several names (the hybrid encoder's trunk) may be given under one of them."""
    expected = module.state_dict()
    aliases = {}
    for k, v in expected.items():
        aliases.setdefault((v.untyped_storage().data_ptr(), v.storage_offset(), tuple(v.shape)), []).append(k)
    state = dict(state)
    for names in aliases.values():
        given = [n for n in names if n in state]
        for name in names if given else ():
            state.setdefault(name, state[given[0]])
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    shapes = [f"{k} {tuple(state[k].shape)} != {tuple(v.shape)}" for k, v in expected.items()
              if k in state and state[k].shape != v.shape]
    problems = []
    if missing:
        problems.append(f"{len(missing)} keys missing (e.g. {missing[0]})")
    if unexpected:
        problems.append(f"{len(unexpected)} unexpected keys (e.g. {unexpected[0]})")
    if shapes:
        problems.append(f"{len(shapes)} keys with wrong shape (e.g. {shapes[0]})")
    if problems:
        raise CheckpointError(f"{source} does not match its config: " + "; ".join(problems))
    module.load_state_dict(state, strict=True)


# Diffusion Policy's other policy classes, and why their checkpoints are refused here
UNSUPPORTED_POLICIES = {
    "DiffusionUnetLowdimPolicy": "a UNet (DP-C) has no transformer residual branches for the cache",
    "DiffusionUnetImagePolicy": "a UNet (DP-C) has no transformer residual branches for the cache",
    "DiffusionUnetHybridImagePolicy": "a UNet (DP-C) has no transformer residual branches for the cache",
}
LOWDIM_DPT, HYBRID_DPT = "DiffusionTransformerLowdimPolicy", "DiffusionTransformerHybridImagePolicy"


def load_diffusion_policy_ckpt(path: str | Path, *, trust_pickle: bool = False) -> DiffusionPolicy:
    """Load a Diffusion Policy transformer workspace checkpoint (low-dim or hybrid image): its EMA policy, or with
    ``training.use_ema: False`` its trained model; the cfg resolved as Diffusion Policy's training script does."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    if not trust_pickle:
        raise CheckpointError(
            f"{path} is a pickle and would run code from the file when loaded; "
            "pass trust_pickle=True (CLI: --trust-pickle) only for files you trust"
        )
    try:
        data = path.read_bytes()
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=False)
    except Exception as exc:  # pickle raises many kinds; one message for all
        raise CheckpointError(f"{path}: cannot unpickle ({type(exc).__name__}: {exc})") from None
    try:
        raw, state_dicts = payload["cfg"], payload["state_dicts"]
        raw["policy"]
    except (KeyError, TypeError):
        raise CheckpointError(f"{path}: not a Diffusion Policy workspace checkpoint (no cfg.policy / state_dicts)") from None
    cfg = _resolved(raw, ("policy", "training"), str(path))
    policy_cfg = cfg["policy"]
    use_ema = (cfg.get("training") or {}).get("use_ema", True)
    key = "ema_model" if use_ema else "model"
    if key not in state_dicts:
        raise CheckpointError(f"{path}: training.use_ema is {use_ema} but state_dicts holds no {key!r} "
                              f"(it holds {', '.join(map(repr, state_dicts)) or 'nothing'})")
    policy = policy_from_diffusion_policy(policy_cfg, state_dicts[key], source=str(path))
    policy.source = PolicySource(str(path), hashlib.sha256(data).hexdigest())
    return policy


def policy_from_diffusion_policy(policy_cfg: dict, state: dict, source: str = "state dict") -> DiffusionPolicy:
    """Build a policy from Diffusion Policy's (resolved) ``cfg.policy`` and its model's state dict: a low-dim DP-T,
    or a hybrid image DP-T (its ``obs_encoder`` and per-key normalizers too)."""
    kind = str(policy_cfg.get("_target_", LOWDIM_DPT)).rsplit(".", 1)[-1]
    if kind not in (LOWDIM_DPT, HYBRID_DPT):
        why = UNSUPPORTED_POLICIES.get(kind, f"only Diffusion Policy's {LOWDIM_DPT} and {HYBRID_DPT} (DP-T) are supported")
        raise CheckpointError(f"{source}: policy class {kind} cannot be cached here: {why}")
    try:
        model_cfg, sched_cfg = (policy_cfg, policy_cfg["noise_scheduler"]) if kind == HYBRID_DPT else (
            policy_cfg["model"], policy_cfg["noise_scheduler"])
        if model_cfg.get("n_cond_layers", 0) or not model_cfg.get("obs_as_cond", True) or not model_cfg.get("time_as_cond", True):
            raise CheckpointError(f"{source}: only DP-T with obs_as_cond, time_as_cond and the MLP cond encoder is supported")
        scheduler_class, sched = _scheduler(sched_cfg, source)
        images = _hybrid_observations(policy_cfg, source) if kind == HYBRID_DPT else {}
        # the hybrid policy's cfg may leave its architecture to its constructor's defaults (the paper's DP-T)
        arch = {name: model_cfg.get(name, default) if images else model_cfg[name]
                for name, default in (("n_layer", 8), ("n_head", 4), ("n_emb", 256))}
        config = PolicyConfig(
            obs_dim=encoder_output_dim(images["obs_shapes"]) if images else policy_cfg["obs_dim"],
            action_dim=policy_cfg["shape_meta"]["action"]["shape"][0] if images else policy_cfg["action_dim"],
            horizon=policy_cfg["horizon"], n_obs_steps=policy_cfg["n_obs_steps"], n_action_steps=policy_cfg["n_action_steps"],
            num_inference_steps=policy_cfg.get("num_inference_steps") or sched_cfg["num_train_timesteps"],
            **arch, p_drop_emb=model_cfg.get("p_drop_emb", 0.0), p_drop_attn=model_cfg.get("p_drop_attn", 0.3), scheduler=sched,
            scheduler_class=scheduler_class, **images,
        )
    except KeyError as exc:
        raise CheckpointError(f"{source}: its cfg.policy has no {exc.args[0]!r} (a {kind} cfg has it)") from None
    except CheckpointError:
        raise
    except (TypeError, ValueError, IndexError) as exc:
        raise CheckpointError(f"{source}: invalid cfg.policy ({exc})") from None
    policy = DiffusionPolicy.build(config)
    parts = [(policy.model, "model.")] + ([(policy.obs_encoder, "obs_encoder.")] if images else [])
    for module, prefix in parts:
        load_state_strict(module, {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}, source=source)
    normalizers = dict(policy.obs_normalizers) if images else {"obs": policy.obs_normalizer}
    for name, norm in normalizers.items() | {("action", policy.action_normalizer)}:
        for field in ("scale", "offset"):
            key = f"normalizer.params_dict.{name}.{field}"
            if key not in state or state[key].numel() != getattr(norm, field).numel():
                raise CheckpointError(f"{source} does not match its config: "
                                      + (f"missing {key}" if key not in state else f"{key} holds {state[key].numel()} numbers"))
            getattr(norm, field).copy_(state[key].reshape(-1))
    return policy.eval()


def _hybrid_observations(policy_cfg: dict, source: str) -> dict:
    """The hybrid image policy's observation keys (``shape_meta.obs``, in order) and crop, for :class:`PolicyConfig`;
    the encoders this project does not reproduce are refused in one line."""
    # (option, its default in Diffusion Policy, the value built here, why another is refused)
    for option, default, wanted, why in (
            ("obs_encoder_group_norm", False, True, "its ResNet-18 keeps BatchNorm (only GroupNorm is built here)"),
            ("eval_fixed_crop", False, True, "it crops at random at evaluation (only the fixed centre crop is built here)"),
            ("pred_action_steps_only", False, False, "it predicts only the executed actions")):
        if policy_cfg.get(option, default) != wanted:
            raise CheckpointError(f"{source}: {HYBRID_DPT} with {option}={policy_cfg.get(option, default)} "
                                  f"cannot be loaded here: {why}")
    obs_shapes = {}
    for key, attr in policy_cfg["shape_meta"]["obs"].items():
        kind = attr.get("type", "low_dim")
        if kind not in ("rgb", "low_dim") or (kind == "rgb") != (len(attr["shape"]) == 3):
            raise CheckpointError(f"{source}: observation {key} of type {kind} and shape {list(attr['shape'])}: "
                                  "only rgb (C, H, W) and low_dim (D,) observations are supported")
        obs_shapes[key] = tuple(attr["shape"])
    crop = policy_cfg.get("crop_shape", (76, 76))
    return {"obs_shapes": obs_shapes, "crop_shape": None if crop is None else tuple(crop)}


def _scheduler(sched_cfg: dict, source: str) -> tuple[str, dict]:
    """The diffusers scheduler a ``noise_scheduler`` cfg names (``_target_``; DDPM when none) and its arguments."""
    name = str(sched_cfg.get("_target_", "DDPMScheduler")).rsplit(".", 1)[-1]
    if name not in SCHEDULERS:
        raise CheckpointError(f"{source}: noise scheduler {name}: the cache reproduces {', '.join(SCHEDULERS)} only")
    accepted = inspect.signature(SCHEDULERS[name].__init__).parameters
    unknown = sorted(set(sched_cfg) - set(accepted) - {"_target_"})
    if unknown:
        raise CheckpointError(f"{source}: noise scheduler {name} takes no {', '.join(unknown)}")
    return name, {k: v for k, v in sched_cfg.items() if k != "_target_"}


def _arithmetic(expression) -> float | int:
    """Diffusion Policy's ``${eval:'...'}`` cfg resolver, for arithmetic only (its training script registers
    Python's ``eval``, which would run any code from the file)."""
    tree = ast.parse(str(expression), mode="eval")
    allowed = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Constant, ast.operator, ast.unaryop)
    if not all(isinstance(node, allowed) for node in ast.walk(tree)):
        raise ValueError(f"not arithmetic: {expression!r}")
    return eval(compile(tree, "<cfg>", "eval"), {"__builtins__": {}})


def _resolved(cfg, keys: tuple[str, ...], source: str) -> dict:
    """These top-level keys of a Diffusion Policy cfg (OmegaConf or dict, resolved or not), resolved against the
    whole cfg into plain dicts (only these: others, as ``logging.name``'s ``${now:...}``, need Hydra's resolvers)."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    if not OmegaConf.has_resolver("eval"):
        OmegaConf.register_new_resolver("eval", _arithmetic)
    try:
        cfg = cfg if OmegaConf.is_config(cfg) else OmegaConf.create(cfg)
        return {k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k]) else cfg[k]
                for k in keys if k in cfg}
    except (OmegaConfBaseException, ValueError) as exc:
        raise CheckpointError(f"{source}: its cfg does not resolve ({str(exc).splitlines()[0]})") from None


def checkpoint_task(folder: str) -> str | None:
    """The task a policy folder was trained on (its metadata), or None."""
    try:
        return json.loads((Path(folder) / "config.json").read_text())["metadata"].get("task")
    except (OSError, KeyError, ValueError, AttributeError):
        return None


def weights_digest(path: str | Path) -> str | None:
    """SHA-256 of a policy folder's weights file (names the policy an evaluation JSON was made with)."""
    weights = Path(path) / WEIGHTS if Path(path).is_dir() else Path(path)
    try:
        return hashlib.sha256(weights.read_bytes()).hexdigest()
    except OSError:
        return None
