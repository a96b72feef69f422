"""On-line policy-iteration Q-learning on the actual plant (Sec. V): one module per
update algorithm, sharing the pieces in ``common``."""
