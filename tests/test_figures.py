"""The result figures: what each panel draws is the saved data, drawn honestly, and the
figure modules never touch the plant or the learning (they read results only)."""

import subprocess
import sys

import numpy as np
import pytest
import synthetic_results as synth
from matplotlib.colors import to_rgba
from matplotlib.patches import StepPatch

from mhd_repro.cli import main
from mhd_repro.plots import offline, online
from mhd_repro.plots.style import save


def _lines(ax, linestyle):
    return [ln for ln in ax.get_lines() if ln.get_linestyle() == linestyle
            and len(ln.get_xdata()) > 2]


def test_policy_steps_jump_only_at_improvements():
    # Verifications every 30 steps, improvements at 150 and 425 (not a verification step).
    steps = np.arange(0, 481, 30)
    values = np.where(steps < 150, -1.0, np.where(steps < 425, -2.0, -3.0))
    x, y = online.policy_steps(steps, values, [150, 425])
    # Flat segments [0, 150], [150, 425], [425, 480]; vertical jumps at the improvements.
    np.testing.assert_array_equal(x, [0, 150, 150, 425, 425, 480])
    np.testing.assert_array_equal(y, [-1, -1, -2, -2, -3, -3])


def test_policy_steps_verification_at_an_improvement_sees_the_new_policy():
    # The verification at step 150 runs at the start of that step, after the improvement.
    x, y = online.policy_steps(np.array([120, 150, 180]), np.array([5.0, 7.0, 7.0]), [150])
    np.testing.assert_array_equal(x, [120, 150, 150, 180])
    np.testing.assert_array_equal(y, [5, 5, 7, 7])


@pytest.mark.parametrize("case", synth.CASES)
def test_q_figure_draws_actual_solid_network_dashed_and_the_improvements(case):
    metrics = synth.online_metrics(case)
    table = synth.verification_table(metrics)
    fig = online.q_figure(metrics, table)
    panels = [ax for ax in fig.axes if ax.get_title(loc="left").startswith("(")]
    assert len(panels) == 4
    improvement_steps = [imp["step"] for imp in metrics["improvements"]]
    # the paper's panel order: Fig. 4 (a) sensor 1 ... (d) sensor 4; Figs. 6, 8 reversed
    order = [1, 2, 3, 4] if case == "simultaneous" else [4, 3, 2, 1]
    assert [ax.get_title(loc="left") for ax in panels] == \
        [f"({letter}) sensor {sensor}" for letter, sensor in zip("abcd", order)]
    for sensor, ax in zip(order, panels):
        rows = table[table.sensor == sensor]
        solid, dashed = _lines(ax, "-"), _lines(ax, "--")
        assert len(solid) == 1 and len(dashed) == 1
        # the network's average is the saved column, point for point
        np.testing.assert_allclose(dashed[0].get_xdata(), rows.step)
        np.testing.assert_allclose(dashed[0].get_ydata(), rows.network_q)
        # the actual average: flat through every verification point, jumps only at
        # improvements
        x, y = np.asarray(solid[0].get_xdata()), np.asarray(solid[0].get_ydata())
        for s, q in zip(rows.step, rows.actual_q):
            assert any(x[i] <= s <= x[i + 1] and y[i] == y[i + 1] == q
                       for i in range(0, x.size, 2))
        jumps = [x[i] for i in range(x.size - 1) if y[i] != y[i + 1]]
        assert all(x[i] == x[i + 1] for i in range(x.size - 1) if y[i] != y[i + 1])
        assert set(jumps) <= {imp["step"] for imp in metrics["improvements"]}
        # one vertical line per improvement, at its step
        verticals = [ln for ln in ax.get_lines() if len(set(ln.get_xdata())) == 1
                     and len(ln.get_xdata()) == 2]
        assert sorted(v.get_xdata()[0] for v in verticals) == improvement_steps
        labels = [t.get_text() for t in ax.texts]
        expected = ["all"] * 5 if case == "simultaneous" else \
            [",".join(map(str, s)) for _, s in synth.SCHEDULES[case]]
        assert labels == expected
    assert f"Fig. {online.case_title(case)[2]}" in fig._suptitle.get_text()


