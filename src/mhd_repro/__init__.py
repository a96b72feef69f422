"""mhd-repro: policy-iteration Q-learning for the e-beam ionization profile of an MHD
generator at a scramjet inlet, reproduced from first principles."""

from . import numerics

# Before numpy or torch load: they read their code-path settings once, when they load,
# and the design turns a last-bit difference into a different design (numerics.py).
numerics.configure()

__version__ = "0.1.0"
