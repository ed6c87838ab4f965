extends: ch6-sim
name: ch6-sim-rangehet
description: >-
  Chapter 6 simulation with heterogeneous communication ranges in [75, 200] m, one per
  service UAV (Table 2, row "heterogeneous"): ranges limit the service vehicles' cells and
  the relay of the maps.
source: "Section 6.5, Table 2 (row heterogeneous in [75, 200])"
choices: |-
  - Everything as ch6-sim; ranges (not in the source) spread evenly over [75, 200] m in the
    agents' order: 75, 89, 103, 117, 131, 144, 158, 172, 186, 200 m.
  - Two service UAVs hear each other when both are within range (the shorter range counts; not
    in the source). As in ch6-sim-range200 the range limits both the cells (docs/model.md A5 /
    A9 / A13, partition.limited = heard: vehicle i builds its Voronoi cell from where it last
    heard every other, news shared over chains of links in range and carried by the search
    team with its maps) and the relay of the maps (A6.3, A8).
  - Why heard (issue 26, docs/model.md A13): of the four readings measured it is the closest
    to the source's Table 2 (see ch6-sim-range75: 75 m the worst row at 120 s, within 15 % of
    no limit by 240 s).
  - Measured under heard (seeds 0-9, search from 100 s, as ch6-sim; 2026-12-23): H / H(no
    limit) = 0.98, 1.04, 0.90, 0.92 at t = 120, 160, 200, 240 s; the source's Table 2: 1.30,
    1.08, 1.06, 1.05. With k1 = 0.05 in every row, no limit included (2026-12-15): 1.12, 1.07,
    1.01, 1.01.
  - partition.limited = clip is still selectable (one override; the presets' reading before
    issue 26): vehicle i's cell is the Voronoi cell of the vehicles it hears cut by its own
    disc B(p_i, r_i / 2). Measured (25 seeds, 2026-12-15): 5.23, 5.21, 5.27, 5.26 (not
    reproduced, see ch6-sim-range75). With partition.limited = neighbours (25 seeds): 2.16,
    2.20, 2.32, 2.48.
overrides:
  search.comm_range: [75.0, 88.9, 102.8, 116.7, 130.6, 144.4, 158.3, 172.2, 186.1, 200.0]
  partition.limited: heard