def test_q_figure_rejects_a_table_without_its_columns():
    metrics = synth.online_metrics("simultaneous")
    table = synth.verification_table(metrics).drop(columns="network_q")
    with pytest.raises(ValueError, match="network_q"):
        online.q_figure(metrics, table)


def test_profile_figure_draws_currents_as_steps_over_the_groups():
    metrics = synth.online_metrics("sequential")
    fig = online.profile_figure(metrics, exit_mach_target=1.5)
    mach_ax, current_ax = fig.axes[0], fig.axes[1]
    profiles = metrics["report_point"]["profiles"]
    steps = [p for p in current_ax.patches if isinstance(p, StepPatch)]
    assert len(steps) == 3
    for patch, stage in zip(steps, ("before", "after", "optimum")):
        values, edges, _ = patch.get_data()
        np.testing.assert_allclose(values, profiles[stage]["current"])
        np.testing.assert_allclose(edges, profiles[stage]["x"])     # 101 group boundaries
    mach_lines = [ln for ln in mach_ax.get_lines() if len(ln.get_xdata()) == 101]
    assert len(mach_lines) == 3
    np.testing.assert_allclose(mach_lines[1].get_ydata(), profiles["after"]["mach"])
    # the target exit Mach is drawn and named in the legend
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("M_e" in t and "1.5" in t for t in legend)
    assert any("exit M 1.455" in t for t in legend)


def test_profile_figure_rejects_currents_that_are_not_one_per_group():
    metrics = synth.online_metrics("simultaneous")
    after = metrics["report_point"]["profiles"]["after"]
    after["current"] = after["current"] + [1.0]         # 101 values for 100 groups
    with pytest.raises(ValueError, match="profile 'after'"):
        online.profile_figure(metrics)


def test_profile_past_a_choke_draws_without_error(tmp_path):
    metrics = synth.online_metrics("simultaneous")
    metrics["report_point"]["profiles"]["after"] = synth.profile(1.05, 40.0, choke_at=80)
    path = save(online.profile_figure(metrics), tmp_path / "choked.png")
    assert path.stat().st_size > 10_000


def test_offline_figure_two_plants_with_the_nominal_optimum_only_on_the_actual():
    profiles = offline.design_profiles(synth.design_metrics(), synth.optimum_metrics())
    assert set(profiles["nominal"]) == {"design", "optimum"}
    assert set(profiles["actual"]) == {"design", "optimum", "nominal_on_actual"}
    fig = offline.offline_design_figure(profiles, synth.REPORT_POINT, exit_mach_target=1.5)
    titled = {ax.get_title(loc="left")[:3]: ax for ax in fig.axes if ax.get_title(loc="left")}
    assert set(titled) == {"(a)", "(b)", "(c)", "(d)"}
    assert len([p for p in titled["(c)"].patches if isinstance(p, StepPatch)]) == 2
    assert len([p for p in titled["(d)"].patches if isinstance(p, StepPatch)]) == 3
    # both columns share each row's scale, so the plants compare at a glance
    assert titled["(a)"].get_ylim() == titled["(b)"].get_ylim()
    assert titled["(c)"].get_ylim() == titled["(d)"].get_ylim()


