"""Optional adapter: Segment Anything (the `segment-anything` package) prompted like `segment.prompt`.

Nothing is downloaded: the user gives the checkpoint file. The package is imported inside `SamSegmenter`, so
nerfaug works without it and only this adapter fails, with a message saying what to install or pass.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nerfaug.segment.prompt import Prompt

_MODEL_TYPES = ("vit_h", "vit_l", "vit_b")


class SamSegmenter:
    """`SamSegmenter(checkpoint, model_type, device)(image, prompt) -> mask uint8 [H, W] {0, 1}`."""

    def __init__(self, checkpoint: str | Path, model_type: str = "vit_b", device: str = "cpu") -> None:
        if model_type not in _MODEL_TYPES:
            raise ValueError(f"SamSegmenter: model_type {model_type!r} is not one of {_MODEL_TYPES}")
        path = Path(checkpoint)
        if not path.is_file():
            raise FileNotFoundError(
                f"SamSegmenter: no checkpoint at {path}. Segment Anything weights are never downloaded by "
                f"nerfaug; pass the path of a {model_type} checkpoint you have (e.g. sam_vit_b_01ec64.pth), "
                f"or use the GrabCut prompt path (no weights)."
            )
        try:
            from segment_anything import SamPredictor, sam_model_registry  # noqa: PLC0415
        except ImportError as e:
            raise ImportError(
                "SamSegmenter needs the optional package 'segment-anything' (pip install segment-anything); "
                f"it is not importable here ({e}). The GrabCut prompt path needs nothing extra."
            ) from e
        sam = sam_model_registry[model_type](checkpoint=str(path))
        sam.to(device)
        self._predictor = SamPredictor(sam)

    def __call__(self, image: np.ndarray, prompt: Prompt) -> np.ndarray:
        self._predictor.set_image(np.ascontiguousarray(image), image_format="RGB")
        box = None if prompt.box_xyxy is None else np.asarray(prompt.box_xyxy, np.float32)
        pts = np.asarray(prompt.points_xy, np.float32) if prompt.points_xy else None
        labels = np.ones(len(prompt.points_xy), np.int64) if prompt.points_xy else None
        masks, scores, _ = self._predictor.predict(point_coords=pts, point_labels=labels, box=box,
                                                   multimask_output=True)
        return masks[int(np.argmax(scores))].astype(np.uint8)
