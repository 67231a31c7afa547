"""`nerfaug bench NAME`: benchmarks that print a table and save JSON + markdown (+ pictures) under their --out."""

from __future__ import annotations

import importlib
import importlib.util
import typing
from typing import Annotated

import tyro

_BENCHES = {
    "sim": "nerfaug.bench.sim_bench",
    "object": "nerfaug.bench.object_bench",
    "erase": "nerfaug.bench.erase_bench",
    "augment": "nerfaug.bench.augment_bench",
    "policy": "nerfaug.bench.policy_bench",
}


def _flat(run):
    """Each module's `run(cfg: <flat config>) -> dict`, with its flags unprefixed (`--out`, not `--cfg.out`)."""
    (name, cfg_type), = ((k, v) for k, v in typing.get_type_hints(run, include_extras=True).items() if k != "return")

    def command(cfg) -> dict:
        return run(cfg)

    # Set as objects, not strings: this module's postponed annotations could not see cfg_type.
    command.__annotations__ = {"cfg": Annotated[cfg_type, tyro.conf.OmitArgPrefixes], "return": dict}
    command.__doc__ = run.__doc__
    return command


def _commands() -> dict:
    return {n: _flat(importlib.import_module(m).run) for n, m in _BENCHES.items() if importlib.util.find_spec(m)}


COMMANDS = _commands()
