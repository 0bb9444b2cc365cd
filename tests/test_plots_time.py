"""Time-response plots: the plotted data are the simulated data (headless)."""

import control
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PolyCollection

from eidmrc_toolbox import InputError
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.plots.time import (
    plot_control,
    plot_disturbance_estimates,
    plot_ensemble,
    plot_estimate_comparison,
    plot_tracking,
    plot_tracking_error,
)
from eidmrc_toolbox.sdo import simulate_sdo
from eidmrc_toolbox.simulate import simulate, simulate_ensemble


@pytest.fixture(scope="module")
def runs():
    ex = f18(t_final=0.4)
    kw = dict(dt=1e-3, n_paths=3, seed=5)
    return {
        "with": simulate(ex, ex.paper_gains, eid=True, **kw),
        "without": simulate(ex, ex.paper_gains, eid=False, **kw),
        "sdo": simulate_sdo(ex, ex.sdo, **kw),
        "stats": simulate_ensemble(ex, ex.paper_gains, **kw),
    }


def lines(ax):
    return {line.get_label(): line for line in ax.get_lines()}


STATES = ("alpha", "q")  # the F-18 example's state names, units deg and deg/s


def test_tracking_plot_shows_tracked_state_and_reference(runs):
    before = len(plt.get_fignums())
    cplt = plot_tracking({"A": runs["with"], "B": runs["without"]}, path=2)
    assert isinstance(cplt, control.ControlPlot)
    assert len(plt.get_fignums()) == before + 1  # a pyplot figure: shown inline by Jupyter
    axes = cplt.axes
    assert axes.shape == (2, 2) and cplt.lines.shape == (2, 2)
    assert [ax.get_title() for ax in axes[0]] == ["A", "B"]
    for col, key in enumerate(("with", "without")):
        res = runs[key]
        for i, name in enumerate(STATES):
            got = lines(axes[i, col])
            np.testing.assert_allclose(got[name].get_ydata(), res.x[:, 2, i], atol=1e-12)
            np.testing.assert_array_equal(got[f"r_{name}"].get_ydata(), res.r[:, 2, i])
            np.testing.assert_array_equal(got[name].get_xdata(), res.t)
    assert axes[1, 0].get_xlabel() == "Time (s)"
    assert [axes[i, 0].get_ylabel() for i in range(2)] == ["alpha [deg]", "q [deg/s]"]
    plt.close(cplt.figure)


def test_tracking_plot_selects_channels(runs):
    cplt = plot_tracking({"A": runs["with"], "B": runs["without"]}, channels=[1])
    got = lines(cplt.axes[0, 1])
    np.testing.assert_allclose(got["q"].get_ydata(), runs["without"].x[:, 0, 1], atol=1e-12)
    for bad in ([], [2], [0.5], "x"):
        with pytest.raises(InputError, match="channels"):
            plot_tracking(runs["with"], channels=bad)


def test_error_and_control_plots_overlay_the_results(runs):
    pair = [runs["with"], runs["without"]]
    ylabels = {
        "e": ["e_alpha [deg]", "e_q [deg/s]"],
        "u": ["deltaE [deg]", "deltaPTV [deg]"],
    }
    for plot, name in ((plot_tracking_error, "e"), (plot_control, "u")):
        cplt = plot(pair)
        assert cplt.axes.shape == (2, 1)
        for i, ax in enumerate(cplt.axes[:, 0]):
            got = lines(ax)
            assert set(got) == {"With EID", "Without EID"}
            np.testing.assert_array_equal(
                got["With EID"].get_ydata(), runs["with"].signal(name)[:, 0, i]
            )
            np.testing.assert_array_equal(
                got["Without EID"].get_ydata(), runs["without"].signal(name)[:, 0, i]
            )
            assert ax.get_ylabel() == ylabels[name][i]
            assert got["With EID"] in cplt.lines[i, 0]


def test_plots_draw_on_given_axes_with_labels_title_and_style(runs):
    fig, axes = plt.subplots(2, 1)
    cplt = plot_control(
        [runs["with"], runs["without"]], ax=axes, label=["mine", "theirs"], title="U", lw=3
    )
    assert cplt.figure is fig and cplt.axes[1, 0] is axes[1]
    assert set(lines(axes[0])) == {"mine", "theirs"}
    assert all(line.get_linewidth() == 3 for line in axes[0].get_lines())
    assert fig.get_suptitle() == "U"
    with pytest.raises(InputError) as err:
        plot_control(runs["with"], ax=axes[0])  # one axes for two channels
    assert err.value.argument == "ax"
    with pytest.raises(InputError) as err:
        plot_control(runs["with"], label=["a", "b"])  # two labels for one result
    assert err.value.argument == "label"
    plt.close(fig)


