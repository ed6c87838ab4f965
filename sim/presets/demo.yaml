extends: ch3-s1
name: demo
description: >-
  The operator's scenario (the default run of `covcon serve`): ch3-s1's ten double
  integrators with their operating costs and its Gaussian peak, starting anywhere in the
  field, under the mass-normalised law, so the team gathers from whole-field starts and
  re-forms within a few seconds wherever an operator drags the peak.
source: "Section 3.4, scenario 1 (team, alpha, priority (3.14), MW partition (3.3)); law of Cortes et al. (2004) instead of (3.11), docs/model.md A11"
choices: |-
  - Everything as ch3-s1 (field, priority, alpha, MW partition, cost alpha_i ||q - p_i||^2,
    speed limit 2 m/s, dt 0.05 s) except:
  - Law: u = k1 2 alpha_i (C_i - p_i) - k2 p' (controller.law: normalised), not proportional
    to the cell mass, so agents in the Gaussian's tail move too (ch3-s1's law (3.11) leaves
    them practically motionless after a drag).
  - Gains (not in the source): k1 = 20, k2 = 6 1/s. From whole-field starts max ||p_i - C_i||
    < 5 cm within 2-3 s (seeds 0-4); after a drag of the peak by 3.5 m every agent is within
    0.2 m of its centroid 1.5-1.8 s later (python -m bench.follow). The gain grows as
    2 alpha_i / h_i: an alpha = 2.78 agent stays steady down to health 0.25, moves at up to
    0.26 m/s around its centroid at 0.1 and jitters at up to 1.3 m/s at 0.05 (the command
    held over dt = 0.05 s).
  - Starts: uniform over the whole field, 0.3 m from the edge, 0.5 m apart (seed 1).
  - t_final 1800 s: a live run an operator can play with for half an hour at speed 1.
placement:
  kind: random
  region: null
  margin: 0.3
  min_separation: 0.5
controller:
  kind: coverage
  law: normalised
gains: {k1: 20.0, k2: 6.0}
t_final: 1800.0
report_times: [0, 5, 10, 30, 60]
