extends: lab3-3
name: lab3-4
description: >-
  Section 3.5.3, lab scenario 4 (the most complete): bimodal Gaussian priority (3.15),
  mu1 = (0.3, 1), mu2 = (1.6, 0.3), sigma = 0.2, and the costs of scenario 3.
source: "Section 3.5.3, scenario 4, Figs. 3.13 and 3.14(d)"
choices: |-
  - As lab3-3 (team, alpha order, start, gains k1 = 40, k2 = 2, k_v = 3, k_w = 6, speed
    limit, dt, t_final); priority (3.15) with the source's 1-D factor (docs/model.md A1).
density:
  kind: gaussian
  peaks:
    - {mean: [0.3, 1.0], sigma: 0.2}
    - {mean: [1.6, 0.3], sigma: 0.2}