def test_disturbance_and_comparison_plots(runs):
    res, sdo = runs["with"], runs["sdo"]
    cplt = plot_disturbance_estimates(res, path=1)
    for i, (ax, name) in enumerate(zip(cplt.axes[:, 0], ("deltaE", "deltaPTV"), strict=True)):
        got = lines(ax)
        np.testing.assert_array_equal(got[f"d_eq_{name}"].get_ydata(), res.d_eq[:, 1, i])
        np.testing.assert_array_equal(got[f"w_hat_{name}"].get_ydata(), res.w_hat[:, 1, i])
        np.testing.assert_array_equal(got[f"ye_{name}"].get_ydata(), res.ye[:, 1, i])
        assert ax.get_ylabel() == f"{name} [deg]"
    cplt = plot_estimate_comparison(res, sdo, eid_estimate="w_hat")
    for i, ax in enumerate(cplt.axes[:, 0]):
        got = lines(ax)
        np.testing.assert_array_equal(got["EID"].get_ydata(), res.w_hat[:, 0, i])
        np.testing.assert_array_equal(got["SDO"].get_ydata(), sdo.d_hat[:, 0, i])


@pytest.mark.parametrize("kind", ["std", "quantile"])
def test_ensemble_bands(runs, kind):
    st, res = runs["stats"], runs["with"]
    for source in (st, res):
        cplt = plot_ensemble(source, "e", kind=kind, k=2.0)
        assert cplt.figure.get_suptitle() == "3 paths"
        assert cplt.axes[1, 0].get_ylabel() == "e_q [deg/s]"
        for i, ax in enumerate(cplt.axes[:, 0]):
            centre = ax.get_lines()[0].get_ydata()
            band = next(c for c in ax.collections if isinstance(c, PolyCollection))
            ys = band.get_paths()[0].vertices[:, 1]
            if kind == "std":
                m, s = res.mean("e")[:, i], res.std("e")[:, i]
                lo, hi = m - 2 * s, m + 2 * s
                np.testing.assert_allclose(centre, m, atol=1e-12)
            else:
                q = res.quantile([0.05, 0.5, 0.95])[:, :, i]
                lo, hi = q[0], q[2]
                np.testing.assert_allclose(centre, q[1], atol=1e-12)
            assert ys.min() == pytest.approx(lo.min(), abs=1e-12)
            assert ys.max() == pytest.approx(hi.max(), abs=1e-12)


def test_plot_arguments_are_checked(runs):
    with pytest.raises(InputError) as err:
        plot_tracking(runs["with"], path=3)
    assert err.value.argument == "path"
    with pytest.raises(InputError) as err:
        plot_tracking([runs["with"], "nope"])
    assert err.value.argument == "results"
    with pytest.raises(InputError) as err:
        plot_disturbance_estimates(runs["with"], estimates=("d_hat",))
    assert err.value.argument == "estimates"
    with pytest.raises(InputError) as err:
        plot_estimate_comparison(runs["with"], runs["with"])
    assert err.value.argument == "sdo_result"
    with pytest.raises(InputError) as err:
        plot_ensemble(runs["stats"], "e", kind="box")
    assert err.value.argument == "kind"
    with pytest.raises(InputError) as err:
        plot_ensemble(runs["stats"], "x_hat")
    assert err.value.argument == "name"


@pytest.mark.parametrize("k", ["x", -1.0, np.nan])
def test_a_band_width_must_be_a_non_negative_number(runs, k):
    """k = -1 drew an inverted band and NaN an empty one; "x" was a numpy UFuncTypeError."""
    for source in (runs["stats"], runs["with"]):
        with pytest.raises(InputError) as err:
            plot_ensemble(source, "e", k=k)
        assert err.value.argument == "k"


@pytest.mark.parametrize("estimates", [None, 5, []])
def test_estimates_must_be_a_sequence_of_names(runs, estimates):
    with pytest.raises(InputError) as err:
        plot_disturbance_estimates(runs["with"], estimates=estimates)
    assert err.value.argument == "estimates"
