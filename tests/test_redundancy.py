import numpy as np
import pytest
import torch

from evo_opt.search.redundancy import METRICS, ResidualRecorder, dissimilarity, normalize


def brute_force(a, metric):
    R, B, T, F = a.shape
    out = np.zeros((B, T))
    for r in range(R):
        for b in range(B):
            for t in range(T):
                vals = []
                for u in range(T):
                    if u == t:
                        continue
                    x, y = a[r, b, t], a[r, b, u]
                    vals.append({"cosine": 1 - x @ y / np.linalg.norm(x) / np.linalg.norm(y),
                                 "mse": ((x - y) ** 2).mean(), "l1": np.abs(x - y).mean(),
                                 "wasserstein": np.abs(np.sort(x) - np.sort(y)).mean()}[metric])
                out[b, t] += np.mean(vals) / R
    return out


@pytest.mark.parametrize("metric", METRICS)
def test_dissimilarity_matches_its_definition(metric):
    a = np.random.default_rng(0).normal(size=(3, 4, 7, 16))
    assert np.allclose(dissimilarity(a, metric), brute_force(a, metric), atol=1e-10)


def test_normalize_and_unknown_metric():
    w = normalize(np.array([[2.0, 4.0], [6.0, 10.0]]))
    assert w.min() == 0.0 and w.max() == 1.0
    with pytest.raises(ValueError, match="unknown metric"):
        dissimilarity(np.zeros((1, 1, 2, 2)), "kl")


def test_recorder_hooks_every_residual_without_changing_outputs(tiny_policy):
    obs = {"obs": torch.randn(2, 2, 18)}
    plain = tiny_policy.predict_action(obs, generator=torch.Generator().manual_seed(0))["action"]
    with ResidualRecorder(tiny_policy, max_queries=3) as rec:
        hooked = [tiny_policy.predict_action(obs, generator=torch.Generator().manual_seed(0))["action"] for _ in range(4)]
    assert all(torch.equal(h, plain) for h in hooked)  # hooks only observe
    assert len(rec.queries) == 3 and rec.queries[0].shape == (6, 10, 16 * 32)  # units x steps x (tokens*emb)
    assert not tiny_policy.model.decoder.layers[0].self_attn._forward_hooks  # removed on exit


def test_cli_writes_the_prior_and_its_heatmap(tiny_policy, tmp_path, capsys):
    import json

    from evo_opt.policy.checkpoint import save_policy
    from evo_opt.redundancy import main

    save_policy(tiny_policy, tmp_path / "policy", metadata={"task": "pusht"})
    out, stem = tmp_path / "prior.json", tmp_path / "redundancy"
    assert main(["--checkpoint", str(tmp_path / "policy"), "--episodes", "1", "--max-queries", "2",
                 "--out", str(out), "--figure", str(stem)]) == 0
    prior = json.loads(out.read_text())
    assert prior["task"] == "pusht" and prior["n_queries"] == 2  # the task from the checkpoint
    for metric in METRICS:  # units x steps, normalised to [0, 1]
        w = np.array(prior[metric])
        assert w.shape == (6, 10) and w.min() == 0.0 and w.max() == 1.0
    assert (stem.with_suffix(".html")).stat().st_size > 1000
    assert (stem.with_suffix(".png")).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    assert main(["--checkpoint", str(tmp_path / "none"), "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith("error:")
