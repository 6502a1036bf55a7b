#!/usr/bin/python3
"""Plots of ofsfuse trajectory CSVs (shared/DESIGN.md "Files"), sized for a paper.

    plot.py --out DIR [--truth truth.csv] [--camera camera.csv] [--est NAME=traj.csv ...]
            [--bias NAME=bias.csv ...] [--title TEXT] [--format png|pdf|svg] [--dpi N]

Writes DIR/xy.EXT (XY path of truth, estimates and camera fixes), DIR/pose.EXT (x, y, yaw vs
time) and, with --truth, DIR/errors.EXT (x, y, yaw error of each estimate vs time, with its
+-3 sigma band when the estimate carries covariance). With --bias, DIR/bias.EXT: one row of
panels per sensor, one column per bias field in the files (additive bx, by in counts/s; scale
sx, sy in %), each estimator's bias with its +-2 sd band, every panel titled and labelled with
its unit. EXT is --format (default png; pdf and svg are vector formats for a paper).
Each estimate has its own colour and line style (solid, dashed, dash-dot, dotted), so the
figures survive greyscale printing; legends sit outside the data. The written files are printed
on stdout, nothing on stderr (no matplotlib warning on the demo's data).
Needs Debian's python3-numpy and python3-matplotlib (run with /usr/bin/python3).
"""
import argparse
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
# Vector output a paper's editor can work with: SVG keeps text as text, PDF embeds TrueType.
matplotlib.rcParams["svg.fonttype"] = "none"
matplotlib.rcParams["pdf.fonttype"] = 42
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

# Colour-blind safe (Okabe-Ito) colours with distinct grey levels, and distinct line styles,
# cycled over the estimates in the order given; the truth is a thick light-grey line underneath.
PALETTE = [("#0b3d91", "-"), ("#e69f00", "--"), ("#009e73", "-."), ("#cc79a7", ":"),
           ("#56b4e9", (0, (5, 1, 1, 1))), ("#d55e00", (0, (1, 1)))]
TRUTH = {"color": "#9a9a9a", "lw": 3.0, "zorder": 1}


