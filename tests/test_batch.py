"""simulate_many: batches on joblib processes and a real Dask cluster, equal to serial runs.

Every comparison between backends is exact (``np.array_equal``): a batch run must be the same
computation as the serial run, whichever process makes it.
"""

from __future__ import annotations

import doctest
import gc
import math
import pickle
import sys
import threading
import time

import numpy as np
import pytest
from scipy.optimize import brentq

import pidpbc_pin as pp
from pidpbc_pin import batch as batch_module
from pidpbc_pin.errors import ConfigurationError

#: short runs: the point is equality and bookkeeping, not the motion
SHORT = {"t_final": 1.5, "solver": pp.Solver(n_out=7)}


@pytest.fixture(scope="module")
def q_singular(ctrl):
    """A pendulum angle where det K(q_u) = 0 (A5 fails): simulate refuses to start there."""
    return brentq(lambda x: ctrl.det_gain(np.array([x, 0.0])), -0.5, 0.0)


@pytest.fixture(scope="module")
def q0s(q_singular):
    """Runs that succeed, one that stops (singular_gain) and one that cannot start."""
    return np.array(
        [
            [0.2, -0.6],
            [q_singular, -0.6],  # raises SimulationError: row status "error"
            [0.6, 0.5],  # stops: det K(q_u) -> 0 along the motion
            [-0.34, 0.0],
            [0.1, 0.3],
        ]
    )


@pytest.fixture(scope="module")
def serial(ctrl, q0s):
    return pp.simulate_many(ctrl, q0s, n_jobs=1, keep_trajectories=True, **SHORT)


def _same_trajectory(a, b) -> bool:
    for name in a._ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        if (x is None) != (y is None):
            return False
        if x is not None and not np.array_equal(x, y, equal_nan=True):
            return False
    return (a.status, a.message, a.nfev) == (b.status, b.message, b.nfev)


def _same_table(a, b) -> None:
    assert a.status == b.status and a.message == b.message
    for name in (
        "q0",
        "v0",
        "final_error",
        "error_norm",
        "settling_time",
        "peak_torque",
        "t_end",
        "nfev",
    ):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    if a.trajectories is not None and b.trajectories is not None:
        for i, (ta, tb) in enumerate(zip(a.trajectories, b.trajectories, strict=True)):
            assert (ta is None) == (tb is None), i
            assert ta is None or _same_trajectory(ta, tb), f"run {i} differs"


class CartPD:
    """A user's own controller (the engine's protocol only): PD on the cart, gravity along
    the slope compensated; the pendulum is left to itself."""

    state_size = 0

    def __init__(self, robot, kp=20.0, kd=8.0):
        self.robot, self.kp, self.kd = robot, kp, kd
        self.q_star = np.zeros(robot.n)

    def initial_state(self, q0, v0):
        return np.zeros(0)

    def control(self, q, v, xi):
        s = self.robot.s
        g = self.robot.potential_gradient(q)[s:]
        return g - self.kp * (q[s:] - self.q_star[s:]) - self.kd * v[s:], np.zeros(0)


# ---------------------------------------------------------------------------- pickling
def test_robot_pickles_exactly(robot, rng):
    clone = pickle.loads(pickle.dumps(robot))
    assert clone.model == robot.model and clone.coordinate_names == robot.coordinate_names
    assert clone.data is not robot.data and not clone.gravity.flags.writeable
    assert "data" not in robot.__getstate__()  # the work buffers are rebuilt, not sent
    for _ in range(5):
        q, v, tau = rng.normal(size=2), rng.normal(size=2), rng.normal(size=1)
        assert np.array_equal(clone.mass_matrix(q), robot.mass_matrix(q))
        assert np.array_equal(clone.forward_dynamics(q, v, tau), robot.forward_dynamics(q, v, tau))
        assert np.array_equal(clone.coupling_potential(q[:1]), robot.coupling_potential(q[:1]))


def test_robot_with_springs_and_generated_urdf_pickles_exactly(rng):
    robot = pp.load_model("cart_pendulum_incline", pendulum_mass=0.1234567890123)
    robot = pp.Robot.from_urdf(robot.urdf_xml, gravity=(0.0, 0.3, -9.7), springs={"cart": 3.3})
    clone = pickle.loads(pickle.dumps(robot))
    assert clone.springs == robot.springs and np.array_equal(clone.gravity, robot.gravity)
    q = rng.normal(size=2)
    assert clone.potential_energy(q) == robot.potential_energy(q)
    assert np.array_equal(clone.potential_gradient(q), robot.potential_gradient(q))


