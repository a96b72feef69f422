# The experiment. Values follow ../shared/spec/plant.md (names in comments); SI units
# unless a key says otherwise (altitudes in km, speeds as Mach numbers at the edges).
seed: 0                        # the run Figs. 4-9 draw (the paper's single run)
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]   # each runs the whole chain in `all`; the development seeds: every setting below was chosen on these
held_out_seeds: [10, 11, 12, 13, 14, 15, 16, 17, 18, 19]   # flown like `seeds`, reported beside them; no setting may be chosen on these

channel:                       # spec section 1
  length: 3.0                  # L, m
  groups: 100                  # piecewise-constant beam-current values (3 cm each)
  sensors: 5                   # x = 0, 0.75, 1.5, 2.25, 3.0 m -> 4 sections of 25 groups
  area: 0.0625                 # A, m^2 (constant: 0.25 m x 0.25 m)
  beam_path: 0.25              # Z, m
  magnetic_field: 7.0          # B, T
  load_factor: 0.5             # k
  group_beam_area: 0.0075      # a_g = 0.03 m x 0.25 m, m^2 (I_b = j_b a_g)

gas:
  gamma: 1.4                   # calorically perfect air
  gas_constant: 287.05         # R, J/(kg K), only where a temperature is wanted

plasma:
  beam_energy: 20.0e+3          # eps_b, V (20 keV electrons)
  ion_pair_energy: 34.0        # Y, eV per ion pair in air
  recombination: 2.0e-13       # beta, m^3/s (nominal model)
  mobility_density: 1.0e+24     # muN, 1/(V m s)
  inlet_electron_density: 1.0e+12   # n_e at the inlet, 1/m^3

limits:
  choke_mach: 1.05             # M_choke: the pass ends if M falls to this
  current_min: 0.0             # j_b range, A/m^2
  current_max: 500.0

actual_plant:                  # spec section 2: the plant the on-line phase flies
  recombination_factor: 1.6    # beta_actual / beta_nominal
  # Further model errors (our addition, `model_errors` below); these values are none of them.
  sensor_noise: [0.0, 0.0, 0.0, 0.0]   # relative sd of the sensed rho, v, P, n_e (log-normal)
  recombination_drift: 0.0     # change of the factor over the first drift_passes passes (linear, then held)
  drift_passes: 750
  load_factor_spread: 0.0      # each leg flies k + spread x U(-1, 1), unsensed

cost:                          # Eq. 3 / Table I, spec section 3
  exit_mach_target: 1.5        # M_e
  p1: 20.0
  q1: 1.0e-5
  r1: 0.005
  r2: 25.0

envelope:                      # off-line training data and validation grid
  altitude_km: [27.0, 33.0]
  mach: [7.2, 8.8]

verification:                  # Eq. 20
  altitude_km: [27.0, 30.0, 33.0]
  mach: [7.2, 8.0, 8.8]
  report_point: {altitude_km: 30.0, mach: 8.0}

integrator:                    # our choice (spec: step from the local relaxation length)
  relaxation_fraction: 1.0     # h <= this x local n_e relaxation length v / (2 beta max(n_e, n_eq)) ...
  transient_fraction: 0.25     # ... or this x it while n_e is still relaxing after a current jump
  equilibrium_band: 0.02       # n_e counts as relaxed within this fraction of n_eq
  max_step: 0.01               # m, upper bound on the RK4 step
  choke_fraction: 0.05         # h <= this x (M^2 - M_choke^2) / |d(M^2)/dx| near choking
  choke_min_step: 1.0e-4       # m, smallest step on the way to choking
  choke_tolerance: 1.0e-9      # m, bisection on the step length that crosses M_choke

validation:                    # the plant validation stage
  currents: [0.0, 2.5, 11.0, 30.0, 70.0, 150.0, 500.0]   # uniform profiles, A/m^2
  random_profiles: 4           # random piecewise profiles per grid point, log-uniform 1-100 A/m^2
  grid_altitude_km: [27.0, 30.0, 33.0]
  grid_mach: [7.2, 8.0, 8.8]
  plot_current: 11.0           # A/m^2, the "sensible current" of the profile figure
  mach_tolerance: 1.0e-4       # spec: exit Mach within 1e-4 of the solve_ivp reference
  x_choke_tolerance: 1.0e-3    # m, spec section 3: the choke located to 1e-3 m

