"""Shared fixtures. Plots are tested headless."""

import importlib.util
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from eidmrc_toolbox.examples import f18


@pytest.fixture(scope="session")
def f18_example():
    """The paper's F-18 scenario (immutable, so shared)."""
    return f18()


@pytest.fixture
def rng():
    """A fixed-seed generator."""
    return np.random.default_rng(20261212)


@pytest.fixture(autouse=True)
def _close_figures():
    """Plots are pyplot figures (inline in Jupyter): close them after each test."""
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


@pytest.fixture(scope="session")
def moments():
    """tests/moment_reference.py, exact moments of a linear SDE (importlib import mode)."""
    spec = importlib.util.spec_from_file_location(
        "moment_reference", Path(__file__).with_name("moment_reference.py")
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
