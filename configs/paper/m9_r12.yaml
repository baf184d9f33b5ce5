# Paper system, guide star M = 9, r0 = 0.12 m at 500 nm.
base: base.yaml
name: paper_m9_r12
atmosphere:
  r0_m: 0.12
wfs:
  magnitude: 9.0
control:                 # the authors' gain for this case (SPEC.md section 2)
  gain_hddm: 0.9
  gain_tt: 0.9
