name: ch3-s1
description: >-
  Chapter 3, scenario 1: ten double integrators with different operating costs alpha_i
  deploy on the MW-Voronoi partition (3.3) under the law (3.11) and converge to the
  centroidal MW-Voronoi configuration (CMWV) around one Gaussian peak at (5, 5).
source: "Section 3.4, scenario 1, Figs. 3.3 and 3.5(a); law (3.11), Lyapunov function (3.12)"
choices: |-
  - Field [0, 10]^2 m, priority (3.14) with mu = (5, 5), sigma = 0.6 and the source's 1-D
    factor 1/(sigma sqrt(2 pi)) (docs/model.md A1), alpha as printed (source). Cost f_i =
    alpha_i ||q - p_i||^2 (3.2) on the MW-Voronoi partition with w_i = 1/sqrt(alpha_i).
  - Gains (not in the source): k1 = 50, k2 = 3 1/s. Speed limit (not in the source): 2 m/s.
    dt = 0.05 s, t_final = 25 s (max ||p_i - C_i|| < 0.05 m from t = 8.7 s on).
  - Start (the source says "chosen randomly" and shows them only in Fig. 3.3): uniform in
    the central square [3, 7]^2, 0.5 m apart, seed 1. Not over the whole field: there the
    agents whose MW cells lie in the Gaussian's tail get masses M_i ~ 1e-7 .. 1e-20, and the
    law (3.11), proportional to M_i, leaves them practically motionless (3 to 7 of the 10
    agents still 1.5 - 2.9 m off their centroids at t = 40 s with k1 = 100, in each of 17
    seeds tried); from [2.5, 7.5]^2, 6 of 10 seeds still leave one agent 0.24 - 0.91 m off
  at t = 30 s.
  - Agents are indexed from 0 here: agent i + 1 of the source is index i.
field:
  rectangle: [0.0, 0.0, 10.0, 10.0]
density:
  kind: gaussian
  peaks:
    - {mean: [5.0, 5.0], sigma: 0.6}
agents:
  - {model: double, alpha: 2.7777777777777777}
  - {model: double, alpha: 2.7777777777777777}
  - {model: double, alpha: 2.7777777777777777}
  - {model: double, alpha: 1.5625}
  - {model: double, alpha: 1.5625}
  - {model: double, alpha: 1.0}
  - {model: double, alpha: 1.0}
  - {model: double, alpha: 1.0}
  - {model: double, alpha: 1.0}
  - {model: double, alpha: 0.5102040816326531}
placement:
  kind: random
  region: [3.0, 3.0, 7.0, 7.0]
  margin: 0.0
  min_separation: 0.5
partition:
  kind: mw
controller:
  kind: coverage
cost: weighted
gains: {k1: 50.0, k2: 3.0}
v_max: 2.0
dt: 0.05
t_final: 25.0
seed: 1
report_times: [0, 5, 10, 20, 25]
