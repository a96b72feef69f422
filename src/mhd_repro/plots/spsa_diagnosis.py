"""Why SPSA fails on the load disturbance, pass by pass: ``figures/spsa_load_diagnosis.png``,
and the command that flies the runs it draws (``mhd-repro spsa-diagnosis``).

The command flies each ``--run`` (seed, off-line design, the committed SPSA run's
metrics.json) again as the baselines' stage flies it, recorded
(``baselines/spsa_diagnosis.py``; its tables: ``analysis/spsa_diagnosis.py``), refuses a
run whose metrics are not the committed ones byte for byte, and with ``--step-bound B`` flies it a second time with SPSA's update
bounded to B c_k per weight (``spsa.search``'s ``step_bound``). The family is the config
with the command's ``--set`` items (``--set actual_plant.load_factor_spread=0.1`` for the
load disturbance).

Outputs, under ``--out-dir``: per run ``seed<s>/spsa/`` and ``seed<s>/spsa_bounded/``
(``iterations.csv``, ``passes.csv``, ``metrics.json``); ``gaps.csv`` (the gap closed
after 750 passes per seed and variant), ``gap_summary.csv`` (mean, sd, worst per variant
and seed set) and ``by_load.csv`` (the unbounded runs' iterations by the leg's distance
from the nominal load); and, with ``--figure``, the figure of the ``--show`` seeds (the
development seeds that closed the least, the second least and the most of the gap by
default), one column each, rows:

(a) the load factor of each pass's leg, the nominal k dashed, choked passes marked;
(b) the size of each iteration's pair difference J(+) - J(-) at the leg's load, of the
    same passes and weights replayed at the nominal load, and of the weights in force alone
    (the Mach ramp's leak);
(c) the gradient estimate's norm |g|; (d) the RMS move of the 420 weights per update,
    Spall's and the bounded one's, with c_k; (e) the gap closed after each update (9-point
    check), unbounded and bounded, and with ``--reference`` the seed's committed SPSA run
    on the reference family (the same draws at the nominal load; every 30 passes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..analysis import seed_sets  # noqa: E402
from ..analysis import spsa_diagnosis as tables_of  # noqa: E402
from ..config import PLANT_SECTIONS, load_config  # noqa: E402
from .style import figure_style, save  # noqa: E402

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "exploration", "offline", "online",
                   "verification", "baselines")
"""The config sections this command reads (the SPSA stage's); its rule tracks these."""
UNBOUNDED, BOUNDED = "spsa", "spsa_bounded"
"""The two variants' names (directories and the gaps' ``variant``)."""
COLOURS = {UNBOUNDED: "tab:red", BOUNDED: "tab:blue", "nominal": "0.45", "drift": "0.15"}
GAP_FLOOR = -1.5
"""Lowest gap closed panel (e) draws (a lower one at the floor, its value in the title)."""


def _panel_label(ax, text: str) -> None:
    ax.set_title(text, fontsize=9, loc="left")


def diagnosis_figure(shown: list[dict], nominal: float) -> plt.Figure:
    """The figure of the module docstring; ``shown``: per column a dict with ``seed``,
    ``set``, ``passes`` (the unbounded run's :func:`~mhd_repro.baselines.spsa_diagnosis.pass_rows` frame) and
    ``iterations`` {variant: frame}; ``nominal``: the verification's load factor."""
    with figure_style():
        fig, axes = plt.subplots(5, len(shown), figsize=(6.2 * len(shown), 15), dpi=150,
                                 sharex=True, squeeze=False, constrained_layout=True)
        for col, run in enumerate(shown):
            ax = axes[:, col]
            passes, tables = run["passes"], run["iterations"]
            plain, bounded = tables[UNBOUNDED], tables.get(BOUNDED)
            gaps = {v: t.gap_closed_after.iloc[-1] for v, t in tables.items()}
            head = f"seed {run['seed']} ({run['set']}): gap closed {gaps[UNBOUNDED]:.0%}"
            if bounded is not None:
                head += f", bounded {gaps[BOUNDED]:.0%}"
            ax[0].step(passes.step, passes.load_factor, where="post", color="k", lw=1.2,
                       label="load factor of the leg")
            ax[0].axhline(nominal, color="0.5", ls="--", lw=0.8, label=f"nominal k = {nominal:g}")
            choked = passes[passes.choked.astype(bool)]
            ax[0].plot(choked.step, choked.load_factor, "v", color="tab:orange", ms=6,
                       label=f"choked pass ({len(choked)})")
            low, high = passes.load_factor.min(), passes.load_factor.max()
            ax[0].set_ylim(low - 0.01, high + 0.3 * (high - low))
            ax[0].set_ylabel("load factor k (-)")
            ax[0].legend(fontsize=7, loc="upper right", ncol=3)
            _panel_label(ax[0], f"(a) {head}")

            for column, style, label in (
                    ("difference", dict(marker="o", ms=3.5, color=COLOURS[UNBOUNDED]),
                     "at the leg's load (flown)"),
                    ("nominal_difference", dict(marker="s", ms=3, mfc="none",
                                                color=COLOURS["nominal"]),
                     "same passes and weights at the nominal load"),
                    ("drift_difference", dict(marker="x", ms=3, color=COLOURS["drift"]),
                     "weights in force alone, leg's load (Mach ramp)")):
                ax[1].plot(plain.step, plain[column].abs(), ls="", label=label, **style)
            ax[1].set_yscale("log")
            ax[1].set_ylabel("|J(+) - J(-)|, mean of 2 pairs (-)")
            p95 = (plain.difference.abs().quantile(0.95),
                   plain.nominal_difference.abs().quantile(0.95))
            ax[1].text(0.01, 0.03, f"95th percentile: {p95[0]:.2f} at the leg's load, "
                       f"{p95[1]:.2f} at the nominal", transform=ax[1].transAxes, fontsize=7)
            ax[1].legend(fontsize=7, loc="upper right")
            _panel_label(ax[1], "(b) each quartet's pair difference (Spall's update)")

            for variant, table in tables.items():
                label = "Spall's update" if variant == UNBOUNDED else "bounded run"
                ax[2].plot(table.step, table.gradient_norm, ".-", lw=0.6, ms=3,
                           color=COLOURS[variant], label=label)
                ax[3].plot(table.step, table.step_rms, ".-", lw=0.6, ms=3,
                           color=COLOURS[variant], label=label)
            ax[2].set_yscale("log")
            ax[2].set_ylabel("|g| (cost per unit weight)")
            ax[2].legend(fontsize=7, loc="upper right")
            _panel_label(ax[2], "(c) the gradient estimate's norm, 420 weights")
            ax[3].plot(plain.step, plain.c_k, color="0.3", ls="--", lw=0.9,
                       label="c_k, the perturbation per weight")
            ax[3].set_yscale("log")
            ax[3].set_ylabel("RMS move of the weights (-)")
            ax[3].legend(fontsize=7, loc="upper right")
            _panel_label(ax[3], "(d) each update's move")

            lowest = ""
            for variant, table in tables.items():
                label = "Spall's update" if variant == UNBOUNDED else "bounded run"
                gap = table.gap_closed_after.to_numpy()
                ax[4].plot(table.step + 4, 100 * np.maximum(gap, GAP_FLOOR), "-",
                           color=COLOURS[variant], label=label)
                if gap.min() < GAP_FLOOR:
                    k = int(np.argmin(gap))
                    lowest += (f"; {label}'s lowest {gap[k]:.0%} at pass "
                               f"{table.step.iloc[k] + 4}")
            if run.get("reference") is not None:
                ref = run["reference"]
                gap = [(ref["before"]["mean_cost"] - p["mean_cost"])
                       / (ref["before"]["mean_cost"] - ref["optimum"]["mean_cost"])
                       for p in ref["curve"]]
                ax[4].plot([p["step"] for p in ref["curve"]], 100 * np.maximum(gap, GAP_FLOOR),
                           "o--", ms=3, lw=0.9, color="0.4",
                           label="Spall's update, reference family (k = nominal), committed")
            ax[4].axhline(0, color="0.3", lw=0.6)
            ax[4].set_ylim(100 * GAP_FLOOR - 8, 105)
            ax[4].set_ylabel("gap closed, 9 points (%)")
            ax[4].set_xlabel("pass through the actual plant")
            ax[4].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2)
            _panel_label(ax[4], f"(e) after each update (drawn down to {GAP_FLOOR:.0%}"
                         f"{lowest})")
        fig.suptitle("SPSA pass by pass: each quartet flies one leg's load, at which the "
                     "pair difference, and so Spall's step, can be many times what the same "
                     "perturbation gives at the nominal load")
    return fig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", nargs=3, action="append", required=True,
                        metavar=("SEED", "DESIGN", "METRICS"),
                        help="a seed, its off-line design.npz and the committed SPSA run's "
                             "metrics.json it must reproduce (repeatable)")
    parser.add_argument("--optimum-dir", type=Path, required=True,
                        help="the optimum stage's directory (the gap's yardstick)")
    parser.add_argument("--step-bound", type=float, default=None,
                        help="also fly each run with SPSA's update bounded to this x c_k")
    seed_sets.add_arguments(parser)
    parser.add_argument("--out-dir", type=Path, required=True, help="the records' directory")
    parser.add_argument("--figure", type=Path, default=None, help="the PNG to write")
    parser.add_argument("--show", type=int, nargs="+", default=None, metavar="SEED",
                        help="the seeds the figure draws (default: the development seeds "
                             "whose committed runs closed the least and the second least of "
                             "the gap, and the one that closed the most)")
    parser.add_argument("--reference", nargs=2, action="append", default=[],
                        metavar=("SEED", "METRICS"),
                        help="a shown seed's committed SPSA run on the reference family, "
                             "whose learning curve panel (e) adds (repeatable)")


