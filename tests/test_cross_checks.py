"""Independent cross-checks between layers: exact-delay frequency responses vs the simulator."""

import dataclasses

import numpy as np
import pytest

from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.loop_response import loop_response
from eidmrc_toolbox.signals import Sinusoid, Stack, Zero
from eidmrc_toolbox.simulate import simulate

W = 1.3  # rad/s: between the harmonics of P = 2 s, where the loop does not track exactly


def steady_state_phasor(t, y, w):
    """Least-squares ``a + jb`` with ``y ~ a sin(wt) + b cos(wt)`` (= Im(G e^{jwt}))."""
    basis = np.column_stack([np.sin(w * t), np.cos(w * t)])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return coef[0] + 1j * coef[1]


@pytest.mark.parametrize("with_eid", [True, False])
@pytest.mark.parametrize("source", ["reference", "disturbance"])
def test_frequency_response_matches_simulated_steady_state(source, with_eid):
    ex = f18(hf_gain=0.0)  # the frequency response is of the linear loop (14)
    sine = Stack((Sinusoid(1.0, W), Zero(1)))
    sc = dataclasses.replace(
        ex,
        reference=sine if source == "reference" else Zero(2),
        disturbance=sine if source == "disturbance" else Zero(2),
        x0=np.zeros(2),
        xo0=np.zeros(2),
        t_final=30.0,
    )
    res = simulate(sc, ex.paper_gains, eid=with_eid, dt=1e-3, noise=False, record_every=5)
    late = res.t >= 22.0  # slowest mode -1.05: transients are below 1e-9 by then
    measured = np.array([steady_state_phasor(res.t[late], res.e[late, 0, i], W) for i in range(2)])
    resp = loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=[W], with_eid=with_eid)
    frd = resp.r_to_e if source == "reference" else resp.wd_to_e
    predicted = frd.frdata[:, 0, 0]
    np.testing.assert_allclose(measured, predicted, rtol=2e-3, atol=1e-6)
