import json
import pathlib

import numpy as np
import pytest

from evo_opt.policy.schedule import Schedule, ScheduleError
from evo_opt.policy.schedule_formats import unit_index, unit_name


def test_unit_naming_round_trip():
    assert [unit_name(b) for b in range(3)] == ["layers.0.SA", "layers.0.CA", "layers.0.FFN"]
    assert unit_name(23) == "layers.7.FFN"
    assert all(unit_index(unit_name(b), 8) == b for b in range(24))


def test_full_uniform_random_budgets():
    assert Schedule.full().k == 2400 and Schedule.full().is_full()
    uniform = Schedule.uniform(refreshes_per_unit=8)
    assert uniform.k == 192 and set(uniform.unit_counts().values()) == {8}
    assert uniform.steps_of(0) == [0, 12, 25, 37, 50, 62, 75, 87]
    rnd = Schedule.random(192, np.random.default_rng(0))
    assert rnd.k == 192 and rnd.mean_refreshes == 8
    assert all(rnd.mask()[:, 0])
    assert Schedule.random(192, np.random.default_rng(0)) == rnd
    assert Schedule.random(192, np.random.default_rng(1)) != rnd


def test_canonical_form_and_signature_ignore_order():
    pos = [(b, 0) for b in range(24)] + [(5, 40), (3, 7)]
    a, b = Schedule(pos), Schedule(list(reversed(pos)))
    assert a == b and a.signature() == b.signature()
    assert a.positions == tuple(sorted(pos))
    assert a.signature() != Schedule(pos[:-1]).signature()


def test_json_round_trip(tmp_path):
    s = Schedule.random(240, np.random.default_rng(3))
    s.save(tmp_path / "s.json")
    assert Schedule.load(tmp_path / "s.json") == s


def test_reference_evo_json_import(tmp_path):
    pairs = [[b, 0] for b in range(24)] + [[3 * 2 + 1, 50], [23, 99]]  # layers.2.CA step 50, layers.7.FFN step 99
    (tmp_path / "ref.json").write_text(json.dumps({"selected_block_timestep_pairs": pairs}))
    s = Schedule.load(tmp_path / "ref.json")
    assert s.k == 26 and s.steps_of(7) == [0, 50] and s.steps_of(23) == [0, 99]
    assert s.unit_counts()["layers.2.CA"] == 2


def test_table_import():
    lines = [f"layers.{i}.{k}: 0" for i in range(8) for k in ("SA", "CA", "FFN")]
    lines[0] = "layers.0.SA: 0, 12, 22  # comment"
    s = Schedule.from_table("\n".join(lines))
    assert s.steps_of(0) == [0, 12, 22] and s.k == 26
    assert Schedule.from_table(s.to_table()) == s


@pytest.mark.parametrize(
    "positions, message",
    [
        ([(b, 0) for b in range(24)] + [(24, 3)], "unit 24 out of range"),
        ([(b, 0) for b in range(24)] + [(0, 100)], "step 100 of unit layers.0.SA out of range"),
        ([(b, 0) for b in range(24)] + [(0, 5), (0, 5)], "duplicate position layers.0.SA step 5"),
        ([(b, 0) for b in range(23)] + [(23, 4)], "step 0 missing for 1 unit(s), e.g. layers.7.FFN"),
    ],
)
def test_validation_errors(positions, message):
    with pytest.raises(ScheduleError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Schedule(positions)


def test_wrong_k_and_bad_inputs(tmp_path):
    with pytest.raises(ScheduleError, match="expected K=30"):
        Schedule([(b, 0) for b in range(24)], k=30)
    with pytest.raises(ScheduleError, match=r"K=10 outside its valid range \[24, 2400\]"):
        Schedule.random(10, np.random.default_rng(0))
    with pytest.raises(ScheduleError, match="unknown unit name 'layers.0.MLP'"):
        Schedule.from_table("layers.0.MLP: 0")
    with pytest.raises(ScheduleError, match="layer 8 out of range"):
        Schedule.from_table("layers.8.SA: 0")
    (tmp_path / "cut.json").write_text('{"format": "evo_opt.schedule/1", "units": {"layers.0.SA": [0, 1')
    with pytest.raises(ScheduleError, match="malformed JSON"):
        Schedule.load(tmp_path / "cut.json")
    data = Schedule.uniform().to_dict()
    data["units"]["layers.0.SA"].append(99)
    data["k"] += 1
    (tmp_path / "edited.json").write_text(json.dumps(data))
    with pytest.raises(ScheduleError, match="signature does not match"):
        Schedule.load(tmp_path / "edited.json")
    with pytest.raises(ScheduleError, match="cannot read schedule"):
        Schedule.load(tmp_path / "absent.json")


def test_a_schedule_carries_its_lattice():
    """The solver travels with the schedule through its file, cuts and signature; a schedule naming none keeps the
    signature it always had (every committed schedule file's stored signature is checked on load)."""
    plain = Schedule.uniform(n_layers=2, n_steps=8, refreshes_per_unit=4)
    dpm = Schedule.uniform(n_layers=2, n_steps=8, refreshes_per_unit=4, solver="dpm++2m")
    assert dpm.positions == plain.positions and dpm.signature() != plain.signature() and dpm != plain
    assert "solver" not in plain.to_dict() and Schedule.from_dict(dpm.to_dict()) == dpm
    assert dpm.cut_to(9).solver == "dpm++2m" and dpm.random_subset(9, np.random.default_rng(0)).solver == "dpm++2m"
    assert Schedule.from_spec("steps:0,3@dpm++2m:8", n_layers=2) == Schedule.together([3], 2, 8, solver="dpm++2m")
    assert Schedule.from_spec("full@ddim:4", n_layers=2) == Schedule.full(2, 4, "ddim")
    # where it runs: its solver; else the policy's own sampler on its own lattice, DDIM on a shorter one
    assert (dpm.solver_on(2, 100), plain.solver_on(2, 8), plain.solver_on(2, 100)) == ("dpm++2m", None, "ddim")
    with pytest.raises(ScheduleError, match="names no solver and has more steps than the policy samples"):
        plain.solver_on(2, 4)
    with pytest.raises(ScheduleError, match=r"does not match the policy \(8 layers\)"):
        plain.solver_on(8, 8)
    with pytest.raises(ScheduleError, match="unknown solver 'euler'"):
        Schedule.full(2, 4, solver="euler")
    with pytest.raises(ScheduleError, match="expected @<solver>:<steps>"):
        Schedule.from_spec("uniform:2@dpm++2m", n_layers=2)


def test_every_committed_file_keeps_the_format_its_reader_expects():
    """A module's move must not rename the formats its files carry (once it did: every committed schedule was refused):
    each committed result with a ``format`` names a reader's, and every committed schedule file loads."""
    import json

    from evo_opt.analysis import certify, frontier_outputs
    from evo_opt.policy import schedule_formats as schedule

    formats = {schedule.FORMAT: 0, frontier_outputs.FORMAT: 0, certify.FORMAT: 0}
    for path in sorted((pathlib.Path(__file__).parents[1] / "docs" / "results").rglob("*.json")):
        data = json.loads(path.read_text())
        if not isinstance(data, dict) or "format" not in data:
            continue
        assert data["format"] in formats, path
        formats[data["format"]] += 1
        if data["format"] == schedule.FORMAT:
            Schedule.load(path)
    assert all(formats.values()), formats  # each kind is committed at least once
