"""The bad inputs of issue 9's fuzz corpus that concern the API and the CLI, one row each.

``API_CASES``: (id, where, call, error, message). ``call`` is a Python expression evaluated
with ``pp`` (pidpbc_pin), ``np``, ``robot`` (the inclined cart-pendulum), ``xml`` (its URDF
text), ``gains`` (the Sec. 6.2 gains), ``ctrl`` (its PID-PBC) and ``tmp`` (a fresh folder);
it must raise ``error`` (a class of ``pidpbc_pin``) with a message matching the regular
expression ``message``, which names the argument, what was given and what is accepted.

``CLI_CASES``: (id, where, argv, message): ``pidpbc ARGV`` exits 2 with one line on stderr
matching ``message``, no traceback. ``{tmp}`` in argv is the fresh folder.

``where`` names the module whose validation the case tests; the cases of modules other than
controller, discrete, cli and the writers of files are checked the same way, and reported
as expected failures while that module does not yet refuse them.
"""

from __future__ import annotations

from pidpbc_pin.scenarios import SEC_6_2

#: valid ``--gains`` (those of Sec. 6.2) for the cases that test another argument
GAINS = SEC_6_2.cli_gains()
SIM = ("simulate", "cart_pendulum_incline", "--q-star", "0", "0", "--t-final", "0.2", "--quiet")

