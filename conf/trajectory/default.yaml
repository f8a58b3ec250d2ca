# Trajectory shaping of RRT* branches (singer_core.planning.trajectory.TrajectoryParams). Plain numbers only.
v_max: 1.5            # m/s, speed bound along the path (indoor flight near furniture)
a_max: 1.5            # m/s², bound on |acceleration| (tangential + centripetal); ~9° of tilt at the limit
yaw_blend_start: 0.0  # fraction of arc length where yaw starts turning from the path heading to the object
yaw_blend_end: 0.0    # fraction from which yaw looks straight at the object (0, 0: from the start, so every frame shows it)
smoothing_s: 0.5      # s, Hann-kernel width that smooths the speed profile (keeps jerk and body rates small)
arc_step: 0.01        # m, arc-length grid for curvature and the speed profile
rate_margin: 0.5      # reference body rates use at most this fraction of drone.omega_max; the MPC keeps the rest
clearance_margin: 0.05  # m beyond drone.radius a shaped trajectory keeps from solid Gaussians (re-checked after shaping)
a_stop: 0.0           # m/s²; gentler deceleration of the final stop (speed <= sqrt(2 a_stop remaining)); 0: brake at a_max (unchanged data)
