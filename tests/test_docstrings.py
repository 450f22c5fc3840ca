"""Every docstring example of the library runs and prints what it says (the examples are its first docs)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import hyperrl

MODULES = sorted(
    name for _, name, _ in pkgutil.walk_packages(hyperrl.__path__, prefix="hyperrl.") if not name.endswith("__main__")
)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} docstring examples of {name} failed"
