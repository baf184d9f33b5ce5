# Paper system, guide star M = 0, r0 = 0.12 m at 500 nm.
base: base.yaml
name: paper_m0_r12
atmosphere:
  r0_m: 0.12
wfs:
  magnitude: 0.0
control:                 # the authors' gain for this case (SPEC.md section 2)
  gain_hddm: 0.99
  gain_tt: 0.99
sac:
  penalty_weight: 1.0e-4   # the paper: 1e-4 at M = 0 (1e-5 at M = 9)
