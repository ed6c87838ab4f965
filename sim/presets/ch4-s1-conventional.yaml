extends: ch4-s1
name: ch4-s1-conventional
description: >-
  Baseline of chapter 4, scenario 1: the same team, faults and starts, but each agent builds
  a conventional Voronoi cell from the same stale positions (no uncertainty discs); the
  faulty agent can collide (Fig. 4.6).
source: "Section 4.6, scenario 1, Figs. 4.6 and 4.8"
choices: |-
  - Everything as ch4-s1 (starts, faults, gains, body radii, resolution); partition.uncertainty
    false: each agent's conventional Voronoi cell from the same stale positions.
partition:
  kind: gv
  resolution: 256
  uncertainty: false
