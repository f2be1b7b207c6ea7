"""One way to run: ``towjax.solve`` of a ``Problem`` -> ``Trajectory``, the same function
on concrete values (the Python edge) and inside ``jit``/``vmap`` (traced), one result
type with its files, and one metrics module for reports and objectives."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import sphere_system

import towjax as tj
from towjax import metrics, presets
from towjax.trajectory import OUTPUT_FIELDS, STEP_FIELDS

#: A short open-loop manoeuvre of the sphere tow (speed change from 1 s).
SHIP = tj.ShipMotion(speed_times=jnp.array([1.0, 4.0]), speeds=jnp.array([3.14, 2.5]),
                     shape="cosine")


def _problem(**kw) -> tj.Problem:
    return tj.Problem(sphere_system(8, ship=SHIP), dt=0.2, t_end=6.0, output_interval=1.0,
                      **kw)


@pytest.fixture(scope="module")
def concrete():
    return tj.solve(_problem())


def test_solve_is_one_function_concrete_and_traced(concrete):
    """The concrete run (checked, in segments, NumPy) and the traced one (one rollout
    inside jit) of the same problem give the same trajectory."""
    traced = jax.jit(lambda s: tj.solve(dataclasses.replace(_problem(), system=s)))(
        sphere_system(8, ship=SHIP)).to_numpy()
    assert concrete.status == traced.status == 0 and concrete.steady_ok and traced.steady_ok
    for name in OUTPUT_FIELDS + STEP_FIELDS:
        np.testing.assert_allclose(getattr(traced, name), getattr(concrete, name),
                                   rtol=1e-12, atol=1e-9, err_msg=name)
    assert concrete.compile_s >= 0.0 and np.isnan(traced.compile_s)
    # the run moved (a speed change), the steady start is the first output
    assert abs(concrete.depth[-1] - concrete.depth[0]) > 0.5
    np.testing.assert_allclose(concrete.t, np.arange(7.0))
    assert concrete.step_t.shape == (30,) and concrete.step_t[-1] == pytest.approx(6.0)
    # open loop: nothing commanded, the tracking errors are zero
    np.testing.assert_array_equal(concrete.depth_command, concrete.depth)


def test_solve_of_constants_inside_jit_takes_the_traced_path(concrete):
    """Every leaf a constant closed over, but inside jit: every array computed from
    them is staged, so solve (and its steady state) must take the traced path."""
    traced = jax.jit(lambda: tj.solve(_problem()))().to_numpy()
    assert traced.status == 0 and traced.steady_ok
    np.testing.assert_allclose(traced.y, concrete.y, rtol=1e-12, atol=1e-9)


def test_a_given_initial_states_ok_is_reported_concrete_and_traced(concrete):
    """A run from a given steady state reports that state's ``ok`` as ``steady_ok`` on
    both paths (what a Monte Carlo chunk does with the steady states it solved apart)."""
    ss = tj.steady_state(sphere_system(8, ship=SHIP))
    bad = dataclasses.replace(ss, ok=jnp.asarray(False))
    run = jax.jit(lambda initial: tj.solve(_problem(initial=initial)))
    for initial, ok in ((ss, True), (bad, False)):
        traced = run(initial).to_numpy()
        plain = tj.solve(_problem(initial=initial), throw=False)
        assert bool(traced.steady_ok) == bool(plain.steady_ok) == ok
        np.testing.assert_allclose(traced.y, concrete.y, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(plain.y, concrete.y)


def test_simulate_and_closed_loop_run_are_wrappers_of_solve(concrete):
    system = sphere_system(8, ship=SHIP)
    ss = tj.steady_state(system)
    sim = tj.simulate(system, ss, dt=0.2, t_end=6.0, output_interval=1.0)
    assert isinstance(sim, tj.Trajectory) and tj.Results is tj.Trajectory
    np.testing.assert_allclose(sim.y, concrete.y, rtol=0, atol=0)
    run = tj.closed_loop_run(system, None, None, dt=0.2, t_end=6.0)
    np.testing.assert_allclose(run.y, concrete.y, rtol=1e-12, atol=1e-9)


def test_a_batch_of_problems_is_one_trajectory_with_a_batch_axis(concrete):
    masses = jnp.array([530.0, 600.0])

    def one(mass):
        system = sphere_system(8, ship=SHIP)
        system = dataclasses.replace(system, terminal=dataclasses.replace(system.terminal,
                                                                          mass=mass))
        return tj.solve(dataclasses.replace(_problem(), system=system))

    batch = jax.jit(jax.vmap(one))(masses).to_numpy()
    assert batch.depth.shape == (2, 7) and batch.status.shape == (2,)
    tj.check_trajectory(batch)
    np.testing.assert_allclose(batch.y[0], concrete.y, rtol=1e-12, atol=1e-9)
    assert batch.depth[1, -1] > batch.depth[0, -1]  # a heavier body hangs deeper


def test_problem_refuses_a_bad_time_grid_and_solve_a_non_problem():
    with pytest.raises(tj.ConfigError, match="output_interval"):
        tj.solve(tj.Problem(sphere_system(8), dt=0.2, t_end=6.0, output_interval=0.3))
    with pytest.raises(TypeError, match="towjax.Problem"):
        tj.solve(sphere_system(8))
    with pytest.raises(tj.ConfigError, match="forward_mode"):
        tj.solve(_problem(), forward_mode="reverse")


def test_a_trajectory_saves_and_loads_every_field(concrete, tmp_path):
    concrete.save(tmp_path / "run.npz")
    back = tj.Trajectory.load(tmp_path / "run.npz")
    for f in dataclasses.fields(tj.Trajectory):
        a, b = getattr(concrete, f.name), getattr(back, f.name)
        if isinstance(a, dict):
            assert a.keys() == b.keys()
        elif f.name in ("compile_s", "run_s"):
            assert a == pytest.approx(b)
        else:
            np.testing.assert_array_equal(a, b, err_msg=f.name)


def test_a_results_file_of_towjax_0x_still_loads(concrete, tmp_path):
    """The old ``Results.save`` layout: ``inputs``, ``step_t``, no commands."""
    old = {name: getattr(concrete, name) for name in
           ("t", "y", "positions", "z", "body_position", "ship_position",
            "newton_iterations", "newton_residual", "factorizations")}
    old.update(inputs=concrete.deflections, step_t=np.arange(1, 31) * 0.2, status=0,
               compile_s=1.0, run_s=2.0)
    np.savez(tmp_path / "old.npz", **old)
    back = tj.Trajectory.load(tmp_path / "old.npz")
    assert back.dt == pytest.approx(0.2) and back.status == 0
    np.testing.assert_array_equal(back.deflections, concrete.deflections)
    assert np.all(np.isnan(back.depth_command))
    np.testing.assert_allclose(back.step_t, concrete.step_t)


def test_the_runs_program_compiles_in_the_background_while_the_steady_state_is_solved(
        compile_calls, monkeypatch):
    """With a core free, the run's program is compiled (or loaded) in a background
    thread from the steady state's shapes, and the run uses that program: the same
    trajectory as compiled in turn, and no program compiled twice."""
    from towjax import _executables

    problem = dataclasses.replace(_problem(), system=sphere_system(9, ship=SHIP))
    monkeypatch.setenv("TOWJAX_BACKGROUND_COMPILES", "0")
    reference = tj.solve(problem)
    monkeypatch.setenv("TOWJAX_BACKGROUND_COMPILES", "1")
    monkeypatch.setattr(_executables, "_MEMORY", {})
    compile_calls.clear()
    calls = compile_calls
    traj = tj.solve(problem)
    run = [(how, main) for name, how, main in calls if name.endswith("_run_segment")]
    assert run[0][0] in ("compiled", "disk") and not run[0][1]  # in the background
    assert run[1:] == [(run[1][0], True)] and run[1][0] in ("prefetched", "memory")
    built = [name for name, how, _ in calls if how in ("compiled", "disk")]
    assert len(built) == len(set(built))  # the polish too: nothing built twice
    for name in OUTPUT_FIELDS + STEP_FIELDS:
        np.testing.assert_array_equal(getattr(traj, name), getattr(reference, name), name)
    assert traj.compile_s >= 0.0


def test_compile_ahead_of_a_problem_from_a_given_steady_state(compile_calls):
    system = sphere_system(10, ship=SHIP)
    initial = tj.steady_state(system)
    problem = dataclasses.replace(_problem(), system=system, initial=initial)
    assert tj.compile_ahead(problem)
    assert not tj.compile_ahead(problem)  # under way, or done: not again
    traj = tj.solve(problem)
    run = [(how, main) for name, how, main in compile_calls if name.endswith("_run_segment")]
    assert [main for _, main in run] == [False, True] and run[1][0] in ("prefetched", "memory")
    assert traj.status == 0 and abs(traj.depth[-1] - traj.depth[0]) > 0.5
    with pytest.raises(TypeError, match="Problem"):
        tj.compile_ahead(system)
    assert not jax.jit(lambda s: tj.compile_ahead(dataclasses.replace(problem, system=s)))(
        system)  # traced: nothing to compile apart


@pytest.fixture(scope="module")
def paper_run():
    """The paper's closed loop, short (N = 30 as in test_closed_loop.py, so that the
    compiled segment is shared through the cache; switch-on at 300 s, to 340 s)."""
    loop = presets.paper_loop(presets.paper_controller(mode="exact"))
    return tj.solve(tj.Problem(presets.paper(30), dt=0.1, t_end=340.0, output_interval=1.0,
                               inputs=presets.paper_deflections(), loop=loop))


def test_report_is_metrics_as_numbers_with_the_correlation(paper_run):
    rep = metrics.report(paper_run, t_from=310.0, limit=np.radians(25.0),
                         control_names=("delta_main",))
    m = metrics.metrics(paper_run, t_from=310.0, limit=np.radians(25.0))
    for key, value in m.items():
        assert rep[key] == pytest.approx(float(value)), key
    assert rep["failed"] is False  # a bool (it was ~True == -2 for a concrete run)
    w = paper_run.t >= 310.0
    expected = np.corrcoef(paper_run.deflections[w, 0], paper_run.depth_command[w])[0, 1]
    assert rep["delta_main_corr_with_cmd"] == pytest.approx(expected, rel=1e-10)
    err = paper_run.depth[w] - paper_run.depth_command[w]
    assert rep["depth_rms_error_m"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-12)
    # the commands are the loop's, at the output times
    cmd = jax.vmap(presets.paper_loop(presets.paper_controller()).commands.at)(
        jnp.asarray(paper_run.t))
    np.testing.assert_allclose(paper_run.depth_command, cmd[:, 0], rtol=1e-14)
    # paper_metrics is the report with the paper's settings
    from towjax.paper import paper_metrics

    assert paper_metrics(paper_run, from_s=310.0)["depth_rms_error_m"] == \
        rep["depth_rms_error_m"]
    with pytest.raises(ValueError, match="no output time at or after 400"):
        metrics.report(paper_run, t_from=400.0)
