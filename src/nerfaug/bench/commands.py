"""`nerfaug bench NAME`: benchmarks that print a table and save JSON + markdown (+ pictures) under their --out."""

from __future__ import annotations

import importlib
import importlib.util

_BENCHES = {
    "sim": "nerfaug.bench.sim_bench",
    "object": "nerfaug.bench.object_bench",
    "erase": "nerfaug.bench.erase_bench",
    "augment": "nerfaug.bench.augment_bench",
    "policy": "nerfaug.bench.policy_bench",
}


def _commands() -> dict:
    # Each module's `run(cfg: <its flat config>) -> dict` is the command; tyro reads the annotation.
    return {name: importlib.import_module(mod).run for name, mod in _BENCHES.items() if importlib.util.find_spec(mod)}


COMMANDS = _commands()
