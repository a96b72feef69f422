"""Figures, one module per figure family; each reads results, never runs the experiment."""
