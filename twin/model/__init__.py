"""Pure math (no pybullet, nothing from sim/): the object's geometry and mass presets, the exact contact
kinematics (paper Sec. IV-A), the gait planner (Sec. V-A), the rocking dynamics (Sec. IV-B, planar and 3D with a
moving apex), the authors' coarse pipeline (a diagnostic), and the UR10's kinematics and limits."""
