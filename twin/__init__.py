"""twin: the world model and the decisions, in parts (docs/ARCHITECTURE.md):

    model/        pure math: the cone, contact kinematics, gait planner, rocking dynamics, UR10 kinematics
    sim/          the PyBullet scene, the simulated arm and IMU, the generated URDFs, the dissipation model
    estimation/   the rocking-state estimator, zero-velocity prediction, IMU mount calibration (live data)
    robot/        the Robot / Imu / Clock interfaces the controller talks to, blocking moves, the servoj law
    control/      the rock-and-walk controller (uses model/, estimation/ and robot/ only)
    experiments/  experiments run on the twin (free rocking, Fig. 5)
    analysis/     signal analysis shared by experiments, runs and comparisons
    runs/         run folders: writing, reading, summaries and plots of dry and live runs

Nothing in twin imports bridge or scripts.
"""
