"""The GA sampler and the encodings, on cheap stand-in objectives (no robots involved).

The stand-in objective scores a subset by how many of a hidden 'good' set it contains: a
choose-k-of-n problem with a known optimum, standing in for rollout fitness.
"""

import subprocess
import sys

import numpy as np
import optuna
import pytest

from evo_opt.samplers.encodings import (IndexEncoding, PriorityEncoding, StepSetEncoding, StepWarpEncoding, UnitWarpEncoding,
                                       warp_steps)
from evo_opt.samplers.fixed_cardinality import FixedCardinalityGASampler

optuna.logging.set_verbosity(optuna.logging.WARNING)
N, K, REQUIRED = 60, 12, [0, 1, 2]
GOOD = set(range(40, 49))
ITEMS_KEY, ORIGIN_KEY = "FixedCardinalityGASampler:items", "FixedCardinalityGASampler:origin"  # the sampler's own keys


def hidden_set_score(trial) -> float:
    return float(len(GOOD & set(trial.user_attrs[trial.study.sampler.items_attr])))


def make_sampler(**kw):
    base = dict(n_items=N, k=K, required=REQUIRED, population_size=8, n_elites=3, seed=0)
    return FixedCardinalityGASampler(**(base | kw))


def run(sampler, n_trials=60, storage=None, **kw):
    study = optuna.create_study(direction="maximize", sampler=sampler, storage=storage, **kw)
    study.optimize(hidden_set_score, n_trials=n_trials)
    return study


def valid(items, k=K):
    return len(items) == k == len(set(items)) and set(REQUIRED) <= set(items) and all(0 <= i < N for i in items)


def test_operators_keep_exactly_k_unique_valid_items():
    s = make_sampler()
    rng = np.random.default_rng(0)
    for _ in range(200):
        a, b = s.random_individual(rng), s.random_individual(rng)
        assert valid(a.tolist()) and valid(b.tolist())
        child = s.crossover(a, b, rng)
        assert valid(child.tolist())
        assert set(np.intersect1d(a, b)) <= set(child)  # shared positions survive crossover
        assert set(child) <= set(a) | set(b)
        assert valid(s.mutate(child, rng).tolist())
    assert valid(s.repair(np.array([5, 5, 5, 70, -1]), rng).tolist())
    assert valid(s.repair(np.arange(N), rng).tolist())


def test_mutation_reaches_the_whole_lattice():
    s = make_sampler(mutation_prob=0.5)
    rng = np.random.default_rng(1)
    base = s.random_individual(rng)
    reached = set()
    for _ in range(300):
        reached |= set(s.mutate(base, rng).tolist())
    assert reached == set(range(N))


def test_guided_individuals_follow_the_prior():
    prior = np.zeros(N)
    prior[50:60] = 1.0
    s = make_sampler(prior=prior, prior_eps=1e-6)
    rng = np.random.default_rng(0)
    guided = np.concatenate([s.random_individual(rng, guided=True) for _ in range(50)])
    unguided = np.concatenate([s.random_individual(rng) for _ in range(50)])
    assert np.mean(guided >= 50) > 0.6 > np.mean(unguided >= 50)


def test_study_children_valid_no_duplicates_and_generations():
    study = run(make_sampler(random_fraction=0.5, prior=np.linspace(0, 1, N)))
    trials = study.trials
    assert all(valid(t.user_attrs[ITEMS_KEY]) for t in trials)
    assert len({tuple(t.user_attrs[ITEMS_KEY]) for t in trials}) == len(trials)
    generations = [t.system_attrs["FixedCardinalityGASampler:generation"] for t in trials]
    assert max(generations) >= 5 and all(generations.count(g) == 8 for g in range(max(generations)))
    origins = {t.user_attrs[ORIGIN_KEY] for t in trials}
    assert {"random", "guided"} <= origins and any("mutation" in o for o in origins)


