"""What the controller talks to: the Robot, Imu and Clock interfaces with their errors and states, the wall and
simulation clocks, blocking moves built on streaming (StreamingRobot), joint and Cartesian trajectories, and the
servoj law that both robot backends share. Imports nothing from twin but model/."""
