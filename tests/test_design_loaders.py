"""The design layer's loaders and verifiers refuse what they cannot vouch for (review 2).

``DesignResult.from_json`` verifies the loaded design again on the loop rebuilt from the
specifications it is given; ``verify`` / ``verify_gains`` name bad arguments and refuse
another loop's ``Hf`` evidence; the cutoff tools name scales that overflow.
"""

import dataclasses
import json

import numpy as np
import pytest

from eidmrc_toolbox import MRC, Gains, InputError, closed_loop
from eidmrc_toolbox.design import (
    AnalysisCertificate,
    Certificate,
    Designer,
    DesignOptions,
    DesignResult,
    design_eid_mrc,
    design_riccati,
    select_cutoff,
    sweep_cutoff,
    verify,
    verify_gains,
)
from eidmrc_toolbox.design.mean_square import mean_square_analysis
from eidmrc_toolbox.errors import VerificationError


@pytest.fixture(scope="module")
def saved(f18_example):
    """The F-18 LMI design (with margins) and its JSON."""
    ex = f18_example
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid)
    return res, res.to_json()


def edited(text, edit):
    data = json.loads(text)
    edit(data)
    return json.dumps(data)


def load(text, ex, mrc=None):
    return DesignResult.from_json(text, ex.plant, ex.mrc if mrc is None else mrc, ex.eid)


# --- item 1: a loaded design is verified for the loop it is attached to ---------------


def test_a_round_trip_reverifies_to_the_same_report(saved, f18_example):
    res, text = saved
    back = load(text, f18_example)
    assert back.success and back.verification == res.verification  # margins kept
    assert back.margins is not None and back.margins == res.margins


def test_another_mrc_cutoff_is_refused_not_verified(saved, f18_example):
    res, text = saved
    ex = f18_example
    other = MRC(period=ex.mrc.period, cutoff=ex.mrc.wm * 50)
    # the truth: the certificate does not hold for the loop with that cutoff
    truth = verify(closed_loop(ex.plant, other, ex.eid, res.gains), res.certificate)
    assert not truth.passed
    with pytest.raises(VerificationError, match="does not verify for the loop rebuilt"):
        load(text, ex, other)
    # with raise_on_failure=False saved in the options: returned, but failed
    lenient = edited(text, lambda d: d["options"].__setitem__("raise_on_failure", False))
    back = load(lenient, ex, other)
    assert back.status == "failed" and not back.success and not back.verification.passed
    assert back.verification.reasons == truth.reasons


def test_edited_gains_are_refused(saved, f18_example):
    res, text = saved
    ex = f18_example
    Ko5 = (np.asarray(res.Ko) * 5).tolist()
    bad = Gains(Ko=Ko5, Km=res.Km, L=res.L)
    assert not verify(closed_loop(ex.plant, ex.mrc, ex.eid, bad), res.certificate).passed
    with pytest.raises(VerificationError):
        load(edited(text, lambda d: d["gains"].__setitem__("Ko", Ko5)), ex)


def test_a_certificate_of_the_wrong_shape_is_refused(saved, f18_example):
    _, text = saved
    with pytest.raises(InputError) as err:
        load(edited(text, lambda d: d["certificate"].__setitem__("X_tilde", [[1.0]])), f18_example)
    assert err.value.argument == "certificate" and "(8, 8)" in str(err.value)


def test_an_unverified_design_stays_unverified_but_must_fit(f18_example):
    ex = f18_example
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, verify=False)
    text = res.to_json()
    back = load(text, ex)
    assert back.status == "unverified" and back.verification is None
    with pytest.raises(InputError) as err:
        load(edited(text, lambda d: d["certificate"].__setitem__("Y_tilde", [[1.0]])), ex)
    assert err.value.argument == "certificate"


def test_a_riccati_design_is_reverified_with_its_analysis_certificate(f18_example):
    ex = f18_example
    res = design_riccati(ex.plant, ex.mrc, ex.eid, report_margins=False)
    text = res.to_json()
    # NaN fields (no design LMI): compare the JSON-ready digests
    assert load(text, ex).summary()["verification"] == res.summary()["verification"]
    other = MRC(period=ex.mrc.period, cutoff=ex.mrc.wm * 50)
    # the truth: the analysis certificate does not fit the other loop's LMI
    cl = closed_loop(ex.plant, other, ex.eid, res.gains)
    assert not verify_gains(cl, res.certificate).mean_square_certified
    with pytest.raises(VerificationError):
        load(text, ex, other)


