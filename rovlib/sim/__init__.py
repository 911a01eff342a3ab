"""The simulator: renders what a stereo rig sees, with ground truth for every frame.

What the methods are flown and judged on (paper §3): the vehicle's dynamics, thrusters, tether and
sensors, the seabed and the stereo rig's renderer with underwater image formation, the named
conditions of the operating envelope, the reference autopilot and the recordings it writes.

May import: core, calibration, control, recordings; never the ORB-SLAM3 clients (``methods``),
studies or cli. Nothing meant for a real vehicle imports it (tests/test_architecture.py).
"""
