extends: lab3-1
name: lab3-all
description: >-
  Section 3.5.3: the four lab scenarios carried out consecutively, each starting where the
  previous one ended (scenario 1 from the corner, then 2, 3 and 4); scheduled events switch
  the priority and the costs at the phase boundaries.
source: "Section 3.5.3, last paragraph (video [74]); scenarios 1-4, Figs. 3.10-3.14"
choices: |-
  - Team, start (south-west corner, as lab3-1), gains k1 = 10, k2 = 2, k_v = 3, k_w = 6,
    speed limit 0.5 m/s and dt 0.05 s as lab3-1 (events cannot change gains, so k1 stays 10
    in phases 3 and 4).
  - Phases of 12 s each (the source gives no durations; each phase has settled to
    max ||p_i - C_i|| < 1 mm before the next event): scenario 1 on [0, 12) s, 2 on
    [12, 24) s, 3 on [24, 36) s, 4 on [36, 48] s; t_final = 48 s.
events:
  - t: 12.0
    label: "scenario 2: Gaussian priority mu = (1.2, 0.6), sigma = 0.2"
    density:
      kind: gaussian
      peaks:
        - {mean: [1.2, 0.6], sigma: 0.2}
  - t: 24.0
    label: "scenario 3: uniform priority, alpha = 1/4, 1/4, 1, 1/25"
    density: {kind: uniform}
    alpha: [0.25, 0.25, 1.0, 0.04]
  - t: 36.0
    label: "scenario 4: bimodal priority mu = (0.3, 1), (1.6, 0.3), sigma = 0.2"
    density:
      kind: gaussian
      peaks:
        - {mean: [0.3, 1.0], sigma: 0.2}
        - {mean: [1.6, 0.3], sigma: 0.2}
t_final: 48.0
report_times: [0, 12, 24, 36, 48]
