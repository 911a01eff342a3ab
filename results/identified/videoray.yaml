# m/s surge, rad/s yaw, m/s heave (+ down); see rovlib.control.vehicle_model
rovlib_vehicle_model: 1
name: simulated videoray, identification flight seed 0
thrust_known: true
source: rovlib identify from videoray-identification-seed0-c4abf5f7.csv
surge:
  inertia: 5.74444135658308
  linear: 1.0868752208081751
  quadratic: 6.405934488792425
  bias: 0.007433617908200357
  forward: 11.655000000000001
  reverse: 4.545
  lag: 0.1
  uncertainty:
    inertia: 0.06838381425091242
    linear: 0.0776342934070524
    quadratic: 0.2975578357277052
    bias: 0.004414980666448328
  residual_rms: 0.009552586294947646
yaw:
  inertia: 0.060637045864958605
  linear: 0.02132616479797202
  quadratic: 0.45580627430723014
  bias: 0.001470867485429659
  forward: 0.4545000000000001
  reverse: 0.45449999999999996
  lag: 0.1
  uncertainty:
    inertia: 0.0021264575139268035
    linear: 0.008346350824079272
    quadratic: 0.017027250270484802
    bias: 6.341817940229985e-05
  residual_rms: 0.017421389199865408
heave:
  inertia: 7.515885895774474
  linear: 3.6814291940162382
  quadratic: 28.535648532663195
  bias: 0.0013929446411025314
  forward: 2.6775
  reverse: 1.6942499999999998
  lag: 0.1
  uncertainty:
    inertia: 0.07567963482274653
    linear: 0.10876632669867714
    quadratic: 1.4946444688597766
    bias: 0.0009012838454777667
  residual_rms: 0.006865067709394117
