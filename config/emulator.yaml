# ROS 2 parameters of the emulator graph (ros__parameters). Used by `maisac launch`, `maisac demo`
# and launch/emulator.launch.py; also usable by hand:
#   ros2 run maisac_ros bs_tx --ros-args --params-file config/emulator.yaml
# Every parameter is declared by its node with a description and range (`ros2 param describe`);
# an unknown or invalid one stops the node at start-up with a one-line error (exit status 2).
# The launchers run one Eve detector node per entry of maisac_launch.detectors, named
# eve_<detector>, each with the eve_detector section below plus `detector: <name>`.

/**:
  ros__parameters:
    config_file: ''               # scenario YAML; '' = config/paper.yaml
    config_overrides: ''          # YAML mapping of dotted keys, e.g. '{scenario.p_sen: 0.3}'
    timing: lockstep              # lockstep | free
    transport: pulse              # pulse: a message per pulse per topic; cpi: one per CPI (/maisac/cpi/...)
    seed: 2026                    # run seed: DL symbols (bs_tx), UL symbols and noise (channel)
    run_id: ''                    # '' = the launchers give each run a fresh id (a node started by hand
                                  # with '' joins the first run it hears); nodes use only their run's messages

bs_tx:
  ros__parameters:
    n_cpis: 20                    # 0 = until stopped
    rate_factor: 0.0              # free mode: x real time; 0 = as fast as possible
    max_cpis_in_flight: 4         # free mode flow control (CPIs ahead of the slowest consumer); 0 = flood
    consumers: [channel, eve_detector, bs_sensing, ue_rx]   # the launchers set the actual names
    ready_nodes: ['*consumers']   # must announce /maisac/ready before CPI 0
    ready_timeout_s: 120.0        # not counting the time the optimizer computes design 0 (its heartbeats)
    lockstep_timeout_s: 60.0
    settle_s: 0.25
    drain_timeout_s: 5.0
    timing_log: ''

channel:
  ros__parameters:
    eve_grid_index: 0             # Eve's actual location: this grid point; -1 = eve_position_m
    eve_position_m: [14.0, 0.0, 0.0]
    target_velocity_mps: [0.0, 0.0, 0.0]   # constant-velocity motion, applied once per CPI
    dl_users_velocity_mps: [0.0, 0.0, 0.0]
    ul_users_velocity_mps: [0.0, 0.0, 0.0]
    eve_velocity_mps: [0.0, 0.0, 0.0]
    cpi_period_s: 0.0             # 0 = L T_r (back-to-back CPIs)
    cpi_timeout_s: 2.0
    max_open_cpis: 3

eve_detector:
  ros__parameters:
    detector: paper
    detector_params: ''           # JSON object, e.g. '{"pfa": 1e-3}'
    observer_index: -1
    cpi_timeout_s: 2.0
    max_open_cpis: 3

bs_sensing:
  ros__parameters:
    cpi_timeout_s: 2.0
    max_open_cpis: 3

ue_rx:
  ros__parameters:
    cpi_timeout_s: 2.0
    max_open_cpis: 3

optimizer:
  ros__parameters:
    scheme: proposed
    rho: 0.5
    design_seed: -1               # -1 = optimizer.seed of the scenario config
    design_file: ''               # first design from this .npz instead of computing it
    initial_budget: full          # full AO | init (seeded initialisation, instant)
    reoptimize: true              # warm replan every CPI with the budget below
    replan_method: gradient       # gradient (L-BFGS, milliseconds) | paper (the AO with the warm_* budget, ~0.3-3 s)
    replan_deadline_s: 1.0        # a replan this late goes out as the design in force, held and counted; 0 = wait
    warm_stage: bcp
    warm_iterations: 1
    warm_powell_maxiter: 10
    warm_max_sweeps: 1
    warm_gradient_iterations: 3   # L-BFGS iterations per CPI (replan_method gradient)
    require_feasible: true
    target_velocity_mps: [0.0, 0.0, 0.0]   # the scene the BS knows: keep equal to channel's
    dl_users_velocity_mps: [0.0, 0.0, 0.0]
    ul_users_velocity_mps: [0.0, 0.0, 0.0]
    cpi_period_s: 0.0

monitor:
  ros__parameters:
    detectors: [paper]            # the launchers set maisac_launch.detectors
    n_cpis: 20
    summary_file: ''
    timeout_s: 10.0

viz:                              # standard topics for RViz, Foxglove, PlotJuggler (/maisac/viz/...)
  ros__parameters:
    detectors: [paper]            # the launchers set maisac_launch.detectors
    n_cpis: 20
    timeout_s: 10.0
    # eve_grid_index, eve_position_m and the motion parameters: the launchers copy the channel's
    # (the scene it moves); maps_from_start: they set it when the recorder records the images

# Not a node: what the launchers start.
maisac_launch:
  ros__parameters:
    detectors: [paper, ca_cfar]   # one eve_<detector> node each
    monitor: true                 # start the monitor (summary of the run)
    viz: true                     # start the viz node (standard topics; --no-viz)
    cpu_affinity: auto            # auto: in free timing, channel + ue_rx on the first half of the CPUs,
                                  # the other nodes on the second (tuned on 2 cores; transport cpi:
                                  # the monitor on the first too); lockstep: none;
                                  # none; or {node: [cpu, ...]}
    stall_timeout_s: 5.0          # stop the run, naming the node, when a node is stopped (SIGSTOP) or
                                  # nothing progresses this long; 0 = never (--stall-timeout)
    progress_every: 10            # without a terminal: a progress line every this many CPIs