offline:                       # spec section 5: predictive control + DP on the nominal model
  states_per_sensor: 3000      # inlet samples over the envelope, propagated to each sensor
  perturbation: 0.3            # upstream alpha x exp(0.3 N(0,1)) so controllers see states off their path
  predictor_spread: 0.5        # first-round predictor data: baseline log alpha + 0.5 N(0,1)
  design_rounds: 2             # per controller: fit predictor, design; resample around the design, refit
  design_sweeps: 2             # backward sweeps i = 4..1; later sweeps fly the designed controllers
  fit_iterations: 400          # L-BFGS iterations of each regression (predictors, V*, Q)
  design_iterations: 150       # L-BFGS iterations of each controller design
  held_out: 0.2                # fraction of samples held out to report fit errors
  baseline_currents: [1.0, 150.0, 60]   # uniform-current scan (min, max, count; log-spaced), A/m^2
  baseline_grid: [13, 9]       # the scan's flight conditions: altitudes x Machs over the envelope (interpolated between)
  q_samples_per_sensor: 4000   # Eq. 7 samples for the Q-network initialisation

exploration: 0.2               # Eqs. 8-9: alpha x (1 + eps), eps uniform in [-0.2, 0.2]

online:                        # spec section 6
  leg_steps: 25                # legs of 25 time steps; Mach 7.2 -> 8.8, then 8.8 -> 7.2
  window: 30                   # semi-batch LM: one step per time step on the last 30 samples
  batch_iterations: 20         # LM iterations of the batch fit closing each evaluation period
  damping_floor: 1.0e-2        # LM damping floor (standardised units)
  verify_every: 30             # verification period on the 9 points of Eq. 20, time steps
  improvement:                 # steepest descent on Q (Eqs. 11-12), adaptive step
    initial_step: 0.05
    grow: 1.5
    shrink: 0.5
    candidates: 40
    rule: paper                # paper: Eqs. 11-12 as written; exploration_band: also keep every state's log alpha within the exploration's reach (our addition, see online/common.py); trust_region: that reach set per sensor by each step's trial on the plant (our addition, online/trust_region.py)
    trust_region:              # read only with rule: trust_region (online/trust_region.py); radii in exploration reaches, log(1 + exploration)
      trial_share: 0.2         # share of each evaluation period's passes that fly the step on trial (learning data too); chosen on the development seeds from 0.1/0.2/0.33 (docs/improvement-step.md)
      initial_radius: 1.0      # every sensor's first step: the exploration band
      grow: 2.0                # radius x grow after a confirmed step, up to max_radius
      shrink: 0.5              # radius x shrink after a step kept unconfirmed or rolled back
      max_radius: 4.0
      confirm: 0.5             # observed / predicted gain (the refitted Q network's over the chosen one's) confirming a step
      reject: 0.0              # below it the step is rolled back: the plant's evidence says it gained nothing
  cases:
    simultaneous:              # Case 1: 150 x 5 = 750 steps
      evaluation_steps: 150
      improvements: 5
      step_limit: 0.2          # RMS change of log alpha allowed per improvement
    sequential:                # Case 2: 150 x 2 per sensor = 1200 steps
      evaluation_steps: 150
      improvements_per_sensor: 2
      step_limit: 0.35
    bootstrapped:              # Case 3: 775 steps
      schedule: [[150, 150], [125, 100], [90, 60], [50, 50]]   # sensor 4, 3, 2, 1
      step_limit: 0.35
      frozen_window: 300       # samples of its own history a frozen downstream Q network is evaluated on (our choice; see online/bootstrapped.py)

sweep:                         # `snakemake sweep`: the three cases per seed x model error
  seeds: [0, 1, 2]             # each its own off-line design, Q init and on-line runs (at the experiment's factor: those of `all`)
  recombination_factors: [1.0, 1.6, 2.0, 2.5]   # actual_plant.recombination_factor; the experiment's own is always added

baselines:                     # `snakemake baselines` (our addition): simpler uses of Case 1's 750 passes, same flight, same verification
  passes: 750                  # passes through the actual plant (Case 1's budget)
  redesign:                    # model-based: refit the section predictors on the actual transitions, redo the DP design (baselines/redesign.py)
    periods: 5                 # a redesign after each 150 passes
    nominal_weight: 0.0        # share of the predictor fit's loss on nominal transitions (0: the nominal data enter as the warm start only; measured, see the module)
    nominal_samples: 1000      # nominal transitions per section, drawn only if nominal_weight > 0
    states: 500                # envelope inlets flown through the refitted predictors to design on
    fit_iterations: 60         # warm-started L-BFGS iterations of each predictor and V* refit
    design_iterations: 60      # L-BFGS iterations of each controller redesign (500/60/60 against 1000/100/100: 6 s a run, not 14-16; gap closed at 150/300/750 passes on seeds 0-1 within 0.04)
    trust_radius: 0.2          # log alpha kept within this of the controller in force (per basis weight)
  spsa:                        # model-free: SPSA on the controllers' 420 weights, quartets of passes (baselines/spsa.py)
    a: 0.03                    # gain a_k = a / (k + 1 + stability)^alpha (seed 0: 0.01 -> 76%, 0.03 -> 87%, 0.06 -> 84%, 0.12 -> 73% of the gap)
    c: 0.02                    # perturbation c_k = c / (k + 1)^gamma, per weight (0.02: RMS log alpha change ~0.07)
    alpha: 0.602               # Spall's (1998) exponents
    gamma: 0.101
    stability: 18              # A, 10% of the ~180 gradient estimates (Spall)
    step_bound: null           # null: Spall's update as written (the shipped rows); b: every update moves each weight by at most b c_k, the fix of the load disturbance's failure (b = 1: docs/model-errors.md)

