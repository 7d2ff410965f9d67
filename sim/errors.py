"""The two ways TreadSim refuses: bad parameters and a carcass iteration that does not settle."""

from __future__ import annotations


class ParameterError(ValueError):
    """A physical or numerical parameter is out of range (one line, fit for the CLI)."""


class ConvergenceError(RuntimeError):
    """The self-consistent carcass iteration (docs/model.md 2.8) did not reach its tolerance."""

    def __init__(self, message: str, n_failed: int, worst_residual: float) -> None:
        super().__init__(message)
        self.n_failed = n_failed
        self.worst_residual = worst_residual