API_CASES = [
    # ------------------------------------------------------------------ controller
    (
        "gains_ke_bool",
        "controller",
        "pp.Gains(ke=True, ka=50.0, ku=-500.0)",
        "GainError",
        r"gain ke must be a real number \(int or float\), got bool True",
    ),
    (
        "gains_ka_numpy_bool",
        "controller",
        "pp.Gains(ke=5.0, ka=np.bool_(True), ku=-500.0)",
        "GainError",
        r"gain ka must be a real number .* got bool (np\.)?True",
    ),
    (
        "gains_ku_text",
        "controller",
        "pp.Gains(ke=5.0, ka=50.0, ku='-500')",
        "GainError",
        r"gain ku must be a real number \(int or float\), got str '-500'",
    ),
    (
        "gains_ke_huge_int",
        "controller",
        "pp.Gains(ke=10**400, ka=50.0, ku=-500.0)",
        "GainError",
        r"gain ke = 1000+ overflows a float64",
    ),
    (
        "gains_KP_text",
        "controller",
        "pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP='x')",
        "GainError",
        r"gain KP must be a real number or a square matrix of real numbers, got "
        r"str 'x'",
    ),
    (
        "gains_KI_ragged",
        "controller",
        "pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KI=[[1.0], [1, 2]])",
        "GainError",
        r"gain KI must be a real number or a square matrix",
    ),
    (
        "gains_KD_not_square",
        "controller",
        "pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KD=[1.0, 2.0])",
        "GainError",
        r"gain KD has shape \(2,\); expected a scalar or a square \(m, m\) matrix",
    ),
    (
        "gains_KP_bools",
        "controller",
        "pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP=[[True, False], [False, True]])",
        "GainError",
        r"gain KP must hold real numbers, not bools",
    ),
    (
        "gains_KI_nan",
        "controller",
        "pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KI=float('nan'))",
        "GainError",
        r"gain KI has non-finite entries",
    ),
    (
        "gains_KP_wrong_size",
        "controller",
        "pp.PIDPBC(robot, gains.replace(KP=np.eye(2)), [0.0, 0.0])",
        "GainError",
        r"gain KP has shape \(2, 2\); expected a scalar or \(1, 1\)",
    ),
    (
        "pidpbc_robot_none",
        "controller",
        "pp.PIDPBC(None, gains, [0.0, 0.0])",
        "ConfigurationError",
        r"robot must be a pidpbc_pin.Robot \(from Robot.from_urdf or "
        r"load_model\), got NoneType None",
    ),
    (
        "pidpbc_robot_path",
        "controller",
        "pp.PIDPBC('cart_pole.urdf', gains, [0.0, 0.0])",
        "ConfigurationError",
        r"robot must be a pidpbc_pin.Robot .* got str 'cart_pole.urdf'",
    ),
    (
        "pidpbc_gains_dict",
        "controller",
        "pp.PIDPBC(robot, {'ke': 5}, [0.0, 0.0])",
        "GainError",
        r"gains must be a pidpbc_pin.Gains, got dict",
    ),
    (
        "pidpbc_q_star_text",
        "controller",
        "pp.PIDPBC(robot, gains, '0 0')",
        "ConfigurationError",
        r"q_star must be 2 finite numbers in the order \('pendulum', "
        r"'cart'\), got str '0 0'",
    ),
    (
        "pidpbc_q_star_none",
        "controller",
        "pp.PIDPBC(robot, gains, None)",
        "ConfigurationError",
        r"q_star must be 2 finite numbers .* got NoneType None",
    ),
    (
        "pidpbc_q_star_bool",
        "controller",
        "pp.PIDPBC(robot, gains, [True, 0.0])",
        "ConfigurationError",
        r"q_star must be 2 finite numbers .* not bools",
    ),
    (
        "pidpbc_q_star_huge",
        "controller",
        "pp.PIDPBC(robot, gains, [10**400, 0.0])",
        "ConfigurationError",
        r"q_star must be 2 finite numbers",
    ),
    (
        "pidpbc_q_star_nested",
        "controller",
        "pp.PIDPBC(robot, gains, [[0.0, 0.0]])",
        "ConfigurationError",
        r"q_star has shape \(1, 2\); expected \(2,\)",
    ),
    (
        "pidpbc_cancel_text",
        "controller",
        "pp.PIDPBC(robot, gains, [0.0, 0.0], 'no')",
        "ConfigurationError",
        r"cancel_potential must be True or False, got str 'no'",
    ),
    (
        "pidpbc_derivative_array",
        "controller",
        "pp.PIDPBC(robot, gains, [0.0, 0.0], derivative=np.array([1, 2]))",
        "ConfigurationError",
        r"derivative must be 'exact' or 'filtered', got array",
    ),
    (
        "pidpbc_filter_text",
        "controller",
        "pp.PIDPBC(robot, gains, [0.0, 0.0], derivative='filtered', derivative_filter='fast')",
        "GainError",
        r"derivative_filter must be a pair \(a, b\) of positive numbers \[1/s\], got "
        r"str 'fast'",
    ),
    (
        "pidpbc_filter_three",
        "controller",
        "pp.PIDPBC(robot, gains, [0.0, 0.0], derivative_filter=(1.0, 2.0, 3.0))",
        "GainError",
        r"derivative_filter must be a pair \(a, b\) \[1/s\]; got 3 values",
    ),
    (
        "pidpbc_filter_negative",
        "controller",
        "pp.PIDPBC(robot, gains, [0.0, 0.0], derivative_filter=(-1.0, 2.0))",
        "GainError",
        r"derivative_filter a must be finite and > 0, got -1\.0",
    ),
    (
        "pidpbc_check_class_text",
        "controller",
        "pp.PIDPBC(robot, gains, [0.0, 0.0], check_class='yes')",
        "ConfigurationError",
        r"check_class must be True or False, got str 'yes'",
    ),
    (
        "pidpbc_equilibrium_tol_text",
        "controller",
        "pp.PIDPBC(robot, gains, [0.0, 0.0], equilibrium_tol='tight')",
        "ConfigurationError",
        r"equilibrium_tol must be a relative tolerance, a number in \(0, 1\) "
        r"such as 1e-3, got str 'tight'",
    ),
    (
        "check_gains_samples_text",
        "controller",
        "ctrl.check_gains(samples='many')",
        "ConfigurationError",
        r"samples must be a positive integer, got 'many'",
    ),
    (
        "check_gains_samples_huge",
        "controller",
        "ctrl.check_gains(samples=10**9)",
        "ConfigurationError",
        r"samples = 1000000000 exceeds the limit MAX_SAMPLES = 100000",
    ),
    (
        "check_gains_seed_text",
        "controller",
        "ctrl.check_gains(seed='x')",
        "ConfigurationError",
        r"seed must be an integer >= 0, a numpy.random.Generator, a numpy.random.SeedSequence "
        r"or None, got str 'x'",
    ),
    # ------------------------------------------------------------------ discrete
    (
        "discrete_dt_text",
        "discrete",
        "ctrl.discrete('fast')",
        "ConfigurationError",
        r"dt must be a number > 0 \[s\], got str 'fast'",
    ),
    (
        "discrete_dt_tiny",
        "discrete",
        "ctrl.discrete(1e-9)",
        "ConfigurationError",
        r"dt = 1e-09 s is outside the accepted range",
    ),
    (
        "discrete_limits_text",
        "discrete",
        "ctrl.discrete(0.01, torque_limits='max')",
        "ConfigurationError",
        r"torque_limits must be None, 'urdf', a positive bound .* got str "
        r"'max'",
    ),
    (
        "discrete_limits_urdf_none",
        "discrete",
        "pp.PIDPBC(pp.Robot.from_urdf(xml.replace('effort=\"1000.0\"', 'effort=\"0\"'), ['cart'], "
        "gravity=robot.gravity), gains, [0.0, 0.0]).discrete(0.01, torque_limits='urdf')",
        "ConfigurationError",
        r"torque_limits='urdf' needs a finite positive <limit effort> on "
        r"every actuated joint; missing or zero on 'cart'",
    ),
    (
        "discrete_step_text",
        "discrete",
        "ctrl.discrete(0.01).step('0 0', [0.0, 0.0])",
        "ConfigurationError",
        r"q must be 2 finite numbers .* got str '0 0'",
    ),
    # ------------------------------------------------------------------ files
    (
        "save_npz_missing_folder",
        "files",
        "ctrl_traj().save_npz(tmp / 'no' / 'run.npz')",
        "ConfigurationError",
        r"path = '.*run\.npz': the folder '.*no' does not exist",
    ),
    ("to_csv_empty", "files", "ctrl_traj().to_csv('')", "ConfigurationError", r"path is empty"),
    (
        "load_npz_missing",
        "files",
        "pp.Trajectory.load_npz(tmp / 'none.npz')",
        "TrajectoryFileError",
        r"cannot read a trajectory from '.*none\.npz': no such file",
    ),
    (
        "load_npz_not_npz",
        "files",
        "(tmp / 'x.npz').write_text('t,q') and pp.Trajectory.load_npz(tmp / 'x.npz')",
        "TrajectoryFileError",
        r"not an \.npz archive",
    ),
    (
        "load_npz_none",
        "files",
        "pp.Trajectory.load_npz(None)",
        "ConfigurationError",
        r"path must be a file path \(str or os.PathLike\), got NoneType",
    ),
    (
        "save_figure_folder_is_file",
        "files",
        "(tmp / 'f').write_text('x') and save_figure(plot(), tmp / 'f' / 'a.png')",
        "ConfigurationError",
        r"is a file, not a folder",
    ),
    (
        "save_html_folder_is_file",
        "files",
        "(tmp / 'f').write_text('x') and save_html(ctrl_traj(), tmp / 'f' / 'a.html')",
        "ConfigurationError",
        r"is a file, not a folder",
    ),
    # ------------------------------------------------------------------ simulate (engine)
    ("simulate_q0_text", "simulation", "pp.simulate(ctrl, 'abc')", "ConfigurationError", r"q0"),
    (
        "simulate_n_out_text",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], solver=pp.Solver(n_out='many'))",
        "ConfigurationError",
        r"n_out",
    ),
    (
        "simulate_n_out_huge",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], solver=pp.Solver(n_out=10**10))",
        "ConfigurationError",
        r"n_out",
    ),
    (
        "simulate_ctrl_none",
        "simulation",
        "pp.simulate(None, [0.1, 0.0])",
        "ConfigurationError",
        r"ctrl",
    ),
    (
        "simulate_progress_text",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], progress='yes')",
        "ConfigurationError",
        r"progress",
    ),
    (
        "simulate_control_period_tiny",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], feedback=pp.Feedback(control_period=1e-9))",
        "ConfigurationError",
        r"control_period",
    ),
    (
        "simulate_max_step_tiny",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], solver=pp.Solver(max_step=1e-9))",
        "ConfigurationError",
        r"max_step",
    ),
    (
        "simulate_setpoints_number",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], setpoints=1.0)",
        "ConfigurationError",
        r"setpoints must be a sequence of pairs \(time \[s\], q_star\) or "
        r"None, got 1\.0",
    ),
    (
        "simulate_setpoint_q_text",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], setpoints=[(0.05, 'abc')])",
        "ConfigurationError",
        r"setpoints\[0\] q_star must be 2 numbers, got 'abc'",
    ),
    (
        "simulate_z1_0_text",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], feedback=pp.Feedback(z1_0='abc'))",
        "ConfigurationError",
        r"z1_0 must be 1 numbers, got 'abc'",
    ),
    (
        "simulate_t_eval_text",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], solver=pp.Solver(t_eval='abc'))",
        "ConfigurationError",
        r"t_eval must be None or increasing times \[s\] in \[0, t_final",
    ),
    (
        "simulate_max_steps_nan",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], solver=pp.Solver(max_steps=np.nan))",
        "ConfigurationError",
        r"max_steps must be a positive integer or None, got nan",
    ),
    (
        "simulate_q0_huge",
        "simulation",
        "pp.simulate(ctrl, [10**400, 0.0])",
        "ConfigurationError",
        r"q0 must be 2 numbers that fit a float64 .* got \[1000+\.\.\.",
    ),
    (
        "simulate_t_final_huge",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], t_final=10**400)",
        "ConfigurationError",
        r"t_final = 1000+\.\.\.00 overflows a float64",
    ),
    (
        "simulate_rtol_huge",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], solver=pp.Solver(rtol=10**400))",
        "ConfigurationError",
        r"rtol = 1000+\.\.\.00 overflows a float64",
    ),
    (
        "simulate_torque_limits_huge",
        "simulation",
        "pp.simulate(ctrl, [0.1, 0.0], torque_limits=10**400)",
        "ConfigurationError",
        r"torque_limits must be 1 limits > 0 .* got 1000+\.\.\.00",
    ),
    # ------------------------------------------------------------------ robot (robot-io)
    ("robot_actuated_int", "robot", "pp.Robot.from_urdf(xml, 123)", "PidPbcError", r"actuated"),
    (
        "robot_actuated_nested",
        "robot",
        "pp.Robot.from_urdf(xml, [['cart']])",
        "PidPbcError",
        r"actuated",
    ),
    (
        "robot_spring_text",
        "robot",
        "pp.Robot.from_urdf(xml, ['cart'], springs={'pendulum': 'stiff'})",
        "PidPbcError",
        r"spring",
    ),
    (
        "robot_spring_triple",
        "robot",
        "pp.Robot.from_urdf(xml, ['cart'], springs={'pendulum': (1.0, 2.0, 3.0)})",
        "PidPbcError",
        r"spring",
    ),
    (
        "robot_gravity_text",
        "robot",
        "pp.Robot.from_urdf(xml, ['cart'], gravity='down')",
        "PidPbcError",
        r"gravity",
    ),
    (
        "assumptions_samples_huge",
        "assumptions",
        "pp.check_assumptions(robot, samples=10**9)",
        "PidPbcError",
        r"samples",
    ),
]

