"""Control: setpoints in, thruster commands out, and the plant a controller is given.

The paper's fuzzy PD controllers (``fuzzy``, §2.5, Table 1, Fig. 14) and rovlib's preset beyond
them (``preset``), the paper's experiments as setpoint profiles (``missions``, §3.1–3.3), the
controllers' normalised outputs to thruster commands (``mixing``, Fig. 11) through the thrusters
as a mixer sees them (``allocation``), the vehicle interface the loop drives (``vehicles``), a
hull's plant model (``vehicle_model``) and its fit to logged flights (``identification``).

May import: core, recordings (a flight's run log, which ``identification`` fits).
"""
