# The seed paper's system (SPEC.md section 1): 8 m telescope, unmodulated pyramid at 0.85 um,
# 40x40 HDDM + tip-tilt stage, 1 kHz, science at 1.6 um. The m*_r*.yaml files override magnitude and r0.
name: paper
telescope:
  diameter_m: 8.0
  obstruction: 0.14
pupil:
  pixels: 448            # 8 pupil samples per WFS pixel; dx = 17.86 mm
atmosphere:
  r0_m: 0.12             # total, at 500 nm
  L0_m: 30.0
  layers:
    - {fraction: 0.50, altitude_m: 0,     wind_speed_mps: 15, wind_direction_deg: 0}
    - {fraction: 0.35, altitude_m: 4000,  wind_speed_mps: 15, wind_direction_deg: 20}
    - {fraction: 0.15, altitude_m: 10000, wind_speed_mps: 35, wind_direction_deg: 180}
wfs:
  wavelength_um: 0.85
  subapertures: 56       # detector pixels across each pupil image
  fft_size: 2048         # 4.57 focal pixels per lambda/D
  field_stop_arcsec: 2.5
  field_stop_shape: round
  pupil_separation_px: 56
  apex: pixel            # COMPASS: PSF and pyramid apex on one focal pixel
  modulation_lambda_over_d: 0.0
  modulation_points: 1
  valid_fraction: 0.1
  reference: flat
  magnitude: 9.0
  zero_point: 1.7e10
  throughput: 0.15
  photon_noise: true
  read_noise_e: 3.0
dm:
  actuators: 40
  coupling: 0.3
  um_per_volt: 0.01
  margin_out: 1.44
  margin_in: 0.0
  tt_arcsec_per_volt: 0.0005
science:
  wavelength_um: 1.6
  fft_size: 0            # automatic: 1024 for a 448 px pupil (2.29 px per lambda/D)
  window_px: 0           # 0: whole PSF by FFT, peak anywhere (COMPASS); e.g. 128: only the 128 x 128 px
                         # (+-28 lambda/D) about the axis, by matrix Fourier transform (GPU path not yet run)
control:
  controller: linear     # the paper's baseline: modal integrator on the push-pull calibration
  gain_hddm: 0.9         # the authors' best gain at M = 9, r0 = 0.12 (each m*_r*.yaml sets its own)
  gain_tt: 0.9
  tt_gain_factor: 1.0    # experiment 6: 0.1
  unet_math: fp32        # the U-Net's convolutions in the loop; bf16 / tf32: reduced precision (its cost: strehl run both)
  unet_conv: auto        # ... fp32 and bf16: streamed (im2col + GEMM, deep products by our weight-streaming kernel); tf32: gemm
  linear_math: fp32      # the command matrix; bf16: rounded to bfloat16 (half the bytes to stream on the GPU)
  unet_fused: true       # gemm / streamed: BatchNorm and activations inside the im2col, concat and col2im kernels
  delay_frames: 2        # WFS exposure of frame k on the mirrors at frame k + 2
  clip_v: 1000.0
  filtered_modes: 100
  actuator_threshold: 0.3
unet:                    # the U-Net reconstructor and its offline training (SPEC.md section 4)
  base_width: 64
  levels: 6
  batch: 32
  learning_rate: 2.0e-4
  adam_beta1: 0.5        # pix2pix's Adam betas (0.5, 0.999)
  plateau_factor: 0.2
  patience: 5
  early_stop: 20
  max_epochs: 1000
loop:
  frame_s: 0.001
  frames: 5000
  frames_cpu: 1000       # a paper-size frame takes ~50 ms on 2 CPU cores: ~1 min in all
  window_frames: 1000
  envs: 1
  seed: 1234
