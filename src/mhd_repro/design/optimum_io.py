"""The saved true optimum (``optimum.json``, ``optimum_currents.csv``) as the later stages
read it, apart from the optimiser (``optimum.py``, which imports scipy and pandas) so that
the on-line and baseline stages start without them."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CURRENT_COLUMNS = ("plant", "altitude_km", "mach", "group", "current")
"""The columns of ``optimum_currents.csv``."""


@dataclass(frozen=True)
class Optimum:
    """The saved reference, as later stages read it."""

    metrics: dict
    """optimum.json."""
    currents: dict
    """optimum_currents.csv by column (:data:`CURRENT_COLUMNS`): plant, altitude_km, mach,
    group, current (A/m^2); any mapping of columns to sequences (a DataFrame too)."""

    def profile(self, kind: str, altitude_km: float, mach: float) -> np.ndarray:
        """(groups,) optimal j_b, A/m^2, of one plant at one verification point."""
        t = self.currents
        rows = np.flatnonzero((np.asarray(t["plant"]) == kind)
                              & np.isclose(np.asarray(t["altitude_km"], float), altitude_km)
                              & np.isclose(np.asarray(t["mach"], float), mach))
        if len(rows) == 0:
            raise KeyError(f"no optimum for {kind} at {altitude_km} km, M {mach}")
        order = np.argsort(np.asarray(t["group"])[rows], kind="stable")
        return np.asarray(t["current"], float)[rows[order]]

    def point(self, kind: str, altitude_km: float, mach: float) -> dict:
        """The metrics entry of one plant at one verification point."""
        for e in self.metrics["plants"][kind]["points"]:
            if np.isclose(e["altitude_km"], altitude_km) and np.isclose(e["mach"], mach):
                return e
        raise KeyError(f"no optimum for {kind} at {altitude_km} km, M {mach}")


def read_currents(path: Path) -> dict:
    """``optimum_currents.csv`` by column (floats parsed exactly: Python's ``float``)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != CURRENT_COLUMNS:
            raise ValueError(f"{path}: columns {reader.fieldnames}, expected {CURRENT_COLUMNS}")
        rows = list(reader)
    return {"plant": np.array([r["plant"] for r in rows]),
            "altitude_km": np.array([float(r["altitude_km"]) for r in rows]),
            "mach": np.array([float(r["mach"]) for r in rows]),
            "group": np.array([int(r["group"]) for r in rows]),
            "current": np.array([float(r["current"]) for r in rows])}


def load_optimum(out_dir: str | Path) -> Optimum:
    """Read ``optimum.json`` and ``optimum_currents.csv`` written by ``optimum.run``."""
    out_dir = Path(out_dir)
    return Optimum(json.loads((out_dir / "optimum.json").read_text()),
                   read_currents(out_dir / "optimum_currents.csv"))
