"""wip-montecarlo's command line, parsed before numba, scipy.stats or matplotlib is imported.

So that ``--help`` and a bad option answer at once; the grid is run by wip_tools.montecarlo.
"""
from __future__ import annotations

import argparse
import sys

from wip_core.harness.cli import EXIT_CODES, common_args
from wip_core.harness.fastloop_scope import BATCH_OBSERVERS
from wip_core.sensing.noise_codes import SENSOR_CODES
from wip_ros.entry import module_doc


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="wip-montecarlo",
                                 description=module_doc("wip_tools.montecarlo"),
                                 epilog=EXIT_CODES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    common_args(ap)
    ap.add_argument("--noise", default="paper_relative,paper_additive",
                    help="sensor models (sensors.model), comma-separated: "
                         f"{', '.join(SENSOR_CODES)}; 'relative'/'relative_all'/"
                         "'additive' are short for paper_relative/paper_relative_all/"
                         "paper_additive")
    ap.add_argument("--levels", default="0.003,0.02,0.05",
                    help="error bounds b (sensors.error_bound): errors uniform in (-b, b)")
    ap.add_argument("--observer", default="inversion", choices=BATCH_OBSERVERS,
                    help="observer.method in the loop (default: the corrected inversion)")
    ap.add_argument("--dt", default="0.1", help="control periods, comma-separated")
    ap.add_argument("--widths", default="0.005,0.01,0.02,0.05,0.1",
                    help="layer widths w for |beta'| < w, comma-separated")
    ap.add_argument("--trajectories", type=int, default=200, help="trajectories per setting")
    ap.add_argument("--duration", type=float, default=700.0,
                    help="dimensionless time per trajectory (the paper's initial state "
                         "reaches beta' = 0 near t = 520)")
    ap.add_argument("--seed", type=int, default=0, help="base seed of all noise")
    ap.add_argument("--chunk", type=int, default=50, help="trajectories per task")
    ap.add_argument("--lmax", type=int, default=200, help="longest visit kept in the histogram")
    ap.add_argument("--conf", type=float, default=0.95, help="confidence level of the CIs")
    ap.add_argument("--backend", default="local", choices=("local", "dask"))
    ap.add_argument("--scheduler", default=None, help="dask scheduler address (backend dask)")
    ap.add_argument("--out-dir", default="out/montecarlo", help="folder for the CSV and PNGs")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--no-law", action="store_true",
                    help="leave out the dwell-time law's prediction (wip_core.analysis.dwell_law)")
    ap.add_argument("--law-trajectories", type=int, default=None,
                    help="trajectories of the law's reduced model per setting (default: 4 x "
                         "--trajectories, at least 200; its own CI is in the CSV)")
    ap.add_argument("--law-seed", type=int, default=16, help="seed of the law's reduced model")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from .montecarlo import run
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
