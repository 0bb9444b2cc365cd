"""The README's Python tour runs as written, and its commands match .ci/run."""

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_python_tour_runs():
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert blocks, "README has a Python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    assert namespace["res"].status == "verified"
    np.testing.assert_allclose(namespace["mrc"].bandwidth(tol=0.05), [82.17, 32.87], atol=0.01)
    assert namespace["sim"].rms((35, 45)).shape == (8, 2)
    assert namespace["delay_independent_check"](namespace["cl"]).stable_for_all_delays


def test_ci_runs_the_readme_test_command():
    command = (
        'python3 -m venv .venv && .venv/bin/pip install -e ".[test]" && .venv/bin/ruff check . '
        "&& .venv/bin/ruff format --check . && .venv/bin/mypy && .venv/bin/pytest"
    )
    assert command in README
    assert command in (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "eidmrc reproduce f18 --out results" in README
