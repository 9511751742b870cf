"""The settings' types: every preset builds its Study, the YAML defaults the presets compose from are the types'
defaults (one set of defaults, not two that drift), and a bad value of each kind is one line naming it."""

import dataclasses

import pytest
from omegaconf import OmegaConf

from evo_opt.analysis.frontier_config import Frontier
from evo_opt.common.typed import validated
from evo_opt.objectives.protocol import Protocol
from evo_opt.search.config import Openloop, Study
from evo_opt.search.settings import CONF, check_study_settings, choices, study_preset
import evo_opt.studies as studies_pkg

PRESETS = choices(__import__("pathlib").Path(studies_pkg.__path__[0]))


def defaults(schema) -> dict:
    return dataclasses.asdict(schema())


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_builds_its_study_and_keeps_its_values(name):
    raw = study_preset(name)
    typed = check_study_settings(raw)
    assert dataclasses.asdict(typed) == defaults(Study) | OmegaConf.to_container(raw) | {
        "protocol": defaults(Protocol) | OmegaConf.to_container(raw.protocol)}


def disagreements(yaml: dict, typed: dict, prefix="") -> list[str]:
    """The keys a YAML block sets to another value than the types' default (its mandatory ``???`` left out)."""
    out = []
    for key, value in yaml.items():
        if isinstance(value, dict):
            out += disagreements(value, typed[key], f"{prefix}{key}.")
        elif value != "???" and value != typed[key]:
            out.append(f"{prefix}{key}: {value!r} != {typed[key]!r}")
    return out


def test_the_yaml_bases_hold_the_types_defaults():
    base = OmegaConf.to_container(OmegaConf.load(studies_pkg.__path__[0] + "/_base.yaml"))
    base.pop("defaults", None)
    assert disagreements(base, defaults(Study)) == []
    assert OmegaConf.to_container(OmegaConf.load(CONF / "config.yaml").openloop) == defaults(Openloop)
    assert OmegaConf.to_container(OmegaConf.load(CONF / "frontier.yaml").frontier) == defaults(Frontier)


def test_the_check_of_the_yaml_bases_can_fail():
    assert disagreements({"protocol": {"quick_episodes": 21}}, defaults(Study)) == ["protocol.quick_episodes: 21 != 20"]


@pytest.mark.parametrize("node, message", [
    ({"quick_episodes": "ten"}, "protocol.quick_episodes='ten': expected a positive integer up to 100000"),
    ({"quick_episodes": True}, "protocol.quick_episodes=True: expected a positive integer up to 100000"),
    ({"env_workers": -1}, "protocol.env_workers=-1: expected an integer >= 0"),
    ({"noise": "shared"}, "protocol.noise='shared': expected batch or episode"),
    ({"formal_episodes": 50, "formal_chunks": 3}, "protocol.formal_chunks=3: expected a positive integer that divides formal_episodes (50)"),
    ({"quick_episode": 20}, "protocol.quick_episode: unknown setting (expected one of quick_episodes,"),
])
def test_a_bad_protocol_setting_is_one_line_naming_it(node, message):
    with pytest.raises(ValueError) as caught:
        validated(Protocol, node, "protocol.")
    assert str(caught.value).startswith(message) and "\n" not in str(caught.value)


def test_a_good_node_converts_as_the_types_say():
    protocol = validated(Protocol, {"quick_episodes": "25", "batch_size": None}, "protocol.")
    assert protocol == Protocol(quick_episodes=25) and isinstance(protocol.quick_episodes, int)
    assert validated(Frontier, {"auto": {"speedups": [8, 16]}}, "frontier.").auto.speedups == [8.0, 16.0]
