extends: ch5-s2
name: ch5-s2-plain
description: >-
  Comparison for chapter 5, scenario 2: the same team, starts and obstacles under the plain
  coverage law u = k1 (C - p) (4.11) on Voronoi cells of the free area, with no collision
  or obstacle avoidance term. The source compares with the visibility-aware MW-Voronoi
  method of its reference [70]; that method is not implemented here and this preset is
  the stand-in.
source: "Section 5.4, scenario 2, Fig. 5.9 (comparison curve)"
choices: |-
  - Everything as ch5-s2 (team, starts, obstacles, cells) with the plain coverage law
    u = k1 (C - p), k1 = 1 1/s, which knows nothing of obstacles or neighbours. Obstacles are
    solid in the engine: a vehicle that drives into one stops on its boundary and is counted
    in obstacle_intrusions.
  - The VMW-Voronoi method of the source's reference [70] (visibility-aware MW-Voronoi) is
    not implemented; this preset is the stand-in for the comparison of Fig. 5.9.
controller:
  kind: coverage
