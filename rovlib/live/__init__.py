"""Live: the closed loop of the paper's Fig. 11 (§2.5, §3) and what it runs on.

One loop from frames to thruster demands with its safety rules and run log (``loop``), where its
stereo frames come from (``sources``), ArduSub over MAVLink (``mavlink``), rovlib as ArduSub's
velocity and distance sensor (``mavlink_sensor``) and live plots of a running loop
(``dashboard``).

May import: core, calibration, vision, estimation, control, methods, recordings. One exception,
stated in tests/test_architecture.py: ``loop`` loads the simulator lazily for ``run``, a scenario
flown in simulation, and for the ORB-SLAM3 peer's training images.
"""
