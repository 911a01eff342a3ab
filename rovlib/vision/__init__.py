"""Vision: each stereo pair to an ``Estimate`` of the camera's velocity and distance from the bottom.

The paper's pipeline (§2.2–2.4): enhancement (``enhance``), feature detectors (``features``),
block matching along rectified rows (``stereo``, §2.3.3), the KLT front end (``tracking``), the
interaction matrix and the robust velocity (``motion``, §2.3.4, eqs. 13–20), a gyro's rates as
the prior on the rotation (``gyro``) and one loop of it all with its timings (``pipeline``).

May import: core, calibration.
"""
