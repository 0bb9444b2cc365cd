"""The public namespace: every exported name resolves, and cvxpy loads only on demand."""

import subprocess
import sys

import eidmrc_toolbox
import eidmrc_toolbox.plots


def test_every_exported_name_resolves():
    for module in (eidmrc_toolbox, eidmrc_toolbox.plots):
        for name in module.__all__:
            assert getattr(module, name) is not None, name
    assert eidmrc_toolbox.design_eid_mrc.__name__ == "design_eid_mrc"
    assert "design_eid_mrc" in dir(eidmrc_toolbox)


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
