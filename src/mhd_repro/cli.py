"""The ``mhd-repro`` command line: one sub-command per stage, dispatched lazily.

Each stage module defines ``add_arguments(parser)`` and ``run(args) -> int``. Only the
module of the chosen sub-command is imported, so ``mhd-repro simulate`` never pays for
torch, and ``mhd-repro --help`` lists every stage even while one is still being written.
Expected failures (bad input, bad config, missing files) end as one line
``mhd-repro: error: <message>`` on stderr with exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from types import ModuleType

from . import numerics
from .config import ConfigError

PROG = "mhd-repro"

COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("mhd_repro.physics.simulate",
                 "one pass through the channel at a flight condition"),
    "validate": ("mhd_repro.physics.validation",
                 "plant validation: the batched plant against the solve_ivp reference"),
    "bench": ("mhd_repro.bench", "time the plant; the on-line learner, the Q initialisation and the design against torch"),
    "optimum": ("mhd_repro.design.optimum", "direct optimum of the 100 beam currents"),
    "offline": ("mhd_repro.design.offline", "off-line DP design on the nominal model (Ref. 10)"),
    "qinit": ("mhd_repro.design.qinit", "Q-network initialisation from the design (Eq. 7)"),
    "online": ("mhd_repro.online.stage", "on-line Q-learning on the actual plant (Cases 1-3)"),
    "diagnose": ("mhd_repro.online.diagnosis",
                 "one case flown as its stage flies it, recording what each improvement does"),
    "diagnosis-table": ("mhd_repro.analysis.diagnosis",
                        "where the improvements go wrong: the diagnosis runs grouped"),
    "plot-diagnosis": ("mhd_repro.plots.diagnosis",
                       "what each improvement does at the 9 points, against its Q network"),
    "baseline": ("mhd_repro.baselines.stage",
                 "a baseline (model-based redesign or SPSA) over Case 1's 750 passes"),
    "sac": ("mhd_repro.baselines.sac",
            "SAC (Stable-Baselines3, optional) from scratch on the channel environment"),
    "warm-rl": ("mhd_repro.baselines.warm_rl",
                "SAC or TD3 (Stable-Baselines3) warm-started from the off-line design"),
    "baseline-table": ("mhd_repro.analysis.baselines",
                       "the baselines against Cases 1-3 at equal passes, over seeds"),
    "plot-baselines": ("mhd_repro.plots.baselines",
                       "9-point cost against passes: Cases 1-3 and the baselines"),
    "spsa-diagnosis": ("mhd_repro.plots.spsa_diagnosis",
                       "SPSA flown again pass by pass, recorded, bounded, with its figure"),
    "improvement-step-table": ("mhd_repro.analysis.improvement_step",
                               "the paper's improvement step against the exploration band"),
    "plot-improvement-step": ("mhd_repro.plots.improvement_step",
                              "9-point cost against passes: each case with either step"),
    "model-error-table": ("mhd_repro.analysis.model_errors",
                          "every method on each model-error family, over seeds"),
    "plot-model-errors": ("mhd_repro.plots.model_errors",
                          "the model-error map and each family's learning curves"),
    "sweep-tables": ("mhd_repro.analysis.sweeps", "tables of a seed x model-error sweep"),
    "seed-statistics": ("mhd_repro.analysis.seeds",
                        "the results table and the paper check over the seeds, per seed set"),
    "claims": ("mhd_repro.analysis.claims",
               "the paper's qualitative claims (Sec. VI), measured over seeds, per seed set"),
    "plot-learning": ("mhd_repro.plots.learning",
                      "learning curves of the three cases over the config's seeds"),
    "plot-sweeps": ("mhd_repro.plots.sweeps", "figures of a seed x model-error sweep"),
    "plot-online": ("mhd_repro.plots.online", "Figs. 4-9 of one on-line case, from its results"),
    "plot-plant": ("mhd_repro.plots.plant", "the plant validation figure, from saved results"),
    "plot-offline": ("mhd_repro.plots.offline", "the off-line design figure, from saved results"),
    "tables": ("mhd_repro.analysis.tables", "Table I and the results table (CSV and Markdown)"),
}
"""Sub-command -> (module, one-line help)."""

EXPECTED_ERRORS = (ValueError, ConfigError, FileNotFoundError, OSError,
                   numerics.NonPortableError)


class UsageError(Exception):
    """A command-line problem, reported as one line."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line instead of usage + message."""

    def error(self, message: str):
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _stage(command: str) -> ModuleType:
    module = COMMANDS[command][0]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as err:
        if err.name != module:      # the stage exists but one of its imports is missing
            raise
        raise UsageError(f"sub-command '{command}' is not available yet "
                         f"(module {module} does not exist)") from None


def build_parser(command: str | None = None) -> ArgumentParser:
    """The parser; only ``command``'s module is imported to add its own arguments."""
    parser = ArgumentParser(prog=PROG, description="Reproduction of policy-iteration Q-learning "
                            "of the e-beam ionization profile of an MHD generator.")
    from . import __version__
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, help_text) in COMMANDS.items():
        # 'resolve' lets a stage redefine --config with its own help text.
        p = sub.add_parser(name, help=help_text, description=help_text,
                           conflict_handler="resolve")
        p.add_argument("--config", type=Path, default=None, metavar="PATH",
                       help="experiment config (default: config/config.yaml of the repo)")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       dest="overrides",
                       help="replace one config value, e.g. --set seed=3 --set "
                            "actual_plant.recombination_factor=2.0 (repeatable)")
        if name == command:
            _stage(name).add_arguments(p)
    return parser


def _warn_if_not_editable() -> None:
    # The workflow tracks src/ as code inputs; a non-editable install would run a stale copy.
    import mhd_repro
    if Path(mhd_repro.__file__).resolve().parent.parent.name != "src":
        print(f"{PROG}: warning: mhd_repro is imported from {Path(mhd_repro.__file__).parent}, "
              "not from a src/ checkout; install with 'pip install -e .'", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    try:
        parser = build_parser(command if command in COMMANDS else None)
        args = parser.parse_args(argv)
        _warn_if_not_editable()
        stage = _stage(args.command)
        numerics.require()      # the libraries the stage loaded run the portable paths
        return int(stage.run(args) or 0)
    except UsageError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except EXPECTED_ERRORS as err:
        message = " ".join(str(err).split()) or type(err).__name__
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return 2
