"""The EID low-pass filter ``Fe(s)``, eq. (10), and the EID estimator (7), (9), (10).

``dxe = [Ae xe + Be w_hat] dt``, ``ye = Ce xe``; ``w_hat`` is the
equivalent-input-disturbance estimate (9), ``ye`` is subtracted from the
control (11).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._validation import as_matrix, as_vector, check_hurwitz, frozen_array
from .errors import DimensionError, InputError
from .plant import StochasticPlant, signal_names

if TYPE_CHECKING:
    import control

__all__ = ["EIDFilter", "eid_estimator"]


@dataclass(frozen=True, eq=False)
class EIDFilter:
    """The EID filter ``Fe(s) = Ce (sI - Ae)^{-1} Be``.

    Parameters
    ----------
    Ae : array_like, shape (ne, ne)
        Filter state matrix; must be Hurwitz.
    Be : array_like, shape (ne, m)
        Filter input matrix (``w_hat`` has the plant's input dimension m).
    Ce : array_like, shape (m, ne)
        Filter output matrix.

    Raises
    ------
    InputError
        Non-finite entries or an ``Ae`` that is not Hurwitz.
    DimensionError
        Non-conformable shapes.

    Examples
    --------
    The paper's filter, ``Fe(s) = diag(100/(s+101), 50/(s+51))``:

    >>> f = EIDFilter(Ae=np.diag([-101.0, -51.0]), Be=np.diag([100.0, 50.0]), Ce=np.eye(2))
    >>> np.round(np.diag(f.dc_gain), 4)
    array([0.9901, 0.9804])
    """

    Ae: np.ndarray
    Be: np.ndarray
    Ce: np.ndarray

    def __post_init__(self):
        Ae = as_matrix("Ae", self.Ae, square=True)
        ne = Ae.shape[0]
        Be = as_matrix("Be", self.Be, shape=(ne, None))
        Ce = as_matrix("Ce", self.Ce, shape=(Be.shape[1], ne))
        check_hurwitz("Ae", Ae, what="Ae must be Hurwitz for a stable EID filter")
        for key, val in (("Ae", Ae), ("Be", Be), ("Ce", Ce)):
            object.__setattr__(self, key, val)

    @classmethod
    def from_ss(cls, sys: control.StateSpace) -> EIDFilter:
        """The filter realised by a continuous-time ``control.StateSpace`` (its A, B, C).

        Parameters
        ----------
        sys : control.StateSpace
            Square (``m`` inputs, ``m`` outputs), strictly proper (``D = 0``), stable.

        Returns
        -------
        EIDFilter

        Raises
        ------
        InputError
            Not a continuous-time ``StateSpace``, not square, ``D`` not zero, or unstable.

        Examples
        --------
        >>> import control
        >>> fe = EIDFilter.from_ss(control.ss([[-11.0]], [[10.0]], [[1.0]], 0))
        >>> np.round(fe.dc_gain, 4)
        array([[0.9091]])
        """
        _check_lti("sys", sys)
        if sys.ninputs != sys.noutputs:
            raise InputError(
                f"sys must be square (Fe maps w_hat to ye, both of the plant's input size); "
                f"got {sys.noutputs} outputs x {sys.ninputs} inputs",
                argument="sys",
            )
        return cls(Ae=sys.A, Be=sys.B, Ce=sys.C)

    @classmethod
    def first_order(cls, cutoff, leak=1.0, gain=1.0) -> EIDFilter:
        """A first-order low-pass per channel, ``Fe_i(s) = gain_i wc_i / (s + wc_i + leak_i)``.

        Inside the EID loop the estimate (9) contains ``ye`` itself, so the filter
        state evolves with ``Ae + Be Ce = -diag(leak + (1 - gain) wc)``: with
        ``leak = 0`` and ``gain = 1`` that is zero, a marginal integrator that no
        design can stabilise. The default ``leak = 1`` is the paper's choice:
        ``first_order([100, 50])`` gives ``Ae = diag(-101, -51)``,
        ``Be = diag(100, 50)``, ``Ce = I``, so ``Ae + Be Ce = -I``.

        Parameters
        ----------
        cutoff : float or array_like (m,)
            Cutoff frequencies ``wc_i`` (rad/s), positive.
        leak : float or array_like (m,)
            Decay rate ``-(Ae + Be Ce)`` of the filter inside the EID loop (for
            ``gain = 1``); non-negative, default 1.
        gain : float or array_like (m,)
            Scale of ``Be``; positive, default 1.

        Returns
        -------
        EIDFilter
            With ``Ae = -diag(wc + leak)``, ``Be = diag(gain * wc)``, ``Ce = I``.

        Raises
        ------
        InputError
            Non-positive cutoff or gain, negative leak, or mismatched sizes.

        Examples
        --------
        >>> f = EIDFilter.first_order([100.0, 50.0])
        >>> np.diag(f.Ae), np.diag(f.effective_A)
        (array([-101.,  -51.]), array([-1., -1.]))
        """
        wc = as_vector("cutoff", cutoff)
        if np.any(wc <= 0):
            raise InputError(f"cutoff entries must be positive; got {wc}", argument="cutoff")
        lk = _per_channel("leak", leak, wc.size)
        g = _per_channel("gain", gain, wc.size)
        if np.any(lk < 0):
            raise InputError(f"leak must be non-negative; got {lk}", argument="leak")
        if np.any(g <= 0):
            raise InputError(f"gain must be positive; got {g}", argument="gain")
        return cls(Ae=-np.diag(wc + lk), Be=np.diag(g * wc), Ce=np.eye(wc.size))

    @property
    def order(self) -> int:
        """Number of filter states ``ne``."""
        return self.Ae.shape[0]

    @property
    def m(self) -> int:
        """Number of channels (the plant's input dimension)."""
        return self.Be.shape[1]

    @property
    def dc_gain(self) -> np.ndarray:
        """``Fe(0) = -Ce Ae^{-1} Be`` (m x m)."""
        return frozen_array(-self.Ce @ np.linalg.solve(self.Ae, self.Be))

    @property
    def effective_A(self) -> np.ndarray:
        """``Ae + Be Ce``: the filter's state matrix inside the EID loop.

        Substituting (9) and (11), ``w_hat`` contains ``ye`` itself, so the
        filter state obeys ``dxe = [(Ae + Be Ce) xe + Be B1+ L C (x - xo)] dt``.
        """
        return frozen_array(self.Ae + self.Be @ self.Ce)

    def system(self) -> control.StateSpace:
        """``Fe(s)`` as a ``control.StateSpace``: inputs ``w_hat[i]``, outputs ``ye[i]``.

        States are ``xe[0..ne-1]``.

        Examples
        --------
        >>> fe = EIDFilter.first_order([100.0, 50.0]).system()
        >>> fe.input_labels, fe.output_labels
        (['w_hat[0]', 'w_hat[1]'], ['ye[0]', 'ye[1]'])
        """
        import control

        return control.ss(
            self.Ae,
            self.Be,
            self.Ce,
            np.zeros((self.m, self.m)),
            inputs=signal_names("w_hat", self.m),
            outputs=signal_names("ye", self.m),
            states=signal_names("xe", self.order),
            name="Fe",
        )


def _check_lti(name: str, sys) -> None:
    # a continuous-time, strictly proper StateSpace (shared with MRC.from_lowpass)
    import control

    if not isinstance(sys, control.StateSpace):
        raise InputError(
            f"{name} must be a control.StateSpace; got {type(sys).__name__}", argument=name
        )
    if not control.isctime(sys, strict=True):
        raise InputError(f"{name} must be continuous-time; got dt = {sys.dt}", argument=name)
    if np.any(np.asarray(sys.D) != 0):
        raise InputError(f"{name} must be strictly proper (D = 0)", argument=name)


def _per_channel(name: str, value, size: int) -> np.ndarray:
    if np.ndim(value) == 0:
        return np.full(size, as_vector(name, value)[0])
    return as_vector(name, value, size=size)


def eid_estimator(plant: StochasticPlant, eid: EIDFilter, L) -> control.StateSpace:
    """The EID estimator: observer (7), disturbance estimate (9) and filter (10).

    With ``ue = u + ye`` (the control law (11), ``u = ue - ye``, solved for ``ue``)::

        dxo/dt = A xo + L (y - C xo) + B1 ue
        w_hat  = B1+ L (y - C xo) + ue - u  =  B1+ L (y - C xo) + ye
        dxe/dt = Ae xe + Be w_hat,            ye = Ce xe

    Parameters
    ----------
    plant : StochasticPlant
        Supplies ``A``, ``B1``, ``C`` and ``B1+``; noise and ``Hf`` are what is estimated.
    eid : EIDFilter
        ``Fe(s)`` with ``m`` channels.
    L : array_like, shape (n, q)
        Observer gain.

    Returns
    -------
    control.StateSpace
        Inputs ``u[0..m-1]`` (the plant input actually applied), ``y[0..q-1]``
        (indexed names whatever the plant's signal names, as in the loop
        builders of :mod:`~eidmrc_toolbox.loop_response`);
        outputs ``xo[0..n-1]``, ``w_hat[0..m-1]``, ``ye[0..m-1]``; states
        ``xo[...]`` then ``xe[...]``.

    Raises
    ------
    InputError
        ``plant`` or ``eid`` of the wrong type.
    DimensionError
        ``L`` not ``n x q`` (``argument="L"``) or a filter without ``m`` channels.

    Examples
    --------
    A constant input disturbance ``d`` is estimated exactly in steady state when
    ``Fe(0) = I``:

    >>> import control
    >>> plant = StochasticPlant(A=[[-1.0]], B1=[[1.0]], C=[[1.0]])
    >>> est = eid_estimator(plant, EIDFilter.first_order(10.0, leak=0.0), L=[[4.0]])
    >>> loop = control.interconnect(
    ...     [plant.to_statespace(), est], inputs=["u[0]", "wd[0]"], outputs=["w_hat[0]"],
    ...     check_unused=False)
    >>> np.round(loop.dcgain(), 12)  # w_hat from (u, d): u is known, d is estimated
    array([[0., 1.]])
    """
    import control

    for key, value, cls in (("plant", plant, StochasticPlant), ("eid", eid, EIDFilter)):
        if not isinstance(value, cls):
            raise InputError(
                f"{key} must be a {cls.__name__}; got {type(value).__name__}", argument=key
            )
    n, m, q = plant.n, plant.m, plant.q
    L = as_matrix("L", L, shape=(n, q))
    if eid.m != m:
        raise DimensionError(
            f"the EID filter must have m = {m} channels (the plant's inputs); got {eid.m}",
            argument="eid",
        )
    A, B1, C, Bp = plant.A, plant.B1, plant.C, plant.B1_pinv
    Ae, Be, Ce = eid.Ae, eid.Be, eid.Ce
    ne = eid.order
    gain = Bp @ L  # m x q: y - C xo -> w_hat
    state = np.block([[A - L @ C, B1 @ Ce], [-Be @ gain @ C, Ae + Be @ Ce]])
    inputs = np.block([[B1, L], [np.zeros((ne, m)), Be @ gain]])
    outputs = np.block(
        [
            [np.eye(n), np.zeros((n, ne))],
            [-gain @ C, Ce],
            [np.zeros((m, n)), Ce],
        ]
    )
    feedthrough = np.block(
        [
            [np.zeros((n, m + q))],
            [np.zeros((m, m)), gain],
            [np.zeros((m, m + q))],
        ]
    )
    return control.ss(
        state,
        inputs,
        outputs,
        feedthrough,
        inputs=signal_names("u", m) + signal_names("y", q),
        outputs=signal_names("xo", n) + signal_names("w_hat", m) + signal_names("ye", m),
        states=signal_names("xo", n) + signal_names("xe", ne),
        name="eid_estimator",
    )
