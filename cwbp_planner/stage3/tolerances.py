"""Feasibility tolerances of a plan (the issue's acceptance test), shared by the
independent check (`cwbp_planner.stage3.feasibility`) and ``cwbp-planner validate``."""

DEFECT_TOL = 1e-3  # dynamics defect ‖x_{k+1} ⊖ f(x_k, u_k)‖∞
LIMIT_TOL = 1e-3  # [rad], [rad/s], [N m]
CONE_TOL = 0.5  # [N] (N m for moments): ~0.15 % of the robot's weight
PENETRATION_TOL = 0.025  # [m]; the paper accepts 2.4 cm
#: [m] a held contact frame's distance from its surface's plane (along the normal), at
#: every knot that holds it: farther, a foot pushes on air or inside its step, a palm
#: from the doorway or inside the wall.
CONTACT_TOL = 0.01
#: [m] a held contact frame's distance from its target along the surface: the Euler step
#: of a rigid contact moves a held frame by −dt² J̇v a knot, and at a foot's touchdown
#: that slid held palms 1.1-1.2 cm along their jambs for one knot (hole_step_over,
#: obstructed_left_step); the force then acts within 2 cm of where it was planned.
SLIP_TOL = 0.02
#: [m] a held palm's hand box inside any obstacle, at every knot that holds the palm: a
#: real hand pressed on a wall at the planned point reaches no deeper (its rubber palm
#: gives ~1 cm), and the env's MuJoCo hand geom, the same box, can be where the plan is.
HAND_DEPTH_TOL = 0.01
