extends: lab3-1
name: lab3-3
description: >-
  Section 3.5.3, lab scenario 3: uniform priority, different operating costs alpha =
  1/4, 1/4, 1, 1/25; vehicles with smaller coefficients get larger regions.
source: "Section 3.5.3, scenario 3, Figs. 3.12 and 3.14(c)"
choices: |-
  - As lab3-1 (team, start, speed limit, dt, t_final); alpha = 1/4, 1/4, 1, 1/25 in the
    order qball, qgv1, qgv2, qbot (the source does not say which vehicle has which).
  - Qball gain k1 = 40 (k2 = 2) so that its effective gain 2 alpha k1 = 20 is the same as in
    lab3-1 / lab3-2 (alpha = 1/4 here); with k1 = 10 it needs about 55 s in lab3-4. The UGV
    gains k_v = 3, k_w = 6 do not change.
agents:
  - {id: qball, model: qball, p: [0.6, 0.2], z: 1.0, z0: 0.0, alpha: 0.25}
  - {id: qgv1, model: unicycle, p: [0.2, 0.2], alpha: 0.25}
  - {id: qgv2, model: unicycle, p: [0.6, 0.6], alpha: 1.0}
  - {id: qbot, model: unicycle, p: [0.2, 0.6], alpha: 0.04}
gains: {k1: 40.0, k2: 2.0, kv: 3.0, kw: 6.0}
