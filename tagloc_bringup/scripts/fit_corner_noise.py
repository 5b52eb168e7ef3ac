#!/usr/bin/env python3
"""Fits the corner-noise model of tagloc_localisation/corner_noise.h to corners measured by tagloc_corner_noise.

  tagloc_corner_noise --scene lab --views 600 --blur-px 12 --csv lab.csv   (and the other scenes)
  fit_corner_noise.py [--no-contrast] lab.csv tank.csv netpen_frame.csv

--no-contrast fits the model without its contrast term (low_contrast = 0, the default of CornerNoiseParams).

Maximum likelihood of the 2-d Gaussian model C = fit_scale^2 F + b^2 I,
b^2 = floor^2 + (small * 50 / size_px)^2 + (oblique * tan^2(min(angle, 75 deg)) * 50 / size_px)^2
      + (blur * max(0, edge_width - blur_width0)^3 * (50 / size_px)^2)^2
      + (low_contrast * 50 / (size_px * contrast_to_noise))^2
over every corner of every file, then the table of the fitted model per bin of size and angle, and per bin of the
motion blur the views were rendered with, of the border's contrast-to-noise ratio the refinement measured
(Detection::contrast_to_noise) and of the corners' saturation (Detection::saturation: the share of
their edge profiles that read a pixel at 0 or 255): RMS error per axis, the RMS the model predicts, mean e'C^-1e
(2 = consistent).
"""
import csv
import math
import sys

import numpy as np
from scipy.optimize import minimize


def load(paths):
    rows = []
    for p in paths:
        with open(p) as f:
            for r in csv.DictReader(f):
                if r['refined'] != '1':
                    continue
                rows.append([float(r[k]) for k in ('ex', 'ey', 'fxx', 'fxy', 'fyy', 'size_px', 'angle_deg',
                                                   'blur_px', 'edge_width', 'saturation', 'contrast_to_noise')] + [r['scene']])
    return rows


def covs(x, d):
    scale, floor, small, obl, blur, w0, low = x
    t2 = np.tan(np.radians(np.clip(d['angle'], 0, 75))) ** 2
    blurred = blur * np.maximum(0.0, d['width'] - w0) ** 3 * (50.0 / d['size']) ** 2
    cnr = d['cnr']
    low_contrast = np.where(cnr > 0, low * 50.0 / (d['size'] * np.maximum(cnr, 1e-9)), 0.0)
    b2 = (floor ** 2 + (small * 50.0 / d["size"]) ** 2 + (obl * t2 * 50.0 / d["size"]) ** 2 + blurred ** 2
          + low_contrast ** 2)
    s2 = scale ** 2
    return s2 * d['fxx'] + b2, s2 * d['fxy'], s2 * d['fyy'] + b2


def nll(x, d):
    a, c, e = covs(x, d)
    det = a * e - c * c
    if np.any(det <= 0):
        return 1e30
    ex, ey = d['ex'], d['ey']
    q = (e * ex * ex - 2 * c * ex * ey + a * ey * ey) / det
    return float(np.sum(np.log(det) + q))


