"""Two simpler ways to spend Case 1's 750 passes through the actual plant: a model-based
redesign (``redesign``) and a model-free policy search (``spsa``); ``stage`` runs one,
``compare`` sets them against Cases 1-3."""

METHOD_LABELS = {"model_based": "model-based redesign", "spsa": "SPSA (model-free)"}
"""Baseline name (configs, paths, the command line) -> the tables' row name."""
