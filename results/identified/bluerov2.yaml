# m/s surge, rad/s yaw, m/s heave (+ down); see rovlib.control.vehicle_model
rovlib_vehicle_model: 1
name: simulated bluerov2, identification flight seed 0
thrust_known: true
source: rovlib identify from bluerov2-identification-seed0-9a886611.csv
surge:
  inertia: 15.87594057074482
  linear: 4.535909470410177
  quadratic: 17.22194220064957
  bias: 0.011030150055063182
  forward: 108.78565864408422
  reverse: 108.78565864408422
  lag: 0.43
  uncertainty:
    inertia: 0.3090636205253198
    linear: 0.39423274520888224
    quadratic: 1.6131980828778418
    bias: 0.012139143371839294
  residual_rms: 0.015980715222164946
yaw:
  inertia: 0.2800846102893405
  linear: 0.08185367491448854
  quadratic: 1.5229505597805322
  bias: 0.0011364823774837323
  forward: 29.045770857970478
  reverse: 29.045770857970485
  lag: 0.43
  uncertainty:
    inertia: 0.002112168381751414
    linear: 0.0152714039109683
    quadratic: 0.030888455314808758
    bias: 0.00036189404654160296
  residual_rms: 0.016137681127450027
heave:
  inertia: 26.239536496993836
  linear: 5.276079766603788
  quadratic: 39.11813616448592
  bias: -2.0126088111160514
  forward: 153.84615384615375
  reverse: 153.84615384615375
  lag: 0.43
  uncertainty:
    inertia: 0.47143002139898993
    linear: 0.5016889503782345
    quadratic: 3.709735783468781
    bias: 0.00979530066374382
  residual_rms: 0.00975637223375253
