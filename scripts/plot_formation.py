#!/usr/bin/python3
"""Figures of a multi-robot run (docs/multi_robot.md): `ofsfuse run DIR --out OUT` on a folder
with rig_<robot>.yaml files.

    plot_formation.py --run DIR --results OUT --out PLOTS [--format png|pdf|svg] [--dpi N]
                      [--title TEXT] [--html REPORT]

Reads OUT/traj_<robot>.csv (joint), OUT/independent_<robot>.csv, OUT/relative.csv and, when
the folder has them, DIR/truth_<robot>.csv and the fixes (DIR/camera.csv, else OUT/camera.csv,
with the robot column). Writes into PLOTS:
  formation_xy.EXT     every robot's joint path (and truth, fixes) in one XY figure, with the
                       formation's polygon drawn every --snapshot seconds
  relative_errors.EXT  with truth: per pair (from < to) the relative position error |dp| of the
                       joint estimate and of the difference of independent smoothers vs time,
                       and the joint yaw error with its +-3 sigma band (relative.csv covariance)
  formation_shape.EXT  the distance of every pair vs time (joint; truth underneath) and, with
                       truth, its error
  formation_summary.json  per pair the relative xy RMSE recomputed here from relative.csv and the
                       independent trajectories at the truth's epochs (the same quantities as
                       metrics.json, a check that the figures plot what the metrics measure)
and with --html REPORT (png or svg figures) one self-contained page: OUT/metrics.json's relative
and absolute tables (joint against independent smoothers), the figures embedded, the number of
camera-frame corrections and the output files (written to REPORT.tmp, then renamed).
The written files are printed on stdout. Needs Debian's python3-numpy and python3-matplotlib.
Exit 2 with a message naming the file for a missing or malformed input.
"""
import argparse
import base64
import csv
import glob
import html
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
# plot.py sets the backend and the vector-output settings; its palette, truth style, figure
# writer and legend are shared so that one robot's figures and the formation's look alike.
from plot import PALETTE, TRUTH, Writer, legend_outside  # noqa: E402
from report import CSS  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

TEXT_COLUMNS = {"robot", "from", "to"}


def fail(msg):
    print(msg, file=sys.stderr)
    sys.exit(2)


def read_csv(path):
    """Columns by name: floats, except the text columns robot/from/to."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        fail(f"{path}: {e.strerror}")
    if not rows:
        fail(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    cols = {h: [] for h in header}
    for n, r in enumerate(rows[1:], start=2):
        if not r:
            continue
        if len(r) != len(header):
            fail(f"{path}:{n}: expected {len(header)} fields like the header, got {len(r)}")
        for h, v in zip(header, r):
            v = v.strip()
            if h in TEXT_COLUMNS:
                cols[h].append(v)
                continue
            try:
                cols[h].append(float(v))
            except ValueError:
                fail(f"{path}:{n}: field '{h}': expected a number, got '{v}'")
    return {h: (np.array(v, dtype=object) if h in TEXT_COLUMNS else np.array(v, dtype=float))
            for h, v in cols.items()}


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def between(xa, ya, yawa, xb, yb, yawb):
    """b in a's body frame (T_a^-1 T_b)."""
    c, s = np.cos(yawa), np.sin(yawa)
    dx, dy = xb - xa, yb - ya
    return c * dx + s * dy, -s * dx + c * dy, wrap(yawb - yawa)


def at(traj, t):
    """Rows of traj at the times t (within 1e-6 s); index array, -1 where none."""
    idx = np.searchsorted(traj["t"], t - 1e-6)
    idx = np.clip(idx, 0, len(traj["t"]) - 1)
    ok = np.abs(traj["t"][idx] - t) <= 1e-6
    return np.where(ok, idx, -1)


def style(i):
    c, ls = PALETTE[i % len(PALETTE)]
    return {"color": c, "ls": ls, "lw": 1.4}


