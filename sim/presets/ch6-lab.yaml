name: ch6-lab
description: >-
  Chapter 6 experiment: three virtual search UAVs explore a 3 m x 3 m terrain for three
  targets in 60 cm x 60 cm uncertainty regions (plus the virtual target); seven virtual
  double integrators and three UGVs (dynamic feedback linearisation 6.10) first spread on
  the a-priori priority; search starts at 30 s and the maps are pushed every 5 s.
source: "Section 6.6, Figs. 6.5-6.6 (experiment); laws 6.8 and 6.10"
choices: |-
  - From the source: 3 m x 3 m, 100 x 100 cells, 3 targets in 60 cm x 60 cm regions + the
    virtual target, 3 virtual search UAVs at 20 cm/s, horizon 5, actions straight / 15 deg
    left / 15 deg right, gamma 0.9, eps 0.1, sigma = 20 cm with the 1-D factor (docs/model.md A1),
    7 virtual double integrators + 3 UGVs (ugv_fbl: the unicycle under the compensator
    6.10, sign corrected, docs/model.md A6), search from t = 30 s, maps every 5 s.
  - The three UGVs (ids ugv1..ugv3) are real in the lab (source external); here they are
    simulated so that the preset runs headless. The Zenoh bridge flips them to external.
  - Regions and targets (figure only): [0.3, 1.8, 0.9, 2.4] with the target at (0.6, 2.1),
    [1.8, 0.4, 2.4, 1.0] at (2.05, 0.65), [1.9, 1.9, 2.5, 2.5] at (2.3, 2.2).
  - Search UAVs: a decision every 0.2 s (4 cm, 1.3 cells per step; the source gives no
    period), starting on a 10 cm line across heading 45 deg centred at (0.3, 0.3);
    terminal_weight = 2 (not in the source; see ch6-sim); lambda 0.9, survival 1,
    cooperation on.
  - Receiving radius 5 m (the whole terrain): in the lab the host computer sends the maps
    to every service vehicle; no range limit between service vehicles.
  - Service starts (figure only): 10 cm in from the border, evenly around it; UGVs face
    the field's centre. Gains (not in the source) k1 = 2, k2 = 1.5 1/s; v_max 0.3 m/s.
  - dt = 0.1 s, t_final = 80 s (the figure's last instant), raster 128 pixels;
    report times 30, 50, 65, 80 s (Fig. 6.5).
field:
  rectangle: [0.0, 0.0, 3.0, 3.0]
agents:
  - {id: v1, model: double, p: [0.6, 0.1]}
  - {id: v2, model: double, p: [1.5, 0.1]}
  - {id: ugv1, model: ugv_fbl, p: [2.4, 0.1], yaw: 2.356}
  - {id: v3, model: double, p: [2.9, 0.9]}
  - {id: v4, model: double, p: [2.9, 2.1]}
  - {id: ugv2, model: ugv_fbl, p: [2.4, 2.9], yaw: -2.356}
  - {id: v5, model: double, p: [1.5, 2.9]}
  - {id: v6, model: double, p: [0.6, 2.9]}
  - {id: ugv3, model: ugv_fbl, p: [0.1, 2.1], yaw: -0.785}
  - {id: v7, model: double, p: [0.1, 0.9]}
partition:
  kind: voronoi
  resolution: 128
controller:
  kind: coverage
cost: half
gains: {k1: 2.0, k2: 1.5}
v_max: 0.3
dt: 0.1
t_final: 80.0
seed: 0
report_times: [0, 30, 50, 65, 80]
search:
  nx: 100
  ny: 100
  targets:
    count: 3
    region_size: 0.6
    positions: [[0.6, 2.1], [2.05, 0.65], [2.3, 2.2]]
    regions: [[0.3, 1.8, 0.9, 2.4], [1.8, 0.4, 2.4, 1.0], [1.9, 1.9, 2.5, 2.5]]
    virtual: true
  vehicles:
    count: 3
    margin: 0.3
    spacing: 0.1
    heading: 0.7853981633974483
    speed: 0.2
    decision_period: 0.2
  horizon: 5
  discount: 0.9
  survival: 1.0
  gamma: 0.9
  eps: 0.1
  turn_angles_deg: [0.0, 15.0, -15.0]
  cooperation: true
  terminal_weight: 2.0
  start_delay: 30.0
  push_period: 5.0
  receive_radius: 5.0
  sigma: 0.2
  normalisation: source
  comm_range: null
  enabled: true
