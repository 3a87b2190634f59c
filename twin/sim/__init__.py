"""The simulated world: the PyBullet scene (floor, UR10 on a pedestal, the object) with its holder on tool0 (the
cage or an ideal pivot: `holders`) and its attached IMU (`scene_imu`), the simulated arm, the simulated BNO055,
the generated URDFs and the dissipation model. Only this package (and bridge/) loads pybullet; `twin.sim.imu`,
`twin.sim.model_imu`, `twin.sim.object_urdf` and `twin.sim.scene_config` are pure and import none."""
