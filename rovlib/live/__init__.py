"""Live: the closed loop of the paper's Fig. 11 (§2.5, §3) and what it runs on.

What the loop is told (``loop_settings``), one loop from frames to thruster demands with its
safety rules (``piloting``), the loop flown every period with its run log (``loop``), a flown
loop's numbers (``scoring``), where its stereo frames come from (``sources``), ArduSub over MAVLink (``mavlink``), rovlib as ArduSub's
velocity and distance sensor (``mavlink_sensor``) and live plots of a running loop
(``dashboard``).

May import: core, calibration, vision, estimation, control, methods, recordings. Exceptions,
stated in tests/test_architecture.py, none loading the simulator when imported: ``loop`` loads it
inside ``run`` (a scenario flown in simulation), ``piloting`` inside ``with_peer_vocabulary`` (the
ORB-SLAM3 peer's training frames), ``loop_settings`` names the simulated rig's type for type
checkers.
"""