def style(i):
    c, ls = PALETTE[i % len(PALETTE)]
    # The first estimate on top (drawn last) so a later one cannot hide it.
    return {"color": c, "ls": ls, "lw": 1.5 if i == 0 else 1.2, "zorder": 10 - i}


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        sys.exit(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    cols = {h: [] for h in header}
    for n, r in enumerate(rows[1:], start=2):
        if not r:
            continue
        for h, v in zip(header, r):
            v = v.strip()
            try:
                cols[h].append(float(v) if v else math.nan)
            except ValueError:
                sys.exit(f"{path}:{n}: field '{h}': expected a number, got '{v}'")
    return {h: np.array(v, dtype=float) for h, v in cols.items()}


def named(spec):
    if "=" in spec:
        name, path = spec.split("=", 1)
    else:
        path = spec
        name = os.path.splitext(os.path.basename(path))[0]
    return name, path


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def interp_on(truth_t, est):
    """Estimate resampled at the truth times inside its span (yaw unwrapped for interpolation)."""
    t = est["t"]
    inside = (truth_t >= t[0]) & (truth_t <= t[-1])
    tt = truth_t[inside]
    out = {"t": tt}
    for c in ("x", "y"):
        out[c] = np.interp(tt, t, est[c])
    out["yaw"] = wrap(np.interp(tt, t, np.unwrap(est["yaw"])))
    for c in ("var_x", "var_y", "var_yaw"):
        if c in est:
            out[c] = np.interp(tt, t, est[c])
    return inside, out


def legend_outside(ax):
    """The legend right of the axes (never over the data); nothing when no artist is labelled."""
    h, lab = ax.get_legend_handles_labels()
    if h:
        ax.legend(h, lab, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                  fontsize=8)


class Writer:
    def __init__(self, out, fmt, dpi):
        self.out, self.fmt, self.dpi, self.written = out, fmt, dpi, []

    def save(self, fig, stem):
        p = os.path.join(self.out, f"{stem}.{self.fmt}")
        fig.savefig(p, dpi=self.dpi, bbox_inches="tight", format=self.fmt)
        plt.close(fig)
        self.written.append(p)


def plot_xy(w, title, truth, cam, ests):
    fig, ax = plt.subplots(figsize=(8, 6))
    if truth is not None:
        ax.plot(truth["x"], truth["y"], label="truth", **TRUTH)
    for i, (name, e) in enumerate(ests):
        ax.plot(e["x"], e["y"], label=name, **style(i))
    if cam is not None and cam["t"].size:
        ax.plot(cam["x"], cam["y"], "+", color="#d55e00", ms=8, mew=1.3, ls="none",
                label="camera fixes", zorder=20)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    legend_outside(ax)
    ax.set_title(f"{title} XY path".strip())
    w.save(fig, "xy")


def plot_pose(w, title, truth, cam, ests):
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    labels = [("x", "x [m]", 1.0), ("y", "y [m]", 1.0), ("yaw", "yaw [deg]", 180 / np.pi)]
    for ax, (c, lab, k) in zip(axes, labels):
        if truth is not None:
            ax.plot(truth["t"], truth[c] * k, label="truth", **TRUTH)
        for i, (name, e) in enumerate(ests):
            ax.plot(e["t"], e[c] * k, label=name, **style(i))
        if cam is not None and cam["t"].size:
            ax.plot(cam["t"], cam[c] * k, "+", color="#d55e00", ms=7, ls="none", label="camera",
                    zorder=20)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    legend_outside(axes[0])
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{title} pose vs time".strip())
    w.save(fig, "pose")


def plot_errors(w, title, truth, ests):
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    units = [("x", "x error [mm]", 1e3, "var_x"), ("y", "y error [mm]", 1e3, "var_y"),
             ("yaw", "yaw error [deg]", 180 / np.pi, "var_yaw")]
    for i, (name, e) in enumerate(ests):
        inside, r = interp_on(truth["t"], e)
        st = style(i)
        for ax, (c, lab, k, var) in zip(axes, units):
            err = r[c] - truth[c][inside]
            if c == "yaw":
                err = wrap(err)
            ax.plot(r["t"], err * k, label=name, **st)
            if var in r:
                s = 3 * np.sqrt(np.maximum(r[var], 0)) * k
                if i == 0:  # the first estimate's band filled, the others' outlined
                    ax.fill_between(r["t"], -s, s, color=st["color"], alpha=0.16, lw=0,
                                    zorder=0)
                else:
                    for b in (-s, s):
                        ax.plot(r["t"], b, color=st["color"], ls=st["ls"], lw=0.7, alpha=0.8,
                                zorder=st["zorder"] - 1)
    for ax, (c, lab, k, var) in zip(axes, units):
        ax.set_ylabel(lab)
        ax.axhline(0, color="k", lw=0.5)
        ax.grid(True, alpha=0.3)
    legend_outside(axes[0])
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{title} error vs truth (bands: +-3 sigma; first estimate shaded)".strip())
    w.save(fig, "errors")


BIAS_FIELDS = [  # column, sd column, panel name, unit, scale to the unit
    ("bx", "sd_bx", "additive bias x", "counts/s", 1.0),
    ("by", "sd_by", "additive bias y", "counts/s", 1.0),
    ("sx", "sd_sx", "scale error x", "%", 100.0),
    ("sy", "sd_sy", "scale error y", "%", 100.0),
]


def plot_bias(w, title, biases):
    """One row per sensor, one column per bias field present in any file."""
    def present(b, c):
        return c in b and b[c].size and not np.all(np.isnan(b[c]))

    fields = [f for f in BIAS_FIELDS if any(present(b, f[0]) for _, b in biases)]
    sensors = sorted({int(s) for _, b in biases for s in b["sensor"][np.isfinite(b["sensor"])]})
    if not fields or not sensors:
        return
    fig, axes = plt.subplots(len(sensors), len(fields),
                             figsize=(3.6 * len(fields) + 1.5, 2.3 * len(sensors) + 0.8),
                             sharex=True, squeeze=False)
    for r, s in enumerate(sensors):
        for c, (col, sd, what, unit, k) in enumerate(fields):
            ax = axes[r][c]
            for i, (name, b) in enumerate(biases):
                if not present(b, col):
                    continue
                m = b["sensor"] == s
                st = style(i)
                ax.plot(b["t"][m], b[col][m] * k, label=name, drawstyle="steps-post", **st)
                if sd in b and not np.all(np.isnan(b[sd][m])):
                    lo, hi = (b[col][m] - 2 * b[sd][m]) * k, (b[col][m] + 2 * b[sd][m]) * k
                    ax.fill_between(b["t"][m], lo, hi, color=st["color"], alpha=0.15, lw=0,
                                    step="post", zorder=0)
            ax.axhline(0, color="k", lw=0.5)
            ax.grid(True, alpha=0.3)
            ax.set_title(f"sensor {s}: {what}", fontsize=9)
            ax.set_ylabel(f"{col} [{unit}]")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    legend_outside(axes[0][-1])
    fig.suptitle(f"{title} OFS bias per sensor (bands: +-2 sd)".strip())
    w.save(fig, "bias")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--truth")
    ap.add_argument("--camera")
    ap.add_argument("--est", action="append", default=[])
    ap.add_argument("--bias", action="append", default=[])
    ap.add_argument("--title", default="")
    ap.add_argument("--format", default="png", choices=["png", "pdf", "svg"],
                    help="file format of the figures (default png)")
    ap.add_argument("--dpi", type=int, default=150, help="resolution of png figures (default 150)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    truth = read_csv(a.truth) if a.truth else None
    cam = read_csv(a.camera) if a.camera else None
    ests = [(n, read_csv(p)) for n, p in map(named, a.est)]
    w = Writer(a.out, a.format, a.dpi)
    plot_xy(w, a.title, truth, cam, ests)
    plot_pose(w, a.title, truth, cam, ests)
    if truth is not None and ests:
        plot_errors(w, a.title, truth, ests)
    biases = [(n, read_csv(p)) for n, p in map(named, a.bias)]
    if biases:
        plot_bias(w, a.title, biases)
    for p in w.written:
        print(p)


if __name__ == "__main__":
    main()
