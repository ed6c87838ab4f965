extends: ch6-sim
name: ch6-sim-rangehet
description: >-
  Chapter 6 simulation with heterogeneous communication ranges in [75, 200] m, one per
  service UAV (Table 2, row "heterogeneous").
source: "Section 6.5, Table 2 (row heterogeneous in [75, 200])"
choices: |-
  - Everything as ch6-sim; ranges (not in the source) spread evenly over [75, 200] m in
    the agents' order: 75, 89, 103, 117, 131, 144, 158, 172, 186, 200 m. A link between two
    service UAVs needs both within range (the shorter range counts).
  - As in ch6-sim-range200: the range limits the relay of the maps only (A6.3, A8).
overrides:
  search.comm_range: [75.0, 88.9, 102.8, 116.7, 130.6, 144.4, 158.3, 172.2, 186.1, 200.0]
