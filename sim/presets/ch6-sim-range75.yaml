extends: ch6-sim
name: ch6-sim-range75
description: >-
  Chapter 6 simulation with the service vehicles' communication range limited to 75 m:
  maps reach a service UAV only from a search UAV within R_r = 150 m or over a chain of
  service UAVs each within 75 m of the next (Table 2, row "75 m").
source: "Section 6.5, Table 2 (row 75 m)"
choices: |-
  - Everything as ch6-sim; search.comm_range = 75 m for every service vehicle.
  - The range limits the relay of the maps (A6.3, A8) only; the partition stays the
    Voronoi of all service vehicles (Assumption 6.2: neighbours in the Voronoi sense
    communicate). SPEC A5's r-limited cell is available as partition.comm_range but is not
    used here: with 10 vehicles on 1 km^2 a cell clipped to B(p, 75/2 m) would stall the
    spreading, which the source's mild degradation rules out.
overrides:
  search.comm_range: 75.0
