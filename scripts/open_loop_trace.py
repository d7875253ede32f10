"""The open loop's episode under a table error, step by step: what its failure looks like.

The paper's open loop, under its +1 mm calibration error (our table 1 mm below the
robot's belief), lifted the block and ended near 40 deg. This prints what the simulated
one does (docs/baselines.md cites it), with the env's failure limits lifted unless
``--terminate``. Examples::

    python scripts/open_loop_trace.py --table -0.001
    python scripts/open_loop_trace.py --table -0.001 --force-weight 0.3 --every 6
    python scripts/open_loop_trace.py --table -0.001 --replay relative
"""

from __future__ import annotations

import argparse

from agents.experiments.paper import open_loop_trace
from suction_gym.cli import run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--table", type=float, default=-0.001, help="true minus believed table height, m")
    parser.add_argument("--replay", choices=("absolute", "relative"), default="absolute")
    parser.add_argument("--force-weight", type=float, default=0.1)
    parser.add_argument("--terminate", action="store_true", help="keep the env's failure limits")
    parser.add_argument("--every", type=int, default=3, help="print every k-th step (and the first five)")
    args = parser.parse_args(argv)
    rows = open_loop_trace(args.table, args.replay, args.force_weight, args.terminate)
    print("| step | angle ° | planned ° | edge slip mm | edge lift mm | push N | planned push N | edge ends N "
          "| failure |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["step"] < 5 or r["step"] % args.every == 0 or r is rows[-1]:
            print(f"| {r['step']} | {r['angle_deg']:.1f} | {r['planned_angle_deg']:.1f} | {r['edge_slip_mm']:.2f} | "
                  f"{r['edge_lift_mm']:.2f} | {r['push_n']:+.1f} | {r['planned_push_n']:+.1f} | "
                  f"{r['edge_normal_1_n']:.1f}, {r['edge_normal_2_n']:.1f} | {r['failure']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
