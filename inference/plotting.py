"""Plot helpers shared by the figures of a fit and of the gap: pyplot, groups of rows."""

import numpy as np

__all__ = ["pyplot", "group_labels"]


def pyplot():
    """``matplotlib.pyplot``, imported on first use.

    No ``matplotlib.use()`` here: the command line sets ``MPLBACKEND=Agg``,
    and a notebook keeps its inline backend.
    """
    # Imported here: pyplot costs ~0.7 s (`python -c "import matplotlib.pyplot"`), which
    # `janssen fit` without --out, and every import of the figure modules, need not pay.
    import matplotlib.pyplot as plt

    return plt


def group_labels(frame, columns):
    """``[(row mask, label)]`` of the groups of rows sharing the values of ``columns``.

    Only columns that vary are used; the label reads ``rh_pct=42, height_mm=77``.
    One group labelled None when none varies.
    """
    present = [c for c in columns if c in frame and frame[c].nunique() > 1]
    if not present:
        return [(np.ones(len(frame), bool), None)]
    keys = frame[present].drop_duplicates().to_dict("records")
    groups = []
    for key in keys:
        mask = np.logical_and.reduce([frame[c].to_numpy() == v for c, v in key.items()])
        groups.append((mask, ", ".join(f"{c}={v:g}" for c, v in key.items())))
    return groups
