name: ch3-s2
description: >-
  Chapter 3, scenario 2: the ten double integrators of scenario 1 start on the border of the
  field and deploy on the MW-Voronoi partition under the law (3.11) around two Gaussian
  peaks at (8, 2) and (2, 8), aggregating around the more important areas.
source: "Section 3.4, scenario 2, Figs. 3.4 and 3.5(b); law (3.11)"
choices: |-
  - Field [0, 10]^2 m, priority (3.15) with mu1 = (8, 2), mu2 = (2, 8), sigma = 0.6 and the
    1-D factor (docs/model.md A1); alpha as scenario 1 (source).
  - Gains (not in the source): k1 = 50, k2 = 3 1/s, speed limit 2 m/s, dt = 0.05 s,
    t_final = 25 s, as ch3-s1.
  - Start (the source says "from the border" and shows them only in Fig. 3.4): five agents
    evenly spaced along each of the two L-shaped stretches of border nearest a peak (bottom
    edge x in [5, 10] with right edge y in [0, 5]; left edge y in [5, 10] with top edge
    x in [0, 5]), 0.2 m inside the edge; even and odd indices alternate between the two
    stretches so each peak gets a mix of costs. Starts spread over the whole border (near
    the corners (0, 0) or (10, 10), about 8 m from both peaks) give cells of mass ~1e-20
    that the law (3.11), proportional to M_i, cannot move.
  - Agents are indexed from 0: agent i + 1 of the source is index i.
field:
  rectangle: [0.0, 0.0, 10.0, 10.0]
density:
  kind: gaussian
  peaks:
    - {mean: [8.0, 2.0], sigma: 0.6}
    - {mean: [2.0, 8.0], sigma: 0.6}
agents:
  - {model: double, alpha: 2.7777777777777777, p: [5.96, 0.2]}
  - {model: double, alpha: 2.7777777777777777, p: [0.2, 5.96]}
  - {model: double, alpha: 2.7777777777777777, p: [7.88, 0.2]}
  - {model: double, alpha: 1.5625, p: [0.2, 7.88]}
  - {model: double, alpha: 1.5625, p: [9.8, 0.2]}
  - {model: double, alpha: 1.0, p: [0.2, 9.8]}
  - {model: double, alpha: 1.0, p: [9.8, 2.12]}
  - {model: double, alpha: 1.0, p: [2.12, 9.8]}
  - {model: double, alpha: 1.0, p: [9.8, 4.04]}
  - {model: double, alpha: 0.5102040816326531, p: [4.04, 9.8]}
placement:
  kind: border
partition:
  kind: mw
controller:
  kind: coverage
cost: weighted
gains: {k1: 50.0, k2: 3.0}
v_max: 2.0
dt: 0.05
t_final: 25.0
seed: 0
report_times: [0, 5, 10, 20, 25]
