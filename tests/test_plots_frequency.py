"""Frequency plots, headless: the plotted data are the analytic responses."""

import json
import warnings
from pathlib import Path

import control
import matplotlib.pyplot as plt
import numpy as np
import pytest

from eidmrc_toolbox import (
    MRC,
    EIDFilter,
    InputError,
    PadeRangeWarning,
    Scenario,
    StochasticPlant,
)
from eidmrc_toolbox.frequency import cutoff_tradeoff
from eidmrc_toolbox.frequency_report import main, summary_text, write_frequency_report
from eidmrc_toolbox.mrc import pade_validity
from eidmrc_toolbox.plots.frequency import (
    plot_cutoff_tradeoff,
    plot_eid_filter,
    plot_internal_model,
    plot_lowpass,
)

W = np.logspace(-1, 3, 200)


def same_phase_deg(plotted, expected_rad):
    """python-control may shift the unwrapped phase by multiples of 360 deg."""
    diff = np.asarray(plotted) - np.degrees(expected_rad)
    return np.allclose((diff + 180.0) % 360.0 - 180.0, 0.0, atol=1e-8)


def vertical_lines(ax):
    return [ln.get_xdata()[0] for ln in ax.get_lines() if np.ptp(ln.get_xdata()) == 0]


def test_lowpass_bode_data_and_band_markers(f18_example):
    mrc = f18_example.mrc
    before = plt.get_fignums()
    cplt = plot_lowpass(mrc, W)
    assert len(plt.get_fignums()) == len(before) + 1  # a pyplot figure: inline in Jupyter
    mag, phase = cplt.lines[0, 0], cplt.lines[1, 0]
    assert len(mag) == 2
    for i, wm in enumerate([250.0, 100.0]):
        np.testing.assert_allclose(mag[i].get_xdata(), W)
        np.testing.assert_allclose(mag[i].get_ydata(), wm / np.abs(1j * W + wm), rtol=1e-12)
        assert same_phase_deg(phase[i].get_ydata(), -np.arctan(W / wm))
    np.testing.assert_allclose(sorted(vertical_lines(cplt.axes[0, 0])), sorted(mrc.bandwidth()))
    assert "Mrc[0], wm = 250" in [t.get_text() for t in cplt.axes[0, 0].get_legend().texts]


def test_lowpass_bode_full_matrix_grid():
    wm = np.array([[2.0, 1.0], [-0.5, 3.0]])
    cplt = plot_lowpass(MRC(1.0, wm), W)
    assert cplt.lines.shape == (4, 2)
    ref = np.array([wm @ np.linalg.inv(1j * x * np.eye(2) + wm) for x in W])
    np.testing.assert_allclose(cplt.lines[0, 1][0].get_ydata(), np.abs(ref[:, 0, 1]), rtol=1e-10)
    np.testing.assert_allclose(cplt.lines[2, 0][0].get_ydata(), np.abs(ref[:, 1, 0]), rtol=1e-10)
    assert same_phase_deg(cplt.lines[3, 1][0].get_ydata(), np.angle(ref[:, 1, 1]))


def test_eid_filter_bode_data(f18_example):
    cplt = plot_eid_filter(f18_example.eid, W)
    mag = cplt.lines[0, 0]
    np.testing.assert_allclose(mag[0].get_ydata(), 100.0 / np.abs(1j * W + 101.0), rtol=1e-12)
    np.testing.assert_allclose(mag[1].get_ydata(), 50.0 / np.abs(1j * W + 51.0), rtol=1e-12)
    default = plot_eid_filter(EIDFilter.first_order([1.0, 2.0, 3.0], leak=0.0))
    assert len(default.lines[0, 0]) == 3
    assert default.lines[0, 0][0].get_xdata()[0] == pytest.approx(0.01)


def test_internal_model_bode_exact_pade_and_validity_marker(f18_example):
    mrc = f18_example.mrc
    w = mrc.frequency_grid(points=100, upper=20 * np.pi)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the plot shows the invalid range, it does not warn
        cplt = plot_internal_model(mrc, w, order=12)
    mag = cplt.lines[0, 0]
    assert len(mag) == 4  # (exact, Padé) per channel
    exact = 1.0 / (1.0 - 250.0 / (1j * w + 250.0) * np.exp(-2j * w))
    np.testing.assert_allclose(mag[0].get_ydata(), np.abs(exact), rtol=1e-10)
    with pytest.warns(PadeRangeWarning):
        pade = mrc.internal_model("pade", order=12)(1j * w)[1, 1]
    np.testing.assert_allclose(mag[3].get_ydata(), np.abs(pade), rtol=1e-10)
    assert mag[3].get_linestyle() == "--" and mag[3].get_color() == mag[2].get_color()
    for ax in cplt.axes[:, 0]:
        assert vertical_lines(ax) == [pytest.approx(pade_validity(12, 2.0))]
    only_exact = plot_internal_model(mrc, w, order=None)
    assert len(only_exact.lines[0, 0]) == 2 and vertical_lines(only_exact.axes[0, 0]) == []