model_errors:                  # `snakemake model_errors` (our addition): every method on each family, the experiment's actual_plant with these values replaced
  reference: {}                # recombination x1.6 alone: the runs of `all` and `baselines`, reused
  sensor_noise:                # what real probes read: wall pressure transducers and velocity (Pitot/time of flight) ~1%, density
    sensor_noise: [0.02, 0.01, 0.01, 0.2]   # inferred from P and T ~2%, n_e from microwave interferometry or probes ~20%
  recombination_drift:         # electrode ablation and seed/contaminant build-up raise the effective recombination and
    recombination_drift: 0.4   # attachment as the flight goes on: x1.6 at the first pass to x2.0 at the 750th (then held);
    drift_passes: 750          # the optimum and the gap are against the plant at the end (x2.0, the sweep's optimum)
  load_disturbance:            # the vehicle's electrical demand switches between legs as its systems cycle: k = 0.5 +- 0.1
    load_factor_spread: 0.1    # per leg, not in w, so the same (w, alpha) gives other outcomes; verified at k = 0.5

sac:                           # `snakemake model_errors` (our addition): SAC from scratch (Stable-Baselines3 defaults, the optional extra
  seeds: [0, 1, 2, 3, 4]       # [sac], baselines/sac.py) on the reference family, read at 750 passes and at its end
  passes: 1050                 # about the largest budget whose five seeds fit in 15 min on 2 cores (docs/model-errors.md)
  evaluate_every: 150          # passes between checks of its policy on the 9 points

warm_rl:                       # `snakemake model_errors` (our addition): SAC and TD3 started from the seed's off-line design (baselines/warm_rl.py,
  agents: [sac, td3]           # the optional extra [sac]) on the reference family, at Case 1's budget (docs/model-errors.md)
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]   # the development seeds
  passes: 750
  evaluate_every: 150
  families:                    # on each other family of model_errors (gym_env.py flies its draws)
    agents: [sac]
    seeds: [0, 1, 2, 3, 4]

spsa_diagnosis:                # `snakemake model_errors` (our addition): SPSA on a family flown again pass by pass, recorded, and with a bounded update (plots/spsa_diagnosis.py)
  family: load_disturbance     # where SPSA failed (docs/model-errors.md)
  step_bound: 1.0              # the bounded variant: every update moves each weight by at most this x c_k (chosen on the development seeds from 0.5/1/2/3)

new_step:                      # `snakemake baselines` (our addition): Cases 1-3 flown with the new improvement step, rows of their own (docs/improvement-step.md): the experiment's `online` with these values replaced
  improvement: {rule: exploration_band}   # the step alone: each case keeps the paper's schedule
  # Halving the evaluation periods of Cases 2 and 3 at the same passes doubles their improvements (the band keeps each one within the
  # exploration's reach): on the development seeds 92.3%/89.6% (Case 2) and 90.8%/85.6% (Case 3) of the gap, mean/worst (held-out
  # 92.2%/88.5% and 89.9%/83.3%), but 6-12% of their improvements then raise the 9-point cost (Case 1 halved: 94.3%/88.1%, worse;
  # docs/improvement-step.md). To fly that variant, add:
  # cases: {sequential: {evaluation_steps: 75, improvements_per_sensor: 4},
  #         bootstrapped: {schedule: [[75, 75, 75, 75], [63, 62, 50, 50], [45, 45, 30, 30], [25, 25, 25, 25]]}}

adaptive_step:                 # `snakemake baselines` and `model_errors` (our addition): Cases 1-3 flown with the trust region, rows of their own beside the band's (docs/improvement-step.md): the experiment's `online` with these values replaced
  improvement: {rule: trust_region}   # its settings: online.improvement.trust_region; each case keeps the paper's schedule
