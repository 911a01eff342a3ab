"""Calibration: chessboards to a rectified stereo rig, and the rig around the cameras.

Zhang's calibration with Brown's distortion model and OpenCV's rectification (``rectification``;
paper §2.1, §2.3.1–2.3.2), every calibration file rovlib reads (``formats``) and the bounds a real
rig's calibration must meet (``checks``), the rig's mount and laser scaler (``rig``) and its
geometry: overlap and depth uncertainty (``geometry``; §2.3.5, Figs 5–8, eq. 7).

May import: core.
"""