def test_margins_of_another_loop_are_dropped(saved, f18_example):
    """A slightly different plant the certificate still covers: verified, margins dropped."""
    res, text = saved
    ex = f18_example
    plant = dataclasses.replace(ex.plant, A=np.asarray(ex.plant.A) * (1 + 1e-4))
    fresh = verify(closed_loop(plant, ex.mrc, ex.eid, res.gains), res.certificate)
    if not fresh.passed:  # pragma: no cover - depends on the certificate's slack
        pytest.skip("the certificate does not cover the perturbed plant")
    back = DesignResult.from_json(text, plant, ex.mrc, ex.eid)
    assert back.success and back.margins is None
    assert any("saved margins were dropped" in n for n in back.verification.notes)


# --- item 2: hf_loop must be the linear-Hf loop of the same gains ----------------------


def test_hf_loop_of_other_gains_is_refused(saved, f18_example):
    res, _ = saved
    ex = f18_example
    own = closed_loop(ex.plant, ex.mrc, ex.eid, res.gains, hf="linear")
    assert verify(res.closed_loop, res.certificate, hf_loop=own).passed
    other = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains, hf="linear")
    with pytest.raises(InputError) as err:
        verify(res.closed_loop, res.certificate, hf_loop=other)
    assert err.value.argument == "hf_loop"
    other_mrc = MRC(period=ex.mrc.period, cutoff=ex.mrc.wm * 2)
    with pytest.raises(InputError):
        verify(
            res.closed_loop,
            res.certificate,
            hf_loop=closed_loop(ex.plant, other_mrc, ex.eid, res.gains, hf="linear"),
        )
    an = mean_square_analysis(
        closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains), DesignOptions()
    )
    clp = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    with pytest.raises(InputError):
        verify_gains(clp, an, hf_loop=own)


# --- item 3: malformed files are InputErrors --------------------------------------------


MALFORMED = {
    "no gains": lambda d: d.pop("gains"),
    "no options": lambda d: d.pop("options"),
    "no certificate": lambda d: d.pop("certificate"),
    "no timings": lambda d: d.pop("timings"),
    "no solver": lambda d: d.pop("solver"),
    "no status": lambda d: d.pop("status"),
    "unknown status": lambda d: d.__setitem__("status", "great"),
    "no verification": lambda d: d.pop("verification"),
    "gains list": lambda d: d.__setitem__("gains", [1]),
    "gains extra": lambda d: d["gains"].__setitem__("Q", [[1.0]]),
    "gains missing": lambda d: d["gains"].pop("L"),
    "Ko string": lambda d: d["gains"].__setitem__("Ko", "abc"),
    "verification extra": lambda d: d["verification"].__setitem__("zz", 1),
    "verification list": lambda d: d.__setitem__("verification", [1]),
    "verification figure string": lambda d: d["verification"].__setitem__("lmi_max_eig", "x"),
    "solver extra": lambda d: d["solver"].__setitem__("zz", 1),
    "timings extra": lambda d: d["timings"].__setitem__("zz", 1),
    "attempts extra": lambda d: d.__setitem__("attempts", [{"a": 1}]),
    "attempts not a list": lambda d: d.__setitem__("attempts", 3),
    "certificate list": lambda d: d.__setitem__("certificate", [1]),
    "margin abc": lambda d: d["certificate"].__setitem__("margin", "abc"),
    "margin nan": lambda d: d["certificate"].__setitem__("margin", "nan"),
    "margin negative": lambda d: d["certificate"].__setitem__("margin", -1.0),
    "decay_rate negative": lambda d: d["certificate"].__setitem__("decay_rate", -1000.0),
    "block string": lambda d: d["certificate"]["blocks"].__setitem__("Y4", "abc"),
    "formulation unknown": lambda d: d["certificate"].__setitem__("formulation", "x"),
}


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_a_malformed_design_file_is_an_input_error(saved, f18_example, name):
    _, text = saved
    with pytest.raises(InputError):
        load(edited(text, MALFORMED[name]), f18_example)


@pytest.mark.parametrize(
    "key, value",
    [
        ("margin", "abc"),
        ("margin", float("nan")),
        ("margin", 0.0),
        ("margin", True),
        ("decay_rate", float("inf")),
        ("decay_rate", -1.0),
    ],
)
def test_certificate_from_dict_validates_its_scalars(saved, key, value):
    res, _ = saved
    data = res.certificate.to_dict()
    data[key] = value
    with pytest.raises(InputError) as err:
        Certificate.from_dict(data)
    assert err.value.argument == key


# --- item 4: verify / verify_gains name bad arguments -----------------------------------


