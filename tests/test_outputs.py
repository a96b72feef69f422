"""A stage's outputs (outputs.py): each at the path its --output gives, the others under
--out-dir by their file names; an unknown name or a missing directory is a clear error."""

import argparse

import pytest

from mhd_repro import outputs

OUTPUTS = {"metrics": "metrics.json", "networks": "networks.npz"}


def parse(*argv, default=None):
    parser = argparse.ArgumentParser()
    outputs.add_arguments(parser, OUTPUTS, default)
    return parser.parse_args(argv)


def test_each_output_goes_where_its_option_says(tmp_path):
    args = parse("--output", f"metrics={tmp_path / 'a' / 'm.json'}",
                 "--output", f"networks={tmp_path / 'b' / 'n.npz'}")
    paths = outputs.paths(args, OUTPUTS)
    assert paths == {"metrics": tmp_path / "a" / "m.json", "networks": tmp_path / "b" / "n.npz"}
    assert (tmp_path / "a").is_dir() and (tmp_path / "b").is_dir()


def test_the_others_go_under_the_out_dir(tmp_path):
    args = parse("--out-dir", str(tmp_path), "--output", f"networks={tmp_path / 'x.npz'}")
    assert outputs.paths(args, OUTPUTS) == {"metrics": tmp_path / "metrics.json",
                                            "networks": tmp_path / "x.npz"}
    assert outputs.paths(parse(), OUTPUTS, tmp_path / "d")["metrics"] == \
        tmp_path / "d" / "metrics.json"


@pytest.mark.parametrize("argv, message", [
    (["--output", "metric=x.json"], "no output 'metric'"),
    (["--output", "metrics"], "expected NAME=PATH"),
    (["--output", "metrics=x.json"], "no --out-dir for the outputs networks"),
])
def test_bad_outputs_are_clear_errors(argv, message):
    with pytest.raises(ValueError, match=message):
        outputs.paths(parse(*argv), OUTPUTS)
