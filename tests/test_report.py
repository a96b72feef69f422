"""The HTML report (``snakemake --report``) holds every figure and table the workflow draws.

Read from the workflow itself (Snakemake's API, in about a second): every file a rule writes
under figures/ is marked ``report(...)`` with a caption file that exists and a category;
every committed figure is one of them; the report command the README shows (and the Snakefile's header) names
every target rule (the rules without outputs: ``all`` and those outside it), whose inputs
take in every marked file; and every marked file those targets take in is committed, since
Snakemake refuses to build a report while one marked file of the DAG is missing (on a
fresh clone only the committed results exist). Then the command itself, on a fresh copy
of the committed results without trained networks: it builds the report, with every
marked file and its caption, and runs no job.
"""

import html
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import workflow_run

REPO = Path(__file__).resolve().parents[1]
REPORT_LINE = re.compile(r"^#?\s+(snakemake --report report\.html(?: [\w-]+)+)\s*$", re.M)


def report_command() -> list[str]:
    """The report command the README shows (the Snakefile's header shows the same), as its
    words."""
    found = {name: REPORT_LINE.findall((REPO / name).read_text())
             for name in ("README.md", "Snakefile")}
    assert len(found["README.md"]) == 1, "the README shows one `snakemake --report` line"
    assert found["Snakefile"] == found["README.md"], "the Snakefile's header shows another"
    return found["README.md"][0].split()


def tracked(*paths: str) -> set[str]:
    return workflow_run.tracked(REPO, *paths)


@pytest.fixture(scope="module")
def workflow():
    """(rule name -> its outputs as (path pattern, regex, ReportObject or None),
    target rule name -> its input files), from the parsed workflow."""
    pytest.importorskip("snakemake.api")
    from snakemake.io import get_flag_value, is_flagged

    with workflow_run.parsed_workflow(REPO) as parsed:
        outputs, targets = {}, {}
        for rule in parsed.rules:
            outputs[rule.name] = [
                (str(f), f.regex(), get_flag_value(f, "report") if is_flagged(f, "report")
                 else None) for f in rule.output]
            if not rule.output:
                targets[rule.name] = [str(f) for f in rule.input]
    return outputs, targets


def marked(workflow):
    """Every output marked for the report: (rule, path pattern, regex, ReportObject)."""
    outputs, _ = workflow
    return [(rule, path, regex, report) for rule, files in outputs.items()
            for path, regex, report in files if report is not None]


def test_every_figure_is_in_the_report_with_its_caption(workflow):
    outputs, _ = workflow
    missing = [f"{rule}: {path}" for rule, files in outputs.items()
               for path, _, report in files if path.startswith("figures/") and report is None]
    assert not missing, f"figures not marked report(..., caption=...): {missing}"
    for rule, path, _, report in marked(workflow):
        assert report.caption is not None, f"{rule}: {path} has no caption"
        caption = Path(report.caption.get_path_or_uri(secret_free=True))
        assert caption.is_file(), f"{rule}: {path}: no caption file {caption}"
        assert report.category, f"{rule}: {path} has no category"


def test_every_committed_figure_is_a_marked_output(workflow):
    regexes = [regex for _, _, regex, _ in marked(workflow)]
    orphans = sorted(f for f in tracked("figures") if not any(r.match(f) for r in regexes))
    assert not orphans, f"committed figures the report leaves out: {orphans}"


def test_the_report_command_takes_in_every_marked_file_and_each_is_committed(workflow):
    _, targets = workflow
    command = report_command()
    assert set(command[3:]) == set(targets), \
        "the report command names every target rule (the rules without outputs)"
    wanted = {f for inputs in targets.values() for f in inputs}
    committed = tracked("results", "figures")
    for rule, path, regex, _ in marked(workflow):
        taken = {f for f in wanted if regex.match(f)}
        assert taken, f"{rule}: {path} is marked for the report but no target takes it in"
        assert taken <= committed, \
            f"{rule}: marked for the report but not committed: {sorted(taken - committed)}"


def caption_opening(report) -> str:
    """The first words of a caption, before any template field, as plain text."""
    text = Path(report.caption.get_path_or_uri(secret_free=True)).read_text()
    text = text.split("{{")[0].replace("*", "").replace("``", "")
    return " ".join(text.split()[:4])


@pytest.mark.skipif(shutil.which("git") is None or shutil.which("snakemake") is None,
                    reason="needs git and snakemake")
def test_the_report_command_builds_on_the_committed_results_alone(workflow, tmp_path):
    """The README's report command on a copy of the working tree (committed results and
    figures, no trained network, no Snakemake records): a report with every marked file
    and its caption, no job run, nothing written but the report (about 20 s)."""
    root = tmp_path / "repo"
    workflow_run.snapshot(REPO, root)
    assert not list(root.glob("results/**/*.npz")), "a fresh copy has no trained networks"
    out = workflow_run.snakemake(root, *report_command()[1:])
    assert "Job stats" not in out and "Select jobs to execute" not in out
    assert subprocess.run(["git", "-C", str(root), "status", "--porcelain"], check=True,
                          capture_output=True, text=True).stdout == ""
    text = html.unescape((root / "report.html").read_text())
    committed = tracked("results", "figures")
    for rule, path, regex, report in marked(workflow):
        for name in filter(regex.match, committed):
            assert f'"{name}"' in text, f"{rule}: {name} is not in the report"
        assert caption_opening(report) in text, f"{rule}: {path}: its caption is not"
