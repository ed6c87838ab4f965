extends: ch3-s1
name: ch3-mc50
description: >-
  Chapter 3, Fig. 3.6: scenario 1 (ch3-s1) repeated from 50 random initial configurations;
  a sweep of this preset runs seeds 0..49 and averages H(t).
source: "Section 3.4, Fig. 3.6"
choices: |-
  - Everything as ch3-s1 (gains k1 = 50, k2 = 3, speed limit 2 m/s, dt 0.05 s,
    t_final 25 s, starts uniform in [3, 7]^2, see its choices); monte_carlo: 50 seeds, run
    by the sweep runner, which averages H(t).
monte_carlo: 50
