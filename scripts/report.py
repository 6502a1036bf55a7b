#!/usr/bin/python3
"""The report of `ofsfuse run`: one self-contained HTML page with the figures embedded as PNG.

    report.py --data OUT/report_data.json --out OUT/report.html
    report.py --check OUT/report.html        # parse a report, print its tables, images, links

--data is written by the run's report stage (pipeline/run.cc): paths of the trajectories, bias
files, the KF's OFS track and resets, the metrics, the drift summary and the warnings. Figures
(also saved as PNG next to the report, in the data's figures_dir), in the seed thesis' style:
  xy.png         XY path: truth, the estimators, camera fixes (outliers circled)
  pose.png       x, y, yaw vs time
  errors.png     x, y, yaw error vs time with +-3 sigma bands (against truth), or the errors at
                 the held-out camera fixes (cross-validation) with the smoother's +-3 sigma band
                 widened by the fix's own sigma
  nees.png       NEES of each estimator with a covariance over time (against truth), with the
                 chi2(3) 95 % band of one epoch and the expected value 3; without truth the NIS
                 at the held-out fixes
  fixes.png      per camera fix: the smoother's residual (mm, deg) and NIS, the EKF's
                 innovation NIS, against the chi2(3) 99 % bound and each gate; gated and
                 outlier fixes marked
  bias.png       OFS bias per sensor and field (smoother +-3 sigma, EKF dashed)
  ofs_drift.png  the OFS pose error of the thesis KF's OFS track (sawtooth: re-anchored at each
                 fix; with truth) and the bias found at each reset (seed eqs. 5.20-5.21)
Each estimator has its own colour (colour-blind safe) and line style (solid, dashed, dash-dot), so
the figures survive greyscale printing; legends sit outside the data. The page also has the fix
table (every gated or outlier fix, all fixes folded) and a provenance block (version, date,
command, every option of every estimator, the model settings side by side with the ones that
differ between estimators highlighted).
--check prints JSON {"tables": [[[cell, ...], ...], ...], "images": [src...], "links": [href...],
"errors": [...]} where errors lists unbalanced tags. Needs Debian's python3-matplotlib and
python3-numpy: run with /usr/bin/python3.
"""
import argparse
import base64
import csv
import html
import html.parser
import io
import json
import math
import os
import sys