def test_controller_pickles_exactly(ctrl, rng):
    pp.simulate(
        ctrl, [0.2, -0.6], t_final=0.1, solver=pp.Solver(n_out=2)
    )  # fills the simulation caches
    clone = pickle.loads(pickle.dumps(ctrl))
    assert not clone.q_star.flags.writeable and not clone.KP.flags.writeable
    for _ in range(5):
        q, v, z1 = rng.normal(size=2) * 0.3, rng.normal(size=2), rng.normal(size=1)
        assert np.array_equal(clone.torque(q, v, z1), ctrl.torque(q, v, z1))
        assert clone.lyapunov(q, v) == ctrl.lyapunov(q, v)
    q0 = np.array([0.2, -0.6])
    assert _same_trajectory(pp.simulate(clone, q0, **SHORT), pp.simulate(ctrl, q0, **SHORT))


def test_every_read_only_array_stays_read_only_after_pickling(ctrl):
    frozen = {
        k for k, v in vars(ctrl).items() if isinstance(v, np.ndarray) and not v.flags.writeable
    }
    assert {"q_star", "KP", "potential_slope"} <= frozen  # the attributes this is about
    clone = pickle.loads(pickle.dumps(ctrl))
    assert {k for k in frozen if not getattr(clone, k).flags.writeable} == frozen
    assert "_read_only" not in vars(clone)


# ---------------------------------------------------------------------------- the table
def test_rows_summarise_the_serial_simulate_calls(ctrl, q0s, serial):
    assert len(serial) == len(q0s) and serial.backend == "serial"
    assert serial.status[1] == "error" and "SimulationError" in serial.message[1]
    assert "det K" in serial.message[1] and serial.trajectories[1] is None
    assert serial.status[2] == "singular_gain"
    assert serial.counts() == {"success": 3, "singular_gain": 1, "error": 1}
    for i in (0, 2, 3, 4):
        direct = pp.simulate(ctrl, q0s[i], **SHORT)
        row = serial[i]
        assert row.index == i and np.array_equal(row.q0, q0s[i])
        assert np.array_equal(row.final_error, direct.q[-1] - direct.q_star[-1])
        assert row.error_norm == float(np.linalg.norm(direct.final_error()))
        peak = np.nanmax(np.abs(direct.tau), axis=0)
        assert np.array_equal(row.peak_torque, peak), (i, row.peak_torque, peak)
        expected = direct.settling_time(band=0.02) if direct.success else math.nan
        assert row.settling_time == expected or (
            math.isnan(expected) and math.isnan(row.settling_time)
        )
        assert row.t_end == direct.t_end and row.nfev == direct.nfev
        assert _same_trajectory(row.trajectory, direct)
        assert row.trajectory.controller is ctrl


def test_indexing_and_subtables(serial):
    assert serial[-1].index == 4 and serial[4].status == serial.status[4]
    ok = serial[serial.success]
    assert len(ok) == 3 and ok.status == ("success",) * 3
    assert np.array_equal(serial[[0, 3]].q0, serial.q0[[0, 3]])
    assert serial[1:3].status == serial.status[1:3]
    assert [r.index for r in serial] == list(range(5))
    with pytest.raises(IndexError, match="out of range"):
        serial[5]
    with pytest.raises(IndexError, match="mask has shape"):
        serial[np.array([True, False])]


def test_text_and_html_summaries(serial):
    text = str(serial)
    assert "success 3, singular_gain 1, error 1" in text
    assert "run 1 (error): SimulationError" in text and "run 2 (singular_gain)" in text
    page = serial._repr_html_()
    assert page.count("<tr>") >= 1 + len(serial) and "singular_gain" in page
    assert "N=5" in repr(serial)


def test_to_pandas(serial):
    pd = pytest.importorskip("pandas")
    df = serial.to_pandas()
    assert isinstance(df, pd.DataFrame) and df.index.name == "run" and len(df) == 5
    assert list(df["status"]) == list(serial.status)
    assert np.array_equal(
        df["error[pendulum]"].to_numpy(), serial.final_error[:, 0], equal_nan=True
    )
    assert np.array_equal(df["peak_tau[cart]"].to_numpy(), serial.peak_torque[:, 0], equal_nan=True)
    assert np.array_equal(df["q0[cart]"].to_numpy(), serial.q0[:, 1])