def test_elitism_keeps_the_best_in_every_parent_population():
    sampler = make_sampler()
    study = run(sampler, n_trials=64)
    gen_key = "FixedCardinalityGASampler:generation"
    last = max(t.system_attrs[gen_key] for t in study.trials)
    for g in range(1, last + 1):
        parents = sampler.get_parent_population(study, g)
        before = [t for t in study.trials if t.system_attrs[gen_key] < g]
        best = max(t.value for t in before)
        assert max(t.value for t in parents) == best
        assert len(parents) == 8


def test_ga_beats_random_search_on_the_stand_in_problem():
    enc = IndexEncoding(N, K, REQUIRED)
    for seed in (1, 2):
        ga = run(make_sampler(seed=seed), n_trials=120)
        rnd = optuna.create_study(direction="maximize", sampler=optuna.samplers.RandomSampler(seed=seed))
        rnd.optimize(lambda t: float(len(GOOD & set(enc.suggest(t)))), n_trials=120)
        assert ga.best_value >= rnd.best_value + 2  # random subsets hold ~1.4 of the 9 good items


def test_reproducible_with_a_seed():
    a = [t.user_attrs[ITEMS_KEY] for t in run(make_sampler(seed=3), n_trials=30).trials]
    b = [t.user_attrs[ITEMS_KEY] for t in run(make_sampler(seed=3), n_trials=30).trials]
    c = [t.user_attrs[ITEMS_KEY] for t in run(make_sampler(seed=4), n_trials=30).trials]
    assert a == b and a != c


def test_block_wise_variant_keeps_each_group_quota():
    groups = np.repeat(np.arange(6), 10)  # 6 units x 10 steps, item = 10 * unit + step
    required = list(range(0, N, 10))
    s = FixedCardinalityGASampler(n_items=N, k=18, required=required, groups=groups,
                                  group_quota={g: 3 for g in range(6)}, population_size=6, n_elites=2, seed=0)
    study = optuna.create_study(direction="maximize", sampler=s)
    study.optimize(hidden_set_score, n_trials=30)
    for t in study.trials:
        items = np.array(t.user_attrs[ITEMS_KEY])
        assert len(items) == 18 and set(required) <= set(items)
        assert np.bincount(groups[items], minlength=6).tolist() == [3] * 6


def test_enqueued_seed_is_tagged_and_repaired():
    study = optuna.create_study(direction="maximize", sampler=make_sampler())
    study.enqueue_trial({}, user_attrs={ITEMS_KEY: [0, 1, 2, 40, 41, 42, 43, 44, 45, 46, 47, 48]})
    study.enqueue_trial({}, user_attrs={ITEMS_KEY: [0, 40, 40]})  # malformed: repaired to K
    study.optimize(hidden_set_score, n_trials=4)
    assert study.trials[0].value == 9
    assert valid(study.trials[1].user_attrs[ITEMS_KEY])
    assert "FixedCardinalityGASampler:generation" in study.trials[0].system_attrs


def test_the_proposal_is_in_the_storage_before_the_objective_runs(tmp_path):
    """The hand-off is the storage's: as soon as a trial is asked, any other handle on the storage (another worker,
    a resumed run) reads its proposal and origin from the trial, and the live trial reads the same."""
    storage = f"sqlite:///{tmp_path / 's.db'}"
    study = optuna.create_study(study_name="s", storage=storage, direction="maximize", sampler=make_sampler())
    trial = study.ask()
    seen_elsewhere = optuna.load_study(study_name="s", storage=storage).trials[0]
    assert seen_elsewhere.state == optuna.trial.TrialState.RUNNING
    assert seen_elsewhere.user_attrs[ITEMS_KEY] == trial.user_attrs[ITEMS_KEY] and valid(trial.user_attrs[ITEMS_KEY])
    assert seen_elsewhere.user_attrs[ORIGIN_KEY] == trial.user_attrs[ORIGIN_KEY]


