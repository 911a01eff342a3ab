"""Core: what every stage shares, none of it a stage of the method.

The paper's constants and rovlib's reconstruction of the camera (``config``; paper §2.3.5, §2.4),
errors and the checks that raise them (``errors``), where the real data lives (``data``), image
files (``images``), Fossen's kinematics (``kinematics``, the paper's eqs. 18–20), the sensors'
sample types (``measurements``), the per-frame loop's median (``small_arrays``), the studies'
intervals (``stats``), CSV tables written atomically (``tables``), interleaved timing
(``timing``) and the one place figures are written (``plots``).

May import: nothing of rovlib.
"""
