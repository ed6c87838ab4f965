extends: ch4-s2
name: ch4-s2-conventional
description: >-
  Baseline of chapter 4, scenario 2: the same team, health factors, faults and starts, but
  each agent builds a conventional MW-Voronoi cell (weights sqrt(h_i)) from the same stale
  positions (Fig. 4.10's dashed curve).
source: "Section 4.6, scenario 2, Fig. 4.10"
choices: |-
  - Everything as ch4-s2; partition.uncertainty false: conventional MW-Voronoi cells
    (weights sqrt(h_i)) from the same stale positions.
partition:
  kind: gmw
  resolution: 256
  uncertainty: false
