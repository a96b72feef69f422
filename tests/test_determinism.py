"""Same inputs, same bits, across processes: a plant kernel compiled in the running
process and the same kernel loaded from numba's cache must agree to the last bit (the
fast-math build did not: a fresh clone's first run differed from its second)."""

import json
import os
import subprocess
import sys

PASSES = """
import json
import numpy as np
import mhd_repro
from mhd_repro.config import load_config
from mhd_repro.physics.gradient import CostGradientKernel
from mhd_repro.physics.plant import Plant

config = load_config()
rng = np.random.default_rng(3)
currents = np.exp(rng.uniform(np.log(1.0), np.log(80.0), size=(40, 100)))
out = {}
for kind in Plant.KINDS:
    plant = Plant(config, kind)
    # batches of 40 (parallel kernel) and of 1 (serial kernel), and the adjoint
    many = plant.fly(np.full(40, 30.0), np.full(40, 8.0), currents)
    one = plant.fly(33.0, 8.8, currents[:1])
    cost, grad = CostGradientKernel(plant).single(plant.inlet(27.0, 7.2)[0], currents[0])
    out[kind] = [x.hex() for x in np.concatenate([many.cost, many.exit_mach, one.cost,
                                                  [cost], grad])]
print(json.dumps(out))
"""


def passes(cache: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, "NUMBA_NUM_THREADS": "2"}
    done = subprocess.run([sys.executable, "-c", PASSES], env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def test_fresh_and_cached_kernels_give_the_same_bits(tmp_path):
    first = passes(str(tmp_path / "a"))       # compiles into an empty cache
    again = passes(str(tmp_path / "a"))       # loads the kernels from that cache
    other = passes(str(tmp_path / "b"))       # compiles afresh elsewhere
    assert len(first["nominal"]) == 40 * 2 + 1 + 1 + 100
    assert first == again == other
