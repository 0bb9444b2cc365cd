"""Exception and warning types of the toolbox.

Every error the toolbox raises on purpose derives from :class:`EidMrcError`.
Errors about bad arguments also derive from :class:`ValueError`, so code that
already catches ``ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = [
    "ConvergenceError",
    "DimensionError",
    "EidMrcError",
    "InfeasibleDesignError",
    "InputError",
    "PadeRangeWarning",
    "StepSizeWarning",
    "VerificationError",
]


class EidMrcError(Exception):
    """Base class of every error raised by eidmrc_toolbox."""


class InputError(EidMrcError, ValueError):
    """An argument has the wrong type, shape or value.

    Parameters
    ----------
    message : str
        Human-readable explanation; it names the argument and what was expected.
    argument : str, optional
        Name of the offending argument, kept for programmatic use.
    """

    def __init__(self, message: str, *, argument: str | None = None):
        super().__init__(message)
        self.argument = argument


class DimensionError(InputError):
    """Matrices or signals do not have conformable dimensions."""


class InfeasibleDesignError(EidMrcError):
    """The design LMIs could not be solved to a verified certificate.

    Parameters
    ----------
    message : str
        What failed; ``" Hint: "`` and ``hint`` are appended when a hint is given.
    status : str, optional
        Stored as :attr:`status` (default ``"infeasible"``).
    hint : str, optional
        Stored as :attr:`hint` (default: none).

    Attributes
    ----------
    status : str
        Solver (or structural check) status, e.g. ``"infeasible"``.
    hint : str
        What to change to make the problem solvable, when known.
    """

    def __init__(self, message: str, *, status: str = "infeasible", hint: str = ""):
        full = message if not hint else f"{message} Hint: {hint}"
        super().__init__(full)
        self.status = status
        self.hint = hint


class VerificationError(EidMrcError):
    """A result failed the toolbox's independent (solver-free) verification."""


class ConvergenceError(EidMrcError):
    """A numerical approximation did not converge (e.g. delay spectrum)."""


class PadeRangeWarning(UserWarning):
    """A Padé approximation was asked for beyond the range it represents."""


class StepSizeWarning(UserWarning):
    """A time step is too large for the chosen integration method."""
