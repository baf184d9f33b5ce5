# A scaled-down system for CPU tests and CI: 2 m telescope, 64 px pupil, 16 px pupil images,
# FFT 256 (4 focal pixels per lambda/D), 8x8 HDDM. The same physics as the paper system, ~500x cheaper.
base: paper/base.yaml
name: small
telescope:
  diameter_m: 2.0
pupil:
  pixels: 64
atmosphere:
  r0_m: 0.12
wfs:
  subapertures: 16
  fft_size: 256
  field_stop_arcsec: 3.0
  pupil_separation_px: 16
  magnitude: 6.0
dm:
  actuators: 8
control:
  gain_hddm: 0.5
  gain_tt: 0.5
  filtered_modes: 5      # of 57 HDDM modes (the paper drops 100 of ~1250)
loop:
  frames: 2000
  frames_cpu: 2000
  window_frames: 500
