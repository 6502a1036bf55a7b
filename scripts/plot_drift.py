#!/usr/bin/python3
"""Figures of `ofsfuse drift --out DIR` (run with Debian's /usr/bin/python3, which has matplotlib).

usage: /usr/bin/python3 scripts/plot_drift.py DIR [--out FIGDIR]

Writes FIGDIR (default DIR) /bias.png (bias per sensor over time, +-2 sigma bands, maneuver
classes shaded; not for a selected model without bias states, and a stale one is removed), drift_by_class.png (count loss per metre and per radian per class, 95 % CI),
planner.png (predicted and measured RMS position error vs fix interval, the target line).
"""
import argparse
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

CLASS_COLORS = {"still": "#dddddd", "translation": "#cfe8ff", "rotation": "#ffe0c0",
                "roto-translation": "#f5c6f5"}
CLASSES = ["still", "translation", "rotation", "roto-translation"]


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def num(s):
    return float(s) if s not in ("", None) else math.nan


def shade_segments(ax, segments):
    for seg in segments:
        ax.axvspan(num(seg["t_start"]), num(seg["t_end"]), color=CLASS_COLORS[seg["class"]],
                   lw=0, zorder=0)


def plot_bias(d, figdir):
    rows = read_csv(os.path.join(d, "bias.csv"))
    segs = read_csv(os.path.join(d, "segments.csv")) if os.path.exists(
        os.path.join(d, "segments.csv")) else []
    if not rows:
        stale = os.path.join(figdir, "bias.png")
        if os.path.exists(stale):  # from an earlier run whose selected model had bias states
            os.remove(stale)
            print(f"plot_drift: removed the stale {stale}")
        print("plot_drift: bias.csv is empty (the selected model has no bias states); no bias.png")
        return False
    sensors = sorted({int(r["sensor"]) for r in rows})
    fields = [f for f in ("bx", "by", "sx", "sy") if rows[0].get(f, "") != ""]
    fig, axes = plt.subplots(len(fields), 1, sharex=True, figsize=(10, 2.5 * len(fields)),
                             squeeze=False)
    for ax, f in zip(axes[:, 0], fields):
        shade_segments(ax, segs)
        for i in sensors:
            rr = [r for r in rows if int(r["sensor"]) == i]
            t = [num(r["t"]) for r in rr]
            v = [num(r[f]) for r in rr]
            line, = ax.step(t, v, where="post", label=f"sensor {i}")
            sd_key = "sd_" + f
            if sd_key in rr[0] and rr[0][sd_key] != "":
                sd = [num(r[sd_key]) for r in rr]
                ax.fill_between(t, [a - 2 * s for a, s in zip(v, sd)],
                                [a + 2 * s for a, s in zip(v, sd)], step="post",
                                color=line.get_color(), alpha=0.2)
        unit = "counts/s" if f.startswith("b") else "-"
        ax.set_ylabel(f"{f} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title("bias per sensor (+-2 sigma); background: maneuver class")
    fig.tight_layout()
    fig.savefig(os.path.join(figdir, "bias.png"), dpi=120)
    plt.close(fig)
    return True


def plot_drift_by_class(d, figdir):
    rows = read_csv(os.path.join(d, "drift_by_class.csv"))
    sensors = sorted({int(r["sensor"]) for r in rows})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.8 / max(1, len(sensors))
    for ax, key, label in ((axes[0], "loss_per_m", "lost counts per metre"),
                           (axes[1], "loss_per_rad", "lost counts per radian")):
        for j, i in enumerate(sensors):
            xs, vs, lo, hi = [], [], [], []
            for c, cls in enumerate(CLASSES):
                r = [r for r in rows if int(r["sensor"]) == i and r["class"] == cls]
                if not r or math.isnan(num(r[0][key])):
                    continue
                v = num(r[0][key])
                xs.append(c + (j - (len(sensors) - 1) / 2) * width)
                vs.append(v)
                lo.append(v - num(r[0][key + "_lo"]))
                hi.append(num(r[0][key + "_hi"]) - v)
            ax.bar(xs, vs, width, yerr=[lo, hi], capsize=3, label=f"sensor {i}")
        ax.set_xticks(range(len(CLASSES)))
        ax.set_xticklabels(CLASSES, rotation=15)
        ax.set_ylabel(label)
        ax.axhline(0, color="k", lw=0.5)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("drift rate per maneuver class (95 % CI)")
    fig.tight_layout()
    fig.savefig(os.path.join(figdir, "drift_by_class.png"), dpi=120)
    plt.close(fig)
    return True


def plot_planner(d, figdir):
    rows = read_csv(os.path.join(d, "planner.csv"))
    if not rows:
        print("plot_drift: planner.csv has no rows (no interval kept 3 fixes); no planner.png")
        return False
    target = None
    side = os.path.join(d, "drift.json")
    if os.path.exists(side):
        import json
        with open(side) as f:
            target = json.load(f).get("summary", {}).get("planner", {}).get("target_rms_pos_m")
    x = [num(r["interval_s"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(x, [1e3 * num(r["predicted_rms_pos_m"]) for r in rows], "o-",
            label="predicted (model covariance, all epochs)")
    ax.plot(x, [1e3 * num(r["predicted_at_dropped_rms_pos_m"]) for r in rows], "s--",
            label="predicted at dropped fixes")
    ax.plot(x, [1e3 * num(r["measured_rms_pos_m"]) for r in rows], "^-",
            label="measured at dropped fixes (camera noise removed)")
    if target:
        ax.axhline(1e3 * target, color="r", lw=1, label="target")
    ax.set_xscale("log")
    ax.set_xlabel("fix interval [s]")
    ax.set_ylabel("RMS position error [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("error vs camera fix interval")
    fig.tight_layout()
    fig.savefig(os.path.join(figdir, "planner.png"), dpi=120)
    plt.close(fig)
    return True


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dir")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    figdir = a.out or a.dir
    os.makedirs(figdir, exist_ok=True)
    for name in ("models.csv", "drift_by_class.csv", "planner.csv", "bias.csv"):
        if not os.path.exists(os.path.join(a.dir, name)):
            sys.exit(f"plot_drift: {os.path.join(a.dir, name)} missing (run ofsfuse drift first)")
    written = [name for name, ok in (("bias.png", plot_bias(a.dir, figdir)),
                                     ("drift_by_class.png", plot_drift_by_class(a.dir, figdir)),
                                     ("planner.png", plot_planner(a.dir, figdir))) if ok]
    print(f"plot_drift: wrote {', '.join(written) if written else 'no figure'} in {figdir}")


if __name__ == "__main__":
    main()
