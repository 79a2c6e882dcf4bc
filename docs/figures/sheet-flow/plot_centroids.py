# Plots a centroid series (cosim's figures/centroids.csv) to PNG.
# Usage: python3 plot_centroids.py CENTROIDS_CSV OUT_PNG TITLE   (needs matplotlib)
import csv, sys
import matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt
src, dst, title = sys.argv[1], sys.argv[2], sys.argv[3]
rows = list(csv.reader(open(src)))
head, data = rows[0], [[float(x) for x in r] for r in rows[1:]]
t = [r[0] for r in data]
fig, ax = plt.subplots(figsize=(9, 4), dpi=110)
for j, (lab, col) in enumerate([('0.5 cm', '#d62728'), ('1.0 cm', '#2ca02c'), ('1.5 cm', '#1f77b4')], start=1):
    ax.plot(t, [r[j] * 1e3 for r in data], color=col, lw=1.2, label=lab)
for p in range(0, 11):
    ax.axvline(5.0 * p, color='0.85', lw=0.6, zorder=0)
ax.set_xlabel('t (s); grey lines = period ends (T = 5 s)')
ax.set_ylabel('centroid height (mm)')
ax.set_xlim(0, 50)
ax.set_title(title)
ax.legend(loc='upper left', ncol=3, frameon=False)
fig.tight_layout()
fig.savefig(dst)
