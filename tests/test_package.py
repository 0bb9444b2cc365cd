"""The public namespace: every exported name resolves, and cvxpy loads only on demand."""

import ast
import importlib.metadata
import subprocess
import sys
from pathlib import Path

import eidmrc_toolbox
import eidmrc_toolbox.plots


def test_every_exported_name_resolves():
    for module in (eidmrc_toolbox, eidmrc_toolbox.plots):
        for name in module.__all__:
            assert getattr(module, name) is not None, name
    assert eidmrc_toolbox.design_eid_mrc.__name__ == "design_eid_mrc"
    assert "design_eid_mrc" in dir(eidmrc_toolbox)


def test_dir_lists_the_public_names_and_not_the_modules_own_imports():
    import importlib

    shown = set(dir(eidmrc_toolbox))
    assert set(eidmrc_toolbox.__all__) <= shown
    assert not shown & {"Any", "sys", "types", "importlib", "annotations", "TYPE_CHECKING"}
    assert not [n for n in shown if n.startswith("_") and n != "__version__"]
    for name in shown - set(eidmrc_toolbox.__all__) - {"__version__"}:
        importlib.import_module(f"eidmrc_toolbox.{name}")  # each listed subpackage exists


def test_import_does_not_pull_in_cvxpy():
    code = "import sys, eidmrc_toolbox; print('cvxpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_unknown_attribute_raises_attribute_error():
    try:
        eidmrc_toolbox.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:  # pragma: no cover
        raise AssertionError("expected AttributeError")


def test_design_package_names_resolve_and_verify_is_the_function():
    import eidmrc_toolbox.design as design

    for name in design.__all__:
        assert getattr(design, name) is not None, name
    assert callable(design.verify) and design.verify.__module__.endswith(".verification")
    assert eidmrc_toolbox.verify is design.verify


APPS = {"cli", "study_cli", "reproduce", "frequency_report", "plots", "examples"}


def _imported_modules(path):
    """Relative package imports of one source file, as top-level package module names."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    depth = len(path.relative_to(PACKAGE).parts) - 1  # 0 for top-level modules
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            parts = path.relative_to(PACKAGE).parts[:-1]
            base = list(parts[: len(parts) - (node.level - 1)]) if node.level - 1 <= depth else []
            target = [*base, *(node.module.split(".") if node.module else [])]
            names = [a.name for a in node.names] if not node.module else []
            for t in [target] if node.module else [[*base, n] for n in names]:
                if t:
                    out.add(t[0])
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("eidmrc_toolbox."):
                    out.add(a.name.split(".")[1])
    return out


PACKAGE = Path(eidmrc_toolbox.__file__).parent


def test_core_modules_import_no_app():
    """The apps (cli, reproduce, frequency_report, plots, examples) sit on the core, never under."""
    offenders = {}
    for path in PACKAGE.rglob("*.py"):
        top = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
        if top in APPS or top == "__init__":
            continue
        bad = _imported_modules(path) & APPS
        if bad:
            offenders[str(path.relative_to(PACKAGE))] = sorted(bad)
    assert offenders == {}


def test_the_checker_sees_an_app_import():
    assert "plots" in _imported_modules(PACKAGE / "cli.py")
    assert "examples" in _imported_modules(PACKAGE / "reproduce.py")


def test_typed_package_with_one_version():
    assert (PACKAGE / "py.typed").is_file()
    assert importlib.metadata.version("eidmrc-toolbox") == eidmrc_toolbox.__version__


HEAVY = ("control", "cvxpy", "matplotlib", "scipy.signal", "dask", "numba")
LIGHT = ("numpy",)  # not needed to answer --help


def _heavy_modules_after(code: str) -> list[str]:
    """The heavy modules a fresh interpreter has loaded after running ``code``."""
    report = f"import sys; print(','.join(m for m in {HEAVY + LIGHT!r} if m in sys.modules))"
    done = subprocess.run(
        [sys.executable, "-c", f"{code}\n{report}"], capture_output=True, text=True, check=True
    )
    last_line = done.stdout.rstrip("\n").rsplit("\n", 1)[-1]
    return [m for m in last_line.split(",") if m]


def test_import_loads_no_heavy_module():
    assert _heavy_modules_after("import eidmrc_toolbox") == []  # not even numpy
    # and the first use of a name does load what it needs (the check can see a module)
    code = "import eidmrc_toolbox; from eidmrc_toolbox.examples import f18; f18().mrc.lowpass()"
    assert "control" in _heavy_modules_after(code)  # a control system: python-control


def test_the_numeric_path_loads_neither_control_nor_cvxpy_nor_matplotlib():
    # what `eidmrc reproduce` simulates and analyses in its main process (issue 13g)
    code = (
        "from eidmrc_toolbox.examples import f18\n"
        "from eidmrc_toolbox import closed_loop, delay_spectrum, simulate, simulate_sdo\n"
        "import eidmrc_toolbox.cli, eidmrc_toolbox.reproduce\n"
        "ex = f18(t_final=0.5)\n"
        "simulate(ex, ex.paper_gains, dt=1e-3, n_paths=1, seed=1, engine='loop')\n"
        "simulate_sdo(ex, ex.sdo, dt=1e-3, n_paths=1, seed=1, engine='loop')\n"
        "delay_spectrum(closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains), count=2)\n"
    )
    assert _heavy_modules_after(code) == ["numpy"]


def test_command_line_help_and_version_load_no_heavy_module():
    code = (
        "import contextlib, io\n"
        "from eidmrc_toolbox.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    codes = [main(['--help']), main(['--version'])]\n"
        "    codes += [main([c, '--help']) for c in ('reproduce', 'design', 'simulate',\n"
        "              'check', 'example-config', 'ensemble', 'study')]\n"
        "assert codes == [0] * 9, codes\n"
    )
    assert _heavy_modules_after(code) == []


def test_functions_named_like_their_modules_survive_the_module_import():
    # importing eidmrc_toolbox.simulate binds the module as the package's attribute
    # `simulate`, which must stay the function (as with the former eager imports)
    code = (
        "import types, eidmrc_toolbox as e\n"
        "import eidmrc_toolbox.simulate, eidmrc_toolbox.closed_loop, eidmrc_toolbox.loop_response\n"
        "names = ('simulate', 'closed_loop', 'loop_response')\n"
        "print(all(isinstance(getattr(e, n), types.FunctionType) for n in names))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "True"
    assert eidmrc_toolbox.simulate is sys.modules["eidmrc_toolbox.simulate"].simulate


def test_lazy_table_matches_the_type_checking_imports_and_all():
    """mypy and IDEs read the ``if TYPE_CHECKING:`` imports, the package ``_SUBMODULES``."""
    tree = ast.parse((PACKAGE / "__init__.py").read_text(encoding="utf-8"))
    guarded = next(
        n
        for n in tree.body
        if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING"
    )
    typed = {
        a.name: node.module
        for node in guarded.body
        if isinstance(node, ast.ImportFrom)
        for a in node.names
    }
    assert typed == eidmrc_toolbox._LAZY
    eager = {
        a.name
        for node in tree.body
        if isinstance(node, ast.ImportFrom) and node.module == "errors"
        for a in node.names
    }
    assert set(eidmrc_toolbox.__all__) == set(typed) | eager
    assert len(eidmrc_toolbox.__all__) == len(set(eidmrc_toolbox.__all__))
