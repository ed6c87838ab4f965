extends: ch6-sim
name: ch6-sim-range200
description: >-
  Chapter 6 simulation with the service vehicles' communication range limited to 200 m:
  each service UAV hears only the service UAVs within 200 m, builds its r-limited Voronoi
  cell from them, and gets the maps from a search UAV within R_r = 150 m or over a chain of
  service UAVs each within 200 m of the next (Table 2, row "200 m").
source: "Section 6.5, Table 2 (row 200 m)"
choices: |-
  - Everything as ch6-sim; search.comm_range = 200 m for every service vehicle.
  - The range limits the service vehicles' cooperation itself (docs/model.md A9: the base case
    assumes "no limit on communication between neighboring service vehicles") as well as
    the relay of the maps (A6.3, A8). The source does not say how a vehicle builds its cell
    from the neighbours it hears; the reading taken (docs/model.md A5, partition.limited = clip) is
    the r-limited Voronoi cell of Cortes, Martinez and Bullo (2005), V_i cap B(p_i, 100 m),
    which a vehicle computes exactly from the vehicles within 200 m, under the source's law
    (6.8) with M and C of that cell. The other reading of A5, the Voronoi cell of the
    vehicles in range without the disc (partition.limited = neighbours), is one override
    away.
  - H is measured on the full Voronoi partition of the true positions (as every row).
  - Measured (25 seeds, search from 100 s, as ch6-sim): H / H(no limit) = 3.32, 3.34, 3.32,
    3.34 at t = 120, 160, 200, 240 s; the source's Table 2: 1.02, 1.01, 1.01, 1.00. Not
    reproduced: the bases are 300-400 m apart, so at t = 0 the cells hold 11.5 % of the
    priority's mass, and the law (6.8), proportional to M_i, hardly spreads the team. With
    partition.limited = neighbours: 0.88, 0.90, 0.93, 0.93.
  - With partition.limited = heard (each vehicle keeps where it last heard every other,
    news shared over chains in range and carried by the search team with its maps;
    seeds 0-9): 0.91, 0.92, 0.89, 0.89; with k1 = 0.05 in every row, no limit included: 0.96, 0.98, 0.98, 0.97.
overrides:
  search.comm_range: 200.0
  partition.limited: clip
