name: ch2-uav-ugv
description: >-
  Chapter 2: a combined team of four quadrotor UAVs and four unicycle UGVs covers a convex
  field with a bimodal Gaussian priority on one Voronoi partition; the UAVs use the planar
  law (2.16) with LQR altitude and yaw holds (distinct flight levels, yaw 20 deg), the UGVs
  the law (2.21).
source: "Section 2.6, Figs. 2.5-2.10, Table 1; laws (2.16), (2.21)"
choices: |-
  - Field [-1.5, 1.5]^2 m (the source: a convex set; its plots span about this square).
    Priority as printed (mu1 = (-0.5, 0.4), mu2 = (1, 0), sigma = 0.2, 1-D factor, docs/model.md A1).
    One Voronoi partition of the whole team, cost f = 1/2 ||q - p||^2 (2.3).
  - Table 1: k1 = 10, k2 = 1, k_v = 3, k_w = 6, quadrotor m = 1.4 kg, l = 0.2 m,
    I = 0.03 kg m^2, LQR Q = diag(1, 0.001), R = 0.1 (the sim.Quadrotor defaults); desired
    yaw 20 deg (the model default).
  - UAVs start on the ground (z0 = 0) with yaw 0 and hold distinct levels 1.0, 1.5, 2.0,
    2.5 m (the source: "each quadrotor UAV flies in a different level", no values); UGVs
    start with orientation 0 (source), kinematic unicycles (2.14) (Theorem 2.2's model).
  - Speed limit (not in the source): 2 m/s. dt = 0.05 s, t_final = 25 s. No body radii.
  - Start (the source: "random initial positions", shown only in Fig. 2.5): uniform in
    [-1, 1.5] x [-0.6, 1] around the two peaks, 0.3 m apart, seed 6. Over the whole field,
    in each of 12 seeds tried at least one quadrotor is left in a cell of mass 1e-4 .. 1e-9,
    where the planar law (2.16), proportional to M, stalls (0.2 - 0.9 m off its centroid at
    t = 20 s) while the UGV law (2.21), independent of M, always converges; from the
    region above 5 of 8 seeds still leave one UAV 0.17 - 0.23 m off at t = 20 s.
field:
  rectangle: [-1.5, -1.5, 1.5, 1.5]
density:
  kind: gaussian
  peaks:
    - {mean: [-0.5, 0.4], sigma: 0.2}
    - {mean: [1.0, 0.0], sigma: 0.2}
agents:
  - {id: uav1, model: quadrotor, z: 1.0, z0: 0.0, yaw: 0.0}
  - {id: uav2, model: quadrotor, z: 1.5, z0: 0.0, yaw: 0.0}
  - {id: uav3, model: quadrotor, z: 2.0, z0: 0.0, yaw: 0.0}
  - {id: uav4, model: quadrotor, z: 2.5, z0: 0.0, yaw: 0.0}
  - {id: ugv1, model: unicycle, yaw: 0.0}
  - {id: ugv2, model: unicycle, yaw: 0.0}
  - {id: ugv3, model: unicycle, yaw: 0.0}
  - {id: ugv4, model: unicycle, yaw: 0.0}
placement:
  kind: random
  region: [-1.0, -0.6, 1.5, 1.0]
  margin: 0.0
  min_separation: 0.3
partition:
  kind: voronoi
controller:
  kind: coverage
cost: half
gains: {k1: 10.0, k2: 1.0, kv: 3.0, kw: 6.0}
v_max: 2.0
dt: 0.05
t_final: 25.0
seed: 6
report_times: [0, 5, 10, 20, 25]
