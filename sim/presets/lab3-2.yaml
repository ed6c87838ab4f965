extends: lab3-1
name: lab3-2
description: >-
  Section 3.5.3, lab scenario 2: as scenario 1 (equal costs) with the Gaussian priority
  (3.14), mu = (1.2, 0.6), sigma = 0.2; the vehicles aggregate around the high-priority area.
source: "Section 3.5.3, scenario 2, Figs. 3.11 and 3.14(b)"
choices: |-
  - As lab3-1 (team, start at the south-west corner, gains k1 = 10, k2 = 2, k_v = 3, k_w = 6,
    speed limit 0.5 m/s, dt 0.05 s, t_final 25 s); priority (3.14) with mu = (1.2, 0.6),
    sigma = 0.2 and the source's 1-D factor (docs/model.md A1).
density:
  kind: gaussian
  peaks:
    - {mean: [1.2, 0.6], sigma: 0.2}
