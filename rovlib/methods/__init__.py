"""Methods: the paper's comparison methods (§3, Tables 2–6), as analogues and as ORB-SLAM3 clients.

Each analogue is the standard technique a practitioner would pick for the same sensor set:
monocular odometry on a flat bottom (``mono``) scaled by two laser dots (``laser_mono``, the
paper's "SLAM lasers") or by an inertial scale filter (``imu_mono`` with ``inertial``, "SLAM
IMU"), and keyframe stereo PnP (``stereo_vo``, the analogue of "SLAM stereo"). Each is a
``rovlib.vision.pipeline.VisionPipeline`` (``process`` -> ``Estimate``), so it feeds the same
filters and controllers as the stereo method. The real ORB-SLAM3 (GPL-3.0) is not imported by
rovlib: it runs as an external peer process (``orbslam3``, ``orbslam3_mono``, ``peers/orbslam3/``),
the orbslam3-* columns beside these.

May import: core, calibration, vision, estimation (the IMU's datasheet noise).
"""