def read_csv(path):
    import numpy as np
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise SystemExit(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    cols = {h: [] for h in header}
    for r in rows[1:]:
        if not r:
            continue
        for h, v in zip(header, r):
            v = v.strip()
            try:
                cols[h].append(float(v) if v else math.nan)
            except ValueError:
                cols[h].append(v)
    out = {}
    for h, v in cols.items():
        try:
            out[h] = np.array(v, dtype=float)
        except (TypeError, ValueError):
            out[h] = np.array(v, dtype=object)
    return out


def wrap(a):
    import numpy as np
    return (a + np.pi) % (2 * np.pi) - np.pi


COV_COLS = ("var_x", "cov_xy", "cov_xyaw", "var_y", "cov_yyaw", "var_yaw")


def resample(t_ref, est, cols=("x", "y", "yaw") + COV_COLS):
    """est at t_ref inside its span (yaw unwrapped for interpolation); the mask of t_ref used."""
    import numpy as np
    t = est["t"]
    inside = (t_ref >= t[0]) & (t_ref <= t[-1])
    tt = t_ref[inside]
    out = {"t": tt}
    for c in cols:
        if c not in est:
            continue
        if c == "yaw":
            out[c] = wrap(np.interp(tt, t, np.unwrap(est[c])))
        else:
            out[c] = np.interp(tt, t, est[c])
    return inside, out


def align_yaw(t, yaw, ref_t, ref_yaw):
    """yaw shifted by multiples of 2 pi, point by point, to lie within pi of the (unwrapped)
    reference at the same time: continuous curves for plotting instead of jumps at +-pi."""
    import numpy as np
    r = np.interp(t, ref_t, ref_yaw)
    return yaw + 2 * np.pi * np.round((r - yaw) / (2 * np.pi))


# Per estimator: colour (Okabe-Ito, colour-blind safe; dark blue / orange / green differ in grey
# too), line style (solid / dashed / dash-dot: what survives greyscale), width and drawing order
# (the smoother on top, so the EKF's line cannot hide it), and how its +-3 sigma band is drawn
# (the smoother's filled, the others' as outlines in their own line style).
STYLE = {
    "smoother": {"color": "#0b3d91", "ls": "-", "lw": 1.5, "z": 5, "band": "fill"},
    "ekf_rts": {"color": "#e69f00", "ls": "--", "lw": 1.3, "z": 4, "band": "line"},
    "thesis_kf": {"color": "#009e73", "ls": "-.", "lw": 1.1, "z": 3, "band": "line"},
}
TRUTH = {"color": "#9a9a9a", "ls": "-", "lw": 3.0, "z": 1}
OTHER = {"color": "#cc79a7", "ls": ":", "lw": 1.1, "z": 2, "band": "line"}


def style(name):
    return STYLE.get(name, OTHER)


def line_kw(name):
    st = style(name)
    return {"color": st["color"], "ls": st["ls"], "lw": st["lw"], "zorder": st["z"]}


def band(ax, t, lo, hi, name):
    """The +-3 sigma band of estimator `name` (its style: filled or outlined)."""
    st = style(name)
    if st.get("band") == "fill":
        ax.fill_between(t, lo, hi, color=st["color"], alpha=0.16, lw=0, zorder=st["z"] - 3)
    else:
        for b in (lo, hi):
            ax.plot(t, b, color=st["color"], ls=st["ls"], lw=0.7, alpha=0.8, zorder=st["z"] - 2)


def legend_outside(ax, **kw):
    """The legend to the right of the axes, never over the data (savefig's tight box keeps it)."""
    h, lab = ax.get_legend_handles_labels()
    if h:
        ax.legend(h, lab, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                  fontsize=8, **kw)


def png(fig, path):
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    data = buf.getvalue()
    with open(path, "wb") as f:
        f.write(data)
    return data


def figures(d):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    os.makedirs(d["figures_dir"], exist_ok=True)
    truth = read_csv(d["truth"]) if d.get("truth") else None
    cam = read_csv(d["camera"])
    has_cam = cam["t"].size > 0
    ests = [(e, read_csv(e["traj"])) for e in d["estimators"]]
    out = []
    deg = 180.0 / np.pi

    # Outlier fixes according to the smoother's per-fix residual.
    outl = None
    if d.get("smooth_fixes") and os.path.exists(d["smooth_fixes"]):
        sf = read_csv(d["smooth_fixes"])
        if sf["t"].size:
            outl = sf["t"][sf["outlier"] > 0.5]

    # 1. XY path.
    fig, ax = plt.subplots(figsize=(9, 6.5))
    if truth is not None:
        ax.plot(truth["x"], truth["y"], color=TRUTH["color"], lw=TRUTH["lw"], zorder=1,
                label="truth")
    for e, tr in ests:
        ax.plot(tr["x"], tr["y"], label=e["label"], **line_kw(e["name"]))
    if has_cam:
        ax.plot(cam["x"], cam["y"], "r+", ms=9, mew=1.5, label="camera fixes")
        ax.plot(cam["x"][:1], cam["y"][:1], "ro", ms=6, mfc="none", label="first fix")
        if outl is not None and outl.size:
            m = np.isin(cam["t"], outl)
            ax.plot(cam["x"][m], cam["y"][m], "o", ms=14, mfc="none", mec="m", mew=1.5,
                    label="outlier fixes")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    legend_outside(ax)
    ax.set_title("XY path")
    fig.tight_layout()
    out.append(("xy.png", "XY path of the robot: truth (when known), the three estimators and "
                "the camera fixes.", png(fig, os.path.join(d["figures_dir"], "xy.png"))))
    plt.close(fig)

    # 2. x, y, yaw vs time; yaw unwrapped along the reference (truth, else the smoother).
    ref = truth if truth is not None else ests[0][1]
    ref_t, ref_yaw = ref["t"], np.unwrap(ref["yaw"])

    def series(tr, c):
        if c != "yaw":
            return tr[c]
        return align_yaw(tr["t"], tr["yaw"], ref_t, ref_yaw)

    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for ax, (c, lab, k) in zip(axes, [("x", "x [m]", 1), ("y", "y [m]", 1),
                                      ("yaw", "yaw [deg]", deg)]):
        if truth is not None:
            ax.plot(truth["t"], series(truth, c) * k, color=TRUTH["color"], lw=TRUTH["lw"],
                    zorder=1, label="truth")
        for e, tr in ests:
            ax.plot(tr["t"], series(tr, c) * k, label=e["label"], **line_kw(e["name"]))
        if has_cam:
            ax.plot(cam["t"], series(cam, c) * k, "r+", ms=8, label="camera")
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    legend_outside(axes[0])
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("pose vs time")
    fig.tight_layout()
    out.append(("pose.png", "x, y and yaw against time.",
                png(fig, os.path.join(d["figures_dir"], "pose.png"))))
    plt.close(fig)

    # 3. Errors with +-3 sigma bands.
    units = [("x", "x error [mm]", 1e3, "var_x"), ("y", "y error [mm]", 1e3, "var_y"),
             ("yaw", "yaw error [deg]", deg, "var_yaw")]
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    if truth is not None:
        for e, tr in ests:
            inside, r = resample(truth["t"], tr)
            for ax, (c, lab, k, var) in zip(axes, units):
                err = r[c] - truth[c][inside]
                if c == "yaw":
                    err = wrap(err)
                ax.plot(r["t"], err * k, label=e["label"], **line_kw(e["name"]))
                if var in r:
                    s = 3 * np.sqrt(np.maximum(r[var], 0)) * k
                    band(ax, r["t"], -s, s, e["name"])
        title = "error vs truth (bands: +-3 sigma of each estimator's covariance)"
        caption = ("Error of each estimator against truth with its own +-3 sigma band (the "
                   "smoother's shaded, the others' as thin lines in the estimator's line style). "
                   "The thesis KF's covariance is, as published, overconfident.")
    else:
        cv = read_csv(d["cv_errors"])
        smooth = dict(ests[0][1])
        used = cv["used"] > 0.5 if "used" in cv else np.ones(cv["t"].size, bool)
        markers = {"smoother": "o", "ekf_rts": "s", "thesis_kf": "^"}
        for i, (e, _) in enumerate(ests):
            m = cv["estimator"] == e["name"]
            col = style(e["name"])["color"]
            mk = markers.get(e["name"], "D")
            for ax, (c, lab, k, var) in zip(axes, units):
                t = cv["t"][m].astype(float)
                v = cv["e" + c][m].astype(float) * k
                u = used[m]
                ax.plot(t[u], v[u], mk, ms=4, color=col, label=e["label"])
                ax.plot(t[~u], v[~u], mk, ms=7, mfc="none", mec=col)
        if np.any(~used):
            axes[0].plot([], [], "o", ms=7, mfc="none", mec="grey",
                         label="at outlier fixes (not in the table)")
        # The smoother's band at the fixes, widened by each fix's own variance.
        inside, r = resample(cam["t"], smooth)
        for ax, (c, lab, k, var) in zip(axes, units):
            v = r.get(var, np.zeros_like(r["t"]))
            if var in cam:
                v = v + cam[var][inside]
            s = 3 * np.sqrt(np.maximum(v, 0)) * k
            ax.fill_between(r["t"], -s, s, color=STYLE["smoother"]["color"], alpha=0.16, lw=0,
                            step="mid")
            # Errors span orders of magnitude (outlier fixes, the KF's drift): linear inside the
            # smoother's typical band, logarithmic outside.
            # The threshold: the power of ten at or above the median 1 sigma (clean ticks).
            if s.size and np.median(s) > 0:
                lt = 10.0 ** np.ceil(np.log10(np.median(s) / 3.0))
                ax.set_yscale("symlog", linthresh=float(lt))
        title = ("error at the held-out camera fixes (band: smoother +-3 sigma incl. the fix's; "
                 "log scale outside it)")
        caption = ("No truth: each estimator was run without the fix (its fold) and compared "
                   "there; the error includes the fix's own noise. Shaded: the smoother's "
                   "+-3 sigma combined with the fix's.")
    for ax, (c, lab, k, var) in zip(axes, units):
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    legend_outside(axes[0])
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    out.append(("errors.png", caption, png(fig, os.path.join(d["figures_dir"], "errors.png"))))
    plt.close(fig)

    out.append(nees_figure(d, truth, ests, plt, np))
    out.append(fixes_figure(d, plt, np))

    # 4. Bias per sensor.
    biases = [(e, read_csv(e["bias"])) for e in d["estimators"] if e.get("bias")]
    fields = []
    for f in ("bx", "by", "sx", "sy"):
        if any(f in b and b[f].size and not np.all(np.isnan(b[f])) for _, b in biases):
            fields.append(f)
    sensors = d.get("sensors", [])
    n_s = max(1, len(sensors))
    nrows = max(1, len(fields))
    fig, axes = plt.subplots(nrows, n_s, figsize=(4 * n_s, 2.6 * nrows + 0.8), sharex=True,
                             squeeze=False)
    for j in range(n_s):
        for i, f in enumerate(fields):
            ax = axes[i][j]
            scale = 100.0 if f.startswith("s") else 1.0
            for e, b in biases:
                if f not in b:
                    continue
                m = b["sensor"] == j
                col = style(e["name"])["color"]
                ax.plot(b["t"][m], b[f][m] * scale, label=e["label"], **line_kw(e["name"]))
                sd = "sd_" + f
                if e["name"] == "smoother" and sd in b and not np.all(np.isnan(b[sd][m])):
                    ax.fill_between(b["t"][m], (b[f][m] - 3 * b[sd][m]) * scale,
                                    (b[f][m] + 3 * b[sd][m]) * scale, color=col, alpha=0.15,
                                    lw=0, step="post")
            ax.axhline(0, color="k", lw=0.5)
            ax.grid(True, alpha=0.3)
            name = sensors[j] if j < len(sensors) else f"s{j}"
            unit = "[%]" if f.startswith("s") else "[counts/s]"
            ax.set_title(f"{name}: {f} {unit}", fontsize=9)
    if fields:
        legend_outside(axes[0][-1])
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("OFS bias per sensor (smoother +-3 sigma; EKF dashed)")
    fig.tight_layout()
    out.append(("bias.png", "Bias states per sensor: scale error in % (lost counts) and/or "
                "additive bias in counts/s.", png(fig, os.path.join(d["figures_dir"], "bias.png"))))
    plt.close(fig)

    # 5. OFS error and drift (seed style): the OFS track's error and the bias at each reset.
    resets = read_csv(d["kf_resets"])
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    if truth is not None:
        track = read_csv(d["kf_ofs_track"])
        inside, r = resample(truth["t"], track)
        ep = np.hypot(r["x"] - truth["x"][inside], r["y"] - truth["y"][inside])
        ey = wrap(r["yaw"] - truth["yaw"][inside])
        axes[0].plot(r["t"], ep * 1e3, color="C3", lw=1.0, label="OFS track error vs truth")
        axes[1].plot(r["t"], ey * deg, color="C3", lw=1.0, label="OFS track error vs truth")
    if resets["t"].size:
        bxy = np.hypot(resets["bias_x"], resets["bias_y"])
        axes[0].stem(resets["t"], bxy * 1e3, linefmt="C4-", markerfmt="C4o", basefmt=" ",
                     label="bias at reset |S_OFS - S_CAM|")
        axes[1].stem(resets["t"], resets["bias_yaw"] * deg, linefmt="C4-", markerfmt="C4o",
                     basefmt=" ", label="bias at reset (yaw)")
    axes[0].set_ylabel("position [mm]")
    axes[1].set_ylabel("yaw [deg]")
    for ax in axes:
        ax.axhline(0, color="k", lw=0.5)
        ax.grid(True, alpha=0.3)
        legend_outside(ax)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("OFS drift: dead-reckoned OFS pose re-anchored at each camera fix")
    fig.tight_layout()
    out.append(("ofs_drift.png", "The thesis KF's OFS pose (its measurement) drifts between "
                "fixes; the stems are the bias removed at each reset (seed eqs. 5.20-5.21).",
                png(fig, os.path.join(d["figures_dir"], "ofs_drift.png"))))
    plt.close(fig)
    return out


def chi2_bounds(d):
    c = d.get("chi2") or {}
    lo, hi = c.get("band_95", [0.2158, 9.3484])
    return float(lo), float(hi), float(c.get("expected", 3.0)), float(c.get("p99", 11.3449))


def nees_figure(d, truth, ests, plt, np):
    """NEES over time (truth) or NIS at the held-out fixes (no truth), with the chi2(3) band of
    one epoch and the expected value."""
    lo, hi, expected, _ = chi2_bounds(d)
    fig, ax = plt.subplots(figsize=(10, 4.2))
    drawn = 0
    if truth is not None:
        for e, tr in ests:
            if not all(c in tr for c in COV_COLS):
                continue
            inside, r = resample(truth["t"], tr)
            err = np.stack([r["x"] - truth["x"][inside], r["y"] - truth["y"][inside],
                            wrap(r["yaw"] - truth["yaw"][inside])], axis=1)
            P = np.empty((err.shape[0], 3, 3))
            for k, (i, j) in enumerate([(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]):
                P[:, i, j] = P[:, j, i] = r[COV_COLS[k]]
            ok = np.all(np.isfinite(P.reshape(-1, 9)), axis=1) & (np.linalg.det(P) > 0)
            nees = np.full(err.shape[0], np.nan)
            nees[ok] = np.einsum("ni,ni->n", err[ok],
                                 np.linalg.solve(P[ok], err[ok][:, :, None])[:, :, 0])
            nees = np.maximum(nees, 1e-6)
            ax.plot(r["t"], nees, label=f"{e['label']} (mean {np.nanmean(nees):.2f})",
                    **line_kw(e["name"]))
            drawn += 1
        what = "NEES (3-DoF) against truth"
        caption = (f"NEES of each estimator with a covariance at every epoch (log scale); shaded: "
                   f"the chi2(3) 95 % band of one epoch [{lo:.2f}, {hi:.2f}], dotted: the "
                   f"expected value {expected:g}. Consecutive epochs are correlated: the band "
                   "shows where one epoch's value should lie, the fraction inside over a "
                   "single run is not a test (that needs seeds, DESIGN.md \"Consistency\").")
    else:
        cv = read_csv(d["cv_errors"])
        markers = {"smoother": "o", "ekf_rts": "s", "thesis_kf": "^"}
        for e, _ in ests:
            m = cv["estimator"] == e["name"]
            if not np.any(m):
                continue
            nis = np.maximum(cv["nis"][m].astype(float), 1e-6)
            st = style(e["name"])
            ax.plot(cv["t"][m].astype(float), nis, markers.get(e["name"], "D"), ms=4,
                    color=st["color"], label=f"{e['label']} (mean {np.nanmean(nis):.2f})",
                    zorder=st["z"])
            drawn += 1
        what = "NIS at the held-out camera fixes"
        caption = (f"No truth: the NIS of each estimator at the fixes it did not use (its "
                   f"covariance plus the fix's). Shaded: the chi2(3) 95 % band of one fix "
                   f"[{lo:.2f}, {hi:.2f}]; dotted: the expected value {expected:g}.")
    ax.axhspan(lo, hi, color="#bbbbbb", alpha=0.35, lw=0, zorder=0,
               label=f"chi2(3) 95 % band [{lo:.2f}, {hi:.2f}]")
    ax.axhline(expected, color="k", ls=":", lw=1.0, zorder=1, label=f"expected {expected:g}")
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(what.split(" ")[0])
    ax.grid(True, alpha=0.3, which="both")
    legend_outside(ax)
    ax.set_title(what + ("" if drawn else " (no estimator with a covariance)"))
    data = png(fig, os.path.join(d["figures_dir"], "nees.png"))
    plt.close(fig)
    return ("nees.png", caption, data)


def fix_rows(d):
    """The per-fix tables of the smoother and the EKF, joined on t: {t: {...}} (sorted)."""
    rows = {}
    sf_path, ef_path = d.get("smooth_fixes"), d.get("ekf_fixes")
    if sf_path and os.path.exists(sf_path):
        sf = read_csv(sf_path)
        nis = sf["nis"] if "nis" in sf else sf["r_sigma"] ** 2
        gated = sf["gated"] if "gated" in sf else sf["t"] * 0
        for i in range(sf["t"].size):
            rows.setdefault(round(float(sf["t"][i]), 9), {}).update({
                "t": float(sf["t"][i]), "s_exy_m": math.hypot(sf["ex"][i], sf["ey"][i]),
                "s_eyaw_rad": float(sf["eyaw"][i]), "s_nis": float(nis[i]),
                "s_status": "gated" if gated[i] > 0.5 else (
                    "outlier" if sf["outlier"][i] > 0.5 else "used")})
    if ef_path and os.path.exists(ef_path):
        ef = read_csv(ef_path)
        for i in range(ef["t"].size):
            rows.setdefault(round(float(ef["t"][i]), 9), {"t": float(ef["t"][i])}).update({
                "e_nis": float(ef["nis"][i]), "e_status": str(ef["use"][i])})
    return [rows[k] for k in sorted(rows)]


def fixes_figure(d, plt, np):
    """Per fix: NIS of the smoother (after the solve) and of the EKF (innovation) against the
    chi2(3) 99 % bound and the gates; the smoother's residual in mm and deg."""
    rows = fix_rows(d)
    _, _, expected, p99 = chi2_bounds(d)
    gates = d.get("gates") or {}
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True,
                             gridspec_kw={"height_ratios": [2, 1, 1]})
    ax = axes[0]

    def col(key, status=None, which=None):
        return np.array([r.get(key, math.nan) for r in rows
                         if status is None or r.get(which) in status], dtype=float)

    for name, key, st_key, label in (("smoother", "s_nis", "s_status", "smoother (residual)"),
                                     ("ekf_rts", "e_nis", "e_status", "EKF (innovation)")):
        sty = style(name)
        t, v = col("t"), col(key)
        m = np.isfinite(v)
        if not np.any(m):
            continue
        v = np.maximum(v, 1e-6)
        ax.plot(t[m], v[m], marker="o" if name == "smoother" else "s", ms=3.5, ls=sty["ls"],
                lw=0.8, color=sty["color"], zorder=sty["z"], label=label)
        for status, mk, lab in ((("gated", "reinit"), "X", "gated"), (("outlier",), "o",
                                                                       "outlier")):
            tg = col("t", status, st_key)
            vg = np.maximum(col(key, status, st_key), 1e-6)
            if tg.size:
                ax.plot(tg, vg, mk, ms=11, mfc="none" if mk == "o" else sty["color"],
                        mec="k", mew=1.2, ls="none", zorder=8,
                        label=f"{label}: {lab} ({tg.size})")
    ax.axhline(p99, color="k", ls="--", lw=0.9, label=f"chi2(3) 99 % ({p99:.2f})")
    ax.axhline(expected, color="k", ls=":", lw=0.9, label=f"expected {expected:g}")
    for key, name, lab in (("smoother_nis", "smoother", "smoother gate"),
                           ("ekf_rts_nis", "ekf_rts", "EKF gate")):
        if gates.get(key):
            ax.axhline(gates[key], color=style(name)["color"], ls=(0, (1, 2)), lw=1.4,
                       label=f"{lab} ({gates[key]:g})")
    ax.set_yscale("log")
    ax.set_ylabel("NIS")
    for a, key, k, lab in ((axes[1], "s_exy_m", 1e3, "|residual xy| [mm]"),
                           (axes[2], "s_eyaw_rad", 180.0 / math.pi, "residual yaw [deg]")):
        t, v = col("t"), col(key) * k
        sty = style("smoother")
        a.plot(t, v, marker="o", ms=3.5, lw=0.8, color=sty["color"], ls=sty["ls"],
               label="smoother")
        for status, mk in ((("gated",), "X"), (("outlier",), "o")):
            tg, vg = col("t", status, "s_status"), col(key, status, "s_status") * k
            if tg.size:
                a.plot(tg, vg, mk, ms=11, mfc="none" if mk == "o" else sty["color"], mec="k",
                       mew=1.2, ls="none", zorder=8, label=status[0])
        a.axhline(0, color="k", lw=0.5)
        a.set_ylabel(lab)
    for a in axes:
        a.grid(True, alpha=0.3)
        legend_outside(a)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("camera fixes: NIS and residuals (X gated, o outlier)")
    data = png(fig, os.path.join(d["figures_dir"], "fixes.png"))
    plt.close(fig)
    return ("fixes.png", "Per camera fix: the smoother's NIS (squared whitened residual after the "
            "solve; a gated fix's is that of a fix it did not use) and the EKF's innovation NIS "
            "before its update, against the chi2(3) 99 % bound and each estimator's gate; below, "
            "the smoother's residual. X: gated, o: outlier (above the robust loss' knee).", data)


def fix_table(d):
    rows = fix_rows(d)
    if not rows:
        return "<p>No per-fix table (no fixes).</p>"
    deg = 180.0 / math.pi
    flagged = [r for r in rows
               if r.get("s_status") in ("gated", "outlier") or r.get("e_status") in ("gated",
                                                                                        "reinit")]

    def table(rs, ident):
        h = [f'<table class="fixes" id="{ident}"><thead><tr><th>t<br><small>s</small></th>'
             "<th>smoother |e_xy|<br><small>mm</small></th><th>smoother e_yaw<br><small>deg"
             "</small></th><th>smoother NIS</th><th>smoother</th><th>EKF NIS</th><th>EKF</th>"
             "</tr></thead><tbody>"]
        for r in rs:
            cls = ' class="flag"' if r in flagged else ""
            h.append(f"<tr{cls}><td>{r['t']:.3f}</td><td>{cell(r.get('s_exy_m'), 1e3, 2)}</td>"
                     f"<td>{cell(r.get('s_eyaw_rad'), deg, 3)}</td>"
                     f"<td>{cell(r.get('s_nis'), 1, 2)}</td>"
                     f"<td>{html.escape(r.get('s_status', '-'))}</td>"
                     f"<td>{cell(r.get('e_nis'), 1, 2)}</td>"
                     f"<td>{html.escape(r.get('e_status', '-'))}</td></tr>")
        h.append("</tbody></table>")
        return "".join(h)

    _, _, expected, p99 = chi2_bounds(d)
    gates = d.get("gates") or {}
    n_sg = sum(r.get("s_status") == "gated" for r in rows)
    n_so = sum(r.get("s_status") == "outlier" for r in rows)
    n_eg = sum(r.get("e_status") in ("gated", "reinit") for r in rows)
    p = [f"<p>{len(rows)} fixes. Smoother: {n_sg} gated (NIS above "
         f"{cell(gates.get('smoother_nis'), 1, 0)}), {n_so} outliers (NIS above "
         f"{cell(gates.get('smoother_outlier_nis'), 1, 0)}); EKF: {n_eg} gated (innovation NIS "
         f"above {cell(gates.get('ekf_rts_nis'), 1, 0)}). A consistent fit has NIS ~ chi2(3): "
         f"mean {expected:g}, 99 % below {p99:.2f}.</p>"]
    if flagged:
        p.append("<p>Gated and outlier fixes:</p>" + table(flagged, "flagged_fixes"))
    else:
        p.append("<p>No fix gated or flagged as an outlier.</p>")
    p.append(f"<details><summary>all {len(rows)} fixes</summary>{table(rows, 'all_fixes')}"
             "</details>")
    return "".join(p)


def comparison_notes(d):
    """Under the comparison table: the fixes each estimator gated, and where the estimators'
    models differ (the full lists: the fix table and the provenance)."""
    gated = {}
    for g in d.get("gated_fixes", []):
        gated.setdefault(g["estimator"], []).append(g)
    labels = {"smoother": "smoother", "ekf_rts": "EKF + RTS"}
    parts = []
    for name in ("smoother", "ekf_rts"):
        gs = gated.get(name, [])
        ts = ", ".join(f"{g['t']:.2f} s" for g in gs[:8]) + (" ..." if len(gs) > 8 else "")
        parts.append(f"{labels[name]} {len(gs)}" + (f" (t = {ts})" if gs else ""))
    p = [f'<p class="notes">Camera fixes gated: {"; ".join(parts)}; the thesis KF gates none '
         '(it resets at every fix); every fix in the section "Camera fixes".</p>']
    diffs = (d.get("provenance") or {}).get("model_differences", [])
    if diffs:
        p.append('<p class="notes">The estimators share the smoother\'s OFS model settings '
                 "except (all settings in the section \"Provenance\"):</p><ul class=\"notes\">" +
                 "".join(f"<li>{html.escape(x)}</li>" for x in diffs) + "</ul>")
    return "".join(p)


def provenance(d):
    pv = d.get("provenance")
    if not pv:
        return "<p>No provenance recorded.</p>"

    def val(v):
        if v is None:
            return "-"
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return f"{v:.6g}"
        if isinstance(v, list):
            return ", ".join(val(x) for x in v)
        return str(v)

    p = ['<table class="prov" id="provenance"><tbody>']
    for k in ("program", "version", "date", "command"):
        p.append(f"<tr><th>{k}</th><td><code>{html.escape(val(pv.get(k)))}</code></td></tr>")
    p.append("</tbody></table>")
    model = pv.get("model", [])
    if model:
        n_diff = sum(1 for m in model if m.get("differs"))
        p.append(f"<p>Model settings of the estimators, side by side ({n_diff} differ between "
                 "the smoother and the EKF, marked <b>differs</b> and highlighted; the thesis KF "
                 "keeps the thesis' own model):</p>")
        p.append('<table class="model" id="model"><thead><tr><th>setting</th><th>unit</th>'
                 "<th>smoother</th><th>EKF + RTS</th><th>thesis KF</th><th></th><th>note</th>"
                 "</tr></thead><tbody>")
        for m in model:
            cls = ' class="differs"' if m.get("differs") else ""
            ekf = val(m.get("ekf"))
            if m.get("ekf_option") and m.get("ekf_option") != m["name"]:
                ekf += f" ({m['ekf_option']})"
            p.append(f"<tr{cls}><td>{html.escape(m['name'])}</td>"
                     f"<td>{html.escape(m.get('unit') or '')}</td>"
                     f"<td>{html.escape(val(m.get('smoother')))}</td><td>{html.escape(ekf)}</td>"
                     f"<td>{html.escape(val(m.get('thesis_kf')))}</td>"
                     f"<td>{'<b>differs</b>' if m.get('differs') else 'same'}</td>"
                     f"<td class=\"note\">{html.escape(m.get('note', ''))}</td></tr>")
        p.append("</tbody></table>")
    labels = {"smoother": "batch smoother", "ekf_rts": "EKF + RTS", "thesis_kf": "thesis KF"}
    for name, opts in (pv.get("estimators") or {}).items():
        p.append(f'<details><summary>every option of the {html.escape(labels.get(name, name))} '
                 f'({len(opts)})</summary><table class="options" id="options_{html.escape(name)}">'
                 "<thead><tr><th>option</th><th>value</th></tr></thead><tbody>")
        for k in sorted(opts):
            p.append(f"<tr><td>{html.escape(k)}</td><td>{html.escape(val(opts[k]))}</td></tr>")
        p.append("</tbody></table></details>")
    return "".join(p)


def cell(v, scale, prec):
    """The number formats of `ofsfuse evaluate`'s table."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v * scale:.{prec}f}"


METRIC_COLS = [  # key, header, unit, scale, precision
    ("coverage", "coverage", "%", 100.0, 1),
    ("rmse_x_m", "RMSE x", "mm", 1e3, 3),
    ("rmse_y_m", "RMSE y", "mm", 1e3, 3),
    ("rmse_pos_m", "RMSE pos", "mm", 1e3, 3),
    ("rmse_yaw_deg", "RMSE yaw", "deg", 1.0, 3),
    ("max_pos_m", "max pos", "mm", 1e3, 3),
    ("max_yaw_deg", "max yaw", "deg", 1.0, 3),
    ("mean_nees", "NEES", "expected 3", 1.0, 2),
    ("rpe_trans_per_m", "RPE trans", "%", 1e2, 3),
    ("rpe_rot_per_m", "RPE rot", "deg/m", 180.0 / math.pi, 3),
    ("rpe_rot_per_rad", "RPE rot", "%/rad", 1e2, 3),
]


def metrics_table(metrics):
    truth = metrics["reference"] == "truth"
    cols = METRIC_COLS if truth else METRIC_COLS[:8]
    h = ['<table class="metrics" id="comparison">', "<thead><tr><th>estimator</th><th>file</th>"]
    for key, name, unit, _, _ in cols:
        if key == "mean_nees" and not truth:
            name = "NIS"
        h.append(f"<th>{html.escape(name)}<br><small>{html.escape(unit)}</small></th>")
    h.append("</tr></thead><tbody>")
    for e in metrics["estimators"]:
        m = e["metrics"]
        h.append(f'<tr><td>{html.escape(e["label"])}</td><td>{html.escape(e["file"])}</td>')
        for key, _, _, scale, prec in cols:
            h.append(f"<td>{cell(m.get(key), scale, prec)}</td>")
        h.append("</tr>")
    h.append("</tbody></table>")
    return "".join(h)


def drift_tables(drift):
    h = []
    rows = [b for b in drift.get("bias", [])]
    if rows:
        h.append('<table class="drift" id="bias"><thead><tr><th>estimator</th><th>sensor</th>'
                 "<th>field</th><th>nodes</th><th>mean</th><th>sd over nodes</th><th>min</th>"
                 "<th>max</th><th>last</th><th>mean posterior sd</th></tr></thead><tbody>")
        for b in rows:
            k = 100.0 if b["field"].startswith("s") else 1.0
            unit = " %" if k == 100.0 else " c/s"
            vals = [cell(b[x], k, 3) + unit for x in ("mean", "sd", "min", "max", "last")]
            vals.append(cell(b.get("mean_posterior_sd"), k, 3) + unit
                        if b.get("mean_posterior_sd") is not None else "-")
            h.append(f"<tr><td>{html.escape(b['estimator'])}</td><td>{html.escape(b['name'])}"
                     f"</td><td>{b['field']}</td><td>{b['nodes']}</td>" +
                     "".join(f"<td>{v}</td>" for v in vals) + "</tr>")
        h.append("</tbody></table>")
    r = drift.get("kf_resets")
    if r:
        h.append('<table class="drift" id="resets"><thead><tr><th>thesis KF resets</th>'
                 "<th>mean</th><th>max</th><th>mean rate</th></tr></thead><tbody>")
        h.append(f"<tr><td>position ({r['count']} resets)</td>"
                 f"<td>{cell(r['mean_xy_m'], 1e3, 2)} mm</td>"
                 f"<td>{cell(r['max_xy_m'], 1e3, 2)} mm</td>"
                 f"<td>{cell(r.get('mean_rate_xy_m_per_s'), 1e3, 2)} mm/s</td></tr>")
        dg = 180.0 / math.pi
        h.append(f"<tr><td>yaw</td><td>{cell(r['mean_yaw_rad'], dg, 3)} deg</td>"
                 f"<td>{cell(r['max_yaw_rad'], dg, 3)} deg</td>"
                 f"<td>{cell(r.get('mean_rate_yaw_rad_per_s'), dg, 3)} deg/s</td></tr>")
        h.append("</tbody></table>")
    o = drift.get("ofs")
    if o:
        h.append('<table class="drift" id="ofs"><thead><tr><th>sensor</th><th>epochs</th>'
                 "<th>missing readings</th><th>saturated</th></tr></thead><tbody>")
        for s in o["sensors"]:
            h.append(f"<tr><td>{html.escape(s['name'])}</td><td>{o['epochs']}</td>"
                     f"<td>{s['missing']}</td><td>{s['saturated']}</td></tr>")
        h.append("</tbody></table>")
    return "".join(h)


CSS = """
body{font-family:sans-serif;margin:1.5em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:0.6em 0 1.2em 0;font-size:0.9em}
th,td{border:1px solid #bbb;padding:3px 7px;text-align:right}
th{background:#eee} td:first-child,th:first-child{text-align:left}
figure{margin:1em 0} img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:0.85em;color:#555} .warn li{font-family:monospace;font-size:0.85em}
tr.differs td{background:#ffe9a8;font-weight:bold} tr.flag td{background:#fde2e2}
td.note{text-align:left;font-size:0.85em;max-width:32em} table.prov td{text-align:left}
"""


def write_report(d, out_path):
    figs = figures(d)
    out_dir = os.path.dirname(os.path.abspath(out_path))
    metrics = d["metrics"]
    warnings = d.get("warnings", [])
    p = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
         f"<title>ofsfuse run report: {html.escape(d['title'])}</title>",
         f"<style>{CSS}</style></head><body>",
         f"<h1>Run report: {html.escape(d['title'])}</h1>",
         f"<p>Run folder <code>{html.escape(d['run_dir'])}</code>; camera fixes from "
         f"<code>{html.escape(d['camera_source'])}</code>; evaluated against "
         f"<b>{html.escape(metrics['reference'])}</b>.</p>",
         "<h2>Comparison</h2>", metrics_table(metrics), comparison_notes(d)]
    if metrics["reference"] != "truth":
        ex = metrics.get("excluded_outlier_fixes") or 0
        p.append("<p>Without truth the errors are taken at camera fixes that the estimator did "
                 "not use; they include the camera's own noise, and NIS uses the estimate's "
                 "covariance plus the fix's (expected value 3)."
                 + (f" {ex} fixes that the smoother flags as outliers are held out too but "
                    "left out of the table (hollow markers in the error figure)." if ex else "")
                 + "</p>")
    p.append(f'<h2>Warnings ({len(warnings)})</h2>')
    if warnings:
        p.append('<ul class="warn">')
        for w in warnings[:40]:
            p.append(f"<li>{html.escape(w)}</li>")
        p.append("</ul>")
        if len(warnings) > 40:
            p.append(f'<details><summary>{len(warnings) - 40} more</summary><ul class="warn">')
            for w in warnings[40:]:
                p.append(f"<li>{html.escape(w)}</li>")
            p.append("</ul></details>")
    else:
        p.append("<p>None.</p>")
    p.append("<h2>Figures</h2>")
    for name, caption, data in figs:
        rel = os.path.relpath(os.path.join(d["figures_dir"], name), out_dir)
        b64 = base64.b64encode(data).decode("ascii")
        p.append(f'<figure id="{name[:-4]}"><img alt="{html.escape(name)}" '
                 f'src="data:image/png;base64,{b64}"><figcaption>{html.escape(caption)} '
                 f'(<a href="{html.escape(rel)}">{html.escape(rel)}</a>)</figcaption></figure>')
    p.append('<h2 id="camera_fixes">Camera fixes</h2>')
    p.append(fix_table(d))
    p.append("<h2>Bias statistics</h2>")
    p.append(drift_tables(d.get("drift", {})))
    p.append("<h2>Stages</h2><table><thead><tr><th>stage</th><th>status</th><th>time</th></tr>"
             "</thead><tbody>")
    for s in d.get("stages", []):
        status = "ran" if s["ran"] else "skipped (inputs unchanged)"
        p.append(f"<tr><td>{html.escape(s['name'])}</td><td>{status}</td>"
                 f"<td>{s['seconds']:.2f} s</td></tr>")
    p.append("<tr><td>report</td><td>ran</td><td>-</td></tr></tbody></table>")
    p.append('<h2 id="prov">Provenance</h2>')
    p.append(provenance(d))
    p.append("<p>Output files: ")
    files = sorted(f for f in os.listdir(out_dir)
                   if os.path.isfile(os.path.join(out_dir, f)) and not f.endswith(".tmp"))
    p.append(", ".join(f'<a href="{html.escape(f)}">{html.escape(f)}</a>' for f in files))
    p.append("</p></body></html>")
    tmp = out_path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write("\n".join(p) + "\n")
    os.replace(tmp, out_path)


VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source",
        "track", "wbr"}


class Checker(html.parser.HTMLParser):
    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack, self.errors = [], []
        self.tables, self.images, self.links = [], [], []
        self.cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag not in VOID:
            self.stack.append(tag)
        if tag == "table":
            self.tables.append([])
        elif tag == "tr" and self.tables:
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self.cell = ""
        elif tag == "img":
            self.images.append(a.get("src", ""))
        elif tag == "a" and "href" in a:
            self.links.append(a["href"])

    def handle_endtag(self, tag):
        if tag in VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"line {self.getpos()[0]}: </{tag}> closes "
                               f"<{self.stack[-1] if self.stack else 'nothing'}>")
            if tag in self.stack:
                while self.stack and self.stack.pop() != tag:
                    pass
            return
        self.stack.pop()
        if tag in ("td", "th") and self.cell is not None and self.tables and self.tables[-1]:
            self.tables[-1][-1].append(self.cell.strip())
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell += data


def check(path):
    c = Checker()
    with open(path, encoding="utf-8") as f:
        c.feed(f.read())
    c.close()
    if c.stack:
        c.errors.append("unclosed: " + " ".join(c.stack))
    print(json.dumps({"tables": c.tables, "images": c.images, "links": c.links,
                      "errors": c.errors}))
    return 1 if c.errors else 0


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data")
    ap.add_argument("--out")
    ap.add_argument("--check")
    a = ap.parse_args()
    if a.check:
        sys.exit(check(a.check))
    if not a.data or not a.out:
        ap.error("--data and --out are required (or --check)")
    with open(a.data, encoding="utf-8") as f:
        d = json.load(f)
    write_report(d, a.out)
    print(f"report: wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
