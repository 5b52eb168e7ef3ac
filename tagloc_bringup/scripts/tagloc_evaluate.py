#!/usr/bin/python3
"""Compares a tagloc map and a localisation run with the synthetic scene's ground truth.

  tagloc_evaluate.py --map MAP.yaml --truth TRUTH_MAP.yaml [--scene SCENE.yaml] [--trajectory trajectory.csv]
                     [--plots DIR] [--pairs "0-1,1-2,..."]

Prints the paper's Table 3 for the map (tag-to-tag distances of the registered pairs against the truth), the 6-DoF
error of every tag relative to the reference tag, and, with --trajectory (written by tagloc_demo.py), the vehicle
trajectory error (RMS, median, max, rotation RMS, % of frames localised among those with a map tag fully in view,
separately for frames with one and with several map tags). With --plots it writes PNGs: a top view of the true and
estimated tags, the estimated and true path, and the error over time (top view in the scene frame when --scene is
given, else in the world frame).
Exit code 0; the numbers are for people (tests assert their own).
"""
import argparse
import csv
import math
import os

import numpy as np
import yaml


def quat_to_rot(x, y, z, w):
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def rpy_to_rot(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                              math.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def pose(position, orientation):
    T = np.eye(4)
    T[:3, :3] = quat_to_rot(orientation["x"], orientation["y"], orientation["z"], orientation["w"])
    T[:3, 3] = [position["x"], position["y"], position["z"]]
    return T


def inv(T):
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def rot_angle(R):
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2))))


def load_map(path):
    with open(path) as f:
        m = yaml.safe_load(f)
    tags = {t["id"]: pose(t["position"], t["orientation"]) for t in m["tags"]}
    edges = [(e["parent"], e["child"]) for e in (m.get("edges") or [])]
    return m, tags, edges


def scene_from_map(scene_path, reference):
    """T_scene_map: the reference tag's pose in the scene frame, from the scene file."""
    if not scene_path:
        return np.eye(4)
    with open(scene_path) as f:
        s = yaml.safe_load(f)
    for t in s["tags"]:
        if t["id"] == reference:
            T = np.eye(4)
            if "rpy" in t:
                T[:3, :3] = rpy_to_rot(*t["rpy"])
            else:
                q = t["quaternion"]
                T[:3, :3] = quat_to_rot(*q)
            T[:3, 3] = t["position"]
            return T
    return np.eye(4)


def table3(est, truth, pairs):
    print("\nTable 3 (paper layout): tag-to-tag distance of each registered pair")
    print("%-10s %14s %14s %14s %8s" % ("IDs", "truth [m]", "tagloc [m]", "|diff| [cm]", "e [%]"))
    worst = 0.0
    for i, j in pairs:
        if i not in est or j not in est or i not in truth or j not in truth:
            print("%-10s %14s" % ("%d to %d" % (i, j), "not in map"))
            continue
        d_true = np.linalg.norm((inv(truth[i]) @ truth[j])[:3, 3])
        d_est = np.linalg.norm((inv(est[i]) @ est[j])[:3, 3])
        diff = abs(d_est - d_true)
        worst = max(worst, diff)
        print("%-10s %14.5f %14.5f %14.5f %8.3f" % ("%d to %d" % (i, j), d_true, d_est, diff * 100,
                                                   100 * diff / d_true))
    print("worst |diff|: %.3f cm" % (worst * 100))
    return worst


def tag_errors(est, truth, reference):
    print("\n6-DoF error of each tag relative to the reference tag %d" % reference)
    print("%-6s %16s %16s" % ("tag", "translation [cm]", "rotation [deg]"))
    rows = []
    for i in sorted(truth):
        if i not in est:
            print("%-6d %16s" % (i, "not in map"))
            continue
        E = inv(truth[i]) @ est[i]
        rows.append((i, np.linalg.norm(E[:3, 3]) * 100, rot_angle(E[:3, :3])))
        print("%-6d %16.3f %16.4f" % rows[-1])
    return rows


def trajectory(path):
    rows = []
    with open(path) as f:
        for r in csv.DictReader(f):
            rows.append(r)
    t = np.array([float(r["stamp"]) for r in rows])
    n_in_view = np.array([int(r["map_tags_in_view"]) for r in rows])
    has = np.array([r["has_pose"] == "1" for r in rows])
    err_t = np.full(len(rows), np.nan)
    err_r = np.full(len(rows), np.nan)
    true_xyz = np.zeros((len(rows), 3))
    est_xyz = np.full((len(rows), 3), np.nan)
    for k, r in enumerate(rows):
        Tt = np.eye(4)
        Tt[:3, :3] = quat_to_rot(*(float(r[c]) for c in ("tqx", "tqy", "tqz", "tqw")))
        Tt[:3, 3] = [float(r[c]) for c in ("tx", "ty", "tz")]
        true_xyz[k] = Tt[:3, 3]
        if has[k]:
            Te = np.eye(4)
            Te[:3, :3] = quat_to_rot(*(float(r[c]) for c in ("eqx", "eqy", "eqz", "eqw")))
            Te[:3, 3] = [float(r[c]) for c in ("ex", "ey", "ez")]
            est_xyz[k] = Te[:3, 3]
            err_t[k] = np.linalg.norm(Te[:3, 3] - Tt[:3, 3])
            err_r[k] = rot_angle(Tt[:3, :3].T @ Te[:3, :3])
    return t, n_in_view, has, err_t, err_r, true_xyz, est_xyz