CLI_CASES = [
    (
        "gains_key_twice",
        "cli",
        (*SIM, "--gains", "ke=5,ke=6,ka=50,ku=-500", "--out", "{tmp}/o"),
        r"gain ke is given twice in --gains \('ke=5,ke=6,ka=50,ku=-500'\); give each once",
    ),
    (
        "gains_empty_value",
        "cli",
        (*SIM, "--gains", "ke=,ka=50,ku=-500", "--out", "{tmp}/o"),
        r"gain ke has no value in --gains \('ke='\); give a number",
    ),
    (
        "gains_bool_word",
        "cli",
        (*SIM, "--gains", "ke=True,ka=50,ku=-500", "--out", "{tmp}/o"),
        r"gain ke = 'True' is not a number",
    ),
    (
        "gains_nan",
        "cli",
        (*SIM, "--gains", "ke=nan,ka=50,ku=-500", "--out", "{tmp}/o"),
        r"gain ke must be finite and nonzero, got nan",
    ),
    (
        "out_empty",
        "cli",
        (*SIM, "--gains", GAINS, "--out", ""),
        r"--out is empty \(''\); give an output directory",
    ),
    ("out_blank", "cli", (*SIM, "--gains", GAINS, "--out", "  "), r"--out is empty"),
    (
        "out_is_a_file",
        "cli",
        (*SIM, "--gains", GAINS, "--out", "{tmp}/a_file"),
        r"cannot create the output directory '.*a_file'",
    ),
    (
        "out_under_a_file",
        "cli",
        (*SIM, "--gains", GAINS, "--out", "{tmp}/a_file/o"),
        r"cannot create the output directory '.*a_file/o'",
    ),
]
