"""simulate()'s options in three groups (Solver, Feedback, Physics), and the old keywords.

Every old keyword still works for one release: it warns once, naming its new spelling, and
goes through the same code path as the grouped call, so the two trajectories are equal
exactly. An old keyword together with its group is refused; a bad field of a group is
refused when the group is made, with the message simulate() gave before. Nothing inside
the package calls simulate() with an old keyword (the entry points below run with
DeprecationWarning as an error).
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import warnings

import numpy as np
import pytest

import pidpbc_pin as pp
import pidpbc_pin.simulation as sim
from pidpbc_pin import cli
from pidpbc_pin.errors import ConfigurationError
from pidpbc_pin.simulation.options import DEPRECATED, GROUPS

Q0 = np.array([0.2, -0.3])
T_FINAL = 0.2
#: The contract's keywords: first-class, never deprecated.
CONTRACT = ("ctrl", "q0", "v0", "t_final", "setpoints", "plant", "torque_limits", "engine")
#: The beginning of every deprecation message (BasinMap.plot's wording).
DEPRECATED_WORDS = "is deprecated and will be removed in the next release: use"


@pytest.fixture(scope="module")
def robot():
    return pp.load_model("cart_pendulum_incline")


@pytest.fixture(scope="module")
def ctrl(robot):
    return pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))


@pytest.fixture(scope="module")
def filtered(robot):
    """The filtered derivative, for z2_0 (its run is short: the gains' stability is not the
    point here)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pp.GainWarning)
        return pp.PIDPBC(
            robot,
            pp.SEC_6_2.gains,
            np.zeros(2),
            derivative="filtered",
            derivative_filter=(40.0, 60.0),
        )


def _old_keywords(ctrl, filtered):
    """(controller, the old keywords of one call, further keywords) for each old keyword."""
    xi0 = ctrl.initial_state(Q0, np.zeros(2)) + 0.01
    period = {"control_period": 0.01}
    return {
        "z1_0": (ctrl, {"z1_0": ctrl.initial_integrator(Q0) + 0.01}, {}),
        "z2_0": (filtered, {"z2_0": [0.05]}, {}),
        "xi0": (ctrl, {"xi0": xi0}, {}),
        "form": (ctrl, {"form": "static"}, {}),
        "control_period": (ctrl, period, {}),
        "measurement_noise": (ctrl, {"measurement_noise": 1e-3, **period}, {"seed": 4}),
        "t_eval": (ctrl, {"t_eval": [0.0, 0.05, 0.2]}, {}),
        "n_out": (ctrl, {"n_out": 7}, {}),
        "method": (ctrl, {"method": "RK45"}, {}),
        "rtol": (ctrl, {"rtol": 1e-7}, {}),
        "atol": (ctrl, {"atol": 1e-9}, {}),
        "max_step": (ctrl, {"max_step": 0.01}, {}),
        "max_steps": (ctrl, {"max_steps": 5}, {}),  # stops the run early: the same stop
        "det_threshold": (ctrl, {"det_threshold": 0.0}, {}),
        "max_state_norm": (ctrl, {"max_state_norm": 50.0}, {}),
        "record_dissipation": (ctrl, {"record_dissipation": True}, {}),
        "damping": (ctrl, {"damping": False}, {}),
        "disturbance": (ctrl, {"disturbance": lambda t: [0.3 * np.sin(5.0 * t)]}, {}),
        "joint_limits": (ctrl, {"joint_limits": "ignore"}, {}),
    }


def _grouped(old):
    """The old keywords written in their groups."""
    fields: dict[str, dict] = {}
    for key, value in old.items():
        fields.setdefault(DEPRECATED[key], {})[key] = value
    return {group: GROUPS[group](**f) for group, f in fields.items()}


