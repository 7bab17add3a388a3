#!/usr/bin/env python3
"""Renders the short summary of a snake-estimators-accuracy run (its accuracy.csv) as a markdown
table, for estimators/README.md: one row per thesis condition with the measured roll / pitch /
yaw MAE next to the thesis's, then the bands. The numbers come from the CSV only.

    scripts/accuracy_summary.py build/release/accuracy/accuracy.csv
    scripts/accuracy_summary.py "thesis profile=docs/estimators_accuracy.csv" \
        "refined=docs/estimators_accuracy_refined.csv"
"""
import csv
import sys

ROWS = [  # (table, condition, label)
    ("4.1", "EKF", "Table 4.1 EKF"), ("4.1", "UKF", "Table 4.1 UKF"), ("4.1", "SSUKF", "Table 4.1 SSUKF"),
    ("4.2", "EKF", "Table 4.2 EKF, no adjustment"), ("4.2", "UKF", "Table 4.2 UKF, no adjustment"),
    ("4.2", "SSUKF", "Table 4.2 SSUKF, no adjustment"),
    ("4.3", "missing_25", "Table 4.3 25 % missing"), ("4.3", "missing_50", "Table 4.3 50 % missing"),
    ("4.3", "missing_75", "Table 4.3 75 % missing"),
    ("4.4", "missing_4_modules", "Table 4.4 modules 3, 6, 7, 12 removed"),
    ("4.5", "od_off", "Table 4.5 flipped IMUs, outlier detection off"),
    ("4.5", "od_on", "Table 4.5 flipped IMUs, outlier detection on"),
    ("4.6", "head_fixed", "Table 4.6 head-fixed frame"),
    ("4.6", "head_orientation_com", "Table 4.6 head orientation / COM"),
    ("4.6", "virtual_chassis", "Table 4.6 virtual chassis"),
    ("4.6", "shape_matching", "Table 4.6 alternate virtual chassis"),
    ("4.9", "imus_1", "Fig. 4.9, 1 IMU"), ("4.9", "imus_4", "Fig. 4.9, 4 IMUs"),
    ("4.9", "imus_8", "Fig. 4.9, 8 IMUs"), ("4.9", "imus_16", "Fig. 4.9, 16 IMUs"),
]


def fmt(v):
    return "-" if v is None else f"{v:.1f}"


def load(path):
    values, thesis, bands = {}, {}, {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            key = (r["table"], r["condition"], r["metric"])
            try:
                values[key] = float(r["value"])
            except ValueError:
                continue
            if r["thesis"]:
                thesis[key] = float(r["thesis"])
            if r["table"] == "bands":
                bands[r["condition"]] = values[key]
    return values, thesis, bands


def measured(path, values, table, cond):
    m = [values.get((table, cond, a + "_mae")) for a in ("roll", "pitch", "yaw")]
    if m[0] is None and table == "4.9" and cond == "imus_16":  # n = 16 is the baseline
        m = [values.get(("4.1", "SSUKF", a + "_mae")) for a in ("roll", "pitch", "yaw")]
    if all(v is None for v in m):
        sys.exit(f"accuracy_summary: {path} has no row {table},{cond}")
    return " / ".join(fmt(v) for v in m)


def main(paths, names):
    runs = [load(p) for p in paths]
    thesis = runs[0][1]
    heads = [f"Measured roll / pitch / yaw ({n})" if n else "Measured roll / pitch / yaw" for n in names]
    print("| Condition | " + " | ".join(heads) + " | Thesis |")
    print("|---|" + "---|" * len(paths) + "---|")
    for table, cond, label in ROWS:
        cells = [measured(p, r[0], table, cond) for p, r in zip(paths, runs)]
        t = [thesis.get((table, cond, a + "_mae")) for a in ("roll", "pitch", "yaw")]
        ts = " / ".join(fmt(v) for v in t) if any(v is not None for v in t) else "-"
        print(f"| {label} | {' | '.join(cells)} | {ts} |")
    print()
    for n, (_, _, bands) in zip(names, runs):
        order = sorted(bands, key=lambda b: int(b.split("-")[1]))
        prefix = f"Bands ({n}): " if n else "Bands: "
        print(prefix + ", ".join(f"{b} {'MET' if bands[b] else 'NOT MET'}" for b in order) + ".")


if __name__ == "__main__":
    # NAME=CSV pairs name the columns (e.g. thesis=a.csv refined=b.csv); a bare CSV is unnamed.
    args = sys.argv[1:]
    if not args:
        sys.exit(__doc__)
    pairs = [a.split("=", 1) if "=" in a else ("", a) for a in args]
    main([p for _, p in pairs], [n for n, _ in pairs])
