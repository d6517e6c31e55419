"""The garbage arguments of the corpus and the valid calls they are substituted into.

``GARBAGE`` are the values of issue 9's fuzz corpus that every public function and class of
``pidpbc_pin`` and ``pidpbc_pin.viz`` must meet with a ``PidPbcError`` subclass (or accept),
never a ``TypeError``, ``IndexError``, ``MemoryError``, a hang... ``VALID`` gives, per public
name, a valid call (keyword arguments built from the fixtures ``robot``, ``ctrl``, ``traj``,
``fig``, ``tmp``); the walk replaces one argument at a time by each garbage value.
"""

from __future__ import annotations

import math

from pidpbc_pin.simulation import Solver

#: id -> value
GARBAGE = {
    "None": None,
    "str": "abc",
    "nan": math.nan,
    "list_of_lists": [[1.0, 2.0], [3.0, 4.0]],
    "huge_int": 10**400,
    "bool": True,
}


def valid_calls(fx: dict) -> dict[str, dict]:
    """Valid keyword arguments per public name; ``fx`` holds the fixtures."""
    robot, ctrl, traj = fx["robot"], fx["ctrl"], fx["traj"]
    return {
        "Gains": {"ke": 5.0, "ka": 50.0, "ku": -500.0, "KP": 1.0, "KI": 2.0, "KD": 0.1},
        "PIDPBC": {"robot": robot, "gains": fx["gains"], "q_star": [0.0, 0.0]},
        "Robot": {"model": robot.model, "actuated": ["cart"]},
        "Spring": {"stiffness": 1.0, "rest": 0.0},
        "DiscretePIDPBC": {"controller": ctrl, "dt": 0.01, "torque_limits": 5.0},
        "check_assumptions": {"robot": robot, "samples": 8, "seed": 0},
        "load_model": {"name": "cart_pendulum_incline"},
        "simulate": {"ctrl": ctrl, "q0": [0.1, 0.0], "t_final": 0.05, "solver": Solver(n_out=11)},
        "plot_trajectory": {"traj": traj},
        "plot_positions": {"traj": traj},
        "plot_velocities": {"traj": traj},
        "plot_input": {"traj": traj},
        "plot_lyapunov": {"traj": traj},
        "plot_sweep": {"trajs": [traj]},
        "save_figure": {"fig": fx["fig"], "path": fx["tmp"] / "f.png"},
        "external_urls": {"html": "<html></html>"},
        "fit_camera": {"robot": robot, "qs": traj.q},
        "CameraView": {"target": [0.0, 0.0, 0.0], "position": [0.0, -2.0, 0.5]},
        "nominal_run": {"ctrl": ctrl, "t_final": 0.1},
        "region_of_attraction": {"ctrl": ctrl, "samples": 16, "seed": 0},
        "basin_map": {"ctrl": ctrl, "grid": {"pendulum": [0.0, 0.1]}, "t_final": 0.1, "n_jobs": 1},
        "Scenarios": {"q0": [0.1, 0.0], "t_final": 0.1},
        "compare": {"controllers": [ctrl], "scenarios": fx["scenarios"]},
        "plot_basin": {"basin": fx["basin"], "region": fx["region"], "resolution": 5},
    }