def _same(a, b):
    assert a.status == b.status and a.message == b.message
    for name in ("t", "q", "v", "xi", "tau", "qdd"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    if a.dissipation is not None or b.dissipation is not None:
        np.testing.assert_array_equal(a.dissipation, b.dissipation)


# ---------------------------------------------------------------------------- the signature
def test_the_signature_reads_in_one_screen():
    params = inspect.signature(pp.simulate).parameters
    assert len(params) <= 14, list(params)
    assert tuple(params)[:5] == CONTRACT[:5]
    for name in (*CONTRACT, "seed", "progress", "solver", "feedback", "physics"):
        assert name in params, name
    assert not set(DEPRECATED) & set(params)  # each old keyword is a field, not a parameter


def test_every_old_keyword_is_a_field_of_one_group():
    names = [f.name for cls in GROUPS.values() for f in dataclasses.fields(cls)]
    assert len(names) == len(set(names)) == len(DEPRECATED) == 19
    assert {pp.Solver, pp.Feedback, pp.Physics} == set(GROUPS.values())
    assert pp.Solver is sim.Solver and pp.Feedback is sim.Feedback and pp.Physics is sim.Physics


def test_the_groups_are_frozen_with_the_old_defaults():
    solver, feedback, physics = pp.Solver(), pp.Feedback(), pp.Physics()
    assert (solver.method, solver.rtol, solver.atol, solver.n_out) == ("DOP853", 1e-9, 1e-11, 1001)
    assert solver.max_step == np.inf and solver.max_steps == 1_000_000
    assert (solver.det_threshold, solver.max_state_norm) == (1e-3, 1e4)
    assert solver.t_eval is None and solver.record_dissipation is False
    assert all(getattr(feedback, f.name) is None for f in dataclasses.fields(feedback))
    assert (physics.damping, physics.disturbance, physics.joint_limits) == (True, None, "refuse")
    with pytest.raises(dataclasses.FrozenInstanceError):
        solver.rtol = 1e-3  # type: ignore[misc]
    for cls in GROUPS.values():  # every field documented, in the class docstring
        for f in dataclasses.fields(cls):
            assert re.search(rf"^\s+{f.name}:", cls.__doc__ or "", re.M), (cls, f.name)


# ---------------------------------------------------------------------------- old keywords
@pytest.mark.parametrize("name", sorted(DEPRECATED))
def test_each_old_keyword_warns_once_and_gives_the_grouped_trajectory(ctrl, filtered, name):
    c, old, more = _old_keywords(ctrl, filtered)[name]
    new = pp.simulate(c, Q0, t_final=T_FINAL, **_grouped(old), **more)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        before = pp.simulate(c, Q0, t_final=T_FINAL, **old, **more)
    deprecations = [w for w in seen if issubclass(w.category, DeprecationWarning)]
    assert len(deprecations) == 1, [str(w.message) for w in seen]
    w = deprecations[0]
    text = str(w.message)
    group = DEPRECATED[name]
    assert text.startswith("simulate(") and DEPRECATED_WORDS in text, text
    assert f"{group}=pidpbc_pin.{GROUPS[group].__name__}(" in text and f"{name}=..." in text
    assert w.filename == __file__  # the warning names the caller's line
    _same(before, new)


def test_old_keywords_of_several_groups_warn_once_together(ctrl):
    old = {"n_out": 5, "rtol": 1e-8, "control_period": 0.01, "damping": False}
    with pytest.warns(DeprecationWarning) as seen:
        before = pp.simulate(ctrl, Q0, t_final=T_FINAL, **old)
    assert len(seen) == 1
    assert str(seen[0].message) == (
        "simulate(n_out=..., rtol=..., control_period=..., damping=...) is deprecated and will "
        "be removed in the next release: use simulate(..., solver=pidpbc_pin.Solver(n_out=..., "
        "rtol=...), feedback=pidpbc_pin.Feedback(control_period=...), "
        "physics=pidpbc_pin.Physics(damping=...))"
    )
    _same(before, pp.simulate(ctrl, Q0, t_final=T_FINAL, **_grouped(old)))


@pytest.mark.parametrize(
    ("old", "group"),
    [
        ({"rtol": 1e-6}, {"solver": pp.Solver(atol=1e-9)}),
        ({"n_out": 5, "t_eval": [0.0, 0.1]}, {"solver": pp.Solver()}),
        ({"control_period": 0.01}, {"feedback": pp.Feedback(form="static")}),
        ({"damping": False}, {"physics": pp.Physics()}),
    ],
)
def test_an_old_keyword_with_its_group_is_refused(ctrl, old, group):
    (key,) = group
    cls = type(group[key]).__name__
    names = ", ".join(old)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # refused before it warns
        with pytest.raises(ConfigurationError) as err:
            pp.simulate(ctrl, Q0, t_final=T_FINAL, **old, **group)
    text = str(err.value)
    assert text.startswith(f"simulate() got {', '.join(f'{k}=' for k in old)} and {key}= ")
    assert f"{names} {'is a field' if len(old) == 1 else 'are fields'} of the {cls}" in text
    assert f"{key}={cls}(..., " in text


def test_an_old_keyword_of_another_group_combines_with_a_group(ctrl):
    with pytest.warns(DeprecationWarning, match=r"feedback=pidpbc_pin\.Feedback\(control_period"):
        before = pp.simulate(
            ctrl, Q0, t_final=T_FINAL, solver=pp.Solver(n_out=5), control_period=0.01
        )
    grouped = pp.simulate(
        ctrl,
        Q0,
        t_final=T_FINAL,
        solver=pp.Solver(n_out=5),
        feedback=pp.Feedback(control_period=0.01),
    )
    _same(before, grouped)


def test_a_group_of_the_wrong_class_and_an_unknown_keyword_are_refused(ctrl):
    with pytest.raises(
        ConfigurationError, match=r"^solver must be a pidpbc_pin\.Solver or None, got "
    ):
        pp.simulate(ctrl, Q0, solver=pp.Feedback())
    with pytest.raises(ConfigurationError, match=r"^physics must be a pidpbc_pin\.Physics or None"):
        pp.simulate(ctrl, Q0, physics={"damping": False})
    with pytest.raises(TypeError, match="simulate.. got an unexpected keyword argument 'n_outs'"):
        pp.simulate(ctrl, Q0, n_outs=5)


# ---------------------------------------------------------------------------- bad fields
#: (group, field, bad value, the message simulate() gave for the old keyword)
BAD_FIELDS = [
    (
        pp.Solver,
        "method",
        "Euler",
        "unknown method 'Euler'; expected one of DOP853, RK45, RK23, Radau, BDF, LSODA",
    ),
    (pp.Solver, "rtol", 0.0, "rtol must be finite and > 0, got 0.0"),
    (pp.Solver, "atol", True, "atol must be a number, got True"),
    (pp.Solver, "max_step", 0.0, "max_step must be > 0 [s], got 0.0"),
    (pp.Solver, "max_steps", 0, "max_steps must be a positive integer or None, got 0"),
    (pp.Solver, "det_threshold", 1.5, "det_threshold must be in [0, 1), got 1.5"),
    (pp.Solver, "max_state_norm", 0.0, "max_state_norm must be > 0, got 0.0"),
    (pp.Solver, "n_out", 1, "n_out must be an integer in [2, 10000000], got 1"),
    (pp.Solver, "record_dissipation", 1, "record_dissipation must be True or False, got 1"),
    (pp.Feedback, "control_period", "1e-3", "control_period must be a number [s], got '1e-3'"),
    (pp.Feedback, "form", "dynamic", "form must be 'integrator' or 'static', got 'dynamic'"),
    (pp.Physics, "damping", "no", "damping must be True or False, got 'no'"),
    (
        pp.Physics,
        "joint_limits",
        "clip",
        "joint_limits must be one of 'refuse', 'warn', 'ignore', got 'clip'",
    ),
]


@pytest.mark.parametrize(("cls", "name", "value", "message"), BAD_FIELDS)
def test_a_group_refuses_a_bad_field_with_the_old_message(ctrl, cls, name, value, message):
    with pytest.raises(ConfigurationError) as made:
        cls(**{name: value})
    assert str(made.value) == message
    with pytest.warns(DeprecationWarning), pytest.raises(ConfigurationError) as old:
        pp.simulate(ctrl, Q0, t_final=T_FINAL, **{name: value})
    assert str(old.value) == message


def test_fields_that_need_the_run_are_checked_by_simulate(ctrl):
    """Sizes and the period against t_final need the robot and the run: simulate checks
    them, with the same messages in either spelling."""
    cases = [
        ({"solver": pp.Solver(t_eval=[0.0, 1.0])}, r"t_eval must lie in \[0, t_final = 0.2\]"),
        ({"feedback": pp.Feedback(control_period=1.0)}, r"control_period must be in \(0, t_final"),
        (
            {"feedback": pp.Feedback(measurement_noise=0.1)},
            "measurement_noise needs control_period",
        ),
        ({"physics": pp.Physics(disturbance=[1.0, 2.0])}, r"disturbance has shape \(2,\)"),
        ({"feedback": pp.Feedback(z1_0=[0.0, 0.0])}, r"z1_0 has shape \(2,\); expected \(1,\)"),
    ]
    for grouped, match in cases:
        (group,) = grouped.values()
        old = {f.name: getattr(group, f.name) for f in dataclasses.fields(group)}
        old = {k: v for k, v in old.items() if v is not getattr(type(group)(), k)}
        with pytest.raises(ConfigurationError, match=match):
            pp.simulate(ctrl, Q0, t_final=T_FINAL, **grouped)
        with pytest.warns(DeprecationWarning), pytest.raises(ConfigurationError, match=match):
            pp.simulate(ctrl, Q0, t_final=T_FINAL, **old)
    with pytest.raises(ConfigurationError, match="give either xi0 or z1_0 / z2_0, not both"):
        pp.Feedback(xi0=[0.0], z1_0=[0.0])


# ---------------------------------------------------------------------------- simulate_many
def test_simulate_many_forwards_the_groups_and_refines_them_per_run(ctrl):
    """Common groups reach every run; a per-run group refines the common one field by
    field; a per-run disturbance goes into the run's Physics."""
    common = {
        "t_final": T_FINAL,
        "solver": pp.Solver(n_out=5),
        "feedback": pp.Feedback(measurement_noise=1e-3),
        "physics": pp.Physics(damping=False),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        runs = pp.simulate_many(
            ctrl,
            [Q0, Q0],
            n_jobs=1,
            seeds=[1, 2],
            disturbances=[[0.1], [0.2]],
            options=[{"feedback": pp.Feedback(control_period=0.01)}, {}],
            keep_trajectories=True,
            **common,
        )
    assert runs.status[1] == "error" and "measurement_noise needs control_period" in runs.message[1]
    direct = pp.simulate(
        ctrl,
        Q0,
        t_final=T_FINAL,
        solver=pp.Solver(n_out=5),
        feedback=pp.Feedback(control_period=0.01, measurement_noise=1e-3),
        physics=pp.Physics(damping=False, disturbance=[0.1]),
        seed=1,
    )
    _same(runs.trajectories[0], direct)


def test_simulate_many_old_keywords_warn_once_at_the_caller(ctrl):
    with pytest.warns(DeprecationWarning) as seen:
        old = pp.simulate_many(ctrl, [Q0], n_jobs=1, t_final=T_FINAL, n_out=5, rtol=1e-8)
    assert [w.filename for w in seen if issubclass(w.category, DeprecationWarning)] == [__file__]
    new = pp.simulate_many(
        ctrl, [Q0], n_jobs=1, t_final=T_FINAL, solver=pp.Solver(n_out=5, rtol=1e-8)
    )
    np.testing.assert_array_equal(old.final_error, new.final_error)


def test_simulate_many_old_keywords_per_run_still_refine_the_common_groups(ctrl):
    """An old keyword in options[i] warns, refines the common group like a per-run group,
    and a bad value fails its own run only, as before."""
    with pytest.warns(DeprecationWarning) as seen:
        runs = pp.simulate_many(
            ctrl,
            [Q0, Q0],
            n_jobs=1,
            t_final=T_FINAL,
            seed=1,
            feedback=pp.Feedback(measurement_noise=1e-3),
            options=[{"control_period": 0.01}, {"rtol": -1.0}],
            keep_trajectories=True,
        )
    texts = sorted(str(w.message) for w in seen)
    assert len(texts) == 2 and texts[0].startswith("simulate(control_period=...) is deprecated")
    assert texts[1].startswith("simulate(rtol=...) is deprecated")
    assert runs.status[1] == "error" and "ConfigurationError: rtol" in runs.message[1]
    direct = pp.simulate(
        ctrl,
        Q0,
        t_final=T_FINAL,
        seed=1,
        feedback=pp.Feedback(control_period=0.01, measurement_noise=1e-3),
    )
    _same(runs.trajectories[0], direct)


def test_simulate_many_refuses_a_disturbance_given_twice(ctrl):
    with pytest.raises(ConfigurationError, match="'disturbance' is given both as disturbances="):
        pp.simulate_many(
            ctrl, [Q0], n_jobs=1, disturbances=[[0.1]], physics=pp.Physics(disturbance=[0.2])
        )


# ---------------------------------------------------------------------------- the package
def _deprecations_are_errors():
    """DeprecationWarning as an error, but meshcat's own (as pyproject.toml's filters)."""
    warnings.simplefilter("error", DeprecationWarning)
    warnings.filterwarnings("ignore", "zmq.eventloop.ioloop is deprecated", DeprecationWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning, module="meshcat.*")


def test_the_package_entry_points_use_no_old_keyword(robot, ctrl, tmp_path):
    """Each entry point that runs simulate() inside the package, with DeprecationWarning as an
    error (meshcat's own zmq deprecation is filtered in pyproject.toml)."""
    other = pp.load_model("cart_pendulum_incline", cart_mass=0.55)
    lqr = pp.LQR(robot, np.zeros(2))
    with warnings.catch_warnings():
        _deprecations_are_errors()
        # the contract's call, first-class keywords only
        tr = pp.simulate(ctrl, Q0, plant=other, torque_limits=[50.0], engine="pinocchio")
        assert tr.success
        pp.simulate(lqr, Q0, t_final=T_FINAL)
        pp.SEC_6_2.simulate(ctrl, solver=pp.Solver(n_out=3))
        pp.basin_map(ctrl, {"pendulum": np.linspace(-0.2, 0.2, 2)}, 0.5, n_jobs=1)
        pp.compare(
            [ctrl, lqr],
            pp.Scenarios(
                q0=Q0,
                t_final=0.5,
                grid={"pendulum": np.linspace(-0.2, 0.2, 2)},
                basin_t_final=0.5,
                domain=dict(pp.SEC_6_2.operating_range),
                region_samples=16,
                mass_length=0.1,
                noise=1e-4,
                seed=0,
            ),
            labels=["PID-PBC", "LQR"],
        )
        code = cli.main(
            [
                "simulate",
                "cart_pendulum_incline",
                "--gains",
                pp.SEC_6_2.cli_gains(),
                "--q-star",
                "0",
                "0",
                "--t-final",
                "0.2",
                "--control-period",
                "0.01",
                "--quiet",
                "--out",
                str(tmp_path),
            ]
        )
        assert code in (cli.EXIT_OK, cli.EXIT_NOT_CONVERGED), code


def test_mujoco_entry_points_use_no_old_keyword(ctrl):
    pytest.importorskip("mujoco")
    from pidpbc_pin.simulation.mujoco import simulate_mujoco

    with warnings.catch_warnings():
        _deprecations_are_errors()
        a = pp.simulate(
            ctrl,
            Q0,
            t_final=T_FINAL,
            torque_limits="urdf",
            engine="mujoco",
            feedback=pp.Feedback(control_period=1e-3),
            solver=pp.Solver(n_out=5),
        )
        b = simulate_mujoco(
            ctrl, Q0, t_final=T_FINAL, torque_limits="urdf", solver=pp.Solver(n_out=5)
        )
    _same(a, b)
    with pytest.raises(ConfigurationError, match="simulate_mujoco sets max_step"):
        simulate_mujoco(ctrl, Q0, feedback=pp.Feedback(control_period=2e-3))
