"""`nerfaug augment DEMOS --object MODEL [--object MODEL2 ...] --erase-cache CACHE -o OUT`."""

from __future__ import annotations

from typing import Annotated

import tyro

from nerfaug.augment.config import AugmentConfig


def augment(cfg: Annotated[AugmentConfig, tyro.conf.OmitArgPrefixes]) -> None:
    """Draw each novel object into every episode (pose chain, NeRF render, eq. 4) and write one dataset per object."""
    from rich.console import Console
    from rich.table import Table

    from nerfaug.augment.pipeline import run_augment

    results = run_augment(cfg)
    table = Table(title="augmented datasets")
    for col in ("object", "episodes written", "already done", "skipped", "frames", "seconds", "frames/s", "output"):
        table.add_column(col)
    for r in results:
        fps = r["frames"] / r["seconds"] if r["seconds"] > 0 and r["frames"] else 0.0
        table.add_row(r["object"], str(r["episodes_written"]), str(r["episodes_already_done"]), str(len(r["skipped"])),
                      str(r["frames"]), f"{r['seconds']:.1f}", f"{fps:.0f}", r["out"])
    console = Console()
    console.print(table)
    for r in results:
        for s in r["skipped"]:
            console.print(f"[yellow]{r['object']}: episode {s['index']} skipped: {s['skipped']}[/]")


COMMANDS = augment