def test_verify_names_bad_arguments(saved, f18_example):
    res, _ = saved
    cl, cert = res.closed_loop, res.certificate
    cases = [
        ((None, cert), {}, "closed_loop"),
        ((res.gains, cert), {}, "closed_loop"),
        ((cl, None), {}, "certificate"),
        ((cl, cert.to_dict()), {}, "certificate"),
        ((cl, AnalysisCertificate("optimal")), {}, "certificate"),
        ((cl, cert), {"hf_loop": "x"}, "hf_loop"),
        ((cl, cert), {"analysis": "x"}, "analysis"),
        ((cl, cert), {"margins": [1]}, "margins"),
        ((cl, cert), {"general_hf": "no"}, "general_hf"),
        ((cl, dataclasses.replace(cert, decay_rate=float("nan"))), {}, "certificate"),
        ((cl, dataclasses.replace(cert, margin=-1.0)), {}, "certificate"),
        ((cl, dataclasses.replace(cert, X_tilde=cert.X_tilde * np.nan)), {}, "certificate"),
    ]
    for args, kw, argument in cases:
        with pytest.raises(InputError) as err:
            verify(*args, **kw)
        assert err.value.argument == argument, (args, kw)


def test_verify_gains_names_bad_arguments(saved, f18_example):
    res, _ = saved
    ex = f18_example
    clp = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    an = mean_square_analysis(clp, DesignOptions())
    assert verify_gains(clp, an).passed
    cases = [
        ((None, an), {}, "closed_loop"),
        ((clp, res.certificate), {}, "analysis"),
        ((clp, an.to_dict()), {}, "analysis"),
        ((clp, AnalysisCertificate("optimal", np.eye(3), np.eye(2))), {}, "analysis"),
        ((clp, AnalysisCertificate("optimal", an.P_bar * np.nan, an.Q_m)), {}, "analysis"),
        ((clp, an), {"hf_loop": "x"}, "hf_loop"),
        ((clp, an), {"synthesis": 5}, "synthesis"),
    ]
    for args, kw, argument in cases:
        with pytest.raises(InputError) as err:
            verify_gains(*args, **kw)
        assert err.value.argument == argument, (args, kw)


# --- item 5: the cutoff tools --------------------------------------------------------------


KW = {"gain_bound": 100.0, "decay_rate": 1e-3}


@pytest.mark.parametrize("scale", [1e306, 7e305])
def test_sweep_cutoff_names_a_scale_that_overflows(f18_example, scale):
    ex = f18_example
    with np.errstate(over="ignore"):
        assert np.isfinite(scale * np.max(ex.mrc.wm)) == (scale < 1e306)
    with pytest.raises(InputError) as err:
        sweep_cutoff(ex.plant, ex.mrc, ex.eid, [scale], **KW)
    assert err.value.argument == "scales"


def test_select_cutoff_names_a_range_that_overflows(f18_example):
    ex = f18_example
    with pytest.raises(InputError) as err:
        select_cutoff(ex.plant, ex.mrc, ex.eid, scales=(0.01, 1e306), tol=0.5, **KW)
    assert err.value.argument == "scales"


def test_cutoff_tools_take_options_like_design_eid_mrc(f18_example):
    ex = f18_example
    for call in (
        lambda: sweep_cutoff(ex.plant, ex.mrc, ex.eid, [0.5], options={"gain_bound": 100}),
        lambda: select_cutoff(ex.plant, ex.mrc, ex.eid, options={"gain_bound": 100}),
        lambda: design_eid_mrc(ex.plant, ex.mrc, ex.eid, options={"gain_bound": 100}),
    ):
        with pytest.raises(InputError) as err:
            call()
        assert err.value.argument == "options"
    sw = sweep_cutoff(ex.plant, ex.mrc, ex.eid, [0.01], options=DesignOptions(**KW))
    assert sw.feasible.tolist() == [True]


def test_designer_solve_validates_cutoff_scale(f18_example):
    ex = f18_example
    fixed = Designer(ex.plant, ex.mrc, ex.eid, DesignOptions(**KW))
    with pytest.raises(InputError) as err:
        fixed.solve(cutoff_scale=0.5)
    assert err.value.argument == "cutoff_scale"
    parametric = Designer(ex.plant, ex.mrc, ex.eid, DesignOptions(**KW), parametric=True)
    for bad in (0.0, -1.0, float("nan"), "1", 1e306):
        with pytest.raises(InputError) as err:
            parametric.solve(cutoff_scale=bad)
        assert err.value.argument == "cutoff_scale"


def test_a_paper_design_is_reverified_with_a_fresh_analysis(f18_example):
    """formulation="paper": the analysis LMI is solved again on load; the F-18 design stays
    refused for the same reasons (its loop is unstable)."""
    ex = f18_example
    kw = dict(ex.paper_parameters.as_kwargs(), formulation="paper", structure="svd")
    res = design_eid_mrc(
        ex.plant, ex.mrc, ex.eid, raise_on_failure=False, report_margins=False, **kw
    )
    assert res.status == "failed"
    back = load(res.to_json(), ex)
    assert back.status == "failed" and back.verification.reasons == res.verification.reasons
    assert back.summary()["verification"] == res.summary()["verification"]
