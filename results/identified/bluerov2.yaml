# m/s surge, rad/s yaw, m/s heave (+ down); see rovlib.control.vehicle_model
rovlib_vehicle_model: 1
name: simulated bluerov2, identification flight seed 1
thrust_known: true
source: rovlib identify from bluerov2-identification-seed1-085e0c57.csv
surge:
  inertia: 14.929323234456824
  linear: 4.451958401492345
  quadratic: 17.484090808766496
  bias: -0.006130091757426181
  forward: 108.78565864408422
  reverse: 108.78565864408422
  lag: 0.43
  uncertainty:
    inertia: 0.32132855613294653
    linear: 0.26729944377361103
    quadratic: 0.855053266586698
    bias: 0.013887906276936852
  residual_rms: 0.015192326186780888
yaw:
  inertia: 0.2805429594570098
  linear: 0.0781439189626717
  quadratic: 1.5362741376860884
  bias: 0.0004550478026119283
  forward: 29.045770857970478
  reverse: 29.045770857970485
  lag: 0.43
  uncertainty:
    inertia: 0.002015537248245653
    linear: 0.016298365676714662
    quadratic: 0.029521571215526836
    bias: 0.00037118054441468584
  residual_rms: 0.01669817901055967
heave:
  inertia: 26.01697687327184
  linear: 5.805619639696334
  quadratic: 33.88253740349311
  bias: -2.0259295395071826
  forward: 153.84615384615375
  reverse: 153.84615384615375
  lag: 0.43
  uncertainty:
    inertia: 0.18225115141470213
    linear: 0.2574075504711842
    quadratic: 2.3906353304709436
    bias: 0.00274518740126874
  residual_rms: 0.0068772592786172345
