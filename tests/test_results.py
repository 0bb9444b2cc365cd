"""Readable results: short reprs, HTML tables, printable summaries, python-control and JSON out."""

import json

import control
import numpy as np
import pytest

from eidmrc_toolbox import InputError
from eidmrc_toolbox.cli import main
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.gains import Gains
from eidmrc_toolbox.sdo import simulate_sdo
from eidmrc_toolbox.simulate import simulate, simulate_ensemble


@pytest.fixture(scope="module")
def run():
    ex = f18(t_final=0.3)
    return simulate(ex, ex.paper_gains, dt=1e-3, n_paths=3, seed=11)


def test_reprs_are_short_and_tables_name_the_signals(run):
    ex = f18(t_final=0.3)
    sdo = simulate_sdo(ex, ex.sdo, dt=1e-3, seed=1)
    for obj in (run, sdo, ex.paper_gains):
        assert len(repr(obj)) < 1000
        assert "<table>" in obj._repr_html_()
    text = run.summary()
    assert "e_alpha [deg]" in text and "deltaPTV [deg]" in text and "paths     3" in text
    # the RMS column is the mean over paths of each path's RMS over the whole run
    row = next(line for line in text.splitlines() if "e_q [deg/s]" in line)
    expected = np.sqrt((run.e[:, :, 1] ** 2).mean(axis=0)).mean()
    assert float(row.split()[-2]) == pytest.approx(expected, rel=1e-3)


def test_ensemble_statistics_repr_and_summary():
    ex = f18(t_final=0.3)
    st = simulate_ensemble(ex, ex.paper_gains, dt=1e-3, n_paths=3, seed=2, windows=[(0.1, 0.3)])
    assert len(repr(st)) < 1000 and "3 paths" in repr(st)
    row = st.summary().splitlines()[-1]
    assert row.split()[:2] == ["[0.1,", "0.3)"]
    rms_mean = st.rms["e"][0].mean(axis=0)
    np.testing.assert_allclose([float(v) for v in row.split()[2:4]], rms_mean, rtol=1e-3)
    assert "<pre>" in st._repr_html_()


def test_to_time_response_is_drawn_by_python_control(run):
    resp = run.to_time_response(path=2)
    assert isinstance(resp, control.TimeResponseData)
    assert resp.output_labels == ["alpha", "q", "e_alpha", "e_q", "deltaE", "deltaPTV"]
    assert resp.input_labels == ["r_alpha", "r_q", "wd[0]", "wd[1]"]
    np.testing.assert_array_equal(resp.time, run.t)
    np.testing.assert_array_equal(resp.outputs[1], run.x[:, 2, 1])
    np.testing.assert_array_equal(resp.outputs[5], run.u[:, 2, 1])
    np.testing.assert_array_equal(resp.inputs[0], run.r[:, 2, 0])
    cplt = control.time_response_plot(resp)
    assert isinstance(cplt, control.ControlPlot)
    np.testing.assert_array_equal(cplt.lines[0, 0][0].get_ydata(), run.x[:, 2, 0])
    sub = run.to_time_response(0, signals=["u"])
    assert sub.noutputs == 2
    for bad, argument in (({"path": 3}, "path"), ({"signals": ["nope"]}, "signals")):
        with pytest.raises(InputError) as err:
            run.to_time_response(**bad)
        assert err.value.argument == argument


def test_gains_json_round_trip_is_exact_and_checked(tmp_path):
    rng = np.random.default_rng(3)
    g = Gains(
        Ko=rng.normal(size=(2, 3)) * 1e5, Km=rng.normal(size=(2, 1)), L=rng.normal(size=(3, 4))
    )
    back = Gains.from_json(g.to_json(tmp_path / "g.json"))
    for source in (tmp_path / "g.json", str(tmp_path / "g.json"), json.loads(g.to_json())):
        back = Gains.from_json(source)
        for key in ("Ko", "Km", "L"):
            np.testing.assert_array_equal(getattr(back, key), getattr(g, key))  # bit for bit
    (tmp_path / "latin1.json").write_bytes(b"\xff\xfe{")
    missing = str(tmp_path / "missing.json")
    deep = "[" * 100_000 + "]" * 100_000
    for bad in (
        '{"gains": {"Ko": [[1.0]]}}',
        "not json",
        3.0,
        tmp_path / "latin1.json",  # not UTF-8
        missing,
        deep,  # RecursionError in json
        tmp_path,  # a folder
        "x" * 10_000,  # too long for a file name
    ):
        with pytest.raises(InputError) as err:
            Gains.from_json(bad)
        assert err.value.argument == "source"
    with pytest.raises(InputError, match="neither JSON text nor an existing file"):
        Gains.from_json(missing)


def test_a_design_saved_by_the_cli_loads_with_the_same_gains(tmp_path):
    from eidmrc_toolbox.design import design_eid_mrc

    out = tmp_path / "gains.json"
    assert main(["design", "--example", "f18", "--out", str(out)]) == 0
    loaded = Gains.from_json(out)
    written = json.loads(out.read_text())["gains"]
    np.testing.assert_array_equal(loaded.Km, written["Km"])
    ex = f18()
    direct = design_eid_mrc(ex.plant, ex.mrc, ex.eid, **ex.paper_parameters.as_kwargs()).gains
    for key in ("Ko", "Km", "L"):
        np.testing.assert_allclose(getattr(loaded, key), getattr(direct, key), rtol=1e-9)


