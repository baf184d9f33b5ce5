# Paper system, guide star M = 9, r0 = 0.08 m at 500 nm.
base: base.yaml
name: paper_m9_r8
atmosphere:
  r0_m: 0.08
wfs:
  magnitude: 9.0
control:                 # the authors' gain for this case (SPEC.md section 2)
  gain_hddm: 0.99
  gain_tt: 0.99
