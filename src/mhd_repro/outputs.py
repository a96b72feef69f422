"""A stage's output files, named by whoever runs it.

Each stage knows its outputs by name (``metrics``, ``verification``, ...) with a default
file name under ``--out-dir``, for a run by hand. The workflow's rules pass every output
explicitly, ``--output metrics=results/online/simultaneous/metrics.json``, so the file
names are the rule's (``workflow/rules/common.smk``: ``output_options``), not a convention
the stage and the rule must both keep.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser, outputs: dict[str, str],
                  out_dir: str | Path | None) -> None:
    """``--out-dir DIR`` (default ``out_dir``) and ``--output NAME=PATH`` (repeatable)
    for a stage whose outputs are ``outputs`` (name -> file name under DIR)."""
    parser.add_argument("--out-dir", type=Path, default=None if out_dir is None else Path(out_dir),
                        metavar="DIR", help="directory of the outputs not given by --output "
                        f"({', '.join(outputs.values())})")
    parser.add_argument("--output", action="append", default=[], metavar="NAME=PATH",
                        dest="outputs", help=f"write output NAME ({', '.join(outputs)}) to "
                        "PATH instead of DIR/<its file name> (repeatable)")


def paths(args: argparse.Namespace, outputs: dict[str, str],
          out_dir: Path | None = None) -> dict[str, Path]:
    """name -> the path of every output: ``--output`` where given, else ``--out-dir`` (or
    ``out_dir``, a default that depends on other arguments) / its file name. Parent
    directories are created."""
    given: dict[str, Path] = {}
    for item in args.outputs:
        name, sep, path = item.partition("=")
        if not sep or not path:
            raise ValueError(f"--output {item}: expected NAME=PATH")
        if name not in outputs:
            raise ValueError(f"--output {item}: no output '{name}' (the outputs are "
                             f"{', '.join(outputs)})")
        given[name] = Path(path)
    base = args.out_dir if args.out_dir is not None else out_dir
    missing = [name for name in outputs if name not in given]
    if missing and base is None:
        raise ValueError(f"no --out-dir for the outputs {', '.join(missing)}")
    result = {name: given.get(name) or Path(base) / outputs[name] for name in outputs}
    for path in result.values():
        path.parent.mkdir(parents=True, exist_ok=True)
    return result
