"""Build the reference slip catalogue of the stick-slip real record.

    python data/real/make_reference.py [--plot DIR]

An independent method, sharing nothing with :func:`janssen.inference.events.find_events`
(which uses a running median, noise-scaled hysteresis and turning points):

1. Linear smoothing: a Gaussian kernel of sd ``SMOOTH_S`` = 5 ms (10 samples), which
   spreads a one-sample spike over ~25 samples (a 10 mN spike becomes a 0.4 mN bump)
   while a slip, 20–100 ms long, keeps its shape.
2. Physics of the spring: ``dF/dt = k (V − v_slider)``, so the force falls exactly when
   the slider moves faster than the drive. A slip is a maximal run of samples where the
   smoothed force falls (central differences < 0).
3. A run counts when the force falls by at least ``MIN_DROP_N`` = 1 mN over it (five
   times the record's noise sd of 0.19 mN; smaller falls are the bumps left by spikes and
   wiggles of the loading); falling runs separated by less than ``MERGE_S`` = 5 ms
   (the smoothing scale, where the derivative is not resolved) are one slip.

Writes ``spring_slider_k168_v1100_reference_slips.csv`` next to this file: per slip, the
times [s] and smoothed forces [N] of its start (``t_start_s``, ``force_start_N``) and end
(``t_end_s``, ``force_end_N``) and the drop [N]. With ``--plot DIR``, overview and
zoomed figures with the catalogue's slips marked, for checking by eye.
"""

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.ndimage import gaussian_filter1d

HERE = Path(__file__).resolve().parent
RECORD = HERE / "spring_slider_k168_v1100.csv"
OUTPUT = HERE / "spring_slider_k168_v1100_reference_slips.csv"
SMOOTH_S = 0.005
MIN_DROP_N = 1e-3
MERGE_S = 0.005


def reference_slips(t, f):
    """The catalogue (a DataFrame) of the falls of the smoothed force ``f(t)``."""
    dt = float(np.median(np.diff(t)))
    smooth = gaussian_filter1d(f, SMOOTH_S / dt, mode="nearest")
    falling = np.gradient(smooth) < 0
    edges = np.diff(np.concatenate([[0], falling.astype(int), [0]]))
    start, stop = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    # Merge runs separated by less than the smoothing scale.
    keep = np.concatenate([[True], t[start[1:]] - t[stop[:-1]] >= MERGE_S])
    group = np.cumsum(keep) - 1
    start = start[keep]
    stop = np.maximum.reduceat(stop, np.flatnonzero(keep))
    drop = smooth[start] - smooth[stop]
    ok = drop >= MIN_DROP_N
    start, stop = start[ok], stop[ok]
    del group
    return pd.DataFrame({"t_start_s": t[start], "t_end_s": t[stop],
                         "force_start_N": smooth[start], "force_end_N": smooth[stop],
                         "drop_N": smooth[start] - smooth[stop]}), smooth


def _plot(t, f, smooth, table, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spans = [(0.0, 3.6), (3.6, 7.2), (7.2, 10.8), (10.8, 14.4)]
    fig, axes = plt.subplots(len(spans), 1, figsize=(16, 13))
    for ax, (a, b) in zip(axes, spans, strict=True):
        m = (t >= a) & (t < b)
        ax.plot(t[m], f[m], lw=0.4, color="0.6", label="record")
        ax.plot(t[m], smooth[m], lw=0.8, color="C0", label="Gaussian 5 ms")
        s = (table["t_start_s"] >= a) & (table["t_start_s"] < b)
        ax.plot(table["t_start_s"][s], table["force_start_N"][s], "rv", ms=5,
                label="slip start")
        ax.plot(table["t_end_s"][s], table["force_end_N"][s], "g^", ms=5, label="slip end")
        ax.set_xlim(a, b)
        ax.set_ylabel("force [N]")
    axes[0].legend(fontsize=8, ncol=4)
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(out / "reference_overview.png", dpi=70)
    plt.close(fig)
    fig, axes = plt.subplots(2, 1, figsize=(14, 8))
    for ax, (a, b) in zip(axes, [(1.4, 2.2), (9.3, 10.1)], strict=True):
        m = (t >= a) & (t < b)
        ax.plot(t[m], f[m], ".-", lw=0.4, ms=2, color="0.6")
        ax.plot(t[m], smooth[m], lw=1, color="C0")
        s = (table["t_start_s"] >= a) & (table["t_start_s"] < b)
        for _, row in table[s].iterrows():
            ax.axvspan(row["t_start_s"], row["t_end_s"], color="C3", alpha=0.2)
        ax.set_xlim(a, b)
        ax.set_ylabel("force [N]")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(out / "reference_zoom.png", dpi=80)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plot", metavar="DIR")
    args = parser.parse_args(argv)
    record = pd.read_csv(RECORD)
    t, f = record["time_s"].to_numpy(), record["force_N"].to_numpy()
    table, smooth = reference_slips(t, f)
    table.to_csv(OUTPUT, index=False, float_format="%.6g")
    print(f"{len(table)} slips (drops {1e3 * table['drop_N'].min():.1f} to "
          f"{1e3 * table['drop_N'].max():.1f} mN); wrote {OUTPUT.name}")
    if args.plot:
        out = Path(args.plot)
        out.mkdir(parents=True, exist_ok=True)
        _plot(t, f, smooth, table, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
