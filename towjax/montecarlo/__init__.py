"""Monte Carlo over scenarios: batches of closed-loop runs, in chunks, on devices.

:func:`montecarlo` draws ``n`` scenarios from a :class:`ScenarioDistribution` (a random
current and any parameters of the system or the control loop named by path) and runs
each one as a whole closed-loop run (:func:`towjax.trajectory.closed_loop_run`: steady
state, then the rollout), ``chunk`` scenarios at a time inside one compiled program,
so memory stays bounded by the chunk: on a CPU each device runs its share one
scenario after another, on an accelerator as one ``jax.vmap`` (the ``lanes``
argument of :func:`montecarlo`). It returns a
:class:`MonteCarloResult`: every scenario's sampled parameters and metrics, its
status (failed scenarios are flagged and counted, never dropped), optionally time
series, and :func:`summarize` gives the statistics over the successful ones.

Determinism: scenario i is a function of ``jax.random.fold_in(key, i)`` only (its
parameters and its current realisation), so the same key gives the same scenarios
whatever n, the chunk size or the number of devices, and :func:`run_scenario` reruns
one scenario on its own.

Batched Newton: under ``vmap`` the runs use :class:`~towjax.solver.NewtonOptions` with
``batch_axis`` set, so the chord Newton of each time step forms a Jacobian only when
some member of the batch needs one, and each member's iterates are those of its own
unbatched solve (see :class:`~towjax.solver.NewtonOptions`).

Scale-out: the chunk is split over a 1-D device mesh (axis ``"scenarios"``) with
``jax.shard_map``: each device runs its share, with no communication
inside the run. By default the mesh holds every device JAX sees, ``jax.devices()``:
all local devices (on a CPU one per core, which towjax asks for at import: see
:mod:`towjax._xla` and ``TOWJAX_CPU_DEVICES``) and, after
``jax.distributed.initialize()``, the devices of every process. Run the same program
on every host: each process builds the same inputs from the key, feeds its own
devices' shares, and every process gets the whole result back.

Units are SI (m, s, m/s, N, rad) unless a name says otherwise (``_deg``).
"""

from towjax.montecarlo.distributions import (
    CurrentDistribution,
    Fixed,
    Normal,
    ScenarioDistribution,
    Uniform,
    default_distribution,
    draw,
    scenario,
)
from towjax.montecarlo.results import MonteCarloResult, summarize, summary_table, to_columns
from towjax.montecarlo.runner import (
    BATCH_AXIS,
    CPU_LANES,
    DEFAULT_SERIES,
    MESH_AXIS,
    SERIES,
    RunSpec,
    montecarlo,
    run_scenario,
)

__all__ = [
    "BATCH_AXIS", "CPU_LANES", "DEFAULT_SERIES", "MESH_AXIS", "SERIES", "CurrentDistribution",
    "Fixed", "MonteCarloResult", "Normal", "RunSpec", "ScenarioDistribution", "Uniform",
    "default_distribution", "draw", "montecarlo", "run_scenario", "scenario", "summarize",
    "summary_table", "to_columns",
]
