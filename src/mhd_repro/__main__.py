"""``python -m mhd_repro``: the same command line as ``mhd-repro``."""

from .cli import main

raise SystemExit(main())
