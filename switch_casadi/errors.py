"""Exceptions raised by switch-casadi: each says what was wrong and what is allowed."""


class SwitchCasadiError(Exception):
    """Base class of the package's own errors (the CLI prints these as one line)."""


class ParameterError(SwitchCasadiError, ValueError):
    """A parameter, option or parameter file is malformed or non-physical."""


class SimulationError(SwitchCasadiError, RuntimeError):
    """The integrator failed; carries the time reached and the solver's message."""

    def __init__(self, t_reached: float, solver: str, message: str):
        self.t_reached = t_reached
        self.solver = solver
        self.solver_message = message
        super().__init__(f"{solver} failed after t = {t_reached:.6g} s: {message}")

    def __reduce__(self):
        """Rebuilt from its three fields: a worker process's failure (a process pool, Dask) reaches the parent whole."""
        return type(self), (self.t_reached, self.solver, self.solver_message)


class OutputError(SwitchCasadiError, OSError):
    """An output path cannot be written (a folder, a FIFO, a missing folder, a full disk, ...)."""
