name: ch6-sim
description: >-
  Chapter 6 simulation: three fixed-wing search UAVs explore a 1 km x 1 km terrain for three
  targets known only to lie in square uncertainty regions (plus the virtual target), and
  update shared probability maps; ten service UAVs (double integrators) start from bases on
  the border, first spread on the a-priori priority, and then move to the centroids of their
  Voronoi cells under the priority of the newest maps they have heard (law 6.8).
source: "Section 6.5, Figs. 6.2-6.5 and Table 2 (no limit on communication); laws 6.2-6.9"
choices: |-
  - From the source: 1 km x 1 km, 100 x 100 cells, 3 targets in square regions + the
    virtual target, 3 fixed-wing search UAVs from the south-west corner, 10 service UAVs
    from bases on the border, R_r = 150 m, horizon 5, actions straight / 15 deg left /
    15 deg right, gamma = 0.9, eps = 0.1, sigma = 70 m with the 1-D factor of (6.9)
    (docs/model.md A1), a sensor footprint of about one cell (the cells swept in the last step),
    report times 0, 120, 160, 200, 240 s, t_final = 240 s. No limit on the service
    vehicles' communication (Table 2, first row).
  - Targets and regions come from the seed, as in Fig. 6.5's averages: each region a
    200 m x 200 m square placed uniformly in the field, its target uniform inside it (drawn
    after the service vehicles' starts). Fig. 6.2's single layout, for a fixed demo: set
    search.targets.regions to [[150, 550, 350, 750], [550, 150, 750, 350], [600, 650, 800,
    850]] and positions to [[290, 610], [600, 300], [720, 780]].
  - Search UAVs (speed not in the source): 40 m/s, a decision every 0.25 s (10 m = one cell
    per step, two decisions per engine step); at 20 m/s they found on average 1 of the 3
    targets by 240 s in 3 seeds, at 40 m/s 2; start on a 30 m line across heading 45 deg
    centred at (50, 50); cooperation on, look-up table from 20,000 rollouts per heading
    bin (the source: "a reasonable amount of simulations").
  - Not in the source: the discount lambda = 0.9 and the operational probability
    delta_k = 1^k (survival 1) of (6.3), which the source leaves symbolic; ignore_localised
    (sim._search: a map whose largest cell holds half its mass is left out of the search
    gain, so a vehicle does not circle a target it has pinned down; the map still feeds
    the priority) and terminal_orbit (a look-ahead path is feasible only if the vehicle
    could circle at its tightest turn from its end without leaving the terrain), both on.
  - terminal_weight = 2 (not in the source; sim._search): a cost-to-go that draws the
    vehicles back to map mass beyond the 5-step horizon. Without it (the pure rolling
    horizon of 6.3.2) the UAVs rarely find the targets in 240 s, because with 15 deg turns
    a vehicle needs 12 steps to turn around.
  - Search starts at t = 100 s (docs/model.md A10): the service vehicles first spread on the
    a-priori priority, Fig. 6.4(a) shows the end of that phase at t = 100 s, and "next,
    search UAVs start"; Table 2's times 120-240 s are 20-140 s into the search. Maps
    pushed every 5 s (the lab's period; the simulation says "on a regular basis"); maps
    flood instantly over the service graph within a push; each vehicle keeps the newest
    version it has heard (docs/model.md A8).
  - Service UAVs as double integrators (the chapter's model; quadrotor altitude dynamics
    are not simulated): bases at 10 m from the border, (100, 10), (500, 10), (900, 10),
    (990, 300), (990, 700), (900, 990), (500, 990), (100, 990), (10, 700), (10, 300);
    gains (not in the source) k1 = 0.01, k2 = 1 1/s (with k1 = 0.002 the law,
    proportional to M_i, left the vehicles far from the targets almost still); v_max = 10 m/s
    (not in the source either).
  - Measured (25 seeds 0-24, random targets, search from 100 s, `covcon sweep ch6-sim
    --seeds 25`): H(240 s) = 1.54e6 +- 0.32e6 with search vs 1.872e6 +- 0.26e6 for
    ch6-sim-nosearch (17.8 % lower; the source claims about 25 %; with search from 30 s it
    was 21.9 %), 1.92 of 3 targets detected on average. H(t) / H(0) = 0.111, 0.103, 0.095,
    0.088 at 120, 160, 200, 240 s (the source's 0.278, 0.256, 0.244, 0.224). The Table 2
    rows with a range limit: see ch6-sim-range75 and docs/missions.md's table of claims. With
    the source's eps = 0.1 single runs can lose to the a-priori maps (false alarms pull an
    undetected target's map onto wrong cells).
  - dt = 0.5 s (not in the source); partition raster 128 pixels (7.8 m, about a map
    cell) to keep a 240 s run within seconds. H is measured with the exact priority
    (Gaussians at the true targets) on the Voronoi of the true positions, in this engine's
    units (m^3): compare Table 2 by the ratios H(t) / H(0) (sim.table2).
field:
  rectangle: [0.0, 0.0, 1000.0, 1000.0]
agents:
  - {id: s1, model: double, p: [100.0, 10.0]}
  - {id: s2, model: double, p: [500.0, 10.0]}
  - {id: s3, model: double, p: [900.0, 10.0]}
  - {id: s4, model: double, p: [990.0, 300.0]}
  - {id: s5, model: double, p: [990.0, 700.0]}
  - {id: s6, model: double, p: [900.0, 990.0]}
  - {id: s7, model: double, p: [500.0, 990.0]}
  - {id: s8, model: double, p: [100.0, 990.0]}
  - {id: s9, model: double, p: [10.0, 700.0]}
  - {id: s10, model: double, p: [10.0, 300.0]}
partition:
  kind: voronoi
  resolution: 128
controller:
  kind: coverage
cost: half
gains: {k1: 0.01, k2: 1.0}
v_max: 10.0
dt: 0.5
t_final: 240.0
seed: 0
report_times: [0, 120, 160, 200, 240]
search:
  nx: 100
  ny: 100
  targets:
    count: 3
    region_size: 200.0
    positions: null
    regions: null
    virtual: true
  vehicles:
    count: 3
    margin: 50.0
    spacing: 30.0
    heading: 0.7853981633974483
    speed: 40.0
    decision_period: 0.25
  horizon: 5
  discount: 0.9
  survival: 1.0
  gamma: 0.9
  eps: 0.1
  turn_angles_deg: [0.0, 15.0, -15.0]
  cooperation: true
  terminal_weight: 2.0
  start_delay: 100.0
  push_period: 5.0
  receive_radius: 150.0
  sigma: 70.0
  normalisation: source
  comm_range: null
  enabled: true
