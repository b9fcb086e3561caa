#!/usr/bin/env python3
"""Readings of MRCLAM Dataset6 whose barcode names the wrong landmark (issue 3).

The wrong-association figure counts a reading against its barcode. A few barcodes are
misread by the robot's camera: the reading's range and bearing, seen from the Vicon
pose, fit another surveyed landmark and not the barcode's (robot 5 at 676 s: four
readings of "18" lie on landmark 8; landmark 18 is 6 m away, behind the robot). A
pipeline that pairs such a reading with the landmark it sees is counted wrong.

A reading is listed when its barcode's landmark is far off (chi-square > 50) and another
surveyed landmark fits (chi-square < 13.8, 99.9 % for 2 dof) under a loose noise model:
range sigma 0.05 + 0.03 r, bearing sigma 0.03 rad (3 times the calibrated model's, so
that a Vicon heading offset or a range bias does not make a reading look misread).

With an associations.csv of `ekfslam mrclam --association nn|jcbb`, it also prints the
wrong fraction with the misread readings set aside.

usage: scripts/mrclam_barcode_misreads.py DATASET_DIR ROBOT [associations.csv]
"""
import bisect
import csv
import math
import sys


def rows(path):
    with open(path) as f:
        for line in f:
            if line.strip() and not line.lstrip().startswith("#"):
                yield [float(x) for x in line.split()]


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    directory, robot = sys.argv[1], int(sys.argv[2])
    subject_of = {int(b): int(s) for s, b in rows(f"{directory}/Barcodes.dat")}
    landmarks = {int(r[0]): (r[1], r[2]) for r in rows(f"{directory}/Landmark_Groundtruth.dat")}
    truth = list(rows(f"{directory}/Robot{robot}_Groundtruth.dat"))
    times = [r[0] for r in truth]

    def pose_at(t):
        i = min(max(bisect.bisect_left(times, t), 1), len(times) - 1)
        a, b = truth[i - 1], truth[i]
        w = (t - a[0]) / (b[0] - a[0]) if b[0] > a[0] else 0.0
        dth = math.atan2(math.sin(b[3] - a[3]), math.cos(b[3] - a[3]))
        return a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]), a[3] + w * dth

    def chi2(pose, subject, r, b):
        x, y, th = pose
        dx, dy = landmarks[subject][0] - x, landmarks[subject][1] - y
        rr = math.hypot(dx, dy)
        bb = math.atan2(dy, dx) - th
        bb = math.atan2(math.sin(bb - b), math.cos(bb - b))
        return ((rr - r) / (0.05 + 0.03 * rr)) ** 2 + (bb / 0.03) ** 2

    misread = set()
    measurements = list(rows(f"{directory}/Robot{robot}_Measurement.dat"))
    start = measurements[0][0] if measurements else 0.0
    for t, barcode, r, b in measurements:
        subject = subject_of.get(int(barcode))
        if subject not in landmarks:
            continue  # a robot or an unknown barcode: not a landmark reading
        pose = pose_at(t)
        own = chi2(pose, subject, r, b)
        best, fit = min((chi2(pose, s, r, b), s) for s in landmarks if s != subject)
        if own > 50.0 and best < 13.8:
            misread.add((f"{t:.3f}", subject))
            print(f"t = {t - start:7.2f} s: barcode says {subject}, the reading fits {fit} "
                  f"(chi-square {own:.0f} against {best:.1f})")
    print(f"robot {robot}: {len(misread)} misread barcodes among {len(measurements)} readings")
    if len(sys.argv) == 4:
        associated = wrong = set_aside = 0
        with open(sys.argv[3]) as f:
            for row in csv.DictReader(f):
                if row["landmark"] == "-1" or row["withheld"] == "1" or row["started_landmark"] == "1":
                    continue
                if (row["time"], int(row["barcode_subject"])) in misread:
                    set_aside += 1
                    continue
                associated += 1
                wrong += row["wrong"] == "1"
        print(f"associations: {wrong} wrong of {associated} with {set_aside} misread set aside "
              f"({100.0 * wrong / max(associated, 1):.2f} %)")


if __name__ == "__main__":
    main()
