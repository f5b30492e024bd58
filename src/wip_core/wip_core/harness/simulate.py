"""wip-simulate: the headless closed loop (harness.loop) for a duration, written as a CSV."""
from __future__ import annotations

import argparse
import math
import sys

from wip_core import params
from .cli import EXIT_CODES, common_args, load_config, output_folder


def main(argv=None, own_process: bool | None = None) -> int:
    """Run wip-simulate with argv (default sys.argv).

    own_process (default: argv is None, as the console script calls it): the process is this
    command's, so that a short run may import the core interpreted (fastloop_scope).
    """
    ap = argparse.ArgumentParser(prog="wip-simulate", description=__doc__, epilog=EXIT_CODES)
    common_args(ap)
    ap.add_argument("--duration", type=float, default=100.0, help="dimensionless time to run")
    ap.add_argument("--seed", type=int, default=None, help="sensor-noise seed (parameter 'seed')")
    ap.add_argument("--out", default="wip.csv", help="CSV file to write")
    args = ap.parse_args(argv)
    try:
        cfg = load_config(args)
        if not (args.duration > 0 and math.isfinite(args.duration)):
            raise params.ParameterError("--duration", args.duration, "a finite value > 0")
    except params.ParameterError as e:
        print(f"wip-simulate: {e}", file=sys.stderr)
        return 2
    # The core (numba) after the arguments: --help and a usage error need none of it. A run
    # shorter than loading the compiled loop takes is interpreted: the same rows, bit for bit.
    from .fastloop_scope import interpret_quicker
    from wip_core.compiled.jit import interpreting
    own = argv is None if own_process is None else own_process
    with interpreting(own and "wip_core.dynamics.kernel" not in sys.modules
                      and interpret_quicker(cfg, args.duration)):
        from wip_core.harness import fastloop
        from wip_core.estimation import make_observer
        from .loop import COLUMNS, closed_loop, write_csv, write_table
        from wip_core.sensing.sensors import make_sensors
        from wip_core.control.stability import check_gains
    try:
        observer = make_observer(cfg)
        make_sensors(cfg)          # a bad sensor parameter is refused here, not mid-run
        output_folder(args.out, "wip-simulate", "--out")
    except params.ParameterError as e:
        print(f"wip-simulate: {e}", file=sys.stderr)
        return 2
    gains = check_gains(cfg)
    if not gains.stable:
        # wip-simulate runs experiments: it warns, whatever allow_unstable_gains says.
        print(f"wip-simulate: warning: {gains.reason}", file=sys.stderr)
    # The compiled loop where it covers cfg (the same rows, bit for bit), else the general one.
    res = fastloop.simulate(cfg, args.duration)
    if res is None:
        res = closed_loop(cfg, args.duration, observer=observer)

    def col(j: int) -> list:
        if isinstance(res, fastloop.TableResult):
            return res.table[:, j].tolist()
        return [r[j] for r in res.rows]

    try:
        if isinstance(res, fastloop.TableResult):
            write_table(args.out, res.table, fastloop.INT_COLUMNS)
        else:
            write_csv(args.out, res.rows)
    except OSError as e:
        print(f"wip-simulate: cannot write {args.out}: {e.strerror}", file=sys.stderr)
        return 2
    n_rows = len(col(0))
    pl = res.plant
    y = pl.y
    print(f"wip-simulate: model={cfg.model} periods={pl.periods} t={pl.t:g} "
          f"fallen={'yes' if res.fallen else 'no'} "
          f"max|alpha|={max(abs(a) for a in col(2)):.4g} rad")
    print(f"  final: A={y[0]:.6g} alpha={y[1]:.6g} alpha'={y[2]:.6g} beta={y[3]:.6g} "
          f"beta'={y[4]:.6g} contact={pl.mode}")
    contact = col(COLUMNS.index("contact"))
    # wip-plot marks a stop where a control instant finds the wheel stuck; the integrator also
    # counts those that end between two instants.
    sampled = sum(1 for a, b in zip(contact, contact[1:]) if b == 0 and a != 0)
    between = (f" ({sampled} at a control instant, as wip-plot marks them; "
               f"{pl.counts[0] - sampled} shorter than a control period)"
               if sampled < pl.counts[0] else "")
    print(f"  events: wheel stops={pl.counts[0]}{between} breakaways={pl.counts[1]} "
          f"chattering-guard steps={pl.counts[2]}")
    if cfg.observer.method != "exact":
        err = [o - a for o, a, v in zip(col(8), col(2), col(15)) if v]
        rms = math.sqrt(sum(e * e for e in err) / len(err)) if err else math.nan
        print(f"  observer: {cfg.observer.method} sensors={cfg.sensors.model}/"
              f"{cfg.sensors.accel_definition} rejected={n_rows - len(err)} "
              f"rms(alpha_obs - alpha)={rms:.3g} rad")
        det = observer.slip
        if det is not None and det.enabled:
            inj = sum(col(COLUMNS.index("slip_injected")))
            print(f"  slip: flagged {det.flagged} samples in {det.episodes} episodes "
                  f"({det.alarms} alarms, threshold {det.threshold:.3g}); injected {inj} samples")
    print(f"  wrote {args.out} ({n_rows} rows)")
    return 1 if res.fallen else 0


if __name__ == "__main__":
    sys.exit(main())
