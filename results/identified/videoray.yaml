# m/s surge, rad/s yaw, m/s heave (+ down); see rovlib.control.vehicle_model
rovlib_vehicle_model: 1
name: simulated videoray, identification flight seed 1
thrust_known: true
source: rovlib identify from videoray-identification-seed1-0e9ae6a0.csv
surge:
  inertia: 5.977066361001825
  linear: 0.9812716468150274
  quadratic: 7.207723771366694
  bias: -0.008929683312046268
  forward: 11.655000000000001
  reverse: 4.545
  lag: 0.1
  uncertainty:
    inertia: 0.19015806309299632
    linear: 0.12345338789815496
    quadratic: 0.5675734809039981
    bias: 0.004586116372745923
  residual_rms: 0.00951539777351018
yaw:
  inertia: 0.0610824952159744
  linear: 0.00979763050330032
  quadratic: 0.47203184727657055
  bias: 0.0018350345333777625
  forward: 0.4545000000000001
  reverse: 0.45449999999999996
  lag: 0.1
  uncertainty:
    inertia: 0.0020491025351320473
    linear: 0.008386528840054822
    quadratic: 0.015657480164424295
    bias: 6.309365614686651e-05
  residual_rms: 0.01800077931122355
heave:
  inertia: 7.549866623386448
  linear: 3.9240453913774713
  quadratic: 24.465515952485873
  bias: -0.0010794720045736253
  forward: 2.6775
  reverse: 1.6942499999999998
  lag: 0.1
  uncertainty:
    inertia: 0.08752130604732025
    linear: 0.16467448017842062
    quadratic: 2.683437873286637
    bias: 0.0007454310330303659
  residual_rms: 0.006527108960594964
