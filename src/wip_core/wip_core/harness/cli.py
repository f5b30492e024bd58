"""What the command-line tools share: the parameter file and overrides, read one way."""
from __future__ import annotations

import argparse
import os
import sys

from wip_core import params

# One table for every command (docs/ros.md); each --help ends with it.
EXIT_CODES = ("exit status: 0 done; 1 the pendulum fell; 2 bad input (an argument, parameter "
              "or file), caught before anything started; 3 a node or the recorder failed")


def output_folder(path: str, prog: str, option: str, is_dir: bool = False) -> None:
    """Create the folder that will hold path (is_dir: path itself) if missing, and say so.

    Every tool treats a missing output folder alike (wip-simulate's first README command writes
    into out/). A folder that cannot be created is a ParameterError of option.
    """
    folder = os.path.abspath(path) if is_dir else os.path.dirname(os.path.abspath(path))
    if os.path.isdir(folder):
        return
    try:
        os.makedirs(folder)
    except OSError as e:
        raise params.ParameterError(option, path, f"a path whose folder can be created "
                                    f"({e.strerror})") from e
    print(f"{prog}: created the folder {folder}", file=sys.stderr, flush=True)


def default_config() -> str | None:
    path = os.path.join(os.getcwd(), "config", "wip.yaml")
    return path if os.path.exists(path) else None


def common_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--config", default=None,
                    help="parameter file in ros__parameters form (default: ./config/wip.yaml "
                         "if present, else the built-in defaults, which equal it)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override one parameter, e.g. --set nu=0.1 (repeatable)")


def load_config(args) -> params.Config:
    """Return the parameters of --config, --set (and --seed) as the Config a tool passes on."""
    overrides = list(args.set)
    if getattr(args, "seed", None) is not None:
        overrides.append(f"seed={args.seed}")
    return params.config(params.load(args.config or default_config(), overrides))
