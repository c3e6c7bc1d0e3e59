"""Feasibility tolerances of a plan (the issue's acceptance test), shared by the
independent check (`cwbp_planner.stage3.feasibility`) and ``cwbp-planner validate``."""

DEFECT_TOL = 1e-3  # dynamics defect ‖x_{k+1} ⊖ f(x_k, u_k)‖∞
LIMIT_TOL = 1e-3  # [rad], [rad/s], [N m]
CONE_TOL = 0.5  # [N] (N m for moments): ~0.15 % of the robot's weight
PENETRATION_TOL = 0.025  # [m]; the paper accepts 2.4 cm
