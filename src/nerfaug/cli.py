"""Entry points only: `nerfaug GROUP COMMAND [--flags]`.

Each stage exposes `COMMANDS: dict[str, callable]` in `nerfaug.<stage>.commands`; tyro turns each callable's
signature (a flat dataclass config) into flags. Groups are imported lazily so `nerfaug --help` stays fast and a
missing optional extra only breaks its own group.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

GROUPS: dict[str, tuple[str, str]] = {
    "sim": ("nerfaug.sim.commands", "the MuJoCo lab: record demos, capture objects, ground truth, preview"),
    "object": ("nerfaug.nerf.commands", "object NeRF: train, render, evaluate"),
    "erase": ("nerfaug.augment.erase_commands", "erase the original object from demos (masks + background fill)"),
    "augment": ("nerfaug.augment.commands", "render a novel object into demos at every frame's pose"),
    "policy": ("nerfaug.policy.commands", "behaviour-cloning policy: train, evaluate"),
    "bench": ("nerfaug.bench.commands", "benchmarks that print and save figures"),
    "demo": ("nerfaug.bench.demo", "run one task end to end on the built-in lab"),
}


def _available() -> dict[str, tuple[str, str]]:
    # Stages that do not exist yet are hidden, never stubbed.
    return {g: v for g, v in GROUPS.items() if importlib.util.find_spec(v[0]) is not None}


def _usage(groups: dict[str, tuple[str, str]]) -> str:
    width = max(len(g) for g in groups) if groups else 0
    rows = "\n".join(f"  {g:<{width}}  {desc}" for g, (_, desc) in groups.items())
    return f"usage: nerfaug GROUP COMMAND [--flags]   (nerfaug GROUP --help)\n\ngroups:\n{rows}\n"


def main(argv: list[str] | None = None) -> None:

    argv = list(sys.argv[1:] if argv is None else argv)
    groups = _available()
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage(groups))
        return
    group = argv[0]
    if group not in groups:
        print(f"nerfaug: unknown group {group!r}; choose one of: {', '.join(groups)}\n", file=sys.stderr)
        print(_usage(groups), file=sys.stderr)
        raise SystemExit(2)
    module = importlib.import_module(groups[group][0])
    commands = module.COMMANDS
    import tyro

    if callable(commands):  # a group with a single command (e.g. `nerfaug demo`)
        tyro.cli(commands, prog=f"nerfaug {group}", args=argv[1:])
    else:
        tyro.extras.subcommand_cli_from_dict(commands, prog=f"nerfaug {group}", args=argv[1:])


if __name__ == "__main__":
    main()