def test_to_pandas_without_pandas_says_how_to_install(serial, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # makes `import pandas` fail
    with pytest.raises(ImportError, match="pip install pandas"):
        serial.to_pandas()


# ---------------------------------------------------------------------------- backends
def test_joblib_processes_equal_serial_bit_for_bit(ctrl, q0s, serial):
    # one run per task: five tasks finish in any order and must come back in input order
    par = pp.simulate_many(ctrl, q0s, n_jobs=2, chunk_size=1, keep_trajectories=True, **SHORT)
    assert par.backend == "joblib" and par.workers == 2 and par.chunk_size == 1
    _same_table(serial, par)
    assert all(t is None or t.controller is ctrl for t in par.trajectories)


@pytest.mark.slow
def test_dask_cluster_equals_serial_bit_for_bit(ctrl, q0s, serial):
    distributed = pytest.importorskip("dask.distributed", reason="pip install 'pidpbc_pin[dask]'")
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        runs = pp.simulate_many(
            ctrl, q0s, backend=client, chunk_size=2, keep_trajectories=True, **SHORT
        )
        assert runs.backend == "dask" and runs.workers == 2
        _same_table(serial, runs)
        # "dask": the current client; summary rows only
        rows = pp.simulate_many(ctrl, q0s, backend="dask", **SHORT)
        assert rows.trajectories is None
        _same_table(serial, rows)  # the table part equals too


class SharedBufferPD(CartPD):
    """CartPD that parks the measured state in the object between two steps, releasing the
    GIL in between: two threads sharing one instance would corrupt each other's torques (as
    they would share a Robot's pin.Data)."""

    def __init__(self, robot):
        super().__init__(robot)
        self.buffer = np.zeros(2 * robot.n)

    def control(self, q, v, xi):
        n = self.robot.n
        self.buffer[:n], self.buffer[n:] = q, v
        time.sleep(0)  # let another thread run here
        return super().control(self.buffer[:n].copy(), self.buffer[n:].copy(), xi)


@pytest.mark.slow
def test_dask_threads_in_one_worker_do_not_share_a_controller(robot, q0s):
    distributed = pytest.importorskip("dask.distributed", reason="pip install 'pidpbc_pin[dask]'")
    pd = SharedBufferPD(robot)
    kw = {"t_final": 0.3, "solver": pp.Solver(n_out=3)}
    serial = pp.simulate_many(pd, q0s[[0, 3, 4, 0, 3, 4]], n_jobs=1, **kw)
    with (
        distributed.LocalCluster(
            n_workers=1,
            threads_per_worker=2,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        runs = pp.simulate_many(pd, q0s[[0, 3, 4, 0, 3, 4]], backend=client, chunk_size=1, **kw)
    _same_table(serial, runs)


def test_dask_without_a_client_is_a_clear_error(ctrl, q0s):
    distributed = pytest.importorskip("dask.distributed", reason="pip install 'pidpbc_pin[dask]'")
    try:
        distributed.default_client()
        pytest.skip("a Dask client is running in this process")
    except ValueError:
        pass
    with pytest.raises(ConfigurationError, match="none is running"):
        pp.simulate_many(ctrl, q0s, backend="dask", **SHORT)


def test_a_users_controller_runs_in_workers_as_in_serial(robot, q0s):
    pd = CartPD(robot)
    serial = pp.simulate_many(pd, q0s[:4], n_jobs=1, keep_trajectories=True, **SHORT)
    par = pp.simulate_many(pd, q0s[:4], n_jobs=2, keep_trajectories=True, **SHORT)
    assert serial.status == ("success",) * 4
    _same_table(serial, par)


class LockedPD(CartPD):
    """A controller holding a lock: it cannot be pickled, so it cannot reach a worker."""

    def __init__(self, robot):
        super().__init__(robot)
        self.lock = threading.Lock()


def test_a_controller_that_cannot_be_pickled_is_a_clear_error(robot, q0s):
    pd = LockedPD(robot)
    assert pp.simulate_many(pd, q0s[:2], n_jobs=1, **SHORT).status == ("success",) * 2
    with pytest.raises(ConfigurationError, match="LockedPD.*cannot be pickled.*n_jobs=1"):
        pp.simulate_many(pd, q0s[:2], n_jobs=2, **SHORT)


def test_a_worker_thread_unpickles_the_controller_once_and_reuses_it(ctrl, q0s):
    """What a worker does with the controller it is sent: one copy per thread and batch,
    reused for the batch's later tasks; another batch (or another thread) gets its own."""
    shipped = batch_module._ship(ctrl)
    first = batch_module._received(shipped)
    assert first is not ctrl and batch_module._received(shipped) is first
    again = batch_module._ship(ctrl)  # the same controller, another batch: a fresh copy
    assert again.token != shipped.token and batch_module._received(again) is not first
    copies = []
    worker = threading.Thread(target=lambda: copies.append(batch_module._received(shipped)))
    worker.start()
    worker.join()
    assert copies[0] is not first and copies[0] is not ctrl
    rows = batch_module._run_shipped(shipped, SHORT, [(0, q0s[0], np.zeros(2), {})], False, {})
    direct = pp.simulate(ctrl, q0s[0], **SHORT)
    assert rows.status == (direct.status,) and rows.nfev[0] == direct.nfev


# ---------------------------------------------------------------------------- memory
def test_without_keep_trajectories_no_trajectory_is_kept_or_sent(ctrl, q0s):
    def live() -> int:
        gc.collect()
        return sum(isinstance(o, pp.Trajectory) for o in gc.get_objects())

    before = live()
    runs = pp.simulate_many(ctrl, q0s, n_jobs=1, **SHORT)
    assert live() == before
    assert runs.trajectories is None and all(r.trajectory is None for r in runs)
    # what a worker sends back: summary rows, a few hundred bytes each, no Trajectory
    jobs = [(i, q0s[i], np.zeros(2), {}) for i in range(len(q0s))]
    rows = batch_module._run_chunk(
        ctrl, {"t_final": 1.5, "solver": pp.Solver(n_out=1001)}, jobs, False, {"band": 0.02}
    )
    sent = pickle.dumps(rows)
    assert rows.trajectories is None and b"Trajectory" not in sent
    assert len(rows.run) == len(q0s) and len(sent) < 600 * len(q0s)
    kept = batch_module._run_chunk(
        ctrl, {"t_final": 1.5, "solver": pp.Solver(n_out=1001)}, jobs[:1], True, {"band": 0.02}
    )
    assert isinstance(kept.trajectories[0], pp.Trajectory)
    assert len(pickle.dumps(kept)) > 50 * len(sent) / len(q0s)


# ---------------------------------------------------------------------------- per-run inputs
def test_per_run_options_and_broadcast_initial_state(ctrl):
    q0 = np.array([0.2, -0.6])
    runs = pp.simulate_many(
        ctrl,
        q0,
        v0s=[0.0, 0.1],
        n_jobs=1,
        solver=pp.Solver(n_out=5),
        options=[
            {"t_final": 1.0},
            {"t_final": 2.0, "setpoints": [(1.0, [-0.3])]},
            {"t_final": 1.0, "solver": pp.Solver(t_eval=[0.0, 5.0])},  # past its t_final
        ],
    )
    assert len(runs) == 3 and np.array_equal(runs.q0, np.tile(q0, (3, 1)))
    assert np.array_equal(runs.v0, np.tile([0.0, 0.1], (3, 1)))
    assert runs.t_end[0] == 1.0 and runs.t_end[1] == 2.0
    direct = pp.simulate(
        ctrl, q0, v0=[0.0, 0.1], t_final=2.0, solver=pp.Solver(n_out=5), setpoints=[(1.0, [-0.3])]
    )
    assert np.array_equal(runs.final_error[1], direct.final_error())
    # a bad option fails its own run only
    assert runs.status[2] == "error" and "ConfigurationError: t_eval" in runs.message[2]
    assert runs.status[:2] == ("success", "success")


def test_one_initial_state_and_nothing_else_is_one_run(ctrl):
    runs = pp.simulate_many(ctrl, [0.2, -0.6], n_jobs=-1, **SHORT)
    assert len(runs) == 1 and runs.backend == "serial"  # one run: no worker is started


def test_seeds_are_spawned_independently():
    assert batch_module._spawn_seeds(7, 3) == batch_module._spawn_seeds(7, 3)
    assert len(set(batch_module._spawn_seeds(7, 100))) == 100
    assert batch_module._spawn_seeds(7, 3) != batch_module._spawn_seeds(8, 3)


@pytest.fixture(scope="module")
def heavy():
    """The same joints with a heavier pendulum: a plant that is not the model."""
    return pp.load_model("cart_pendulum_incline", pendulum_mass=0.35)


def test_per_run_plants_disturbances_and_seeds_equal_direct_runs(ctrl, robot, heavy):
    """Each run's variation reaches its own simulate call, also in worker processes."""
    q0 = np.array([0.2, -0.6])
    common = {
        "t_final": 1.0,
        "solver": pp.Solver(n_out=5),
        "feedback": pp.Feedback(control_period=0.01, measurement_noise=(1e-3, 1e-2)),
    }
    plants = [robot, heavy, heavy, robot]
    disturbances = [None, None, [0.2], [-0.1]]
    runs = pp.simulate_many(
        ctrl,
        q0,
        plants=plants,
        disturbances=disturbances,
        seeds=11,
        n_jobs=2,
        chunk_size=1,
        keep_trajectories=True,
        **common,
    )
    seeds = batch_module._spawn_seeds(11, 4)
    for i in range(4):
        direct = pp.simulate(
            ctrl,
            q0,
            plant=plants[i],
            physics=pp.Physics(disturbance=disturbances[i]),
            seed=seeds[i],
            **common,
        )
        assert _same_trajectory(runs.trajectories[i], direct), i
        assert runs.trajectories[i].plant_name == plants[i].name
    finals = {tuple(e) for e in runs.final_error}
    assert len(finals) == 4  # plant, disturbance and noise seed each change the run


def test_common_and_per_run_keywords_combine_before_validation(ctrl):
    """Noise needs a control period: given per run, it makes the common noise valid; the run
    without one fails into its row."""
    runs = pp.simulate_many(
        ctrl,
        [0.2, -0.6],
        n_jobs=1,
        t_final=0.5,
        solver=pp.Solver(n_out=3),
        feedback=pp.Feedback(measurement_noise=1e-3),
        seed=1,
        options=[{"feedback": pp.Feedback(control_period=0.01)}, {}],
    )
    assert runs.status[0] == "success"
    assert runs.status[1] == "error" and "ConfigurationError" in runs.message[1]


# ---------------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (([[0.1, 0.2, 0.3]],), {}, r"q0s has shape \(1, 3\); expected \(N, 2\)"),
        (([[0.1, np.nan]],), {}, r"q0s\[0\] has a non-finite entry at 'cart'"),
        (([[0.1, 0.2]] * 3, [[0.0, 0.0]] * 2), {}, "q0s has 3, v0s has 2"),
        (([[0.1, 0.2]] * 3,), {"options": [{}, {}]}, "q0s has 3, options has 2"),
        (([0.1, 0.2],), {"options": [{"q0": [0, 0]}]}, r"options\[0\] cannot set 'q0'"),
        (([0.1, 0.2],), {"options": [{"t_finale": 1.0}]}, r"options\[0\] has 't_finale'"),
        (([0.1, 0.2],), {"options": [3.0]}, r"options\[0\] must be a dict"),
        (([0.1, 0.2],), {"options": {"t_final": 1.0}}, "options must be a sequence"),
        (([0.1, 0.2],), {"t_finale": 1.0}, "common keywords has 't_finale'"),
        (([0.1, 0.2],), {"v0": [0.0, 0.0]}, "cannot set 'v0'"),
        (([0.1, 0.2],), {"seeds": -1}, "seeds must be an integer >= 0"),
        (([0.1, 0.2],), {"seeds": 1, "options": [{"seed": 3}]}, r"options\[0\] sets \['seed'\]"),
        (([0.1, 0.2],), {"plants": [None]}, r"plants\[0\] must be a pidpbc_pin.Robot"),
        (([0.1, 0.2],), {"n_jobs": 0}, "n_jobs must be a nonzero integer"),
        (([0.1, 0.2],), {"n_jobs": 1.5}, "n_jobs must be a nonzero integer"),
        (([0.1, 0.2],), {"backend": "spark"}, "backend must be None or 'joblib'"),
        (([0.1, 0.2],), {"chunk_size": 0}, "chunk_size must be an integer >= 1"),
        (([0.1, 0.2],), {"settling": {"width": 1}}, r"settling has \['width'\]"),
        (([0.1, 0.2],), {"settling": {"band": -1}}, "settling band must be finite and > 0"),
        (([0.1, 0.2],), {"settling": 0.05}, "settling must be a dict of Trajectory.settling"),
    ],
)
def test_batch_argument_errors_raise_before_any_run(ctrl, args, kwargs, match):
    kwargs, started = dict(kwargs), []
    with pytest.raises(ConfigurationError, match=match):
        pp.simulate_many(
            ctrl,
            *args,
            n_jobs=kwargs.pop("n_jobs", 1),
            progress=lambda t, tf: started.append(t),
            **kwargs,
            **SHORT,
        )
    assert started == []


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"t_final": -1.0}, "t_final"),
        ({"t_final": 1.0, "feedback": pp.Feedback(measurement_noise=1e-3)}, "noise"),
        ({"t_final": 1.0, "setpoints": [(0.5, [0.3, -0.3])]}, "cannot be assigned"),
        ({"t_final": 1.0, "plant": pp.load_model("cart_pole")}, "joint"),
    ],
)
def test_common_keywords_simulate_rejects_raise_before_any_run(ctrl, kwargs, match):
    started = []
    with pytest.raises(pp.PidPbcError, match=match):
        pp.simulate_many(
            ctrl,
            [[0.2, -0.6], [0.1, 0.3]],
            n_jobs=1,
            progress=lambda t, tf: started.append(t),
            **kwargs,
        )
    assert started == []


