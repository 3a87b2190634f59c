"""Runs on live data: the rocking-state estimator (UKF), the zero-velocity predictor and the authors'
gyro-threshold baseline, and the IMU mount calibration. Imports nothing from sim/ and no pybullet."""
