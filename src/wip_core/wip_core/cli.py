"""What the command-line tools share: the parameter file and overrides, read one way."""
from __future__ import annotations

import argparse
import os

from . import params as P


def default_config() -> str | None:
    path = os.path.join(os.getcwd(), "config", "wip.yaml")
    return path if os.path.exists(path) else None


def common_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--config", default=None,
                    help="parameter file in ros__parameters form (default: ./config/wip.yaml "
                         "if present, else the built-in defaults, which equal it)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override one parameter, e.g. --set nu=0.1 (repeatable)")


def load_params(args) -> dict:
    overrides = list(args.set)
    if getattr(args, "seed", None) is not None:
        overrides.append(f"seed={args.seed}")
    return P.load(args.config or default_config(), overrides)
