"""Exceptions raised at towjax's Python entry points (never inside traced code)."""


class TowjaxError(Exception):
    """Base class of all towjax errors."""


class ConfigError(TowjaxError, ValueError):
    """Invalid input: names the field, the value given and what is allowed."""

    def __init__(self, field: str, value: object, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"{field} = {value!r} is invalid: {allowed}")


class ConvergenceError(TowjaxError, RuntimeError):
    """A Newton solve did not converge (time in s, final scaled residual)."""

    #: What to try, by what was solved.
    HINTS = {
        "time step": "try a smaller dt, more Newton iterations, or check that the cable "
                     "stays taut",
        "steady state": "check the configuration: a body that barely sinks, a current "
                        "faster than the tow, or fins at a large angle",
    }

    def __init__(self, time: float, residual: float, iterations: int, what: str = "time step",
                 hint: str | None = None):
        self.time, self.residual, self.iterations = time, residual, iterations
        hint = self.HINTS.get(what, "") if hint is None else hint
        super().__init__(
            f"Newton solve of the {what} at t = {time:.4f} s did not converge: scaled residual "
            f"{residual:.3e} after {iterations} iterations" + (f" ({hint})" if hint else "")
        )


class SlackCableError(TowjaxError, RuntimeError):
    """The cable went slack (tension <= 0), which the taut-cable model cannot represent."""

    def __init__(self, time: float, node: int, tension: float):
        self.time, self.node, self.tension = time, node, tension
        super().__init__(
            f"cable went slack at t = {time:.4f} s: tension {tension:.4g} N at node {node} "
            f"(node 0 is the body end). The Ablow-Schechter model needs T > 0 everywhere; "
            f"reduce the manoeuvre's severity or increase the body's wet weight/drag"
        )


class OutOfWaterError(TowjaxError, RuntimeError):
    """A part of the tow lies above the sea surface or below the seabed, outside the
    water the model describes (a fully submerged cable and body)."""

    def __init__(self, time: float, what: str, depth: float, limit: str):
        self.time, self.what, self.depth = time, what, depth
        super().__init__(f"{what} is {limit} at t = {time:.4f} s (depth {depth:.4g} m): the "
                         "model holds a submerged cable and body (check buoyancy, mass and "
                         "current)")


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C (SIGINT) between two of its segments.

    A ``KeyboardInterrupt``, so that it stops a script or a notebook cell as Ctrl-C does;
    ``results`` holds what was computed up to ``time`` (s), when there is any.
    """

    def __init__(self, time: float, results: object = None):
        self.time, self.results = time, results
        super().__init__(f"run interrupted at t = {time:.4f} s")