@pytest.fixture(scope="module")
def f18_analyses():
    """Every analysis result type of the toolbox on the paper's F-18 loop."""
    from eidmrc_toolbox.closed_loop import closed_loop
    from eidmrc_toolbox.delay_margin import delay_margins, period_margin
    from eidmrc_toolbox.frequency import cutoff_tradeoff, harmonic_precision
    from eidmrc_toolbox.loop_response import harmonic_tracking, loop_response, loop_shape
    from eidmrc_toolbox.spectrum import delay_independent_check, delay_spectrum

    ex = f18()
    loop = (ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    cl = closed_loop(*loop)
    shape = loop_shape(*loop)
    return {
        "LoopShape": shape,
        "ChannelMargins": shape.channels[0],
        "LoopResponse": loop_response(*loop),
        "HarmonicTracking": harmonic_tracking(*loop, harmonics=20),
        "DelaySpectrum": delay_spectrum(cl, count=40),
        "DelayIndependentResult": delay_independent_check(cl),
        "DelayMargins": delay_margins(cl),
        "PeriodMargin": period_margin(cl),
        "HarmonicPrecision": harmonic_precision(ex.mrc, harmonics=20),
        "CutoffTradeoff": cutoff_tradeoff(ex.mrc.period, [250.0, 100.0], harmonics=20),
    }


@pytest.mark.parametrize(
    "name",
    [
        "LoopShape",
        "ChannelMargins",
        "LoopResponse",
        "HarmonicTracking",
        "DelaySpectrum",
        "DelayIndependentResult",
        "DelayMargins",
        "PeriodMargin",
        "HarmonicPrecision",
        "CutoffTradeoff",
    ],
)
def test_analysis_reprs_are_short(f18_analyses, name):
    obj = f18_analyses[name]
    assert type(obj).__name__ == name
    assert len(repr(obj)) < 1000
    html = getattr(obj, "_repr_html_", lambda: "")()
    assert len(html) < 20_000


def _cell(html: str, header: str) -> str:
    """The table cell right after the row header ``header``."""
    return html.split(f"<th>{header}</th><td>", 1)[1].split("</td>", 1)[0]


def test_loop_shape_html_and_summary_show_the_margins(f18_analyses):
    shape = f18_analyses["LoopShape"]
    html = shape._repr_html_()
    # independent of the margin code: sigma_max of S and of S - T = 2S - I on the grid
    S = np.moveaxis(shape.S.frdata, -1, 0)
    sigma_S = np.linalg.norm(S, 2, axis=(1, 2))
    sigma_ST = np.linalg.norm(2 * S - np.eye(2), 2, axis=(1, 2))
    disk = _cell(html, "disk margin").split()
    assert float(disk[0]) == pytest.approx(2 / sigma_ST.max(), rel=1e-3)
    assert float(disk[2]) == pytest.approx(shape.omega[np.argmax(sigma_ST)], rel=1e-3)
    peak = _cell(html, "peak |S|").split()
    assert float(peak[0]) == pytest.approx(sigma_S.max(), rel=1e-3)
    assert float(peak[2]) == pytest.approx(shape.omega[np.argmax(sigma_S)], rel=1e-3)
    assert float(_cell(html, "input delay margin").split()[0]) == pytest.approx(
        shape.input_delay_margin, rel=1e-3
    )
    assert float(_cell(html, "T bandwidth").split()[0]) == pytest.approx(
        shape.bandwidth_T, rel=1e-3
    )
    assert f"{shape.omega.size} frequencies" in html
    # one row per channel: gain margin, where, phase margin, where, delay margin
    rows = html.split("</th></tr>")[-1].split("</table>")[0].split("</tr>")[:-1]
    assert len(rows) == len(shape.channels) == 2
    for row, c in zip(rows, shape.channels, strict=True):
        cells = [float(v.split("</td>")[0]) for v in row.split("<td>")[1:]]
        expected = [c.channel, c.gain_margin, c.phase_crossover, c.phase_margin]
        expected += [c.gain_crossover, c.delay_margin]
        np.testing.assert_allclose(cells, expected, rtol=1e-3)
    text = shape.summary()
    assert text.splitlines()[0] == "LoopShape"
    assert _cell(html, "disk margin") in text and "delay margin (s)" in text
    assert f"{shape.disk_margin:.4g}" in repr(shape) and f"{shape.peak_S:.4g}" in repr(shape)


def test_strict_json_writes_non_finite_floats_as_strings_and_reads_them_back():
    from eidmrc_toolbox._json import from_json_ready, json_ready

    data = {"a": (1.0, np.inf), "b": [np.float32("nan"), -np.inf, 2], "c": {"d": "x"}}
    text = json.dumps(json_ready(data), allow_nan=False)  # strict: would raise on NaN
    assert json.loads(text) == {"a": [1.0, "inf"], "b": ["nan", "-inf", 2], "c": {"d": "x"}}
    back = from_json_ready(json.loads(text))
    assert back["a"] == [1.0, np.inf] and np.isnan(back["b"][0]) and back["b"][1:] == [-np.inf, 2]
