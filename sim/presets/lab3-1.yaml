name: lab3-1
description: >-
  Section 3.5.3, lab scenario 1: one Qball-X4 quadrotor and three unicycle UGVs start from a
  corner of a 2 m x 2 m field and deploy on the MW-Voronoi partition with equal costs
  (alpha = 1) and uniform priority; the field is divided symmetrically among the four.
source: "Section 3.5.3, scenario 1, Figs. 3.10 and 3.14(a); models (3.16), (2.14); laws (3.11), (2.21)"
choices: |-
  - Field [0, 2]^2 m, uniform priority, alpha = 1, 1, 1, 1 (source), MW-Voronoi cells.
  - Team: index 0 is the Qball-X4 (model (3.16); the source gives no airframe numbers, the
    assumed ones of sim.QballX4 apply), indices 1-3 the UGVs (two QGVs and a Qbot, all the
    kinematic unicycle (2.14), as the source says). Vehicle i + 1 of the source (alpha
    order) is index i.
  - Start (the source: "from the corner of the field", positions only in the figures): the
    south-west corner, a 2 x 2 pattern 0.4 m apart: Qball (0.6, 0.2), UGVs (0.2, 0.2),
    (0.6, 0.6), (0.2, 0.6), all heading 0. The Qball takes off from the floor (z0 = 0) to
    hold 1 m. The Qball sits on the corner nearest the peak of scenario 2: its planar law
    (3.11) is proportional to its cell's mass: from each of the other three corners it
    ends lab3-2 or a phase of lab3-all in a light cell, 0.38 - 0.52 m off its centroid,
    while the UGV law (2.21), which does not depend on the mass, always converges.
  - Gains (the source gives none for the lab): k1 = 10 (Table 1), k2 = 2 1/s for the
    Qball, so that 2 alpha k1 M = 20 with M = 1 m^2 stays inside the stability limit of the
    attitude cascade of the model (about 40 at k2 = 2, see sim.QballX4); k_v = 3, k_w = 6 1/s
    (Table 1) for the UGVs. Speed limit 0.5 m/s for all (lab vehicles).
  - dt = 0.05 s, t_final = 25 s.
field:
  rectangle: [0.0, 0.0, 2.0, 2.0]
density:
  kind: uniform
agents:
  - {id: qball, model: qball, p: [0.6, 0.2], z: 1.0, z0: 0.0, alpha: 1.0}
  - {id: qgv1, model: unicycle, p: [0.2, 0.2], alpha: 1.0}
  - {id: qgv2, model: unicycle, p: [0.6, 0.6], alpha: 1.0}
  - {id: qbot, model: unicycle, p: [0.2, 0.6], alpha: 1.0}
partition:
  kind: mw
controller:
  kind: coverage
cost: weighted
gains: {k1: 10.0, k2: 2.0, kv: 3.0, kw: 6.0}
v_max: 0.5
dt: 0.05
t_final: 25.0
seed: 0
