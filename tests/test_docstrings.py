"""Every public function and class documents each of its parameters (numpydoc), like
python-control's docstring test: names in ``__all__`` of the package and its modules."""

import dataclasses
import importlib
import inspect
import pkgutil

import pytest

import eidmrc_toolbox

SECTIONS = ("Parameters", "Other Parameters", "Attributes")


def public_modules():
    names = ["eidmrc_toolbox"]
    for info in pkgutil.walk_packages(eidmrc_toolbox.__path__, "eidmrc_toolbox."):
        if not info.name.rsplit(".", 1)[-1].startswith("_"):
            names.append(info.name)
    return sorted(names)


def public_objects():
    seen, out = set(), []
    for name in public_modules():
        module = importlib.import_module(name)
        for attr in getattr(module, "__all__", ()):
            obj = getattr(module, attr)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if not getattr(obj, "__module__", "").startswith("eidmrc_toolbox"):
                continue
            key = (obj.__module__, obj.__qualname__)
            if key not in seen:
                seen.add(key)
                out.append(pytest.param(obj, id=f"{obj.__module__}.{obj.__qualname__}"))
    return out


def documented_names(doc: str) -> set[str]:
    """Names on the ``name : type`` (or ``a, b : type``) lines of the parameter sections."""
    names: set[str] = set()
    lines = inspect.cleandoc(doc).splitlines()
    section = None
    for i, line in enumerate(lines):
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if nxt and set(nxt.strip()) == {"-"} and len(nxt.strip()) >= 3:
            section = line.strip()
            continue
        if section not in SECTIONS or line.startswith(" ") or not line.strip():
            continue
        if set(line.strip()) == {"-"}:  # the section's underline
            continue
        head = line.split(" : ")[0]
        names |= {n.strip().lstrip("*") for n in head.split(",")}
    return names


def expected_names(obj) -> list[str]:
    if inspect.isclass(obj):
        if dataclasses.is_dataclass(obj):
            return [f.name for f in dataclasses.fields(obj) if f.init]
        if "__init__" not in vars(obj):
            return []
        target = obj.__init__
    else:
        target = obj
    params = inspect.signature(target).parameters.values()
    return [p.name for p in params if p.name not in ("self", "cls")]


@pytest.mark.parametrize("obj", public_objects())
def test_every_parameter_is_documented(obj):
    doc = inspect.getdoc(obj) or ""
    assert doc.strip(), "no docstring"
    if inspect.isclass(obj) and "__init__" in vars(obj) and not dataclasses.is_dataclass(obj):
        doc += "\n" + (inspect.getdoc(obj.__init__) or "")
    missing = [n for n in expected_names(obj) if n not in documented_names(doc)]
    assert not missing, f"parameters not documented: {missing}"


def test_the_checker_finds_a_missing_parameter():
    def f(a, b, *args, **kwargs):
        """Do.

        Parameters
        ----------
        a, b : float
            Numbers.
        *args
            More.
        """

    assert documented_names(f.__doc__) == {"a", "b", "args"}
    assert "kwargs" not in documented_names(f.__doc__)
