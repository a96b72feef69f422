"""The progress reporter: lines at the first item, every few seconds, and at the end."""

import io

from mhd_repro.progress import Progress


class Clock:
    def __init__(self, step):
        self.t, self.step = 0.0, step

    def __call__(self):
        self.t += self.step
        return self.t


def test_reports_first_every_interval_and_last():
    stream = io.StringIO()
    bar = Progress(range(10), label="train", every=3.0, stream=stream, clock=Clock(1.0))
    assert list(bar) == list(range(10))
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("train: 1/10 (10%)")
    assert lines[-1].startswith("train: 10/10 (100%)")
    assert len(lines) == 4      # items 1, 4, 7 by the clock (every 3 s), 10 as the last


def test_status_text_and_unknown_total():
    stream = io.StringIO()
    bar = Progress(iter("abc"), label="pass", every=100.0, stream=stream, clock=Clock(0.1))
    for i, _ in enumerate(bar):
        bar.status = f"step {i}, exit Mach 1.52"
    lines = stream.getvalue().splitlines()
    # The line follows the loop body, so it shows the status set for that item; with
    # the total unknown there is no last-item line.
    assert lines == ["pass: 1 0.1 s step 0, exit Mach 1.52"]
    bar.report(3, 2.0)
    assert stream.getvalue().splitlines()[-1] == "pass: 3 2.0 s step 2, exit Mach 1.52"
