"""mhd-repro: policy-iteration Q-learning for the e-beam ionization profile of an MHD
generator at a scramjet inlet, reproduced from first principles."""

__version__ = "0.1.0"
