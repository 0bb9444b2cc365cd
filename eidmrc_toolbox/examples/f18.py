"""The F-18 example of Section IV of the paper (Mach 0.7, 14 000 ft, longitudinal).

States ``x = [alpha, q]`` (angle of attack [deg], pitch rate [deg/s]); inputs
``u = [deltaE, deltaPTV]`` (symmetric elevator and pitch thrust-vectoring nozzle
positions [deg]). The paper's figures label the angle of attack in degrees; the
model's signals are named and unit-labelled accordingly (:data:`STATES`,
:data:`INPUTS`, :data:`UNITS`).

Interpretations (the paper's text leaves these open):

* ``Hf(t, x) = 0.1 x1(t)`` is written as a scalar; we add it to *both* state
  equations, ``Hf = 0.1 x1 [1, 1]'`` (the literal reading of a scalar added to
  a vector). ``f18(hf_direction=...)`` picks another direction.
* Plant and observer both start at ``[0.1, 0.2]``; the MRC and filter states at 0.
* The horizon is 60 s, read off the figures.
* The SDO data of the comparison are kept as printed; ``H1`` is ref. [13]'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..eid import EIDFilter
from ..gains import DesignParameters, Gains
from ..mrc import MRC
from ..plant import LinearStateCoupling, StochasticPlant
from ..scenario import Scenario
from ..sdo import SDOParameters
from ..signals import Ramp, Sinusoid, Stack

__all__ = ["AS", "B1", "INPUTS", "STATES", "UNITS", "A", "C", "F18Scenario", "f18"]

STATES = ("alpha", "q")
INPUTS = ("deltaE", "deltaPTV")
UNITS = {"alpha": "deg", "q": "deg/s", "deltaE": "deg", "deltaPTV": "deg"}

A = np.array([[-1.175, 0.9871], [-8.458, -0.8776]])
B1 = np.array([[-0.194, -0.0359], [-19.29, -3.803]])
AS = np.array([[0.1, 0.2], [0.1, 0.2]])
C = np.array([[0.14, 0.1], [-1.0, 2.0]])

PAPER_GAINS: dict[str, Any] = dict(
    Ko=[[21750.0, 5830.0], [-110320.0, -29550.0]],
    Km=[[-223200.0, -500.0], [1134100.0, -11900.0]],
    L=[[1.6723, 0.2288], [167.0297, 22.8573]],
)

PAPER_SDO: dict[str, Any] = dict(
    K=[[43240.0, -7360.0], [-230190.0, 69810.0]],
    L=[[1048.5, 342.1], [-10.6, -3.5]],
    G=np.diag([-3.0, -5.0]),
    H2=np.diag([0.022, 0.015]),
    V=np.diag([5.0, 5.0]),
    H1=[[0.0, 10.0], [0.0, 0.0]],
    gamma=10.0,
    lam=1.0,
)


@dataclass(frozen=True, eq=False, kw_only=True)
class F18Scenario(Scenario):
    """The paper's scenario plus what the paper reports about it.

    The fields of :class:`~eidmrc_toolbox.scenario.Scenario` hold the values
    :func:`f18` gives them; the last three hold the paper's printed data.

    Parameters
    ----------
    plant : StochasticPlant
        The F-18 model (:data:`A`, :data:`B1`, ``B2 = B1``, :data:`C`,
        :data:`AS`) with ``Hf = hf_gain * x1 * hf_direction``.
    mrc : MRC
        Period 2 s, cutoffs ``[250, 100]`` rad/s.
    eid : EIDFilter
        ``Ae = diag(-101, -51)``, ``Be = diag(100, 50)``, ``Ce = I``.
    reference : Signal
        ``[0.5 sin(pi t), 2 cos(pi t)]``.
    disturbance : Signal
        ``[2.9 t, 0.6 t]`` for ``15 < t <= 45`` s, zero elsewhere.
    x0, xo0 : ndarray (2,)
        Plant and observer initial states, both ``[0.1, 0.2]``.
    t_final : float
        Horizon (s), 60 by default.
    tracking : {"state", "output"}
        ``"state"``, as in the paper.
    name : str
        ``"F-18 (paper, Section IV)"``.

    Attributes
    ----------
    paper_gains : Gains
        ``Ko``, ``Km``, ``L`` as printed in Section IV.
    paper_parameters : DesignParameters
        ``sigma = rho = 1``, ``gamma = 1e-6``, ``eps = 1e-4``, ``beta = 1e-3``.
    sdo : SDOParameters
        The SDO comparison data (``K``, ``L``, ``G``, ``H2``, ``V``, ``H1``).
    """

    paper_gains: Gains
    paper_parameters: DesignParameters
    sdo: SDOParameters


def f18(*, hf_direction=(1.0, 1.0), hf_gain: float = 0.1, t_final: float = 60.0) -> F18Scenario:
    """The F-18 scenario of the paper.

    Parameters
    ----------
    hf_direction : array_like (2,)
        Which state equations ``Hf = hf_gain * x1`` enters; default both.
    hf_gain : float
        Factor of ``x1`` in ``Hf`` (0.1 in the paper; 0 removes the nonlinearity).
    t_final : float
        Horizon in seconds (60 in the paper's figures).

    Returns
    -------
    F18Scenario
        A frozen dataclass; ``dataclasses.replace`` makes variants.

    Examples
    --------
    >>> ex = f18()
    >>> ex.plant.n, ex.mrc.period, ex.t_final
    (2, 2.0, 60.0)
    """
    plant = StochasticPlant(
        A=A,
        B1=B1,
        C=C,
        B2=B1,
        AS=AS,
        nonlinearity=LinearStateCoupling(hf_gain, 0, hf_direction),
        name="F-18",
        states=STATES,
        inputs=INPUTS,
        units=UNITS,
    )
    reference = Stack((Sinusoid(0.5, np.pi), Sinusoid(2.0, np.pi, phase=np.pi / 2)))
    disturbance = Stack((Ramp(2.9, 15.0, 45.0), Ramp(0.6, 15.0, 45.0)))
    return F18Scenario(
        plant=plant,
        mrc=MRC(period=2.0, cutoff=[250.0, 100.0]),
        eid=EIDFilter(Ae=np.diag([-101.0, -51.0]), Be=np.diag([100.0, 50.0]), Ce=np.eye(2)),
        reference=reference,
        disturbance=disturbance,
        x0=np.array([0.1, 0.2]),
        xo0=np.array([0.1, 0.2]),
        t_final=t_final,
        tracking="state",
        name="F-18 (paper, Section IV)",
        paper_gains=Gains(**PAPER_GAINS),
        paper_parameters=DesignParameters(sigma=1.0, rho=1.0, gamma=1e-6, eps=1e-4, beta=1e-3),
        sdo=SDOParameters(**PAPER_SDO),
    )
