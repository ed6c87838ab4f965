name: ch4-s1
description: >-
  Chapter 4, scenario 1 (Algorithm 1): nine double integrators start in the top-left corner
  and deploy on guaranteed Voronoi cells built from their information vectors; agents 3 and
  5 of the source have faulty links delayed by 0.5 s and 0.8 s, and no collision occurs.
source: "Section 4.6, scenario 1, Figs. 4.4-4.8; Algorithm 1, law (4.5)"
choices: |-
  - Field [0, 10]^2 m, priority (4.12) with mu1 = (2, 2), mu2 = (8, 8), sigma = 1 and the
    1-D factor (docs/model.md A1), v_max = 2 m/s, cost f = 1/2 ||q - p||^2, guaranteed Voronoi cells
    from the information vectors with r = v_max tau (source).
  - Faulty agents: source agents 3 and 5 = ids a3 and a5 = indices 2 and 4 (ids a1..a9
    follow the source's numbering, indices are 0-based), delays 0.5 s and 0.8 s on all
    their links both ways (10 and 16 steps). The link between the two faulty agents takes
    the larger delay, 0.8 s, both ways (not in the source, which gives one delay per agent:
    a link is as late as its slower end).
  - Start (the source: "the area indicated in the top-left corner", Fig. 4.4 only): the
    nine nodes of a 3 x 3 grid 2 m apart over [0.5, 4.5] x [5.5, 9.5]. The spacing exceeds
    the largest uncertainty radius, 1.6 m: closer, an agent inside a faulty neighbour's
    disc has an empty guaranteed cell and stops for good with that neighbour (seen with a
    random 3 m corner start). Which agent takes which node: one of 20 arrangements tried
    (row by row and 19 random permutations), picked because the guaranteed run leaves only
    one agent (a2, in the grid's corner) stranded in the Gaussians' tail, where the law
    (4.5), proportional to M_i, cannot move it; row by row (a5 in the middle) the stuck
    a5 fences in three more. In all 20 the guaranteed run has no collision; in 13 the
    conventional baseline collides (here a5 hits a1, a3 and a8, as in Fig. 4.6).
  - Gains (not in the source): k1 = 100, k2 = 3 1/s (far cells are light). dt = 0.05 s,
    t_final = 40 s. Body radius 0.2 m for every agent (not in the source). Raster
    resolution 256 pixels (4 cm) to keep the four partitions per step cheap.
field:
  rectangle: [0.0, 0.0, 10.0, 10.0]
density:
  kind: gaussian
  peaks:
    - {mean: [2.0, 2.0], sigma: 1.0}
    - {mean: [8.0, 8.0], sigma: 1.0}
agents:
  - {id: a1, model: double, p: [4.5, 5.5], body_radius: 0.2}
  - {id: a2, model: double, p: [0.5, 9.5], body_radius: 0.2}
  - {id: a3, model: double, p: [4.5, 7.5], body_radius: 0.2, faulty: true, delay: 0.5}
  - {id: a4, model: double, p: [2.5, 7.5], body_radius: 0.2}
  - {id: a5, model: double, p: [4.5, 9.5], body_radius: 0.2, faulty: true, delay: 0.8}
  - {id: a6, model: double, p: [2.5, 5.5], body_radius: 0.2}
  - {id: a7, model: double, p: [0.5, 5.5], body_radius: 0.2}
  - {id: a8, model: double, p: [2.5, 9.5], body_radius: 0.2}
  - {id: a9, model: double, p: [0.5, 7.5], body_radius: 0.2}
partition:
  kind: gv
  resolution: 256
controller:
  kind: coverage
cost: half
gains: {k1: 100.0, k2: 3.0}
v_max: 2.0
dt: 0.05
t_final: 40.0
seed: 0
