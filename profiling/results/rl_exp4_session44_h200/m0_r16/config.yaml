name: paper_m0_r16
telescope:
  diameter_m: 8.0
  obstruction: 0.14
pupil:
  pixels: 448
atmosphere:
  r0_m: 0.16
  L0_m: 30.0
  layers:
    - {fraction: 0.5, altitude_m: 0.0, wind_speed_mps: 15.0, wind_direction_deg: 0.0}
    - {fraction: 0.35, altitude_m: 4000.0, wind_speed_mps: 15.0, wind_direction_deg: 20.0}
    - {fraction: 0.15, altitude_m: 10000.0, wind_speed_mps: 35.0, wind_direction_deg: 180.0}
wfs:
  wavelength_um: 0.85
  subapertures: 56
  fft_size: 2048
  field_stop_arcsec: 2.5
  field_stop_shape: round
  pupil_separation_px: 56
  apex: pixel
  modulation_lambda_over_d: 0.0
  modulation_points: 1
  valid_fraction: 0.1
  reference: flat
  magnitude: 0.0
  zero_point: 17000000000.0
  throughput: 0.15
  photon_noise: true
  read_noise_e: 3.0
  propagation: pruned
dm:
  actuators: 40
  coupling: 0.3
  um_per_volt: 0.01
  margin_out: 1.44
  margin_in: 0.0
  tt_arcsec_per_volt: 0.0005
science:
  wavelength_um: 1.6
  fft_size: 0
  window_px: 0
control:
  controller: unet+linear
  gain_hddm: 0.8
  gain_tt: 0.8
  tt_gain_factor: 1.0
  gain_nl: 0.3
  unet: /work/main/.devstate/unet-m0
  unet_math: fp32
  unet_conv: auto
  unet_fused: true
  delay_frames: 2
  clip_v: 1000.0
  filtered_modes: 100
  actuator_threshold: 0.3
unet:
  base_width: 64
  levels: 6
  batch: 32
  learning_rate: 0.0002
  adam_beta1: 0.5
  plateau_factor: 0.2
  patience: 5
  early_stop: 20
  max_epochs: 1000
  math: fp32
  conv: gemm
sac:
  frames: 60000
  explore_frames: 30000
  update_frames: 60000
  batch: 256
  replay: 50000
  gamma: 0.1
  tau: 0.005
  learning_rate: 0.0003
  initial_alpha: 0.2
  hidden: 64
  freedom_v: 10.0
  reward_scale: 10.0
  penalty_weight: 0.0001
  math: bf16
  conv_algorithms: measured
  layout: auto
  agent_streams: true
  overlap_updates: true
  change:
    frame: 0
    kind: none
    wind_direction_offset_deg: 90.0
    wind_speeds_mps: [30.0, 30.0, 40.0]
    r0_m: 0.16
    reset_optimisers: false
    scratch: true
    explore_always: true
loop:
  frame_s: 0.001
  frames: 5000
  frames_cpu: 1000
  window_frames: 1000
  envs: 1
  seed: 1234