def test_parallel_threads_n_jobs_2(tmp_path):
    storage = f"sqlite:///{tmp_path}/s.db"
    study = optuna.create_study(direction="maximize", sampler=make_sampler(), storage=storage)
    study.optimize(hidden_set_score, n_trials=40, n_jobs=2)
    items = [tuple(t.user_attrs[ITEMS_KEY]) for t in study.trials]
    assert len(items) == 40 and len(set(items)) == 40 and all(valid(list(i)) for i in items)


WORKER = """
import sys, optuna
sys.path.insert(0, {root!r})
from tests.test_samplers import make_sampler, hidden_set_score
optuna.logging.set_verbosity(optuna.logging.WARNING)
study = optuna.load_study(study_name="two", storage={storage!r}, sampler=make_sampler(seed=None))
study.optimize(hidden_set_score, n_trials=25)
"""


def test_two_processes_share_one_storage(tmp_path):
    import pathlib

    storage = f"sqlite:///{tmp_path}/two.db"
    optuna.create_study(study_name="two", direction="maximize", storage=storage)  # create once, then workers
    root = str(pathlib.Path(__file__).resolve().parents[1])
    code = WORKER.format(root=root, storage=storage)
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(2)]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    study = optuna.load_study(study_name="two", storage=storage)
    items = [tuple(t.user_attrs[ITEMS_KEY]) for t in study.trials]
    assert len(items) == 50 and all(valid(list(i)) for i in items)
    # each worker avoids every candidate already in storage; only a simultaneous proposal could
    # collide, which the rollout objective prunes (tests/test_objective.py)
    assert len(set(items)) >= 48
    gens = [t.system_attrs["FixedCardinalityGASampler:generation"] for t in study.trials]
    assert max(gens) >= 3


@pytest.mark.parametrize("encoding", [PriorityEncoding, IndexEncoding])
@pytest.mark.parametrize("sampler", [optuna.samplers.RandomSampler, optuna.samplers.TPESampler, optuna.samplers.NSGAIISampler])
def test_encodings_always_decode_to_exactly_k(encoding, sampler):
    enc = encoding(N, K, REQUIRED)
    study = optuna.create_study(direction="maximize", sampler=sampler(seed=0))

    def objective(trial):
        items = enc.suggest(trial)
        assert valid(items)
        return float(len(GOOD & set(items)))

    study.optimize(objective, n_trials=12)
    assert len(study.trials) == 12


def test_index_encoding_collisions_move_to_next_free():
    enc = IndexEncoding(10, 5, required=[0])
    assert enc.decode([3, 3, 3, 8]) == [0, 4, 5, 6, 9]  # free items are 1..9
    assert enc.decode([8, 8, 8, 8]) == [0, 1, 2, 3, 9]  # wraps around
    assert PriorityEncoding(10, 3, required=[0]).decode(np.array([0, 0, 0.9, 0, 0, 0, 0, 0.9, 0])) == [0, 3, 8]


# 6 units x 10 steps (item = 10 x unit + step), step 0 of every unit required, K = 18: 2 more steps per unit on average
ROWS, STEPS, K_LATTICE = 6, 10, 18
LATTICE_REQUIRED = list(range(0, ROWS * STEPS, STEPS))


def lattice_sampler(**kw):
    base = dict(n_items=ROWS * STEPS, k=K_LATTICE, required=LATTICE_REQUIRED, population_size=8, n_elites=3, seed=0,
                n_steps=STEPS, aligned_rate=0.5, aligned_fraction=0.25)
    return FixedCardinalityGASampler(**(base | kw))