def test_plants_must_be_robots(ctrl):
    with pytest.raises(ConfigurationError, match=r"plants\[1\] must be a pidpbc_pin.Robot"):
        pp.simulate_many(ctrl, [0.2, -0.6], plants=[ctrl.robot, "robot"], n_jobs=1, **SHORT)


def test_controller_without_robot_is_rejected():
    with pytest.raises(ConfigurationError, match="ctrl must be a controller with a .robot"):
        pp.simulate_many(object(), [0.2, -0.6])


# ---------------------------------------------------------------------------- progress, docs
def test_progress_bar(ctrl, q0s, capsys):
    pytest.importorskip("tqdm")
    pp.simulate_many(ctrl, q0s[:2], n_jobs=1, chunk_size=1, progress=True, **SHORT)
    err = capsys.readouterr().err
    assert "simulate_many" in err and "2/2" in err
    pp.simulate_many(ctrl, q0s[:2], n_jobs=1, chunk_size=1, progress=None, **SHORT)
    assert capsys.readouterr().err == ""  # not a terminal: no bar


def test_default_chunking_gives_each_worker_about_four_tasks(ctrl):
    runs = pp.simulate_many(
        ctrl, np.tile([0.2, -0.6], (9, 1)), n_jobs=1, t_final=0.2, solver=pp.Solver(n_out=2)
    )
    assert runs.chunk_size == 3  # ceil(9 / (4 x 1 worker))
    size = batch_module._chunk_size
    assert size(None, 400, 2) == 50 and size(None, 10_000, 2) == 64 and size(None, 3, 2) == 1
    assert size(7, 400, 2) == 7


def test_docstring_example_runs():
    result = doctest.testmod(batch_module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0, result


def test_a_common_plant_that_is_the_model_gives_the_runs_of_this_process(ctrl, robot):
    """``plant=ctrl.robot`` as a common keyword: worker runs equal the direct runs (the
    plant is the worker's controller's own robot, not a copy sent beside it)."""
    q0s = np.array([[0.2, -0.6], [0.1, 0.3]])
    common = {
        "t_final": 0.3,
        "solver": pp.Solver(n_out=4),
        "feedback": pp.Feedback(control_period=0.01),
    }
    runs = pp.simulate_many(
        ctrl, q0s, plant=robot, n_jobs=2, chunk_size=1, keep_trajectories=True, **common
    )
    for i, q0 in enumerate(q0s):
        direct = pp.simulate(ctrl, q0, plant=robot, **common)
        assert _same_trajectory(runs.trajectories[i], direct), i
