"""The simulated world: the PyBullet scene (floor, UR10 on a pedestal, the object, the cage or a pivot), the
simulated arm, the simulated BNO055, the generated URDFs and the dissipation model. Only this package (and
bridge/) loads pybullet; `twin.sim.imu` and `twin.sim.model_imu` are pure and import none."""
