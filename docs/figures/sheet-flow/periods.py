# Per-period summary of a sheet-flow centroid series: centroid of each class at each period
# end (nearest row), the d15 - d5 separation, and its mean over each period.
# Usage: python3 periods.py CENTROIDS_CSV [PERIOD_S]   (markdown table on stdout)
import csv, sys
f = sys.argv[1]; T = float(sys.argv[2]) if len(sys.argv) > 2 else 5.0
rows = [[float(x) for x in r] for r in list(csv.reader(open(f)))[1:]]
t = [r[0] for r in rows]
def near(tt): return min(range(len(t)), key=lambda i: abs(t[i] - tt))
print("| t (s) | 0.5 cm (mm) | 1.0 cm (mm) | 1.5 cm (mm) | separation d15 − d5 (mm) | mean separation over the period ending here (mm) |")
print("|---|---|---|---|---|---|")
# the series is sampled every 0.02 s, so a period end within 0.05 s of the last row counts
n = int((t[-1] + 0.05) / T)
for p in range(0, n + 1):
    i = near(p * T)
    r = rows[i]
    sep = (r[3] - r[1]) * 1e3
    if p > 0:
        m = [(x[3] - x[1]) * 1e3 for x in rows if (p - 1) * T <= x[0] <= p * T]
        ms = f"{sum(m)/len(m):.2f}"
    else:
        ms = "–"
    print(f"| {t[i]:.2f} | {r[1]*1e3:.2f} | {r[2]*1e3:.2f} | {r[3]*1e3:.2f} | {sep:.2f} | {ms} |")
