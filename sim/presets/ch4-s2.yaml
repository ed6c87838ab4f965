name: ch4-s2
description: >-
  Chapter 4, scenario 2 (Algorithm 2): eight single integrators with sensor health factors
  h_i start from the border and deploy on guaranteed multiplicatively weighted Voronoi
  (GMW) cells under the law (4.11); agents 3 and 7 of the source have faulty links.
source: "Section 4.6, scenario 2, Figs. 4.9-4.10; Algorithm 2, law (4.11)"
choices: |-
  - Field [0, 10]^2 m, priority (4.12) with mu1 = (2, 8), mu2 = (8, 2), sigma = 0.6 and the
    1-D factor (docs/model.md A1); health h as printed; cost f_i = ||q - p_i||^2 / h_i (4.8) on GMW
    cells (definition (4.9), docs/model.md A4) with weights sqrt(h_i); law (4.11).
  - Faulty agents: source agents 3 and 7 = ids a3 and a7 = indices 2 and 6, delays 0.5 s
    and 0.25 s (docs/model.md A3 reads the printed tau_5 as tau_7), all their links, both ways. The
    link between a3 and a7 takes the larger delay, 0.5 s, both ways (not in the source,
    which gives one delay per agent: a link is as late as its slower end).
  - Gains (not in the source): k1 = 1 1/s; speed limit v_max = 2 m/s (as scenario 1).
    dt = 0.05 s, t_final = 25 s. Body radius 0.2 m (not in the source). Raster resolution
    256 pixels.
  - Start (the source: "from the border", Fig. 4.9 only): random points on the border 0.2 m
    inside the edge, 1.5 m apart, seed 0 (the law (4.11) does not scale with the cell's
    mass, so starts far from the peaks still move).
field:
  rectangle: [0.0, 0.0, 10.0, 10.0]
density:
  kind: gaussian
  peaks:
    - {mean: [2.0, 8.0], sigma: 0.6}
    - {mean: [8.0, 2.0], sigma: 0.6}
agents:
  - {id: a1, model: single, health: 1.0, body_radius: 0.2}
  - {id: a2, model: single, health: 0.25, body_radius: 0.2}
  - {id: a3, model: single, health: 0.2, body_radius: 0.2, faulty: true, delay: 0.5}
  - {id: a4, model: single, health: 0.66, body_radius: 0.2}
  - {id: a5, model: single, health: 0.33, body_radius: 0.2}
  - {id: a6, model: single, health: 0.1, body_radius: 0.2}
  - {id: a7, model: single, health: 1.0, body_radius: 0.2, faulty: true, delay: 0.25}
  - {id: a8, model: single, health: 0.66, body_radius: 0.2}
placement:
  kind: border
  margin: 0.2
  min_separation: 1.5
partition:
  kind: gmw
  resolution: 256
controller:
  kind: coverage
cost: weighted
gains: {k1: 1.0}
v_max: 2.0
dt: 0.05
t_final: 25.0
seed: 0