def plot_xy(w, title, names, joint, truth, fixes, snapshot):
    fig, ax = plt.subplots(figsize=(8, 6))
    for i, n in enumerate(names):
        if n in truth:
            ax.plot(truth[n]["x"], truth[n]["y"], **TRUTH, label="truth" if i == 0 else None)
        ax.plot(joint[n]["x"], joint[n]["y"], label=f"{n} (joint)", zorder=10, **style(i))
        if fixes is not None:
            m = fixes["robot"] == n
            ax.plot(fixes["x"][m], fixes["y"][m], "+", color=style(i)["color"], ms=6, ls="none",
                    label=f"{n} fixes", zorder=20)
    # The formation's polygon every `snapshot` s (joint estimate).
    t0 = joint[names[0]]["t"]
    for ts in np.arange(t0[0], t0[-1] + 1e-9, snapshot):
        pts = []
        for n in names:
            k = int(np.argmin(np.abs(joint[n]["t"] - ts)))
            pts.append((joint[n]["x"][k], joint[n]["y"][k]))
        pts.append(pts[0])
        xs, ys = zip(*pts)
        ax.plot(xs, ys, color="#555555", lw=0.7, ls=":", zorder=5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{title}: every robot (dotted: the formation every {snapshot:g} s)")
    legend_outside(ax)
    w.save(fig, "formation_xy")


def pairs_of(names):
    return [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]


def relative_errors(names, rel, joint, indep, truth):
    """Per pair (a, b): times, joint error (dx, dy, dyaw, var_yaw), independent |dp|."""
    out = {}
    for a, b in pairs_of(names):
        m = (rel["from"] == a) & (rel["to"] == b)
        t = rel["t"][m]
        ia, ib = at(truth[a], t), at(truth[b], t)
        ok = (ia >= 0) & (ib >= 0)
        t, ia, ib = t[ok], ia[ok], ib[ok]
        tx, ty, tyaw = between(truth[a]["x"][ia], truth[a]["y"][ia], truth[a]["yaw"][ia],
                               truth[b]["x"][ib], truth[b]["y"][ib], truth[b]["yaw"][ib])
        ex, ey = rel["x"][m][ok] - tx, rel["y"][m][ok] - ty
        eyaw = wrap(rel["yaw"][m][ok] - tyaw)
        var_yaw = rel["var_yaw"][m][ok] if "var_yaw" in rel else None
        ja, jb = at(indep[a], t), at(indep[b], t)
        ok2 = (ja >= 0) & (jb >= 0)
        ix, iy, _ = between(indep[a]["x"][ja[ok2]], indep[a]["y"][ja[ok2]], indep[a]["yaw"][ja[ok2]],
                            indep[b]["x"][jb[ok2]], indep[b]["y"][jb[ok2]], indep[b]["yaw"][jb[ok2]])
        ind = np.hypot(ix - tx[ok2], iy - ty[ok2])
        out[(a, b)] = {"t": t, "ex": ex, "ey": ey, "eyaw": eyaw, "var_yaw": var_yaw,
                       "t_ind": t[ok2], "ind": ind}
    return out


def plot_relative(w, title, errs):
    n = len(errs)
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.6 * n), squeeze=False, sharex=True)
    for row, ((a, b), e) in enumerate(errs.items()):
        ax = axes[row][0]
        ax.plot(e["t_ind"], 1e3 * e["ind"], label="independent smoothers", **style(1))
        ax.plot(e["t"], 1e3 * np.hypot(e["ex"], e["ey"]), label="joint", **style(0))
        ax.set_ylabel("|dp| [mm]")
        ax.set_title(f"{b} in {a}'s frame: position error")
        if row == 0:
            ax.legend(loc="upper left", fontsize=7)
        ax = axes[row][1]
        ax.plot(e["t"], np.degrees(e["eyaw"]), label="joint", **style(0))
        if e["var_yaw"] is not None:
            s = 3 * np.degrees(np.sqrt(np.maximum(e["var_yaw"], 0.0)))
            ax.fill_between(e["t"], -s, s, color=style(0)["color"], alpha=0.15, lw=0,
                            label="+-3 sigma")
        ax.set_ylabel("yaw error [deg]")
        ax.set_title(f"{b} in {a}'s frame: yaw error")
        if row == 0:
            ax.legend(loc="upper left", fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{title}: relative pose error against truth")
    w.save(fig, "relative_errors")


def plot_shape(w, title, names, joint, truth):
    has_truth = all(n in truth for n in names)
    fig, axes = plt.subplots(2 if has_truth else 1, 1, figsize=(9, 6 if has_truth else 3.5),
                             squeeze=False, sharex=True)
    for i, (a, b) in enumerate(pairs_of(names)):
        t = joint[a]["t"]
        kb = at(joint[b], t)
        ok = kb >= 0
        d = np.hypot(joint[b]["x"][kb[ok]] - joint[a]["x"][ok], joint[b]["y"][kb[ok]] - joint[a]["y"][ok])
        ax = axes[0][0]
        if has_truth:
            ta, tb = at(truth[a], t[ok]), at(truth[b], t[ok])
            good = (ta >= 0) & (tb >= 0)
            dt = np.hypot(truth[b]["x"][tb[good]] - truth[a]["x"][ta[good]],
                          truth[b]["y"][tb[good]] - truth[a]["y"][ta[good]])
            ax.plot(t[ok][good], dt, **TRUTH, label="truth" if i == 0 else None)
            axes[1][0].plot(t[ok][good], 1e3 * (d[good] - dt), label=f"{a}-{b}", **style(i))
        ax.plot(t[ok], d, label=f"{a}-{b} (joint)", **style(i))
    axes[0][0].set_ylabel("distance [m]")
    axes[0][0].set_title(f"{title}: formation shape (distance of every pair)")
    legend_outside(axes[0][0])
    if has_truth:
        axes[1][0].set_ylabel("distance error [mm]")
        legend_outside(axes[1][0])
    axes[-1][0].set_xlabel("t [s]")
    w.save(fig, "formation_shape")


def cells(row, keys, tag="td"):
    return "<tr>" + "".join(f"<{tag}>{html.escape(str(row[k]) if k in row else '-')}</{tag}>"
                            for k in keys) + "</tr>"


def table(table_id, columns, rows):
    """HTML lines of a table: columns (metrics key, heading), one row per metrics entry, floats
    at 3 decimals, '-' for a key the entry lacks."""
    keys = [k for k, _ in columns]
    out = [f'<table id="{table_id}"><thead>' + cells(dict(columns), keys, "th") + "</thead><tbody>"]
    out += [cells({k: (f"{v:.3f}" if isinstance(v, float) else v) for k, v in r.items()}, keys)
            for r in rows]
    return out + ["</tbody></table>"]


def write_html(path, title, names, results, figures, corrections):
    """The formation report (--html): the tables of OUT/metrics.json and the figures."""
    mp = os.path.join(results, "metrics.json")
    metrics = None
    if os.path.isfile(mp):
        try:
            with open(mp, encoding="utf-8") as f:
                metrics = json.load(f)
        except (OSError, ValueError) as e:
            fail(f"{mp}: {e}")
    p = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
         f"<title>ofsfuse formation report: {html.escape(title)}</title>",
         f"<style>{CSS}</style></head><body>",
         f"<h1>Formation report: {html.escape(title)}</h1>",
         f"<p>{len(names)} robots ({html.escape(', '.join(names))}), one joint smoother with a "
         f"camera-to-ground correction per frame ({corrections} frames), compared with each robot "
         "smoothed alone (independent).</p>"]
    if metrics is None:
        p.append("<p>No truth in the run folder: no error tables (metrics.json).</p>")
    else:
        p.append("<h2>Relative poses (<code>to</code> in the <code>from</code> robot's frame)</h2>")
        p += table("relative", [
            ("from", "from"), ("to", "to"), ("epochs", "epochs"),
            ("relative_rmse_xy_mm", "joint xy RMSE mm"),
            ("independent_relative_rmse_xy_mm", "independent xy RMSE mm"),
            ("ratio_xy", "joint / independent"), ("relative_rmse_yaw_deg", "joint yaw RMSE deg"),
            ("independent_relative_rmse_yaw_deg", "independent yaw RMSE deg"),
            ("relative_nees", "NEES (3)"), ("ekf_rts_relative_rmse_xy_mm", "EKF+RTS xy RMSE mm"),
            ("kf_relative_rmse_xy_mm", "thesis KF xy RMSE mm")], metrics.get("pairs", []))
        p.append("<h2>Absolute poses</h2>")
        p += table("absolute", [
            ("robot", "robot"), ("absolute_rmse_xy_mm", "joint xy RMSE mm"),
            ("independent_absolute_rmse_xy_mm", "independent xy RMSE mm"),
            ("absolute_rmse_yaw_deg", "joint yaw RMSE deg"),
            ("independent_absolute_rmse_yaw_deg", "independent yaw RMSE deg"),
            ("absolute_nees", "NEES (3)"), ("ekf_rts_absolute_rmse_xy_mm", "EKF+RTS xy RMSE mm"),
            ("kf_absolute_rmse_xy_mm", "thesis KF xy RMSE mm")], metrics.get("robots", []))
    p.append("<h2>Figures</h2>")
    out_dir = os.path.dirname(os.path.abspath(path))
    for f in figures:
        ext = os.path.splitext(f)[1]
        if ext not in (".png", ".svg"):
            continue
        with open(f, "rb") as fh:
            data = base64.b64encode(fh.read()).decode("ascii")
        mime = "image/png" if ext == ".png" else "image/svg+xml"
        rel = os.path.relpath(f, out_dir)
        stem = os.path.splitext(os.path.basename(f))[0]
        p.append(f'<figure id="{html.escape(stem)}"><img alt="{html.escape(stem)}" '
                 f'src="data:{mime};base64,{data}"><figcaption><a href="{html.escape(rel)}">'
                 f"{html.escape(rel)}</a></figcaption></figure>")
    me = os.path.basename(path)
    files = sorted({f for f in os.listdir(results)
                    if os.path.isfile(os.path.join(results, f)) and not f.endswith(".tmp")}
                   | ({me} if os.path.abspath(os.path.dirname(path)) == os.path.abspath(results)
                      else set()))
    rel_results = os.path.relpath(results, out_dir)
    p.append("<p>Output files: " + ", ".join(
        f'<a href="{html.escape(os.path.normpath(os.path.join(rel_results, f)))}">{html.escape(f)}</a>'
        for f in files) + "</p></body></html>")
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write("\n".join(p) + "\n")
    os.replace(tmp, path)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", required=True, help="the multi-robot run folder (rig_<robot>.yaml)")
    p.add_argument("--results", required=True, help="the folder `ofsfuse run` wrote (OUT)")
    p.add_argument("--out", required=True, help="folder for the figures (created)")
    p.add_argument("--format", default="png", choices=["png", "pdf", "svg"])
    p.add_argument("--dpi", type=int, default=150)
    p.add_argument("--title", default="formation")
    p.add_argument("--snapshot", type=float, default=10.0, help="s between formation polygons")
    p.add_argument("--html", help="also write this self-contained report page (png or svg)")
    a = p.parse_args()
    if a.html and a.format == "pdf":
        fail("--html embeds the figures: use --format png or svg")
    names = sorted(os.path.basename(f)[4:-5] for f in glob.glob(os.path.join(a.run, "rig_*.yaml")))
    if len(names) < 2:
        fail(f"{a.run}: fewer than two rig_<robot>.yaml files (not a multi-robot folder)")
    joint = {n: read_csv(os.path.join(a.results, f"traj_{n}.csv")) for n in names}
    indep = {n: read_csv(os.path.join(a.results, f"independent_{n}.csv")) for n in names}
    rel = read_csv(os.path.join(a.results, "relative.csv"))
    truth = {n: read_csv(os.path.join(a.run, f"truth_{n}.csv")) for n in names
             if os.path.isfile(os.path.join(a.run, f"truth_{n}.csv"))}
    fixes = None
    for f in (os.path.join(a.run, "camera.csv"), os.path.join(a.results, "camera.csv")):
        if os.path.isfile(f):
            fixes = read_csv(f)
            if "robot" not in fixes:
                fail(f"{f}: no robot column (a multi-robot camera.csv, docs/file_formats.md)")
            break
    os.makedirs(a.out, exist_ok=True)
    w = Writer(a.out, a.format, a.dpi)
    plot_xy(w, a.title, names, joint, truth, fixes, a.snapshot)
    summary = {"pairs": []}
    if len(truth) == len(names):
        errs = relative_errors(names, rel, joint, indep, truth)
        plot_relative(w, a.title, errs)
        for (fa, fb), e in errs.items():
            summary["pairs"].append({
                "from": fa, "to": fb, "epochs": int(e["t"].size),
                "relative_rmse_xy_mm": 1e3 * math.sqrt(np.mean(e["ex"] ** 2 + e["ey"] ** 2)),
                "independent_relative_rmse_xy_mm": 1e3 * math.sqrt(np.mean(e["ind"] ** 2))})
    plot_shape(w, a.title, names, joint, truth)
    sp = os.path.join(a.out, "formation_summary.json")
    with open(sp, "w") as f:
        json.dump(summary, f, indent=1)
    w.written.append(sp)
    if a.html:
        corr = os.path.join(a.results, "camera_correction.csv")
        n_corr = read_csv(corr)["t"].size if os.path.isfile(corr) else 0
        write_html(a.html, a.title, names, a.results, w.written, n_corr)
        w.written.append(a.html)
    for f in w.written:
        print(f)


if __name__ == "__main__":
    main()
