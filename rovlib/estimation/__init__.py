"""Estimation: from the vision's estimates to the filtered state a controller reads, and tracks.

The paper's Kalman filters for surge and distance (``filters``, §2.5, eqs. 21–25), the pipeline
and filters over a recorded sequence (``odometry``, ``rovlib odometry``), trajectories in TUM
format and their APE/RPE (``trajectory``) and an inertial unit's datasheet noise the IMU methods
are told (``imu_noise``).

May import: core, calibration, vision.
"""
