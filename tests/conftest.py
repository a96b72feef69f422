"""Shared test set-up: every test starts from the same global state (python-control's
habit). Matplotlib style and open figures are process-wide, and so are torch's default
dtype and thread count once a test has imported torch (the stages no longer do; the
tests' torch oracles do, and the import costs 2 s, so conftest does not make it); a test
that changes them must not leak into the next one."""

import mhd_repro  # noqa: F401  (first: fixes numpy's, torch's and MKL's code paths as they load)

import sys

import matplotlib
import matplotlib.pyplot as plt
import pytest

matplotlib.use("Agg")   # no display on CI; figures are written to files


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "fresh_run: reads the session's fresh run of the workflow "
                   "(tests/workflow_run.py); selecting one starts that run at collection")


def pytest_collection_finish(session):
    """Start the fresh run in the background as soon as the session is known to need it
    (a selected test is marked ``fresh_run``): it computes for minutes on both cores while
    the tests before the first that reads it keep mostly one busy (workflow_run.start).
    A test that reads it unmarked still gets it, computed when first asked for."""
    if session.config.option.collectonly:
        return
    if any(item.get_closest_marker("fresh_run") for item in session.items):
        import workflow_run

        workflow_run.start(session.config._tmp_path_factory)


def _torch_state():
    """(default dtype, thread count) of torch if a test has imported it, else None."""
    torch = sys.modules.get("torch")
    return None if torch is None else (torch.get_default_dtype(), torch.get_num_threads())


@pytest.fixture(autouse=True)
def reset_global_state():
    torch_state = _torch_state()
    yield
    plt.close("all")
    matplotlib.rcdefaults()
    matplotlib.use("Agg")
    torch = sys.modules.get("torch")
    if torch is not None:
        # torch imported during this test started at float32 (its thread count at import
        # is not known without importing it first, so it is not restored)
        dtype, torch_threads = torch_state or (torch.float32, None)
        torch.set_default_dtype(dtype)
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)


def flown_seeds(raw: dict) -> list[int]:
    """The seeds `all` flies for a config mapping ``raw``: the development ``seeds`` (with
    the main run's ``seed``) and the ``held_out_seeds`` (workflow/rules/instances.smk)."""
    return sorted(set(raw["seeds"]) | {raw["seed"]} | set(raw.get("held_out_seeds", [])))


def small_config(**sections):
    """The shipped config with smaller stages: ``sections`` maps 'a.b' keys to values."""
    import copy

    from mhd_repro.config import DEFAULT_CONFIG, from_mapping
    import yaml

    data = copy.deepcopy(yaml.safe_load(DEFAULT_CONFIG.read_text()))
    data["offline"].update(states_per_sensor=300, fit_iterations=60, design_iterations=30,
                           design_sweeps=1, design_rounds=1, q_samples_per_sensor=300,
                           baseline_currents=[2.0, 100.0, 12])
    data["online"]["cases"]["simultaneous"].update(evaluation_steps=20, improvements=2)
    data["online"]["cases"]["sequential"].update(evaluation_steps=10, improvements_per_sensor=1)
    data["online"]["cases"]["bootstrapped"]["schedule"] = [[10], [10], [10], [10]]
    for key, value in sections.items():
        node = data
        *path, last = key.split(".")
        for p in path:
            node = node[p]
        node[last] = value
    return from_mapping(data)


@pytest.fixture(scope="session")
def tiny_native(tmp_path_factory):
    """The shrunken chain of every stage (``tiny_chain.py``), run natively once for the
    session, each stage recording the config sections it reads: (results dir, dir of the
    section logs). Shared by tests/test_config_sections.py and tests/test_portability.py."""
    import tiny_chain

    root = tmp_path_factory.mktemp("tiny_native")
    out = root / "native"
    tiny_chain.run_chain(out, tiny_chain.base_env(root / "numba_native"), workers=2,
                         section_logs=root / "sections")
    return out, root / "sections"


@pytest.fixture(scope="session")
def touched_clone(tmp_path_factory):
    """A copy of the working tree (``workflow_run.snapshot``) with every output of ``all
    baselines sweep`` present and recorded up to date by ``snakemake --touch``: the
    committed results and figures as they are, empty placeholders for what is not
    committed (trained networks, the sweep's instances); its dry run has nothing to do.
    Shared by tests/test_workflow.py and tests/test_dry_run.py, whose tests edit it and
    put it back as it was."""
    import workflow_run

    root = tmp_path_factory.mktemp("touched") / "repo"
    workflow_run.snapshot(workflow_run.REPO, root)
    targets = ("all", "baselines", "sweep")
    for line in workflow_run.snakemake(root, *targets, "--summary").splitlines()[1:]:
        cells = line.split("\t")          # output_file, date, rule, log-file(s), status
        if len(cells) >= 5 and cells[4] == "missing":
            (root / cells[0]).parent.mkdir(parents=True, exist_ok=True)
            (root / cells[0]).touch()
    workflow_run.snakemake(root, *targets, "--touch", "--forceall", "-c1")
    jobs = workflow_run.planned(root, *targets, aggregates=targets)
    assert jobs == {}, f"the pristine copy, every output touched, still plans {jobs}"
    return root


@pytest.fixture(scope="session")
def small_offline(tmp_path_factory):
    """A small off-line design and its Q networks: (config, design.npz, q_networks.npz)."""
    from mhd_repro.design import offline, qinit

    config = small_config()
    out = tmp_path_factory.mktemp("offline")
    design = offline.run_design(config)
    offline.save_design(design, out / "design.npz")
    q_networks, _ = qinit.initialise_q_networks(config, out / "design.npz")
    qinit.save_q_networks(q_networks, out / "q_networks.npz")
    return config, out / "design.npz", out / "q_networks.npz", design
