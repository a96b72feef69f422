$schema: "https://json-schema.org/draft/2020-12/schema"
description: The mhd-repro experiment config (config/config.yaml); spec names and SI units. Every object refuses keys it does not list (additionalProperties false), so a misspelt key is an error, not a silent default.
type: object
additionalProperties: false
definitions:
  positive: {type: number, exclusiveMinimum: 0}
  nonnegative: {type: number, minimum: 0}
  range: {type: array, items: {type: number}, minItems: 2, maxItems: 2}
required: [seed, channel, gas, plasma, limits, actual_plant, cost, envelope, verification, integrator, validation, offline, exploration, online]
properties:
  seed: {type: integer, minimum: 0}
  seeds: {type: array, items: {type: integer, minimum: 0}, minItems: 1, uniqueItems: true}
  held_out_seeds: {type: array, items: {type: integer, minimum: 0}, uniqueItems: true}
  channel:
    type: object
    additionalProperties: false
    required: [length, groups, sensors, area, beam_path, magnetic_field, load_factor, group_beam_area]
    properties:
      length: {$ref: "#/definitions/positive"}
      groups: {type: integer, minimum: 1}
      sensors: {type: integer, minimum: 2}
      area: {$ref: "#/definitions/positive"}
      beam_path: {$ref: "#/definitions/positive"}
      magnetic_field: {$ref: "#/definitions/nonnegative"}
      load_factor: {type: number, minimum: 0, maximum: 1}
      group_beam_area: {$ref: "#/definitions/positive"}
  gas:
    type: object
    additionalProperties: false
    required: [gamma, gas_constant]
    properties:
      gamma: {type: number, exclusiveMinimum: 1}
      gas_constant: {$ref: "#/definitions/positive"}
  plasma:
    type: object
    additionalProperties: false
    required: [beam_energy, ion_pair_energy, recombination, mobility_density, inlet_electron_density]
    properties:
      beam_energy: {$ref: "#/definitions/positive"}
      ion_pair_energy: {$ref: "#/definitions/positive"}
      recombination: {$ref: "#/definitions/positive"}
      mobility_density: {$ref: "#/definitions/positive"}
      inlet_electron_density: {$ref: "#/definitions/positive"}
  limits:
    type: object
    additionalProperties: false
    required: [choke_mach, current_min, current_max]
    properties:
      choke_mach: {type: number, exclusiveMinimum: 1}
      current_min: {$ref: "#/definitions/nonnegative"}
      current_max: {$ref: "#/definitions/positive"}
  actual_plant:
    type: object
    additionalProperties: false
    required: [recombination_factor]
    properties:
      recombination_factor: {$ref: "#/definitions/positive"}
      # The model-error families (`model_errors`, physics/model_error.py); 0 is none.
      sensor_noise: {type: array, items: {type: number, minimum: 0, maximum: 1}, minItems: 4, maxItems: 4}
      recombination_drift: {type: number}      # end factor checked positive by the package
      drift_passes: {type: integer, minimum: 1}
      load_factor_spread: {type: number, minimum: 0}   # k +- spread checked inside (0, 1)
  cost:
    type: object
    additionalProperties: false
    required: [exit_mach_target, p1, q1, r1, r2]
    properties:
      exit_mach_target: {type: number, exclusiveMinimum: 1}
      p1: {$ref: "#/definitions/nonnegative"}
      q1: {$ref: "#/definitions/nonnegative"}
      r1: {$ref: "#/definitions/nonnegative"}
      r2: {$ref: "#/definitions/nonnegative"}
  envelope:
    type: object
    additionalProperties: false
    required: [altitude_km, mach]
    properties:
      altitude_km: {$ref: "#/definitions/range"}
      mach: {$ref: "#/definitions/range"}
  verification:
    type: object
    additionalProperties: false
    required: [altitude_km, mach, report_point]
    properties:
      altitude_km: {type: array, items: {type: number}, minItems: 1}
      mach: {type: array, items: {type: number, exclusiveMinimum: 1}, minItems: 1}
      report_point:
        type: object
        additionalProperties: false
        required: [altitude_km, mach]
        properties:
          altitude_km: {type: number}
          mach: {type: number, exclusiveMinimum: 1}
  integrator:
    type: object
    additionalProperties: false
    required: [relaxation_fraction, transient_fraction, equilibrium_band, max_step, choke_fraction, choke_min_step, choke_tolerance]
    properties:
      relaxation_fraction: {type: number, exclusiveMinimum: 0, maximum: 2.5}
      transient_fraction: {type: number, exclusiveMinimum: 0, maximum: 2.5}
      equilibrium_band: {type: number, exclusiveMinimum: 0, maximum: 1}
      max_step: {$ref: "#/definitions/positive"}
      choke_fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
      choke_min_step: {$ref: "#/definitions/positive"}
      choke_tolerance: {$ref: "#/definitions/positive"}
  validation:
    type: object
    additionalProperties: false
    required: [currents, random_profiles, grid_altitude_km, grid_mach, plot_current, mach_tolerance, x_choke_tolerance]
    properties:
      currents: {type: array, items: {$ref: "#/definitions/nonnegative"}, minItems: 1}
      random_profiles: {type: integer, minimum: 0}
      grid_altitude_km: {type: array, items: {type: number}, minItems: 1}
      grid_mach: {type: array, items: {type: number, exclusiveMinimum: 1}, minItems: 1}
      plot_current: {$ref: "#/definitions/nonnegative"}
      mach_tolerance: {$ref: "#/definitions/positive"}
      x_choke_tolerance: {$ref: "#/definitions/positive"}
  offline:
    type: object
    additionalProperties: false
    required: [states_per_sensor, perturbation, predictor_spread, design_rounds, design_sweeps, fit_iterations, design_iterations, held_out, baseline_currents, baseline_grid, q_samples_per_sensor]
    properties:
      states_per_sensor: {type: integer, minimum: 10}
      perturbation: {$ref: "#/definitions/nonnegative"}
      predictor_spread: {$ref: "#/definitions/positive"}
      design_rounds: {type: integer, minimum: 1}
      design_sweeps: {type: integer, minimum: 1}
      fit_iterations: {type: integer, minimum: 1}
      design_iterations: {type: integer, minimum: 1}
      held_out: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      baseline_currents:
        type: array
        prefixItems: [{$ref: "#/definitions/positive"}, {$ref: "#/definitions/positive"}, {type: integer, minimum: 2}]
        minItems: 3
        maxItems: 3
      baseline_grid:
        type: array
        items: {type: integer, minimum: 2}
        minItems: 2
        maxItems: 2
      q_samples_per_sensor: {type: integer, minimum: 10}
  exploration: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
  online:
    type: object
    additionalProperties: false
    required: [leg_steps, window, batch_iterations, damping_floor, verify_every, improvement, cases]
    properties:
      leg_steps: {type: integer, minimum: 1}
      window: {type: integer, minimum: 1}
      batch_iterations: {type: integer, minimum: 0}
      damping_floor: {$ref: "#/definitions/positive"}
      verify_every: {type: integer, minimum: 1}
      improvement:
        type: object
        additionalProperties: false
        required: [initial_step, grow, shrink, candidates]
        properties:
          initial_step: {$ref: "#/definitions/positive"}
          grow: {type: number, minimum: 1}
          shrink: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
          candidates: {type: integer, minimum: 0}
          rule: {enum: [paper, exploration_band, trust_region]}
          trust_region:
            type: object
            additionalProperties: false
            properties:
              trial_share: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
              initial_radius: {$ref: "#/definitions/positive"}
              grow: {type: number, minimum: 1}
              shrink: {type: number, exclusiveMinimum: 0, maximum: 1}
              max_radius: {$ref: "#/definitions/positive"}
              confirm: {type: number}
              reject: {type: number}
      cases:
        type: object
        additionalProperties: false
        required: [simultaneous, sequential, bootstrapped]
        properties:
          simultaneous:
            type: object
            additionalProperties: false
            required: [evaluation_steps, improvements, step_limit]
            properties:
              evaluation_steps: {type: integer, minimum: 1}
              improvements: {type: integer, minimum: 1}
              step_limit: {$ref: "#/definitions/positive"}
          sequential:
            type: object
            additionalProperties: false
            required: [evaluation_steps, improvements_per_sensor, step_limit]
            properties:
              evaluation_steps: {type: integer, minimum: 1}
              improvements_per_sensor: {type: integer, minimum: 1}
              step_limit: {$ref: "#/definitions/positive"}
          bootstrapped:
            type: object
            additionalProperties: false
            required: [schedule, step_limit, frozen_window]
            properties:
              schedule:
                type: array
                items: {type: array, items: {type: integer, minimum: 1}, minItems: 1}
              step_limit: {$ref: "#/definitions/positive"}
              frozen_window: {type: integer, minimum: 1}
  sweep:
    type: object
    required: [seeds, recombination_factors]
    additionalProperties: false
    properties:
      seeds: {type: array, items: {type: integer, minimum: 0}, minItems: 1, uniqueItems: true}
      recombination_factors: {type: array, items: {$ref: "#/definitions/positive"}, minItems: 1, uniqueItems: true}
  baselines:
    type: object
    required: [passes, redesign, spsa]
    additionalProperties: false
    properties:
      passes: {type: integer, minimum: 1}
      redesign:
        type: object
        additionalProperties: false
        required: [periods, nominal_weight, nominal_samples, states, fit_iterations, design_iterations, trust_radius]
        properties:
          periods: {type: integer, minimum: 1}
          nominal_weight: {type: number, minimum: 0, exclusiveMaximum: 1}
          nominal_samples: {type: integer, minimum: 1}
          states: {type: integer, minimum: 1}
          fit_iterations: {type: integer, minimum: 1}
          design_iterations: {type: integer, minimum: 1}
          trust_radius: {$ref: "#/definitions/positive"}
      spsa:
        type: object
        additionalProperties: false
        required: [a, c, alpha, gamma, stability]
        properties:
          a: {$ref: "#/definitions/positive"}
          c: {$ref: "#/definitions/positive"}
          alpha: {$ref: "#/definitions/positive"}
          gamma: {$ref: "#/definitions/nonnegative"}
          stability: {$ref: "#/definitions/nonnegative"}
          step_bound: {oneOf: [{type: "null"}, {$ref: "#/definitions/positive"}]}
  model_errors:
    # `snakemake model_errors`: each family is the experiment with these actual_plant keys
    # replaced (the workflow applies them and checks the result). A family's name is its
    # kind: one of these, each with its own keys.
    type: object
    additionalProperties: false
    properties:
      reference: {type: object, additionalProperties: false, properties: {}}
      sensor_noise:
        type: object
        additionalProperties: false
        required: [sensor_noise]
        properties:
          sensor_noise: {$ref: "#/properties/actual_plant/properties/sensor_noise"}
      recombination_drift:
        type: object
        additionalProperties: false
        required: [recombination_drift]
        properties:
          recombination_drift: {type: number}
          drift_passes: {type: integer, minimum: 1}
      load_disturbance:
        type: object
        additionalProperties: false
        required: [load_factor_spread]
        properties:
          load_factor_spread: {$ref: "#/definitions/nonnegative"}
  sac:
    # `snakemake model_errors`: SAC from scratch on the reference family (baselines/sac.py).
    type: object
    additionalProperties: false
    required: [seeds, passes, evaluate_every]
    properties:
      seeds: {type: array, items: {type: integer, minimum: 0}, uniqueItems: true}
      passes: {type: integer, minimum: 1}
      evaluate_every: {type: integer, minimum: 1}
  warm_rl:
    # `snakemake model_errors`: SAC and TD3 from the off-line design (baselines/warm_rl.py).
    type: object
    additionalProperties: false
    required: [agents, seeds, passes, evaluate_every]
    properties:
      agents: {type: array, items: {enum: [sac, td3]}, uniqueItems: true}
      seeds: {type: array, items: {type: integer, minimum: 0}, uniqueItems: true}
      passes: {type: integer, minimum: 1}
      evaluate_every: {type: integer, minimum: 1}
      families:
        type: object
        additionalProperties: false
        required: [agents, seeds]
        properties:
          agents: {type: array, items: {enum: [sac, td3]}, uniqueItems: true}
          seeds: {type: array, items: {type: integer, minimum: 0}, uniqueItems: true}
  spsa_diagnosis:
    # `snakemake model_errors`: SPSA's diagnosis on one family (plots/spsa_diagnosis.py).
    type: object
    additionalProperties: false
    required: [family, step_bound]
    properties:
      family: {type: string}
      step_bound: {$ref: "#/definitions/positive"}
  new_step:
    # Keys of the `online` section, replaced in the new-step runs (`snakemake baselines`);
    # the workflow applies them to the experiment's config and checks the result.
    type: object
    required: [improvement]
    additionalProperties: false
    properties:
      improvement:
        type: object
        required: [rule]
        properties:
          rule: {enum: [exploration_band]}
      cases: {type: object}
  adaptive_step:
    # Keys of the `online` section, replaced in the trust-region runs (`snakemake baselines`);
    # the workflow applies them to the experiment's config and checks the result.
    type: object
    required: [improvement]
    additionalProperties: false
    properties:
      improvement:
        type: object
        required: [rule]
        properties:
          rule: {enum: [trust_region]}
      cases: {type: object}
