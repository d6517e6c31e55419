"""The analysis layer: linearisation, the LQR baseline, gain synthesis, regions of attraction
and side-by-side comparison. Sits above the robot, the checker, the controller and the engine."""