def test_offline_figure_draws_each_saved_profile_under_its_own_name():
    # Every Mach line and current step is the saved profile its legend names: design from
    # design_metrics.json, the optimum and the nominal optimum on the actual plant from
    # optimum.json (a swap of any two would draw the right shapes under the wrong names).
    design, optimum = synth.design_metrics(), synth.optimum_metrics()
    saved = {"nominal": {"design": design["report_point"]["profiles"]["nominal"],
                         "optimum": optimum["report_point"]["profiles"]["nominal"]},
             "actual": {"design": design["report_point"]["profiles"]["actual"],
                        "optimum": optimum["report_point"]["profiles"]["actual"],
                        "nominal_on_actual":
                            optimum["report_point"]["profiles"]["nominal_on_actual"]}}
    fig = offline.offline_design_figure(offline.design_profiles(design, optimum),
                                        synth.REPORT_POINT, exit_mach_target=1.5)
    titled = {ax.get_title(loc="left")[:3]: ax for ax in fig.axes if ax.get_title(loc="left")}
    for kind, mach_panel, current_panel in (("nominal", "(a)", "(c)"), ("actual", "(b)", "(d)")):
        assert kind in titled[mach_panel].get_title(loc="left")
        lines = {ln.get_label(): ln for ln in titled[mach_panel].get_lines()
                 if len(ln.get_xdata()) == 101}
        steps = [p for p in titled[current_panel].patches if isinstance(p, StepPatch)]
        assert len(lines) == len(steps) == len(saved[kind])
        for name, profile in saved[kind].items():
            style = offline.STYLES[name]
            label = (f"{style['label']}: exit M {profile['exit_mach']:.3f}, "
                     f"J {profile['cost']:.3f}")
            line = lines[label]
            np.testing.assert_array_equal(line.get_ydata(), profile["mach"])
            assert (line.get_color(), line.get_linestyle()) == (style["color"], style["ls"])
            (step,) = [p for p in steps if np.array_equal(p.get_data()[0], profile["current"])]
            assert step.get_edgecolor() == to_rgba(style["color"])
            assert step.get_linestyle() == style["ls"]


def test_offline_figure_names_a_missing_profile():
    design = synth.design_metrics()
    del design["report_point"]["profiles"]
    with pytest.raises(ValueError, match="report_point.profiles"):
        offline.design_profiles(design, synth.optimum_metrics())


def test_commands_write_every_figure_from_saved_results(tmp_path):
    synth.write_results(tmp_path)
    res = tmp_path / "results"
    for case in synth.CASES:
        m, v = res / "online" / case / "metrics.json", res / "online" / case / "verification.csv"
        assert main(["plot-online", "q", "--metrics", str(m), "--verification", str(v),
                     "--out", str(tmp_path / f"{case}_q.png")]) == 0
        assert main(["plot-online", "profiles", "--metrics", str(m),
                     "--out", str(tmp_path / f"{case}_profiles.png")]) == 0
    assert main(["plot-offline", "--design-metrics", str(res / "offline/design_metrics.json"),
                 "--optimum", str(res / "offline/optimum.json"),
                 "--out", str(tmp_path / "offline.png")]) == 0
    pngs = sorted(tmp_path.glob("*.png"))
    assert len(pngs) == 7
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_q_command_without_verification_is_a_one_line_error(tmp_path, capsys):
    synth.write_results(tmp_path)
    m = tmp_path / "results/online/simultaneous/metrics.json"
    assert main(["plot-online", "q", "--metrics", str(m), "--out", str(tmp_path / "q.png")]) == 2
    assert "needs --verification" in capsys.readouterr().err


COMPUTE = ("torch", "numba", "mhd_repro.physics", "mhd_repro.design", "mhd_repro.online",
           "mhd_repro.baselines")
"""What a figure or a table may never load: the plant, the designs, the learning."""


def test_figures_and_tables_never_import_the_plant_or_the_learning():
    # Restyling a figure or a table must retrain nothing: every module under plots/ and
    # analysis/ reads results only (mhd_repro.analysis.baselines is the baselines' table).
    code = ("import importlib, pkgutil, sys\n"
            "import mhd_repro.analysis, mhd_repro.plots\n"
            "names = [m.name for p in (mhd_repro.analysis, mhd_repro.plots)\n"
            "         for m in pkgutil.walk_packages(p.__path__, p.__name__ + '.')]\n"
            "for name in names:\n"
            "    importlib.import_module(name)\n"
            f"compute = {COMPUTE!r}\n"
            "bad = sorted(m for m in sys.modules if not m.startswith(('torch.', 'numba.'))\n"
            "             and any(m == c or m.startswith(c + '.') for c in compute))\n"
            "print(len(names), 'modules;', 'loaded:', bad)\n"
            "sys.exit(1 if bad or len(names) < 10 else 0)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
