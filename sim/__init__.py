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
world
    ``WorldConfig`` and ``World``: PyBullet stepping (dynamic or kinematic), state,
    the per-decision ``WorldState`` snapshot, clearance, contacts, static occupancy.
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
