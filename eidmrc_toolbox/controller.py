"""The designed EID-MRC controller as a python-control system, ready for ``control.interconnect``.

The controller of the paper is LTI apart from the MRC's delay ``xmd(t) = xm(t - P)``.
:func:`controller_system` returns the LTI part with the delay cut (input ``xmd``,
output ``xm``) and the delay line separately, so the loop can be closed exactly in
the frequency domain or with a Padé approximant in the time domain
(:meth:`ControllerSystem.with_pade`)::

    r ──►┌───────────────────────────┐──► u (the plant's input names)
    y ──►│  e = r - T x,  xm = e + v │
    x ──►│  v' = -wm v + wm xmd      │──► xm ──► e^{-sP} ──► xmd
  xmd ──►│  observer, EID, law (11)  │
         └───────────────────────────┘

Signals carry the plant's names: inputs ``r_<tracked>``, the tracked signals (the
plant states for state tracking; for output tracking the outputs, already among
``y``), the outputs ``y`` and ``xmd[i]``; outputs the plant inputs ``u`` and ``xm[i]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .eid import EIDFilter, eid_estimator
from .errors import InputError
from .gains import Gains
from .mrc import DEFAULT_PADE_ORDER, MRC, PADE_TOL
from .plant import StochasticPlant, as_plant, signal_names
from .scenario import tracking_matrix

if TYPE_CHECKING:
    import control

__all__ = ["ControllerSystem", "controller_system"]


@dataclass(frozen=True, eq=False)
class ControllerSystem:
    """The EID-MRC controller: its LTI part and the delay of the MRC.

    Attributes
    ----------
    lti : control.StateSpace
        The controller with the delay cut: inputs :attr:`reference_inputs`,
        :attr:`measured_inputs`, then ``xmd[i]``; outputs the plant inputs then
        ``xm[i]``. States: the MRC low-pass ``v``, the observer ``xo`` and (with
        EID) the filter ``xe``.
    mrc : MRC
        Provides the delay ``P`` and :meth:`MRC.delay`.
    reference_inputs : tuple of str
        Names of the reference channels ``r``.
    measured_inputs : tuple of str
        What the controller measures: the tracked states (state tracking) and the
        plant outputs ``y``.
    control_outputs : tuple of str
        The plant inputs ``u`` the controller drives.
    """

    lti: control.StateSpace
    mrc: MRC
    reference_inputs: tuple[str, ...]
    measured_inputs: tuple[str, ...]
    control_outputs: tuple[str, ...]

    @property
    def period(self) -> float:
        """The delay ``P`` of the repetitive controller (s)."""
        return self.mrc.period

    def delay(
        self, order: int = DEFAULT_PADE_ORDER, *, tol: float = PADE_TOL
    ) -> control.StateSpace:
        """The Padé approximant of the delay ``xm -> xmd`` (see :meth:`MRC.delay`).

        Parameters
        ----------
        order : int
            Padé order per channel.
        tol : float
            Tolerance of the validity warning.

        Returns
        -------
        control.StateSpace
            Inputs ``xm[i]``, outputs ``xmd[i]``.
        """
        return self.mrc.delay("pade", order, tol=tol)

    def with_pade(
        self, order: int = DEFAULT_PADE_ORDER, *, tol: float = PADE_TOL
    ) -> control.StateSpace:
        """The whole controller with the delay replaced by a Padé approximant.

        Valid only below the Padé validity frequency (a ``PadeRangeWarning`` says
        when that is below the MRC cutoff); the exact delay is kept by closing
        :attr:`lti` with ``exp(-j w P)`` in the frequency domain instead.

        Parameters
        ----------
        order : int
            Padé order per channel.
        tol : float
            Tolerance of the validity warning.

        Returns
        -------
        control.StateSpace
            Inputs :attr:`reference_inputs` + :attr:`measured_inputs`, outputs
            :attr:`control_outputs`; named, ready for ``control.interconnect``.
        """
        import control

        return control.interconnect(
            [self.lti, self.delay(order, tol=tol)],
            inputs=[*self.reference_inputs, *self.measured_inputs],
            outputs=list(self.control_outputs),
            name=f"{self.lti.name}_pade{order}",
        )

    def __repr__(self) -> str:
        return (
            f"<ControllerSystem {self.lti.nstates} states + delay P = {self.period:g} s; "
            f"in: {', '.join(self.reference_inputs + self.measured_inputs)}; "
            f"out: {', '.join(self.control_outputs)}>"
        )


def controller_system(
    plant: StochasticPlant | control.StateSpace,
    mrc: MRC,
    eid: EIDFilter,
    gains: Gains,
    *,
    tracking: str = "state",
    with_eid: bool = True,
) -> ControllerSystem:
    """The designed EID-MRC controller (7)-(11) as named python-control systems.

    Parameters
    ----------
    plant : StochasticPlant or control.StateSpace
        Supplies ``A``, ``B1``, ``C`` for the observer and the signal names.
    mrc : MRC
    eid : EIDFilter
    gains : Gains
        ``Ko``, ``Km``, ``L`` (e.g. ``design_eid_mrc(...).gains``).
    tracking : {"state", "output"}
        ``e = r - x`` or ``e = r - y``.
    with_eid : bool
        Feed the filtered estimate back, ``u = ue - ye`` (11); ``False`` gives ``u = ue``.

    Returns
    -------
    ControllerSystem

    Raises
    ------
    InputError, DimensionError
        Wrong types, gains or filter of the wrong size, unknown ``tracking``.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> ctrl = controller_system(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    >>> ctrl.lti.input_labels
    ['r_alpha', 'r_q', 'alpha', 'q', 'y[0]', 'y[1]', 'xmd[0]', 'xmd[1]']
    >>> ctrl.lti.output_labels
    ['deltaE', 'deltaPTV', 'xm[0]', 'xm[1]']
    """
    import control

    plant = as_plant(plant)
    for key, value, cls in (("mrc", mrc, MRC), ("eid", eid, EIDFilter), ("gains", gains, Gains)):
        if not isinstance(value, cls):
            raise InputError(
                f"{key} must be a {cls.__name__}; got {type(value).__name__}", argument=key
            )
    if not isinstance(with_eid, (bool, np.bool_)):
        raise InputError(f"with_eid must be a bool; got {with_eid!r}", argument="with_eid")
    T = tracking_matrix(plant, tracking)
    n, m, q, k = plant.n, plant.m, plant.q, T.shape[0]
    if mrc.channels != k:
        raise InputError(
            f"mrc must have {k} channels for {tracking} tracking; got {mrc.channels}",
            argument="mrc",
        )
    gains.check_dimensions(n, m, q, k)
    # Blocks with indexed names (those of eid_estimator and MRC.lowpass), renamed at the end.
    tracked = "x" if tracking == "state" else "y"
    error = control.ss(
        [],
        [],
        [],
        np.hstack([np.eye(k), -T if tracking == "state" else -np.eye(k)]),
        inputs=signal_names("r", k) + signal_names(tracked, k),
        outputs=signal_names("e", k),
        name="error",
    )
    junction = control.summing_junction(inputs=["e", "v"], output="xm", dimension=k, name="xm")
    law = np.hstack([gains.Km, gains.Ko])
    law_in = signal_names("xm", k) + signal_names("xo", n)
    if with_eid:
        estimator = eid_estimator(plant, eid, gains.L)
        law, law_in = np.hstack([law, -np.eye(m)]), law_in + signal_names("ye", m)
    else:  # the observer (7) alone, driven by the applied u = ue
        estimator = control.ss(
            plant.A - gains.L @ plant.C,
            np.hstack([plant.B1, gains.L]),
            np.eye(n),
            np.zeros((n, m + q)),
            inputs=signal_names("u", m) + signal_names("y", q),
            outputs=signal_names("xo", n),
            name="observer",
        )
    control_law = control.ss(
        [], [], [], law, inputs=law_in, outputs=signal_names("u", m), name="control_law"
    )
    measured = (signal_names("x", n) if tracking == "state" else []) + signal_names("y", q)
    lti = control.interconnect(
        [error, junction, mrc.lowpass(), estimator, control_law],
        inputs=signal_names("r", k) + measured + signal_names("xmd", k),
        outputs=signal_names("u", m) + signal_names("xm", k),
        check_unused=False,  # the estimator's w_hat is not needed by the law
        name="eidmrc_controller",
    )
    names = plant.states if tracking == "state" else plant.outputs
    reference = tuple(f"r_{s}" for s in names)
    measured_names = (*(plant.states if tracking == "state" else ()), *plant.outputs)
    lti = control.ss(
        lti,
        inputs=[*reference, *measured_names, *signal_names("xmd", k)],
        outputs=[*plant.inputs, *signal_names("xm", k)],
        name="eidmrc_controller",
    )
    return ControllerSystem(
        lti=lti,
        mrc=mrc,
        reference_inputs=reference,
        measured_inputs=measured_names,
        control_outputs=tuple(plant.inputs),
    )
