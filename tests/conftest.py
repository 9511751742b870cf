import json
import os

import numpy as np
import pytest
import torch

from evo_opt.policy.diffusion import DiffusionPolicy, PolicyConfig

# robosuite's cameras render through EGL (no display), as the CLIs do: set before anything imports robosuite
os.environ.setdefault("MUJOCO_GL", "egl")

def pytest_addoption(parser):
    parser.addoption("--bad-input-table", metavar="FILE",
                     help="write the table of tests/test_bad_input.py's cases and their messages here (docs/bad_input.md)")


# Small enough for fast tests, same architecture as the paper's DP-T (24 units at n_layer=8).
TINY = dict(obs_dim=18, action_dim=2, n_layer=2, n_emb=32, n_head=4, num_inference_steps=10)


@pytest.fixture
def tiny_policy():
    torch.manual_seed(0)
    policy = DiffusionPolicy.build(PolicyConfig(**TINY)).eval()
    # random (not DP-initialised) normalizers and embeddings so nothing is trivially zero
    policy.action_normalizer.scale.uniform_(0.5, 2.0)
    policy.action_normalizer.offset.uniform_(-0.5, 0.5)
    for p in policy.model.parameters():
        if p.numel():
            p.data.add_(0.05 * torch.randn_like(p))
    return policy


@pytest.fixture
def toy_demos(tmp_path):
    """A learnable demonstration file (action a fixed linear function of the observation), 3 episodes."""
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 512, size=(600, 18)).astype(np.float32)
    action = (obs[:, :2] * 0.5 + 50).astype(np.float32)
    path = tmp_path / "demos.npz"
    np.savez(path, obs=obs, action=action, episode_ends=np.array([200, 400, 600]), seeds=np.arange(3),
             meta=json.dumps({"task": "pusht"}))
    return path


# the CLI tests' Push-T episodes end after this many steps: their tiny policies are untrained, so every episode would
# run to the benchmark's 300 steps, five sixths of the suite's rollout time for nothing the tests look at
SHORT_STEPS = 48
SHORT_EPISODES = f"+study.protocol.max_episode_steps={SHORT_STEPS}"


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A saved tiny Push-T policy (2 layers, 10 steps, untrained) for the CLI tests."""
    from evo_opt.policy.checkpoint import save_policy

    torch.manual_seed(0)
    policy = DiffusionPolicy.build(PolicyConfig(obs_dim=18, action_dim=2, n_layer=2, n_emb=32, num_inference_steps=10))
    folder = tmp_path_factory.mktemp("ckpt") / "tiny"
    save_policy(policy.eval(), folder, metadata={"task": "pusht"})
    return folder


# the database servers of the machine (.ci/run sets both EVO_REQUIRE_* to 1: there a missing server fails)
SERVERS = {
    "postgresql": (os.environ.get("EVO_TEST_POSTGRES_URL", "postgresql://postgres@127.0.0.1:5432/test"), "EVO_REQUIRE_POSTGRES"),
    "mysql": (os.environ.get("EVO_TEST_MYSQL_URL", "mysql+pymysql://root@127.0.0.1:3306/test"), "EVO_REQUIRE_MYSQL"),
}


def server_url(kind: str) -> str:
    """The URL of database server ``kind`` (a key of SERVERS); skips the test with a reason where it does not
    answer, unless its EVO_REQUIRE_* variable is 1, which turns the skip into a failure."""
    import sqlalchemy

    url, require = SERVERS[kind]
    try:
        with sqlalchemy.create_engine(url, connect_args={"connect_timeout": 3}).connect():
            pass
    except Exception as exc:  # any failure to connect means no usable server
        reason = f"{kind} not reachable at {url}: {str(exc).splitlines()[0]}"
        if os.environ.get(require) == "1":
            pytest.fail(f"{reason} ({require}=1)")
        pytest.skip(reason)
    return url


def fresh_database(kind: str) -> tuple[str, callable]:
    """A new, empty database on server ``kind`` (no Optuna tables yet) and a function that drops it."""
    import uuid

    import sqlalchemy

    url = sqlalchemy.engine.make_url(server_url(kind))
    name = f"evo_{uuid.uuid4().hex[:10]}"
    admin = sqlalchemy.create_engine(url, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(sqlalchemy.text(f"CREATE DATABASE {name}"))

    def drop():
        sqlalchemy.create_engine(url.set(database=name)).dispose()
        with admin.connect() as c:
            c.execute(sqlalchemy.text(f"DROP DATABASE {name}" + (" WITH (FORCE)" if kind == "postgresql" else "")))

    return url.set(database=name).render_as_string(hide_password=False), drop


def interrupt_when(args, ready, delay=0.0, timeout=300):
    """Starts the CLI ``args``, sends SIGINT (Ctrl-C) ``delay`` s after ``ready(stdout so far)`` holds; returns
    (rc, stdout, stderr)."""
    import signal
    import subprocess
    import threading
    import time

    # SIGINT back to its default in the child: a shell's background job (`cmd &`) ignores it, and so would the run
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    out, err = [], []
    readers = [threading.Thread(target=lambda s=s, b=b: b.extend(iter(s.readline, "")), daemon=True)
               for s, b in ((proc.stdout, out), (proc.stderr, err))]
    for r in readers:
        r.start()
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None and not ready("".join(out)):
        time.sleep(0.05)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=120)
    for r in readers:
        r.join(timeout=10)
    return proc.returncode, "".join(out), "".join(err)


def trial_running(storage: str, study_name: str, after: int = 0) -> bool:
    """A trial numbered ``after`` or later of the study is running (its objective has started)."""
    import optuna

    try:
        study = optuna.load_study(study_name=study_name, storage=storage)
    except KeyError:  # not created yet
        return False
    return any(t.number >= after for t in study.get_trials(states=(optuna.trial.TrialState.RUNNING,)))
