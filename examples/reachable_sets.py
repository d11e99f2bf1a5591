"""Reachable sets of the 3-D double integrator at t = 0.25, 0.5 and 1.0 s (like the paper's Fig. 1).

Draws the x-y, x-z and x-xdot projections of R(t) from a small initial box under
|u_i| <= 1 m/s^2 (support-function outlines), with Monte-Carlo trajectory end points and the
Lemma-1 contact points overlaid, and writes a PNG (see nerfreach.reach.figures).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nerfreach.reach.figures import draw_reachable_sets


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--out", type=Path, default=Path("outputs/reachable_sets.png"), help="PNG to write"
    )
    parser.add_argument("--samples", type=int, default=400, help="Monte-Carlo trajectories")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the samples")
    parser.add_argument("--quick", action="store_true", help="few samples, coarse outlines (tests)")
    args = parser.parse_args(argv)
    if args.samples < 1:
        parser.error("--samples must be >= 1")
    path = draw_reachable_sets(args.out, samples=args.samples, seed=args.seed, quick=args.quick)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
