"""mhd-repro: policy-iteration Q-learning for the e-beam ionization profile of an MHD
generator at a scramjet inlet, reproduced from first principles."""

import os

# Bitwise-reproducible MKL (torch's BLAS) regardless of memory alignment: without it, a
# matrix product's last bits can change from run to run with where the allocator put a
# tensor, and the off-line fits amplify that into a different design (seen: one of two
# identical design jobs in a CI run gave a different V* and a 0.02 different "before").
# MKL reads this once, when torch loads it, so it is set before any stage imports torch.
os.environ.setdefault("MKL_CBWR", "AUTO,STRICT")

__version__ = "0.1.0"
