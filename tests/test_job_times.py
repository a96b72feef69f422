"""The cost table of docs/time.md from Snakemake's benchmark files (analysis/job_times.py)."""

from pathlib import Path

from mhd_repro.analysis import job_times

HEADER = "s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"


def _bench(root: Path, name: str, seconds: float) -> None:
    path = root / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(HEADER + f"{seconds}\t0:00:01\t1\t1\t1\t1\t0\t0\t90\t{seconds / 2}\n")


def test_jobs_are_summed_by_stage_whatever_the_instance_names(tmp_path):
    _bench(tmp_path, "offline/design.tsv", 50.0)              # the main run's name
    _bench(tmp_path, "seeds/seed1/offline_design.tsv", 60.0)  # an instance's
    _bench(tmp_path, "online/simultaneous.tsv", 9.0)
    _bench(tmp_path, "seeds/seed1/simultaneous.tsv", 7.0)
    _bench(tmp_path, "seeds/seed1/new_rule.tsv", 1.0)         # unknown: its own name
    table = job_times.summarise(job_times.read_jobs(tmp_path)).set_index("stage")
    assert table.loc["off-line design", ["jobs", "wall_s", "shortest_s", "longest_s"]].tolist() \
        == [2, 110.0, 50.0, 60.0]
    assert table.loc["Case 1", "wall_s"] == 16.0 and table.loc["new_rule", "jobs"] == 1
    assert table.index[0] == "off-line design" and table.index[-1] == "all jobs"
    assert table.loc["all jobs", "wall_s"] == 127.0 and table.loc["all jobs", "jobs"] == 5
    text = job_times.markdown(table.reset_index())
    assert "| off-line design | 2 | 110 | 50.0 | 60.0 |" in text


def test_no_or_bad_benchmark_files_exit_2(tmp_path, capsys):
    assert job_times.main([str(tmp_path)]) == 2
    (tmp_path / "x.tsv").write_text("a\tb\n1\t2\n")
    assert job_times.main([str(tmp_path)]) == 2
    assert "not a Snakemake benchmark file" in capsys.readouterr().err
