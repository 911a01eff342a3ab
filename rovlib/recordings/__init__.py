"""Recordings: stereo sequences and flights on disk, in and out.

A stereo recording with real frame times (``sequences``), ROS 1 and ROS 2 bags (``bags``), KITTI
and EuRoC folders (``datasets``) and the run log the loop writes as it flies (``runlog``; the
paper's Figs 15–20 are plots of it).

May import: core, calibration.
"""
