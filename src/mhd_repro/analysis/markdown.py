"""The tables of the pages as GitHub-flavoured Markdown (no extra dependency).

Every table stage (Table I and the results table, the seed statistics, the claims, the
sweep and the baselines tables) writes its Markdown with :func:`to_markdown`: an edit here
reruns them all, an edit of one of them reruns that one only.
"""

from __future__ import annotations

import pandas as pd


def to_markdown(table: pd.DataFrame, columns: dict[str, tuple[str, str]]) -> str:
    """A GitHub-flavoured Markdown table.

    Parameters
    ----------
    table : DataFrame
    columns : dict
        Column -> (header, format spec such as ``"{:.3f}"``); only these columns, in
        this order. Missing values (None, NaN) print as "-".
    """
    lines = ["| " + " | ".join(h for h, _ in columns.values()) + " |",
             "|" + "|".join("---" for _ in columns) + "|"]
    for _, row in table.iterrows():
        cells = []
        for col, (_, fmt) in columns.items():
            value = row[col]
            cells.append("-" if value is None or pd.isna(value) else fmt.format(value))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
