"""UR10 kinematics cost: the vectorised reference (twin.model.ur10) against the scalar one the control loop uses
(twin.model.ur10_fast), on single configurations as the controller and the backends call them.

    python benchmarks/bench_kinematics.py [--n 2000]

Prints the median cost of a forward kinematics and of a nearest-branch IK for each, and the ratios. Nothing is
asserted.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from twin.model import ur10, ur10_fast  # noqa: E402


def _median_us(f, args_list, repeats: int = 5) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in args_list:
            f(*a)
        out.append((time.perf_counter() - t0) / len(args_list))
    return 1e6 * statistics.median(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    lo, hi = np.array(ur10.UR10.q_min), np.array(ur10.UR10.q_max)
    qs = [np.clip(rng.uniform(-np.pi, np.pi, 6), lo, hi) for _ in range(args.n)]
    poses = [ur10_fast.fk(q) for q in qs]
    seeds = [q + rng.normal(0.0, 0.05, 6) for q in qs]
    print(f"UR10 kinematics, {args.n} configurations, load average {os.getloadavg()[0]:.2f}")
    fk_ref = _median_us(ur10.fk, [(q,) for q in qs])
    fk_fast = _median_us(ur10_fast.fk, [(q,) for q in qs])
    ik_ref = _median_us(ur10.ik_nearest, list(zip(poses, seeds)))
    ik_fast = _median_us(ur10_fast.ik_nearest, list(zip(poses, seeds)))
    print(f"  fk          reference {fk_ref:8.1f} us   scalar {fk_fast:8.1f} us   ratio {fk_ref / fk_fast:5.1f}x")
    print(f"  ik_nearest  reference {ik_ref:8.1f} us   scalar {ik_fast:8.1f} us   ratio {ik_ref / ik_fast:5.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