def default_show(runs: list[list[str]], held_out) -> list[int]:
    """The development seeds of ``runs`` (``--run`` triples) whose committed metrics closed
    the least, the second least and the most of the gap: the failure twice, a success."""
    closed = {int(seed): json.loads(Path(committed).read_text())["gap_closed"]
              for seed, _, committed in runs if int(seed) not in set(held_out)}
    if not closed:
        raise ValueError("--show: no development seed among the runs to choose from")
    order = sorted(closed, key=closed.get)
    return list(dict.fromkeys(order[:2] + order[-1:]))


def run(args) -> int:
    # the flying is the baselines' (imported here: the figure alone loads no learning)
    from ..baselines import spsa_diagnosis as diagnosis
    from ..design.offline import load_design

    gaps, shown, loads = [], {}, []
    show = args.show or default_show(args.run, args.held_out)
    missing = sorted(set(show) - {int(r[0]) for r in args.run})
    if args.figure is not None and missing:
        raise ValueError(f"--show {missing}: no such --run")
    sets = {seed_sets.HELD_OUT: list(args.held_out)}
    nominal = None
    references = {int(s): json.loads(Path(p).read_text()) for s, p in args.reference}
    for seed, design, committed in args.run:
        config = load_config(args.config, [*args.overrides, f"seed={int(seed)}"])
        nominal = config.channel.load_factor
        tables = {}
        for variant, bound in ((UNBOUNDED, None), (BOUNDED, args.step_bound)):
            if variant == BOUNDED and bound is None:
                continue
            controllers, _, _ = load_design(config, Path(design))
            flown = diagnosis.fly(config, controllers, args.optimum_dir, bound)
            if variant == UNBOUNDED and not diagnosis.reproduces(flown, Path(committed)):
                raise ValueError(f"seed {seed}: the rerun's metrics are not {committed}'s: "
                                 "another config, design or code")
            tables[variant] = diagnosis.iterations(flown)
            diagnosis.write(flown, tables[variant], args.out_dir / f"seed{seed}" / variant)
            gaps.append({"seed": int(seed), "variant": variant,
                         "gap_closed": flown.metrics["gap_closed"]})
            if variant == UNBOUNDED:
                passes = pd.DataFrame(diagnosis.pass_rows(flown))
                loads.append(tables[variant].assign(seed=int(seed),
                                                    set=seed_sets.set_of(int(seed), sets)))
        if int(seed) in show:
            shown[int(seed)] = {"seed": int(seed), "set": seed_sets.set_of(int(seed), sets),
                                "passes": passes, "iterations": tables,
                                "reference": references.get(int(seed))}
    gaps = pd.DataFrame(gaps)
    summary = tables_of.gap_summary(gaps, args.held_out)
    gaps.to_csv(args.out_dir / "gaps.csv", index=False)
    summary.to_csv(args.out_dir / "gap_summary.csv", index=False)
    table = pd.concat(loads, ignore_index=True)
    by_load = pd.concat([tables_of.by_load(part, nominal).assign(set=name)
                         for name, part in table.groupby("set")], ignore_index=True)
    by_load.to_csv(args.out_dir / "by_load.csv", index=False)
    print(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(by_load.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.figure is not None:
        save(diagnosis_figure([shown[s] for s in show], nominal), args.figure)
        print(f"SPSA diagnosis of seeds {show} -> {args.figure}")
    return 0
