"""One enumeration of status codes: how a run ended and why an optimiser stopped.

A run (:class:`~towjax.trajectory.Trajectory`, a
Monte Carlo scenario) reports :data:`OK` (0) or one of its failure codes; an
optimiser of :mod:`tuning` reports a stop reason (``History.reason``). The codes are
unique across both, so a code means one thing wherever it appears (non-finite values
are :data:`NON_FINITE` in both), and 0 means OK only: no stop reason is 0.
"""

#: A run: every step converged (the only code that means success of a run).
OK = 0
#: A run: a Newton solve did not converge.
NOT_CONVERGED = 1
#: A run: the cable went slack (tension <= 0).
SLACK = 2
#: A run: non-finite values; an optimiser: the loss or gradient was NaN/inf.
NON_FINITE = 3
#: A run: the body or the cable rose above the surface (or below a seabed).
OUT_OF_WATER = 4
#: A run: stopped by Ctrl-C.
INTERRUPTED = 5

#: An optimiser: the iteration budget was used up.
MAXITER = 10
#: An optimiser: gradient norm <= gtol (converged).
GTOL = 11
#: An optimiser: relative decrease of the loss in one iteration <= ftol (converged).
FTOL = 12
#: An optimiser: step length <= xtol relative to the iterate (converged).
XTOL = 13
#: An optimiser: no trial point of the line search gave a sufficient decrease.
LINESEARCH = 14
#: An optimiser: Levenberg-Marquardt rejected steps until the damping overflowed.
STALLED = 15
#: An optimiser's loop has not stopped yet (never in a returned history).
RUNNING = -1

#: The codes a run can end with, and those an optimiser can stop with.
RUN_CODES = (OK, NOT_CONVERGED, SLACK, NON_FINITE, OUT_OF_WATER, INTERRUPTED)
STOP_CODES = (MAXITER, GTOL, FTOL, XTOL, NON_FINITE, LINESEARCH, STALLED)
#: The stop reasons that mean an optimiser converged.
CONVERGED_CODES = (GTOL, FTOL, XTOL)
