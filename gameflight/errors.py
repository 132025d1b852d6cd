"""The one error family of gameflight.

Every error a user can cause or meet derives from :class:`GameflightError`,
and each also subclasses the builtin it resembles, so library users can catch
``ValueError`` or ``ConnectionError`` as usual. The CLI turns these into a
message and an exit code in one place (``gameflight.cli``); nothing else
prints them.

Exit codes: 2 for bad input (mission, vehicle, reference, game parameters),
3 for link and autopilot problems, 4 for a flight that ended in a failsafe.
"""

from __future__ import annotations

from dataclasses import dataclass


class GameflightError(Exception):
    """Base of every gameflight error."""

    exit_code: int = 1


@dataclass(frozen=True)
class Problem:
    """One problem in an input file: where it is and what is wrong."""

    path: str  #: dotted field path, e.g. ``game.alpha`` or ``reference.waypoints[2].t``
    message: str
    line: int | None = None  #: 1-based line in the file, when known
    file: str | None = None

    def __str__(self) -> str:
        where = self.file or ""
        if self.line is not None:
            where = f"{where}:{self.line}" if where else f"line {self.line}"
        loc = f"{where}: " if where else ""
        field = f"{self.path}: " if self.path else ""
        return f"{loc}{field}{self.message}"


class InputError(GameflightError, ValueError):
    """Bad input: a file, a parameter or a reference that cannot be used (exit 2)."""

    exit_code = 2


class MissionError(InputError):
    """A mission or vehicle file that does not validate; carries one :class:`Problem` per fault."""

    def __init__(self, problems: list[Problem] | Problem | str, file: str | None = None):
        if isinstance(problems, str):
            problems = [Problem(path="", message=problems, file=file)]
        elif isinstance(problems, Problem):
            problems = [problems]
        self.problems = list(problems)
        self.file = file
        super().__init__("\n".join(str(p) for p in self.problems))


class InfeasibleReference(InputError):
    """A reference that is singular or infeasible for the vehicle, at a given time."""

    def __init__(self, message: str, t: float | None = None):
        self.t = t
        where = f"at t = {t:.3f} s: " if t is not None else ""
        super().__init__(f"reference refused {where}{message}")


class GameEscapeError(InputError):
    """The game Riccati equation escaped to infinity: no saddle point for these parameters."""

    def __init__(self, alpha: float, beta: float, t: float, detail: str = ""):
        self.alpha, self.beta, self.t = alpha, beta, t
        msg = (
            f"the game has no saddle point for alpha = {alpha:g}, beta = {beta:g}: "
            f"the Riccati solution P escapes to infinity at t = {t:.3f} s (integrating backward from t_f)"
        )
        if detail:
            msg += f"; {detail}"
        msg += ". Raise beta or lower alpha (alpha < beta always solves)."
        super().__init__(msg)


class SampledLoopUnstable(InputError):
    """The gains are too fast for the control rate: the zero-order-hold loop is unstable."""

    def __init__(self, alpha: float, beta: float, rate_hz: float, radius: float, t: float):
        self.alpha, self.beta, self.rate_hz, self.radius, self.t = alpha, beta, rate_hz, radius, t
        super().__init__(
            f"the gains for alpha = {alpha:g}, beta = {beta:g} are too fast for a {rate_hz:g} Hz loop: "
            f"the sampled closed loop has spectral radius {radius:.3g} > 1 at t = {t:.3f} s, so the flight "
            "would diverge. Raise beta (further from alpha), raise alpha, or raise rate_hz."
        )


class ScheduleError(InputError):
    """A schedule file that is missing, corrupt or not of this format version."""


class LinkError(GameflightError, ConnectionError):
    """The MAVLink link or the pose feed failed (no heartbeat, refused command, bad URL) (exit 3)."""

    exit_code = 3


class EngineError(GameflightError, RuntimeError):
    """The compiled SITL engine could not be built in this environment (numba failed to compile it) (exit 1)."""

    exit_code = 1


class FlightAborted(GameflightError, RuntimeError):
    """A flight ended in a failsafe (the vehicle was told to hold) (exit 4)."""

    exit_code = 4

    def __init__(self, reason: str, action: str = "hold"):
        self.reason, self.action = reason, action
        super().__init__(f"flight ended by failsafe: {reason}; vehicle commanded to {action}")
