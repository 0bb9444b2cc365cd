"""Every tutorial runs as a notebook in a Jupyter kernel, in quick mode, and shows its figures.

The percent scripts are converted with jupytext and executed with nbclient, as Jupyter
runs them (inline matplotlib backend). A code cell that draws must show a figure inline
(an ``image/png`` output), and no cell may show a figure only as its text repr
(``<Figure size ...>``). The numerical checks live in each tutorial's own assert cells.
"""

import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
jupytext = pytest.importorskip("jupytext")
nbclient = pytest.importorskip("nbclient")

TUTORIALS = sorted((Path(__file__).parent.parent / "tutorials").glob("[0-9]*.py"))
# calls that draw: the toolbox's plot_* functions, python-control's *_plot, pyplot figures
DRAWS = re.compile(r"\bplot_\w+\(|\b\w+_plot\(|\bplt\.(subplots|figure|plot)\(")


def test_tutorials_exist():
    stems = [p.stem for p in TUTORIALS]
    assert stems[:5] == [
        "01_frequency_design",
        "02_lmi_design",
        "03_simulation_monte_carlo",
        "04_reproduce_paper",
        "05_design_your_plant",
    ]


def test_draw_detection_is_not_vacuous():
    assert DRAWS.search("cplt = plot_lowpass(mrc)")
    assert DRAWS.search("control.bode_plot(sys)")
    assert DRAWS.search("fig, ax = plt.subplots(2)")
    assert not DRAWS.search("from eidmrc_toolbox.plots import (\n    plot_lowpass,\n)")


def _draws(source: str) -> bool:
    # imports and comments name plot functions without calling them
    code = "\n".join(
        line
        for line in source.splitlines()
        if not line.lstrip().startswith(("#", "from ", "import ")) and "import" not in line
    )
    return bool(DRAWS.search(code))


@pytest.mark.parametrize("path", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorial_executes_as_a_notebook_with_inline_figures(path, tmp_path, monkeypatch):
    text = path.read_text(encoding="utf-8")
    assert "# %%" in text, "tutorials are percent-format scripts"
    monkeypatch.setenv("EIDMRC_QUICK", "1")
    monkeypatch.setenv("EIDMRC_OUT", str(tmp_path / "out"))  # tutorials write files here
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend
    nb = jupytext.reads(text, fmt="py:percent")
    work = tmp_path / "cwd"
    work.mkdir()
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(work)}}
    )
    client.execute()
    assert list(work.iterdir()) == [], "tutorials must not write to the working folder"
    problems, drawing = figure_problems(nb)
    assert not problems, "\n\n".join(problems)
    assert drawing > 0, "every tutorial draws at least one figure"


def figure_problems(nb) -> tuple[list[str], int]:
    """Cells that draw without an inline figure, or show a figure as text; and the drawing count."""
    problems, drawing = [], 0
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        outputs = cell.get("outputs", [])
        # an inline figure carries image/png beside its text/plain "<Figure size ...>"
        texts = [
            o.get("text", "") + str(o.get("data", {}).get("text/plain", ""))
            for o in outputs
            if "image/png" not in o.get("data", {})
        ]
        if any("<Figure size" in t for t in texts):
            problems.append(f"a figure shown as text, not inline, in:\n{cell.source[:300]}")
        if _draws(cell.source):
            drawing += 1
            if not any("image/png" in o.get("data", {}) for o in outputs):
                problems.append(f"no inline figure in a cell that draws:\n{cell.source[:300]}")
    return problems, drawing


def test_figure_check_catches_text_figures_and_missing_images():
    new = nbformat.v4.new_output
    figure = new("display_data", data={"image/png": "...", "text/plain": "<Figure size 6x4>"})
    as_text = new("execute_result", data={"text/plain": "<Figure size 640x480>"}, execution_count=1)
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell("cplt = plot_lowpass(mrc)", outputs=[figure]),
        nbformat.v4.new_code_cell("fig = plot_tracking(runs).figure\nfig", outputs=[as_text]),
        nbformat.v4.new_code_cell("control.bode_plot(sys)", outputs=[]),
        nbformat.v4.new_code_cell("x = 1", outputs=[]),
    ]
    problems, drawing = figure_problems(nb)
    assert drawing == 3 and len(problems) == 3  # text figure, and two cells without an image
