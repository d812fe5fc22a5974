"""The examples in the production code's docstrings run and hold (``>>>`` lines are tests too)."""
from __future__ import annotations

import doctest
import importlib

import pytest

from tests.test_layers import modules

WITH_EXAMPLES = sorted(name for name, path in modules().items() if ">>>" in path.read_text())


def test_some_modules_have_examples():
    assert len(WITH_EXAMPLES) >= 5, WITH_EXAMPLES


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_doctests(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS,
                             raise_on_error=False, verbose=False)
    assert result.attempted > 0, f"{name}: no example ran"
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed"
