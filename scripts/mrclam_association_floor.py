#!/usr/bin/env python3
"""How well can ANY per-reading association do on MRCLAM Dataset6? (issue 3)

An oracle: each reading is compared with the *surveyed* landmark positions seen from
the *Vicon* pose, after removing a range bias (r_meas = r (a + c b^2)) and a bearing
bias fitted on the evaluated robot itself (optimistic: the pipeline's model is
leave-one-out). Noise: range sigma 0.01 + 0.015 r, bearing sigma 0.009 rad (the
pipeline's calibrated model). It prints, per robot, the share of readings whose
nearest landmark (Mahalanobis) is not their barcode's, and the same for a joint
one-to-one assignment of each image's readings (no image holds two readings of one
barcode).

The Vicon heading does not always agree with the camera: on robot 1, for example, both
landmarks 14 and 15 read 0.04 rad off for 25 s, while their range residuals stay small.
A SLAM pose is fitted to its own landmarks and carries no such offset, so the oracle
is run twice: with the Vicon heading ("vicon"), and with the heading corrected by the
median bearing residual of the readings of *other* images within +-2 s (their own
barcodes; "consistent"), i.e. a pose that agrees with the map as a SLAM pose does. For
the consistent oracle it also prints what abstaining costs: a reading is paired only
when the runner-up's chi-square exceeds the nearest's by 4.6 (likelihood ratio 10),
giving the share paired and the wrong share among the paired readings.

The consistent figures are the floor for per-reading and per-image association; the
vicon ones overstate it wherever the Vicon heading and the camera disagree.

usage: scripts/mrclam_association_floor.py [DATASET_DIR]
"""
import bisect
import itertools
import math
import os
import sys

DEFAULT = os.path.join(os.path.dirname(os.path.abspath(__file__)),
                       "../../shared/datasets/mrclam/MRCLAM_Dataset6")


def rows_of(path):
    with open(path) as f:
        for line in f:
            if line.strip() and not line.startswith("#"):
                yield line.split()


def wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else DEFAULT
    subject_of = {int(b): int(s) for s, b in rows_of(os.path.join(root, "Barcodes.dat"))}
    landmarks = {int(p[0]): (float(p[1]), float(p[2]))
                 for p in rows_of(os.path.join(root, "Landmark_Groundtruth.dat"))}
    print("robot | readings | heading | nearest landmark wrong | joint per image wrong | "
          "paired when ratio >= 10 | wrong among paired")
    for robot in range(1, 6):
        truth = [tuple(map(float, p)) for p in rows_of(os.path.join(root, f"Robot{robot}_Groundtruth.dat"))]
        times = [g[0] for g in truth]

        def pose(t):
            i = min(max(bisect.bisect_left(times, t), 1), len(truth) - 1)
            a, b = truth[i - 1], truth[i]
            w = (t - a[0]) / (b[0] - a[0]) if b[0] > a[0] else 0.0
            return a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]), a[3] + w * wrap(b[3] - a[3])

        readings = []
        for t, barcode, r, b in rows_of(os.path.join(root, f"Robot{robot}_Measurement.dat")):
            s = subject_of.get(int(barcode), 0)
            if s in landmarks:
                readings.append((float(t), s, float(r), float(b)))

        def truth_rb(t, s):
            x, y, th = pose(t)
            dx, dy = landmarks[s][0] - x, landmarks[s][1] - y
            return math.hypot(dx, dy), wrap(math.atan2(dy, dx) - th)

        # Biases fitted on this robot: range ratio a + c b^2 (least squares), bearing median.
        pairs = [(b, r / truth_rb(t, s)[0]) for t, s, r, b in readings]
        n = len(pairs)
        s2 = sum(b * b for b, _ in pairs)
        s4 = sum(b ** 4 for b, _ in pairs)
        sq = sum(q for _, q in pairs)
        sq2 = sum(q * b * b for b, q in pairs)
        det = n * s4 - s2 * s2
        a, c = (sq * s4 - s2 * sq2) / det, (n * sq2 - s2 * sq) / det
        bearing_bias = sorted(wrap(b - truth_rb(t, s)[1]) for t, s, r, b in readings)[n // 2]

        # Heading that agrees with the map: the median bearing residual of the readings
        # of other images within +-2 s (their own barcodes) is removed from each reading.
        residual_t = [t for t, _, _, _ in readings]
        residual_b = [wrap(b - bearing_bias - truth_rb(t, s)[1]) for t, s, r, b in readings]

        def heading_offset(t):
            lo = bisect.bisect_left(residual_t, t - 2.0)
            hi = bisect.bisect_right(residual_t, t + 2.0)
            others = sorted(residual_b[j] for j in range(lo, hi) if abs(residual_t[j] - t) > 0.02)
            return others[len(others) // 2] if others else 0.0

        for consistent in (False, True):
            report(robot, readings, landmarks, truth_rb, a, c, bearing_bias,
                   heading_offset if consistent else (lambda t: 0.0), consistent)


def report(robot, readings, landmarks, truth_rb, a, c, bearing_bias, heading_offset, consistent):
    n = len(readings)

    def cost(t, r, b):
        rc, bc = r / (a + c * b * b), b - bearing_bias - heading_offset(t)
        out = {}
        for k in landmarks:
            rt, bt = truth_rb(t, k)
            out[k] = ((rc - rt) / (0.01 + 0.015 * rt)) ** 2 + (wrap(bc - bt) / 0.009) ** 2
        return out

    nearest_wrong = paired = paired_wrong = 0
    images, current = [], []
    for reading in readings:
        t, s, r, b = reading
        c_ = cost(t, r, b)
        nearest = min(c_, key=c_.get)
        nearest_wrong += nearest != s
        best, runner_up = sorted(c_.values())[:2]
        if runner_up - best >= 4.6 and best < 13.8:  # ratio 10, inside the 0.999 gate
            paired += 1
            paired_wrong += nearest != s
        if current and t - current[0][0][0] > 0.02:
            images.append(current)
            current = []
        current.append((reading, c_))
    images.append(current)
    joint_wrong = 0
    for image in images:
        options = [sorted(c_, key=c_.get)[:4] for _, c_ in image]
        best = None
        for choice in itertools.product(*options):
            if len(set(choice)) < len(choice):
                continue
            total = sum(image[i][1][choice[i]] for i in range(len(image)))
            if best is None or total < best[0]:
                best = (total, choice)
        joint_wrong += sum(best[1][i] != image[i][0][1] for i in range(len(image)))
    abstain = (f"{100.0 * paired / n:21.0f} % | {100.0 * paired_wrong / max(paired, 1):16.2f} %"
               if consistent else f"{'':23s} | {'':18s}")
    print(f"{robot:5d} | {n:8d} | {'consistent' if consistent else 'vicon':10s} | "
          f"{100.0 * nearest_wrong / n:20.2f} % | {100.0 * joint_wrong / n:19.2f} % | {abstain}")


if __name__ == "__main__":
    main()
