extends: ch6-sim
name: ch6-sim-range100
description: >-
  Chapter 6 simulation with the service vehicles' communication range limited to 100 m:
  each service UAV hears only the service UAVs within 100 m (directly or over a chain),
  builds its Voronoi cell from where it last heard each of them, and gets the maps (and
  the positions they carry) from a search UAV within R_r = 150 m or over a chain of
  service UAVs each within 100 m of the next (Table 2, row "100 m").
source: "Section 6.5, Table 2 (row 100 m)"
choices: |-
  - Everything as ch6-sim; search.comm_range = 100 m for every service vehicle.
  - The range limits the service vehicles' cooperation itself (docs/model.md A9: the base case
    assumes "no limit on communication between neighboring service vehicles") as well as the
    relay of the maps (A6.3, A8).
  - The source does not say how a vehicle builds its cell from the neighbours it hears; the
    reading taken (docs/model.md A5 / A13, partition.limited = heard): each vehicle keeps
    where it last heard every other (at the start: everyone's start), the vehicles linked
    directly or over a chain of links in range share what they know each step (the newest
    entry of each vehicle wins), the search team carries the positions it hears with its maps
    (to and from every service vehicle within R_r, sim.mission.relay_positions), and each
    vehicle builds its Voronoi cell from that table, under the source's law (6.8) with M and C
    of that cell.
  - Why this reading (issue 26): of the four measured for Table 2 (clip, neighbours, heard,
    heard with k1 = 0.05; docs/model.md A13) it is the closest to the source's: 75 m is the
    worst row at 120 s (1.25; the source 2.07) and within 15 % of no limit by 240 s (1.02; the
    source 1.08). Under clip the 75 m row stays 8.4-9.8x no limit.
  - Measured under heard (seeds 0-9, search from 100 s, as ch6-sim; 2026-12-23): H / H(no
    limit) = 0.95, 0.94, 0.93, 0.92 at t = 120, 160, 200, 240 s; the source's Table 2: 1.15,
    1.03, 1.03, 1.02. With k1 = 0.05 in every row, no limit included (2026-12-15): 1.08, 1.06,
    1.04, 1.05. Stale vehicles look farther away than they are, so the cells, and under (6.8)
    the speeds, are larger: with k1 = 0.01 every limited row but 75 m ends slightly better
    than no limit (0.88-0.92 at 240 s).
  - partition.limited = clip is still selectable (one override; the presets' reading before
    issue 26): the r-limited Voronoi cell of Cortes, Martinez and Bullo (2005), V_i cap B(p_i,
    50 m), computed exactly from the vehicles within 100 m. Measured (25 seeds, 2026-12-15):
    7.27, 7.39, 7.58, 7.67: the bases are 300-400 m apart, so at t = 0 the cells hold 2.6 % of
    the priority's mass, and the law (6.8), proportional to M_i, hardly spreads the team.
    partition.limited = neighbours (the Voronoi cell of the vehicles in range, unclipped; 25
    seeds): 2.75, 2.79, 2.93, 3.03.
  - H is measured on the full Voronoi partition of the true positions (as every row).
overrides:
  search.comm_range: 100.0
  partition.limited: heard
