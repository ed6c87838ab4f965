name: ch5-s1
description: >-
  Chapter 5, scenario 1: five single integrators start in the top-left corner and cover a
  Gaussian priority around (7.5, 3.5) under the navigation-function law (5.7), avoiding
  each other and a square obstacle.
source: "Section 5.4, scenario 1, Figs. 5.3-5.6; navigation function (5.3)-(5.9)"
choices: |-
  - Field [0, 10]^2 m, priority (5.15) with mu = (7.5, 3.5), sigma = 0.6 and the 1-D factor
    (docs/model.md A1), R_col = 0.8 m, k = 1, Voronoi cells of the free area, f = ||q - p||^2 (5.2)
    (cost 'weighted' with alpha = h = 1).
  - Obstacle (the source shows "a fixed square obstacle" only in Figs. 5.3-5.4): the square
    [3.8, 5.0] x [5.3, 6.5], on the straight way from the start to the peak. Obstacles enter
    the collision set by their nearest point (docs/model.md 5).
  - Bodies (not in the source, whose agents are points; docs/model.md A12): radius 0.2 m (R_col / 4),
    and the collision set (5.1) and beta (5.6) measure the gap between bodies,
    ||p_i - p_l|| - r_i - r_l, and from the body to an obstacle, dist - r_i (obstacles and
    the other bodies inflated by r_i, configuration-space style), so beta = 1/2 at a gap of
    R_col / 2. A contact is a body overlapping an obstacle or another body.
  - Goal (not in the source, whose obstacles are points): the centroid, or where it lies
    within r_i + R_col / 4 of an obstacle (the centroid of a cell wrapped around one lies
    inside it) or within r_i + r_l + R_col / 12 of another agent, the nearest point that
    keeps that clearance (sim._navigation: closer to an obstacle than 0.19 R_col, (5.3) with
    k = 1 has a local minimum short of the goal).
  - Time (not in the source, whose law is continuous): each agent follows the flow of (5.7)
    over a step with its goal and the others held at t_k, in sub-steps (exponential Euler
    for the goal's pull, moves below R_col / 24); a command held over dt instead chatters
    at 2 m/s around goals where beta is small (beta (5.5) is a product over the collision
    set, ~1e-3 among five neighbours, and the pull's stiffness is 2 alpha / beta).
  - Start (the source: "from up-left corner", Fig. 5.3 only): five agents in a 2-1-2 pattern
    over [0.7, 1.9] x [7.3, 9.3], at least 1.17 m apart.
  - Gain (not in the source): alpha = 10 in (5.7) (far from the goal the gradient falls
    like 1/||p - C||^3). Speed limit 2 m/s, dt = 0.05 s, t_final = 40 s, raster resolution
    256 pixels (none in the source).
field:
  rectangle: [0.0, 0.0, 10.0, 10.0]
  obstacles:
    - [[3.8, 5.3], [5.0, 5.3], [5.0, 6.5], [3.8, 6.5]]
density:
  kind: gaussian
  peaks:
    - {mean: [7.5, 3.5], sigma: 0.6}
agents:
  - {id: a1, model: single, p: [0.7, 9.3], body_radius: 0.2}
  - {id: a2, model: single, p: [1.9, 9.3], body_radius: 0.2}
  - {id: a3, model: single, p: [1.3, 8.3], body_radius: 0.2}
  - {id: a4, model: single, p: [0.7, 7.3], body_radius: 0.2}
  - {id: a5, model: single, p: [1.9, 7.3], body_radius: 0.2}
partition:
  kind: voronoi
  resolution: 256
controller:
  kind: navigation
  r_col: 0.8
  k: 1.0
cost: weighted
gains: {nav: 10.0}
v_max: 2.0
dt: 0.05
t_final: 40.0
seed: 0
