"""Shared test set-up: every test starts from the same global state (python-control's
habit). Matplotlib style, open figures, torch's default dtype and thread count are
process-wide; a test that changes them must not leak into the next one."""

import matplotlib
import matplotlib.pyplot as plt
import pytest
import torch

matplotlib.use("Agg")   # no display on CI; figures are written to files


@pytest.fixture(autouse=True)
def reset_global_state():
    dtype, threads = torch.get_default_dtype(), torch.get_num_threads()
    yield
    plt.close("all")
    matplotlib.rcdefaults()
    matplotlib.use("Agg")
    torch.set_default_dtype(dtype)
    torch.set_num_threads(threads)
