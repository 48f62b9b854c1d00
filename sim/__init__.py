"""armreflex.sim: the UR5 world (numpy and pybullet; rendering imports matplotlib lazily).

Modules
-------
kinematics
    Numpy UR5 DH forward kinematics, Jacobian, collision spheres, IK; frames and limits.
urdf
    Generates ``assets/ur5.urdf`` and ``assets/table.urdf`` from the kinematics constants.
motion
    Obstacle motion models (linear_bounce, turning, stop_and_go, conveyor) and
    ``sample_trajectories`` for predictor training.
scene
    TOML scenes (``scenes/*.toml``), validation (``SceneError``) and seeded start/goal sampling.
rates
    The loop's rates: physics, the decision rate (``check_decision_hz``), the
    joint-step bound (2.5 rad/s × period), the global period.
world
    ``WorldConfig`` and ``World``: PyBullet stepping (dynamic or kinematic), state,
    the per-decision ``WorldState`` snapshot, clearance, contacts, static occupancy;
    a thin composition of the parts below.
physics
    ``Physics``: the PyBullet ``DIRECT`` client, its engine settings and the table.
arm
    ``UR5Arm``: the UR5 body, joint state, flange pose, spheres, joint stepping.
obstacle_field
    ``ObstacleField``: static bodies, the moving spheres and their motion models.
collision
    ``Collisions``, ``Clearance``, ``Contact``: PyBullet's contacts and closest points.
snapshot
    ``WorldState`` and ``build_snapshot``: the arm and the obstacles as sensed.
static_map
    The static voxel grid of a scene (``World.static_occupancy``).
geometry
    Analytic arm–sphere distances (the snapshot's clearance of moving obstacles).
occupancy
    ``OccupancyGrid``: the one static voxel grid and its cell convention.
task
    ``ReachTask``: waypoints, the eq.-1 and stall advance, ``goal_reached`` (success).
metrics
    The one definition of every episode metric (``EpisodeRecorder``, ``EpisodeMetrics``,
    ``aggregate``).
render
    Headless PNG trajectory plots, EE heat maps and GIFs.
"""
