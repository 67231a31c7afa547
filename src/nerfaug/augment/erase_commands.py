"""`nerfaug erase DEMOS --original MODEL -o CACHE` (or `--prompts PROMPTS.json` / `--roi-min ... --roi-max ...`)."""

from __future__ import annotations

from typing import Annotated

import tyro

from nerfaug.augment.erase_config import EraseConfig


def erase(cfg: Annotated[EraseConfig, tyro.conf.OmitArgPrefixes]) -> None:
    """Erase the original object from every frame of the demos: masks (object, fingers), background NeRF, fill.
    The cache is computed once per task and reused for every novel object; a rerun resumes."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from nerfaug.augment.erase import run_erase

    cols = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*cols) as progress:
        r = run_erase(cfg, progress)
    table = Table(title=f"erase cache {r['cache']}")
    for col in ("episodes", "resumed", "frames now", "masks s", "fingers/plates s", "background s", "fill s", "total s"):
        table.add_column(col)
    table.add_row(str(r["episodes"]), str(r["resumed"]), str(r["frames_erased_now"]), f"{r['masks_s']:.1f}",
                  f"{r['occluders_s']:.1f}", f"{r['background_s']:.1f}", f"{r['fill_s']:.1f}", f"{r['seconds']:.1f}")
    Console().print(table)


COMMANDS = erase
