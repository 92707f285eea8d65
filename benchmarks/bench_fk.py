"""Batch forward kinematics of the Niryo One: foreco (vectorised numpy) vs ikpy, in one run.

Baseline: ``ikpy.chain.Chain.forward_kinematics`` called once per configuration (ikpy has no
batch API), on a subsample; both are reported as configurations per second, with the ratio.
"""

from __future__ import annotations

import argparse
from importlib import resources

import numpy as np
from timing import timed


def main() -> None:
    from ikpy.chain import Chain

    from foreco.robot import load_robot

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=187_109, help="configurations for foreco")
    parser.add_argument("--n-baseline", type=int, default=5_000, help="configurations for ikpy")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    robot = load_robot("niryo_one")
    rng = np.random.default_rng(args.seed)
    q = rng.uniform(robot.lower, robot.upper, size=(args.n, robot.n_joints))
    best = min(timed(lambda: robot.forward_kinematics(q)) for _ in range(5))

    urdf = resources.files("foreco.robot") / "models" / "niryo_one.urdf"
    with resources.as_file(urdf) as path:
        chain = Chain.from_urdf_file(str(path), base_elements=["base_link"],
                                     active_links_mask=[False] + [True] * 6 + [False])
    sub = q[:args.n_baseline]
    full = np.zeros((len(sub), 8))
    full[:, 1:7] = sub
    t_ref = timed(lambda: [chain.forward_kinematics(row) for row in full])
    ours_rate, ref_rate = args.n / best, len(sub) / t_ref
    print(f"foreco batch FK: {args.n} configurations in {best * 1e3:.1f} ms "
          f"({ours_rate:,.0f}/s, best of 5)")
    print(f"ikpy per-configuration FK: {len(sub)} in {t_ref:.2f} s ({ref_rate:,.0f}/s)")
    print(f"ratio foreco/ikpy: {ours_rate / ref_rate:.0f}x")


if __name__ == "__main__":
    main()