def test_cutoff_tradeoff_plot_data():
    table = cutoff_tradeoff(2.0, [25.0, 100.0, 250.0], harmonics=4)
    cplt = plot_cutoff_tradeoff(table)
    assert isinstance(cplt, control.ControlPlot) and cplt.axes.shape == (1, 2)
    fig = cplt.figure
    att_lines, lag_lines = fig.axes[0].get_lines(), fig.axes[1].get_lines()
    assert len(att_lines) == 3 and fig.axes[0].get_yscale() == "log"
    for row in range(3):
        np.testing.assert_array_equal(att_lines[row].get_xdata(), [1, 2, 3, 4])
        np.testing.assert_allclose(att_lines[row].get_ydata(), table.attenuation[row])
        np.testing.assert_allclose(lag_lines[row].get_ydata(), np.degrees(table.phase_lag[row]))
    labels = [t.get_text() for t in fig.axes[0].get_legend().texts]
    assert labels[2].startswith("wm = 250 (w_c = 82.2 rad/s")


def test_plots_save_headless(tmp_path, f18_example):
    out = tmp_path / "lp.png"
    plot_lowpass(f18_example.mrc).figure.savefig(out)
    assert out.stat().st_size > 10_000


def test_plots_reject_bad_input(f18_example):
    for call, argument in [
        (lambda: plot_lowpass("mrc"), "mrc"),
        (lambda: plot_lowpass(f18_example.mrc, [-1.0, 1.0]), "omega"),
        (lambda: plot_eid_filter(f18_example.mrc), "eid"),
        (lambda: plot_internal_model(f18_example.mrc, [2.0, 1.0]), "omega"),
        (lambda: plot_internal_model(f18_example.mrc, [1.0, 2.0], order=20), "order"),
        (lambda: plot_cutoff_tradeoff({"cutoffs": [1.0]}), "table"),
    ]:
        with pytest.raises(InputError) as info:
            call()
        assert info.value.argument == argument


# the report -------------------------------------------------------------------------
def test_frequency_report_for_f18(tmp_path, f18_example):
    summary = write_frequency_report(f18_example, tmp_path, points=100)
    for key in ("mrc_bode", "eid_filter_bode", "internal_model_bode", "cutoff_tradeoff"):
        assert Path(summary["files"][key]).stat().st_size > 10_000
    assert json.loads((tmp_path / "frequency_report.json").read_text()) == json.loads(
        json.dumps(summary)
    )
    np.testing.assert_allclose(
        summary["bandwidth"]["omega"], np.array([250.0, 100.0]) * np.sqrt(1 / 0.95**2 - 1)
    )
    pade = summary["pade"]
    assert pade["order_needed_for_cutoff"] is None and pade["cutoff_wP"] == 500.0
    assert [v["omega_max"] for v in pade["validity"]] == [
        pade_validity(n, 2.0) for n in range(1, 13)
    ]
    dc = summary["dc_gain"]
    np.testing.assert_allclose(dc["Fe"], np.diag([100 / 101, 50 / 51]))
    np.testing.assert_allclose(dc["Mrc"], np.eye(2), atol=1e-14)
    assert dc["estimation_loop_stable"] and dc["estimation_loop_state_effect_error"] < 2e-3
    np.testing.assert_allclose(
        summary["harmonic_precision"]["gain"][0], np.abs(1j * np.pi + np.array([250, 100])) / np.pi
    )
    assert 250.0 in summary["cutoff_tradeoff"]["cutoffs"]
    assert "no Padé order <= 12" in summary_text(summary)


def test_frequency_report_other_scenario_and_cli(tmp_path, capsys):
    plant = StochasticPlant(np.diag([-1.0, -2.0, -3.0]), [[1.0], [0.0], [1.0]], np.eye(3)[:2])
    scenario = Scenario(
        plant=plant, mrc=MRC(1.0, [2.0, 3.0, 4.0]), eid=EIDFilter.first_order(20.0), name="s3"
    )
    summary = write_frequency_report(scenario, tmp_path / "s3", points=50, harmonics=2)
    assert summary["pade"]["order_needed_for_cutoff"] == 4  # w P = 4 rad: 4.24 rad at order 4
    assert "estimation_loop_wd_to_w_hat" not in summary["dc_gain"]  # no L given
    assert np.array(summary["harmonic_precision"]["attenuation"]).shape == (2, 3)
    with pytest.raises(InputError) as info:
        write_frequency_report("f18", tmp_path)
    assert info.value.argument == "scenario"
    assert main(["--out", str(tmp_path / "cli"), "--quick"]) == 0
    assert "band |Mrc| >= 0.95: 82.17, 32.87 rad/s" in capsys.readouterr().out
    assert (tmp_path / "cli" / "frequency_report.json").exists()
