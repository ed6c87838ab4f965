name: ch5-s2
description: >-
  Chapter 5, scenario 2: nine single integrators from random starts cover a Gaussian
  priority around (5, 5) under the navigation-function law (5.7), avoiding each other and
  two square obstacles.
source: "Section 5.4, scenario 2, Figs. 5.7-5.9; navigation function (5.3)-(5.9)"
choices: |-
  - Field [0, 10]^2 m, priority (5.15) with mu = (5, 5), sigma = 0.6 and the 1-D factor
    (docs/model.md A1), R_col = 0.8 m, k = 1 (as scenario 1), f = ||q - p||^2.
  - Obstacles (the source shows "two fixed obstacles" only in Figs. 5.7-5.8): unit squares
    centred at (3.6, 6.4) and (6.4, 3.6), their nearest corners 1.27 m from the peak.
  - Start (the source: "random initial positions"): uniform over the free area 0.3 m inside
    the edge, 1 m apart, every body clear of the obstacles (a draw whose body overlaps one
    is drawn again), seed 0.
  - Bodies of radius 0.2 m measured from (docs/model.md A12), the goal kept clear of obstacles and
    bodies, the flow of (5.7) over each step: as ch5-s1, whose choices say why.
  - Gain alpha = 10, speed limit 2 m/s, dt = 0.05 s, t_final = 25 s, raster resolution
    256 pixels (as ch5-s1; none in the source).
field:
  rectangle: [0.0, 0.0, 10.0, 10.0]
  obstacles:
    - [[3.1, 5.9], [4.1, 5.9], [4.1, 6.9], [3.1, 6.9]]
    - [[5.9, 3.1], [6.9, 3.1], [6.9, 4.1], [5.9, 4.1]]
density:
  kind: gaussian
  peaks:
    - {mean: [5.0, 5.0], sigma: 0.6}
agents:
  - {id: a1, model: single, body_radius: 0.2}
  - {id: a2, model: single, body_radius: 0.2}
  - {id: a3, model: single, body_radius: 0.2}
  - {id: a4, model: single, body_radius: 0.2}
  - {id: a5, model: single, body_radius: 0.2}
  - {id: a6, model: single, body_radius: 0.2}
  - {id: a7, model: single, body_radius: 0.2}
  - {id: a8, model: single, body_radius: 0.2}
  - {id: a9, model: single, body_radius: 0.2}
placement:
  kind: random
  margin: 0.3
  min_separation: 1.0
partition:
  kind: voronoi
  resolution: 256
controller:
  kind: navigation
  r_col: 0.8
  k: 1.0
cost: weighted
gains: {nav: 10.0, k1: 1.0}
v_max: 2.0
dt: 0.05
t_final: 25.0
seed: 0
