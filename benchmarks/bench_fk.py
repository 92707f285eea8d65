"""Batch forward kinematics of the Niryo One: foreco (vectorised numpy) vs ikpy, in one run.

Baseline: ``ikpy.chain.Chain.forward_kinematics`` called once per configuration (ikpy has no
batch API), on a subsample; both best of ``--repeats``, reported as configurations per second,
with the ratio. Exits 1 when the two disagree on the tip positions of the subsample.
"""

from __future__ import annotations

import argparse
from importlib import resources

import numpy as np
from timing import Checks, best_of


def main() -> None:
    from ikpy.chain import Chain

    from foreco.robot import load_robot

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=187_109, help="configurations for foreco")
    parser.add_argument("--n-baseline", type=int, default=5_000, help="configurations for ikpy")
    parser.add_argument("--repeats", type=int, default=5, help="timings per side (best of)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    robot = load_robot("niryo_one")
    rng = np.random.default_rng(args.seed)
    q = rng.uniform(robot.lower, robot.upper, size=(args.n, robot.n_joints))
    best = best_of(lambda: robot.forward_kinematics(q), args.repeats)

    urdf = resources.files("foreco.robot") / "models" / "niryo_one.urdf"
    with resources.as_file(urdf) as path:
        chain = Chain.from_urdf_file(str(path), base_elements=["base_link"],
                                     active_links_mask=[False] + [True] * 6 + [False])
    sub = q[:args.n_baseline]
    full = np.zeros((len(sub), 8))
    full[:, 1:7] = sub
    t_ref = best_of(lambda: [chain.forward_kinematics(row) for row in full], args.repeats)
    ours_rate, ref_rate = args.n / best, len(sub) / t_ref
    print(f"foreco batch FK: {args.n} configurations in {best * 1e3:.1f} ms "
          f"({ours_rate:,.0f}/s, best of {args.repeats})")
    print(f"ikpy per-configuration FK: {len(sub)} in {t_ref:.2f} s ({ref_rate:,.0f}/s, best of "
          f"{args.repeats})")
    print(f"ratio foreco/ikpy: {ours_rate / ref_rate:.0f}x")
    ours = robot.forward_kinematics(sub)
    theirs = np.array([chain.forward_kinematics(row)[:3, 3] for row in full])
    diff = float(np.abs(ours - theirs).max())
    check = Checks("bench_fk")
    check(ours.shape == theirs.shape and diff < 1e-9,
          f"tip positions equal ikpy's on {len(sub)} configurations (max |diff| {diff:.1e} m)")
    check.exit_on_failure()


if __name__ == "__main__":
    main()
