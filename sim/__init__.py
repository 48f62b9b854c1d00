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
    clearance, contacts, static occupancy.
metrics
    The one definition of every episode metric (``EpisodeRecorder``, ``EpisodeMetrics``,
    ``aggregate``).
render
    Headless PNG trajectory plots, EE heat maps and GIFs.
"""
