"""The doctests of samplers/ and objectives/: they install as evo_opt.samplers and evo_opt.objectives, outside the
evo_opt/ folder that pytest's --doctest-modules collects, so they are run here from the installed modules."""

import doctest
import importlib
import pkgutil

import pytest

import evo_opt.objectives
import evo_opt.samplers

MODULES = [f"{package.__name__}.{m.name}" for package in (evo_opt.samplers, evo_opt.objectives)
           for m in pkgutil.iter_modules(package.__path__)]


@pytest.mark.parametrize("name", MODULES)
def test_doctests_pass(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0


def test_the_modules_with_examples_are_among_them():
    """(So a layout change that loses the modules shows here instead of passing with nothing run.)"""
    ran = {name: doctest.testmod(importlib.import_module(name)).attempted for name in MODULES}
    assert {n for n, attempted in ran.items() if attempted} >= {"evo_opt.samplers.fixed_cardinality",
                                                                 "evo_opt.samplers.encodings",
                                                                 "evo_opt.objectives.openloop_pruner"}
