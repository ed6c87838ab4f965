extends: ch6-sim
name: ch6-sim-nosearch
description: >-
  Baseline of the chapter 6 simulation: the same terrain, targets and service UAVs, but no
  search; the service vehicles cover with the a-priori maps only.
source: "Section 6.5, Table 2 (the reference for the claimed ~25 % gain of search)"
choices: |-
  - Everything as ch6-sim; search.enabled false: the search UAVs stay grounded, the maps
    keep their a-priori values, and the service UAVs converge on the priority of the
    uniform uncertainty regions.
overrides:
  search.enabled: false
