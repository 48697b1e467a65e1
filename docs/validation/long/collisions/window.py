"""The storm's 208-s window at 0.1-s snapshots: the share of particles within 0.3 dr of another and the
closest pair, per run directory (issue 34, 2026-12-24): python docs/validation/long/collisions/window.py OUT.csv RUN...
"""
import sys, h5py, numpy as np, glob, csv
from scipy.spatial import cKDTree
dr = 0.00622
runs = sys.argv[2:]
rows = {}
for d in runs:
    for f in sorted(glob.glob(d + '/snapshots/*.h5')):
        with h5py.File(f) as h:
            t = round(float(h.attrs['time']), 1); P = h['pos'][()][:, 1:]
        dd, _ = cKDTree(P).query(P, 2)
        rows.setdefault(t, {})[d.rstrip('/').split('/')[-1]] = (np.mean(dd[:, 1] < 0.3 * dr), dd[:, 1].min() / dr)
names = [d.rstrip('/').split('/')[-1] for d in runs]
with open(sys.argv[1], 'w', newline='') as fh:
    w = csv.writer(fh); w.writerow(['t'] + [f'{n}_{k}' for n in names for k in ('paired_share', 'closest_dr')])
    for t in sorted(rows):
        w.writerow([t] + [f'{rows[t][n][k]:.5g}' if n in rows[t] else '' for n in names for k in (0, 1)])
