#!/usr/bin/python3
"""Where a SLAM run's ATE comes from: Sim(3)-aligned ATE of the whole run and of segments, and the path length the
estimate travels in a segment at the whole run's alignment scale (a scale jump between segments shows there).
Usage: scripts/ate_segments.py RUN_DIR [SPLIT]   (RUN_DIR: a sequence folder of `d3flow eval --out`, with
traj_est.tum and traj_gt.tum; SPLIT: the first frame of the second segment, default 10)"""
import os
import sys
import numpy as np


def load(p):
    if not os.path.isfile(p):
        sys.exit(f"ate_segments: {p} not found (run `d3flow eval ... --out DIR` and pass DIR/<sequence>)")
    a = np.loadtxt(p, ndmin=2)
    return a[:, 1:4]


def umeyama(x, y):  # y ~ s R x + t
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    u, d, vt = np.linalg.svd(yc.T @ xc / len(x))
    e = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        e[2, 2] = -1
    r = u @ e @ vt
    s = np.trace(np.diag(d) @ e) / ((xc ** 2).sum() / len(x))
    return s, r, my - s * r @ mx


def path(p):
    return np.linalg.norm(np.diff(p, axis=0), axis=1).sum()


def main(run, split):
    est, gt = load(run + "/traj_est.tum"), load(run + "/traj_gt.tum")
    if len(est) != len(gt):
        sys.exit(f"{run}: {len(est)} estimated vs {len(gt)} ground-truth poses")
    s_all, _, _ = umeyama(est, gt)
    for lo, hi in [(0, len(gt)), (0, split), (split, len(gt))]:
        s, r, t = umeyama(est[lo:hi], gt[lo:hi])
        err = gt[lo:hi] - (s * (r @ est[lo:hi].T).T + t)
        print(f"frames {lo}-{hi - 1}: ATE {np.sqrt((err ** 2).sum(1).mean()):.4f} m (own Sim(3)), GT path "
              f"{path(gt[lo:hi]):.3f} m, estimated path at the whole run's scale {s_all * path(est[lo:hi]):.3f} m")


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__)
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) == 3 else 10)
