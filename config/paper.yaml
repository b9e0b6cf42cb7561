# Scenario and algorithm settings of the paper (§V, Table I) plus the decisions of docs/model.md.
# SI units and linear powers unless a key says otherwise. Every value is validated on load.
scenario:
  wavelength_m: 0.01            # lambda (paper: f_c = 30 GHz, lambda = 0.01 m)
  n_tx: 6                       # transmit MAs
  n_rx: 6                       # receive MAs
  n_pulses: 16                  # L pulses per CPI
  pri_s: 1.0e-4                 # T_r, pulse repetition interval
  p_max: 1.0                    # total transmit power budget
  p_sen: 0.2                    # sensing power
  noise_power: 1.0e-3           # sigma_n^2 at every receiver (BS, Eve, UEs)
  rho_si: 0.002                 # residual self-interference factor
  beta0: 2.0                    # reference gain at 1 m (docs/model.md §3)
  path_loss_exponent: 2.0       # nu
  target_reflection: 1.0        # xi
  target_m: [8.0, 2.0, 0.0]
  dl_users_m: [[4.0, 7.0, 0.0], [5.0, -7.0, 0.0]]
  ul_users_m: [[-4.5, 6.0, 0.0], [-5.0, -6.0, 0.0]]
  alpha_dl: [0.18, 0.16]        # path-loss coefficients of the DL array channels
  alpha_ul: [0.20, 0.17]        # path-loss coefficients of the UL array channels
  ul_power: [5.0e-5, 5.0e-5]    # p_j
  eve_grid:                     # Eve's uncertainty region, discretised (x-major order)
    x_m: [12.0, 16.0]
    y_m: [-4.0, 4.0]
    z_m: 0.0
    nx: 4
    ny: 4
  delay_bins: [0, 1, 2, 3, 4, 5, 6]                               # pulse lags
  doppler_bins_hz: [-1875.0, -1250.0, -625.0, 0.0, 625.0, 1250.0, 1875.0]
  true_bin: [5, 0.0]            # (delay lag, Doppler Hz) of the target; also its echo's delay/Doppler
  dummy_bin: [1, 1250.0]        # designed dummy DD bin
  signals_before_cpi: cyclic    # cyclic | zero  (docs/model.md §4)
  echo_tx_state: rx             # rx: steering at the receive pulse (paper) | tx: at transmission
  code_seed: 42                 # probing code c[l] ~ exp(j U[0, 2pi)), default_rng(code_seed)

geometry:
  total_area_m2: 0.08           # A_t + A_r
  region_gap_m: 0.02            # g between C_t and C_r
  d_min_tx_m: 0.01
  d_min_rx_m: 0.01
  max_step_tx_m: 0.012          # Delta_t, pulse-to-pulse motion
  max_step_rx_m: 0.012
  tolerance_m: 1.0e-9

sensing:
  sinr_bs_min: 4.0              # Gamma_BS^sinr
  sinr_dl_min: [0.10, 0.10]     # gamma_k^dl
  beta_th: 2.0                  # detection threshold: mean + beta_th * std
  guard: [1, 1]                 # guard half-widths (delay bins, Doppler bins)
  ring: [2, 2]                  # ring depth outside the guard
  omega: 0.7                    # local/global interference weight
  epsilon: 1.0e-12
  bs_receiver: matched          # BS matched filter: matched (paper, s_ref = ||s_sen|| c) | aware (the per-pulse
                                # reference g[l] c[l - l_tau], g[l] ~ a_t^H(P_t[l]) s_sen; docs/model.md §9)
  eve_reference: code           # Eve's reference: code (paper: she knows c) | direct (her direct-path channel, docs/model.md §9)