def main():
    no_contrast = '--no-contrast' in sys.argv[1:]
    rows = load([p for p in sys.argv[1:] if p != '--no-contrast'])
    a = np.array([r[:11] for r in rows])
    d = {'ex': a[:, 0], 'ey': a[:, 1], 'fxx': a[:, 2], 'fxy': a[:, 3], 'fyy': a[:, 4], 'size': a[:, 5],
         'angle': a[:, 6], 'blur': a[:, 7], 'width': a[:, 8], 'sat': a[:, 9], 'cnr': a[:, 10]}
    x0 = [1.0, 0.02, 0.02, 0.01, 0.3, 0.8, 0.0 if no_contrast else 0.5]
    free = (lambda x: [abs(v) for v in x[:6]] + [0.0]) if no_contrast else (lambda x: [abs(v) for v in x])
    res = minimize(lambda x: nll(free(x), d), x0, method='Nelder-Mead',
                   options={'maxiter': 20000, 'xatol': 1e-6, 'fatol': 1e-4})
    x = free(res.x)
    print('corners %d; fit_scale %.3f floor_px %.4f small_tag_px %.4f oblique_px %.4f blur_px %.4f '
          'blur_width0_px %.3f low_contrast_px %.4f; -2 log L %.1f' % (len(rows), *x, res.fun))
    A, C, E = covs(x, d)
    det = A * E - C * C
    q = (E * d['ex'] ** 2 - 2 * C * d['ex'] * d['ey'] + A * d['ey'] ** 2) / det
    sizes = [(0, 30), (30, 45), (45, 70), (70, 110), (110, 1e9)]
    angles = [(0, 20), (20, 40), (40, 55), (55, 65), (65, 90)]
    scenes = sorted(set(r[11] for r in rows))
    sc = np.array([r[11] for r in rows])

    def binned(title, values, bins, label):
        """One table row per bin [lo, hi) of `values` with at least 8 corners."""
        print('| %s | corners | RMS error px | model RMS px | mean e\'C^-1e |' % title)
        print('|---|---|---|---|---|')
        for lo, hi in bins:
            m = (values >= lo) & (values < hi)
            if m.sum() < 8:
                continue
            print('| %s | %d | %.3f | %.3f | %.2f |' % (
                label(lo, hi), m.sum(), math.sqrt(np.mean(d['ex'][m] ** 2 + d['ey'][m] ** 2) / 2),
                math.sqrt(np.mean(A[m] + E[m]) / 2), np.mean(q[m])))

    binned('motion blur px', d['blur'], [(0, 1e-9), (1e-9, 3), (3, 6), (6, 9), (9, 1e9)],
           lambda lo, hi: 'still' if hi < 1e-6 else ('%g-%g' % (lo if lo > 1e-6 else 0, hi) if hi < 1e9
                                                      else '>= %g' % lo))
    for still in (True, False):
        m0 = (d['blur'] == 0) == still
        print('%s views:' % ('still' if still else 'moving'))
        binned('contrast-to-noise', np.where(m0, d['cnr'], -1.0),
               [(0, 5), (5, 10), (10, 15), (15, 20), (20, 30), (30, 45), (45, 70), (70, 1e9)],
               lambda lo, hi: '< %g' % hi if lo == 0 else ('%g-%g' % (lo, hi) if hi < 1e9 else '>= %g' % lo))
    binned('saturation', d['sat'], [(0, 1e-9), (1e-9, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 2)],
           lambda lo, hi: 'none' if hi < 1e-6 else '%g-%g' % (lo if lo > 1e-6 else 0, min(hi, 1)))
    print('| scene | size px | angle deg | corners | RMS error px | model RMS px | mean e\'C^-1e |')
    print('|---|---|---|---|---|---|---|')
    for s in scenes + ['all']:
        for lo, hi in sizes:
            for alo, ahi in angles:
                m = (d['size'] >= lo) & (d['size'] < hi) & (d['angle'] >= alo) & (d['angle'] < ahi)
                if s != 'all':
                    m &= sc == s
                if m.sum() < 8:
                    continue
                err = math.sqrt(np.mean(d['ex'][m] ** 2 + d['ey'][m] ** 2) / 2)
                pred = math.sqrt(np.mean(A[m] + E[m]) / 2)
                print('| %s | %s | %s | %d | %.3f | %.3f | %.2f |' % (
                    s, '%d-%d' % (lo, hi) if hi < 1e9 else '>= %d' % lo, '%d-%d' % (alo, ahi), m.sum(), err, pred,
                    np.mean(q[m])))
        m = np.ones(len(rows), bool) if s == 'all' else sc == s
        print('| %s | all | all | %d | %.3f | %.3f | %.2f |' % (
            s, m.sum(), math.sqrt(np.mean(d['ex'][m] ** 2 + d['ey'][m] ** 2) / 2), math.sqrt(np.mean(A[m] + E[m]) / 2),
            np.mean(q[m])))


if __name__ == '__main__':
    main()