def trajectory_report(t, n_in_view, has, err_t, err_r):
    print("\nVehicle trajectory error (base_link in the world frame)")
    print("%-22s %8s %10s %10s %10s %12s %12s" % ("frames", "count", "RMS [cm]", "median", "max [cm]", "rot RMS [deg]",
                                                 "localised [%]"))
    for label, sel in (("all with a map tag", n_in_view >= 1), ("one map tag", n_in_view == 1),
                       ("several map tags", n_in_view >= 2)):
        n = int(sel.sum())
        ok = sel & has
        if n == 0:
            print("%-22s %8d" % (label, 0))
            continue
        e = err_t[ok] * 100
        r = err_r[ok]
        if len(e) == 0:
            print("%-22s %8d %10s" % (label, n, "no poses"))
            continue
        print("%-22s %8d %10.3f %10.3f %10.3f %12.4f %12.2f" % (
            label, n, math.sqrt(np.mean(e ** 2)), np.median(e), e.max(), math.sqrt(np.mean(r ** 2)),
            100.0 * ok.sum() / n))
    none = n_in_view == 0
    print("frames with no map tag in view: %d, poses published for them: %d" % (none.sum(), (none & has).sum()))
    flips = int(np.sum(err_r[has] > 90.0))
    print("180-degree flips (rotation error > 90 deg): %d" % flips)


def plots(out_dir, est, truth, T_scene_map, traj):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)

    def to_scene(p):
        return (T_scene_map @ np.append(p, 1.0))[:3]

    fig, ax = plt.subplots(figsize=(6, 8))
    tt = np.array([to_scene(T[:3, 3]) for T in truth.values()])
    ax.scatter(tt[:, 0], tt[:, 1], s=80, facecolors="none", edgecolors="k", label="true tags")
    for i, T in truth.items():
        p = to_scene(T[:3, 3])
        ax.annotate(str(i), (p[0], p[1]), textcoords="offset points", xytext=(6, 6))
    if est:
        ee = np.array([to_scene(T[:3, 3]) for T in est.values()])
        ax.scatter(ee[:, 0], ee[:, 1], s=20, c="r", marker="x", label="registered tags")
    if traj is not None:
        t, n_in_view, has, err_t, err_r, true_xyz, est_xyz = traj
        ts = np.array([to_scene(p) for p in true_xyz])
        ax.plot(ts[:, 0], ts[:, 1], "k-", lw=1, label="true path")
        es = np.array([to_scene(p) if not np.isnan(p[0]) else [np.nan] * 3 for p in est_xyz])
        ax.plot(es[:, 0], es[:, 1], "r.", ms=2, label="tagloc path")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Top view: true vs registered tags and vehicle path")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "top_view.png"), dpi=110)
    plt.close(fig)

    if traj is not None:
        t, n_in_view, has, err_t, err_r, true_xyz, est_xyz = traj
        fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
        t0 = t[0]
        axes[0].plot(t - t0, err_t * 100, "r.", ms=3)
        axes[0].set_ylabel("position error [cm]")
        axes[0].grid(True, alpha=0.3)
        axes[1].plot(t - t0, err_r, "b.", ms=3)
        axes[1].set_ylabel("rotation error [deg]")
        axes[1].set_xlabel("time [s]")
        axes[1].grid(True, alpha=0.3)
        ax2 = axes[0].twinx()
        ax2.step(t - t0, n_in_view, "k-", lw=0.8, where="mid", alpha=0.5)
        ax2.set_ylabel("map tags in view")
        fig.suptitle("Localisation error over time")
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, "error_over_time.png"), dpi=110)
        plt.close(fig)
    print("\nplots written to %s" % out_dir)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", help="map written by registration")
    ap.add_argument("--truth", required=True, help="ground-truth map of the scene")
    ap.add_argument("--scene", help="scene file (for the top view in the scene frame)")
    ap.add_argument("--trajectory", help="trajectory.csv written by tagloc_demo.py")
    ap.add_argument("--plots", help="folder for the PNG plots")
    ap.add_argument("--pairs", help="pairs for Table 3, e.g. '0-1,1-2' (default: the map's edges)")
    args = ap.parse_args()

    truth_meta, truth, _ = load_map(args.truth)
    est, edges = {}, []
    if args.map:
        _, est, edges = load_map(args.map)
        pairs = edges
        if args.pairs:
            pairs = [tuple(int(x) for x in p.split("-")) for p in args.pairs.split(",")]
        seen, unique = set(), []
        for p in pairs:
            if p not in seen and (p[1], p[0]) not in seen:
                seen.add(p)
                unique.append(p)
        table3(est, truth, unique)
        tag_errors(est, truth, truth_meta["reference_tag"])
    traj = None
    if args.trajectory:
        traj = trajectory(args.trajectory)
        trajectory_report(*traj[:5])
    if args.plots:
        plots(args.plots, est, truth, scene_from_map(args.scene, truth_meta["reference_tag"]), traj)


if __name__ == "__main__":
    main()