world:                          # the world the signals really go through (docs/model.md §11); these defaults
                                # are the paper's ideal world - exactly the design's model. Changes no design
                                # (not in config_sha256): evaluate, reproduce, sweep, launch honour it.
  csi_error: 0.0                # eps: each believed channel h is h + eps |h| n in the world, n ~ CN(0, 1)
                                # per element, drawn per trial / CPI (DL, UL, SI, BS round trip, Eve's echo)
  target_offset_m: [0.0, 0.0, 0.0]  # the world's target is at target_m + this (direction and range differ)
  position_jitter_m: 0.0        # sigma of N(0, sigma^2) on x and y of every antenna, pulse and trial
  position_bias_m: 0.0          # the same, drawn once per trial / CPI and held (calibration error)
  port_pitch_m: 0.0             # world positions snapped to a port grid of this pitch; 0 = continuous
  eve_positions: grid           # grid | uniform:N | dense:AxB | distance:D1,D2,... (Monte Carlo's Eve points)
  clutter: []                   # static scatterers [{position_m: [x, y, z], reflectivity: a or [re, im]}, ...]
  rician_k_db: .inf             # Rician K factor [dB] of the user links; .inf = pure LoS
  swerling: 0                   # 0 steady target | 1 amplitude ~ CN(0, 1) per CPI / trial | 2 per pulse
  eve_cfo_hz: 0.0               # Eve's carrier frequency offset
  eve_phase_noise_rad: 0.0      # std of one step of Eve's per-pulse phase random walk
  rho_si: null                  # the world's residual-SI factor; null = scenario.rho_si

evaluation:
  trials_per_point: 50
  seed: 2026

optimizer:
  method: paper                 # paper: the paper's AO (Powell beam block + coordinate moves, §IV) |
                                # gradient: the same stages by L-BFGS on analytic gradients (docs/optimizer_methods.md)
  seed: 42
  random_starts: 2              # R
  stage_iterations: {mws: 4, hc: 4, edd: 3, bcp: 3}
  convergence_rtol: 1.0e-6
  beam:
    n_b: 5
    powell_maxiter: 60
    evaluation: numpy           # numpy: Evaluator.surrogates to the last bit; compiled: the same to rounding,
                                # ~2.5x faster a design, another design of the method (optim/beam_kernel.py)
  position:
    step_m: 0.006
    min_step_m: 0.001
  penalties:
    mu_bs: 1000.0
    mu_dl: 500.0
  weights:
    lambda_bs_mws: 0.03
    lambda_e_dom: 0.03
    lambda_e_thr: 0.01
    lambda_e_pk: 0.03
    true_bin_penalty: 0.02
    lambda_wc: 0.35
    lambda_bs_dom: 0.08
    lambda_bs_peak: 0.02
    lambda_bs_thr: 0.05
  preserve: {margin: 0.85, dominance: 0.85, threshold: 0.80, peak: 0.80}
  rho_list: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
  gradient:                     # optimizer.method: gradient only (maisac_ros/optim/gradient_method.py)
    iterations: {mws: 80, hc: 40, edd: 60, bcp: 40}   # L-BFGS iterations per stage (a stage with
                                # stage_iterations 0 is skipped, as in the paper's AO)
    rounds: 3                   # augmented-Lagrangian rounds (multiplier updates + 1)
    psi_temperature: 0.02       # soft-min of Psi_E over Eve's grid: T = 0.02 max(|Psi_E|, 1) at the stage start
    peak_order: 16.0            # p-norm soft-max of the off-peak cells (>= the max)
    hinge_temperature: 0.05     # softplus of the EDD true-bin crossing
    sharpen: 3.0                # per round: temperatures / 3, peak order x 3
    penalty: 100.0              # mu of the augmented Lagrangian on the normalised constraints
    margin: 1.0e-3              # constraints enforced with this relative margin on the safe side
    memory: 10                  # L-BFGS correction pairs
    replan_penalty: 1.0e+4      # mu of a warm replan (optimizer node, one round from the previous design)
    evaluation: numpy           # numpy: the stage objective to the last bit; compiled: the same to rounding
                                # in one numba call, ~4x faster a replan (optim/gradient_kernel.py)
  robust:                       # a design that expects the world (docs/model.md §12): off while every strength is 0
    position_jitter_m: 0.0      # sigma of the sampled worlds' per-pulse x/y antenna jitter (as world.position_jitter_m)
    csi_error: 0.0              # eps of their CSI error (as world.csi_error)
    samples: 32                 # S worlds, drawn once per design (common random numbers: a deterministic objective;
                                # fewer fit the design to its samples: README "A design that expects the world")
    aggregate: mean             # mean | cvar: each surrogate's mean over the S worlds, or the mean of its
                                # ceil(cvar_alpha S) worst
    cvar_alpha: 0.25
    constraints: model          # model | both: SINR_BS, SINR_DL meet their floors in the design model alone, or
                                # there and on the worlds' aggregate (the smaller of the two)
    seed: 0                     # the worlds' generators default_rng([seed, 12, impairment]); the Monte Carlo's are others
