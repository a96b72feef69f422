# Helpers of the model-error rules (workflow/rules/model_errors.smk): the families, the
# methods, where each run writes and what it reads.

MODEL_ERRORS_DIR = "results/model_errors"
# The config's `model_errors`: family name -> the actual_plant values it replaces. The
# reference (recombination x factor alone) is the experiment itself.
FAMILIES = config.get("model_errors", {"reference": {}})
REFERENCE_FAMILY = "reference"
NEW_FAMILIES = [f for f in FAMILIES if f != REFERENCE_FAMILY]
MODEL_ERROR_METHODS = list(CASE_KEYS) + NEW_STEP_METHODS + BASELINE_METHODS
# SAC from scratch (baselines/sac.py, the optional extra [sac]) on the reference family.
SAC = config.get("sac", {"seeds": [], "passes": 750, "evaluate_every": 150})
SAC_SEEDS = sorted(int(s) for s in SAC["seeds"])
# SAC and TD3 from the off-line design (baselines/warm_rl.py) on the reference family.
WARM_RL = config.get("warm_rl", {"agents": [], "seeds": [], "passes": 750,
                                 "evaluate_every": 150})
WARM_RL_SEEDS = sorted(int(s) for s in WARM_RL["seeds"])
WARM_RL_METHODS = [f"warm_{agent}" for agent in WARM_RL["agents"]]
WARM_RL_FAMILIES = WARM_RL.get("families", {"agents": [], "seeds": []})
WARM_RL_FAMILY_METHODS = [f"warm_{agent}" for agent in WARM_RL_FAMILIES["agents"]]
DEEP_RL_METHODS = ["sac", *WARM_RL_METHODS]
"""The deep-RL rows: flown on the reference family alone, in its own directory."""
MODEL_ERROR_RUNS = ([(s, family, m) for family in FAMILIES for s in SEEDS
                     for m in MODEL_ERROR_METHODS]
                    + [(s, REFERENCE_FAMILY, "sac") for s in SAC_SEEDS]
                    + [(s, REFERENCE_FAMILY, m) for m in WARM_RL_METHODS
                       for s in WARM_RL_SEEDS]
                    + [(int(s), family, m) for family in NEW_FAMILIES
                       for m in WARM_RL_FAMILY_METHODS for s in WARM_RL_FAMILIES["seeds"]])
"""Every run of the map: (seed, family, method); the reference's are the runs of `all`
and `baselines`, SAC's and the warm-started agents'."""


def family_items(family, method):
    """The override items of a family's run of ``method``: the method's (the new step's,
    baselines_common.smk) then the family's `actual_plant` values
    (config.section_overrides)."""
    return method_items(method) + section_overrides("actual_plant", FAMILIES[family])


def family_end_factor(family):
    """The recombination factor the family's verification flies: at the drift's end
    (``ActualPlant.end_factor`` of the family's checked config, below)."""
    return FAMILY_CONFIGS[family].actual_plant.end_factor


def family_optimum(family):
    """The optimum a family's gap is measured against: the plant its verification flies
    (the sweep's optimum at a drift's end factor, the main one otherwise)."""
    return sweep_optimum(family_end_factor(family))


def family_optimum_currents(family):
    return sweep_optimum_currents(family_end_factor(family))


def model_error_run_dir(seed, family, method):
    if family == REFERENCE_FAMILY and method in DEEP_RL_METHODS:
        return f"{MODEL_ERRORS_DIR}/{REFERENCE_FAMILY}/seed{seed}/{method}"
    if family == REFERENCE_FAMILY:
        return baseline_run_dir(seed, method)
    return f"{MODEL_ERRORS_DIR}/{family}/seed{seed}/{method}"


def model_error_run_arguments():
    """`--run SEED FAMILY METHOD DIR` for every run of the map."""
    return " ".join(f"--run {s} {f} {m} {model_error_run_dir(s, f, m)}"
                    for s, f, m in MODEL_ERROR_RUNS)


# Each family's instance config is checked once, here: a bad value stops the workflow
# before any job runs, with the family and the key named. The typed configs are kept.
FAMILY_CONFIGS = {}
for _family in FAMILIES:
    try:
        FAMILY_CONFIGS[_family] = from_mapping(
            instance_config(MAIN_SEED, extra=family_items(_family, CASE_KEYS[0])))
    except ValueError as err:
        raise ValueError(f"model_errors.{_family}: {err}") from None