def steps_per_unit(items) -> list[tuple]:
    items = np.asarray(items)
    return [tuple(sorted(items[items // STEPS == u] % STEPS)) for u in range(ROWS)]


def lattice_valid(items) -> bool:
    return len(items) == K_LATTICE == len(set(items)) and set(LATTICE_REQUIRED) <= set(items)


def test_step_aligned_operators_keep_exactly_k_and_aligned_units_aligned():
    s = lattice_sampler()
    rng = np.random.default_rng(0)
    for _ in range(200):
        # structured individuals: every unit at the same steps (K - 6 = 12 = 2 shared steps for all 6)
        a, b = s.structured_individual(rng), s.structured_individual(rng)
        assert lattice_valid(a.tolist()) and len(set(steps_per_unit(a))) == 1
        # column crossover of aligned parents: whole columns, so the child is aligned too
        child = s.column_crossover(a, b, rng)
        assert lattice_valid(child.tolist()) and len(set(steps_per_unit(child))) == 1
        assert set(child) <= set(a) | set(b)
        # a column shift keeps them aligned; a group shift keeps the group together
        shifted = s.shift_step(child, rng, whole_column=True)
        assert lattice_valid(shifted.tolist()) and len(set(steps_per_unit(shifted))) == 1
        moved = s.shift_step(shifted, rng, whole_column=False)
        assert lattice_valid(moved.tolist()) and len(set(steps_per_unit(moved))) <= 2
        # on any schedule, exactly K unique valid positions
        c, d = s.random_individual(rng), s.random_individual(rng)
        for items in (s.column_crossover(c, d, rng), s.shift_step(c, rng), s.shift_step(d, rng, whole_column=False)):
            assert lattice_valid(items.tolist())
    # K leaving rows over (K = 20: 2 shared steps for all, a third for 2 of the 6 units)
    odd = lattice_sampler(k=20)
    counts = sorted(len(t) for t in steps_per_unit(odd.structured_individual(rng)))
    assert counts == [3, 3, 3, 3, 4, 4]


def test_a_study_with_step_aligned_operators_is_valid_reproducible_and_has_each_origin():
    def score(trial):
        return float(sum(trial.user_attrs[trial.study.sampler.items_attr]) % 7)

    def study(seed):
        st = optuna.create_study(direction="maximize", sampler=lattice_sampler(seed=seed))
        st.optimize(score, n_trials=40)
        return [t.user_attrs[ITEMS_KEY] for t in st.trials], {t.user_attrs[ORIGIN_KEY] for t in st.trials}

    (a, origins), (b, _), (c, _) = study(1), study(1), study(2)
    assert all(lattice_valid(x) for x in a) and len({tuple(x) for x in a}) == len(a)  # no schedule twice
    assert a == b and a != c
    assert {"structured", "random", "aligned crossover+mutation", "crossover+mutation"} <= origins
    # the paper's operators alone stay available: the defaults draw no structured individual nor aligned child
    plain = optuna.create_study(direction="maximize", sampler=lattice_sampler(aligned_rate=0.0, aligned_fraction=0.0))
    plain.optimize(score, n_trials=40)
    assert not {t.user_attrs[ORIGIN_KEY] for t in plain.trials} & {"structured", "aligned mutation", "aligned crossover+mutation"}
    with pytest.raises(ValueError, match="step-aligned operators need n_steps"):
        lattice_sampler(n_steps=7)


def test_an_operator_whose_draws_are_all_seen_gives_way_to_a_random_individual():
    # 4 steps, one free step per unit: only 3 structured individuals exist, and half the 8 first slots ask for one
    rows, steps = 6, 4
    required = list(range(0, rows * steps, steps))
    sampler = FixedCardinalityGASampler(n_items=rows * steps, k=2 * rows, required=required, population_size=8,
                                        n_elites=3, seed=0, n_steps=steps, aligned_rate=1.0, aligned_fraction=0.5)
    study = optuna.create_study(direction="maximize", sampler=sampler)
    study.optimize(lambda t: float(sum(t.user_attrs[t.study.sampler.items_attr]) % 5), n_trials=30)
    drawn = [tuple(t.user_attrs[ITEMS_KEY]) for t in study.trials]
    assert len(set(drawn)) == 30 and all(len(d) == 2 * rows and set(required) <= set(d) for d in drawn)
    first = [t.user_attrs[ORIGIN_KEY] for t in study.trials[:8]]
    assert first.count("structured") == 3 and first[-1] == "random"  # slot 7 asked for a 4th structured one


STEP_ENCODINGS = [StepSetEncoding, StepWarpEncoding, UnitWarpEncoding]
STOCK_SAMPLERS = {"random": optuna.samplers.RandomSampler, "tpe": optuna.samplers.TPESampler,
                  "nsga2": optuna.samplers.NSGAIISampler, "cmaes": optuna.samplers.CmaEsSampler}


@pytest.mark.parametrize("encoding, sampler", [(e, s) for e in STEP_ENCODINGS for s in STOCK_SAMPLERS
                                               if not (s == "cmaes" and e is StepSetEncoding)])  # CMA-ES: the warps
def test_step_encodings_give_exactly_k_on_the_lattice_reproducibly(encoding, sampler):
    """Every point of a step encoding's space is a valid schedule of exactly K; the shared ones put every unit at the
    same steps; a study is reproducible from its seed. (The stand-in objective: a hidden good step set.)"""
    enc = encoding(ROWS * STEPS, K_LATTICE, LATTICE_REQUIRED)
    good = {0, 2, 5}

    def study(seed):
        st = optuna.create_study(direction="maximize", sampler=STOCK_SAMPLERS[sampler](seed=seed))
        drawn = []

        def objective(trial):
            items = enc.suggest(trial)
            assert lattice_valid(items)
            if encoding is not UnitWarpEncoding:
                assert len(set(steps_per_unit(items))) == 1  # one shared step set
            drawn.append(items)
            return float(np.mean([len(good & set(steps)) for steps in steps_per_unit(items)]))

        st.optimize(objective, n_trials=16)
        return drawn

    a, b = study(0), study(0)
    assert a == b and len({tuple(x) for x in a}) > 1


def test_the_warp_spans_the_uniform_schedule_and_crowds_refreshes_early_or_late():
    from evo_opt.policy.schedule import Schedule

    assert warp_steps(1.0, 1.0, 8, 100) == Schedule.uniform(1, 100, 8).steps_of(0)
    early, late = warp_steps(3.0, 1.0, 8, 100), warp_steps(1.0, 3.0, 8, 100)  # a > 1 early, b > 1 late
    assert np.mean(late) > np.mean(warp_steps(1.0, 1.0, 8, 100)) > np.mean(early)
    for a, b in ((0.25, 4.0), (4.0, 0.25), (4.0, 4.0), (0.25, 0.25)):  # the range's corners: still m distinct steps
        steps = warp_steps(a, b, 10, 12)
        assert steps[0] == 0 and len(set(steps)) == 10 and max(steps) < 12 and steps == sorted(steps)


def test_unit_warp_balances_the_units_deviations_to_the_same_k():
    enc = UnitWarpEncoding(ROWS * STEPS, K_LATTICE, LATTICE_REQUIRED)  # m = 3, deviations within +-1
    assert enc.max_deviation == 1 and enc.counts([0] * ROWS).tolist() == [3] * ROWS
    assert enc.counts([1, 1, 1, 1, 1, -1]).tolist() == [3, 3, 3, 3, 4, 2]  # the surplus taken from the most
    assert enc.counts([-1, -1, -1, -1, 1, 0]).tolist() == [3, 3, 3, 2, 4, 3]  # the shortfall given to the fewest
    items = enc.decode(1.0, 1.0, [1, -1, 0, 0, 0, 0])
    assert lattice_valid(items) and [len(s) for s in steps_per_unit(items)] == [4, 2, 3, 3, 3, 3]
    with pytest.raises(ValueError, match="k=20 must be 6 units x m refreshes"):
        UnitWarpEncoding(ROWS * STEPS, 20, LATTICE_REQUIRED)
    with pytest.raises(ValueError, match="the required items must be step 0 of every unit"):
        StepSetEncoding(ROWS * STEPS, K_LATTICE, list(range(6)))
