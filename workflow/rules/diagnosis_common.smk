# Helpers of the diagnosis rules (workflow/rules/diagnosis.smk): where each run writes.

DIAGNOSIS_DIR = "results/diagnosis"


def diagnosis_file(seed, case):
    """The improvements.csv of the diagnosis of one case on one seed."""
    return f"{DIAGNOSIS_DIR}/seed{seed}/{case}/improvements.csv"
