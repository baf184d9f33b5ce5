# Paper system, guide star M = 9, r0 = 0.16 m at 500 nm.
base: base.yaml
name: paper_m9_r16
atmosphere:
  r0_m: 0.16
wfs:
  magnitude: 9.0
control:                 # the authors' gain for this case (SPEC.md section 2)
  gain_hddm: 0.7
  gain_tt: 0.7
