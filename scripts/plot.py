#!/usr/bin/python3
"""Plots of ofsfuse trajectory CSVs (shared/DESIGN.md "Files").

    plot.py --out DIR [--truth truth.csv] [--camera camera.csv] [--est NAME=traj.csv ...]
            [--bias NAME=bias.csv ...] [--title TEXT]

Writes DIR/xy.png (XY path of truth, estimates and camera fixes), DIR/pose.png (x, y, yaw vs time)
and, with --truth, DIR/errors.png (x, y, yaw error of each estimate vs time, with +-3 sigma bands
when the estimate carries covariance). With --bias, DIR/bias.png (bias per sensor vs time, +-2 sd).
Needs Debian's python3-numpy and python3-matplotlib (run with /usr/bin/python3).
"""
import argparse
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        sys.exit(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    cols = {h: [] for h in header}
    for r in rows[1:]:
        if not r:
            continue
        for h, v in zip(header, r):
            v = v.strip()
            cols[h].append(float(v) if v else math.nan)
    return {h: np.array(v) for h, v in cols.items()}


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


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--truth")
    ap.add_argument("--camera")
    ap.add_argument("--est", action="append", default=[])
    ap.add_argument("--bias", action="append", default=[])
    ap.add_argument("--title", default="")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    truth = read_csv(a.truth) if a.truth else None
    cam = read_csv(a.camera) if a.camera else None
    ests = [(n, read_csv(p)) for n, p in map(named, a.est)]
    written = []

    # XY path.
    fig, ax = plt.subplots(figsize=(9, 6))
    if truth is not None:
        ax.plot(truth["x"], truth["y"], "k-", lw=2.0, label="truth")
    for name, e in ests:
        ax.plot(e["x"], e["y"], lw=1.0, label=name)
    if cam is not None:
        ax.plot(cam["x"], cam["y"], "r+", ms=8, label="camera fixes")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(f"{a.title} XY path".strip())
    fig.tight_layout()
    p = os.path.join(a.out, "xy.png")
    fig.savefig(p, dpi=120)
    plt.close(fig)
    written.append(p)

    # x, y, yaw vs time.
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    labels = [("x", "x [m]", 1.0), ("y", "y [m]", 1.0), ("yaw", "yaw [deg]", 180 / np.pi)]
    for ax, (c, lab, k) in zip(axes, labels):
        if truth is not None:
            ax.plot(truth["t"], truth[c] * k, "k-", lw=2.0, label="truth")
        for name, e in ests:
            ax.plot(e["t"], e[c] * k, lw=1.0, label=name)
        if cam is not None:
            ax.plot(cam["t"], cam[c] * k, "r+", ms=7, label="camera")
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{a.title} pose vs time".strip())
    fig.tight_layout()
    p = os.path.join(a.out, "pose.png")
    fig.savefig(p, dpi=120)
    plt.close(fig)
    written.append(p)

    # Errors vs truth, with +-3 sigma bands.
    if truth is not None and ests:
        fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        units = [("x", "x error [mm]", 1e3, "var_x"), ("y", "y error [mm]", 1e3, "var_y"),
                 ("yaw", "yaw error [deg]", 180 / np.pi, "var_yaw")]
        for i, (name, e) in enumerate(ests):
            inside, r = interp_on(truth["t"], e)
            color = f"C{i}"
            for ax, (c, lab, k, var) in zip(axes, units):
                err = r[c] - truth[c][inside]
                if c == "yaw":
                    err = wrap(err)
                ax.plot(r["t"], err * k, color=color, lw=1.0, label=name)
                if var in r:
                    s = 3 * np.sqrt(np.maximum(r[var], 0)) * k
                    ax.fill_between(r["t"], -s, s, color=color, alpha=0.12, lw=0)
                ax.set_ylabel(lab)
        for ax in axes:
            ax.axhline(0, color="k", lw=0.5)
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="best", fontsize=8)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle(f"{a.title} error vs truth (bands: +-3 sigma)".strip())
        fig.tight_layout()
        p = os.path.join(a.out, "errors.png")
        fig.savefig(p, dpi=120)
        plt.close(fig)
        written.append(p)

    # Bias per sensor.
    biases = [(n, read_csv(p)) for n, p in map(named, a.bias)]
    if biases:
        fields = [("bx", "sd_bx", "additive bias [counts/s]"), ("by", "sd_by", ""),
                  ("sx", "sd_sx", "scale error [-]"), ("sy", "sd_sy", "")]
        fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
        for name, b in biases:
            for ax, (c, sd, lab) in zip(axes.flat, fields):
                if c not in b or np.all(np.isnan(b[c])):
                    continue
                for s in sorted(set(b["sensor"].astype(int))):
                    m = b["sensor"] == s
                    line, = ax.plot(b["t"][m], b[c][m], lw=1.0, label=f"{name} s{s}")
                    if sd in b:
                        ax.fill_between(b["t"][m], b[c][m] - 2 * b[sd][m], b[c][m] + 2 * b[sd][m],
                                        color=line.get_color(), alpha=0.15, lw=0)
                ax.set_title(c)
                ax.set_ylabel(lab)
                ax.grid(True, alpha=0.3)
        axes[0][0].legend(fontsize=7)
        fig.suptitle(f"{a.title} OFS bias per sensor (bands: +-2 sd)".strip())
        fig.tight_layout()
        p = os.path.join(a.out, "bias.png")
        fig.savefig(p, dpi=120)
        plt.close(fig)
        written.append(p)

    for p in written:
        print(p)


if __name__ == "__main__":
    main()
