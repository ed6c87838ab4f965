extends: ch6-lab
name: ch6-lab-ugv
description: >-
  The chapter 6 experiment with the three UGVs driven by real vehicles: ugv1, ugv2 and ugv3
  take their poses from Zenoh (covcon/<fleet>/agents/<id>/pose) and receive the coverage
  commands; the search UAVs and the seven double integrators stay virtual.
source: "Section 6.6 (experiment: three physical UGVs under motion capture, laws 6.8, 6.10)"
choices: |-
  - Everything as ch6-lab; agents 2, 5, 8 (ugv1, ugv2, ugv3) are external.
  - Under `covcon serve` an external UGV that sends no pose for the hold timeout (2 s) is
    held and leaves the partition until an operator resumes it; run headless (no Zenoh),
    the UGVs stay at their starts and the others cover around them.
overrides:
  agents.2.source: external
  agents.5.source: external
  agents.8.source: external
