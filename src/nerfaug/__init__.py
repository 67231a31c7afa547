"""nerfaug: NeRF-Aug (CoRL 2025) — render a novel object into expert demonstrations at every frame's pose."""

__version__ = "0.1.0"
