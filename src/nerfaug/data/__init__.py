"""Data formats: the episode dataset (schema v1, `episodes`) and object captures (nerfstudio, `capture`)."""

from nerfaug.data.capture import ROI, Capture, read_capture, write_capture
from nerfaug.data.episodes import (
    SCHEMA_VERSION,
    CameraSpec,
    DatasetMeta,
    DatasetReader,
    DatasetWriter,
    Episode,
    export_robomimic,
    validate_episode,
)
from nerfaug.data.errors import CaptureError, DatasetError

__all__ = [
    "SCHEMA_VERSION", "CameraSpec", "DatasetMeta", "Episode", "DatasetWriter", "DatasetReader", "DatasetError",
    "CaptureError", "validate_episode", "export_robomimic", "ROI", "Capture", "read_capture", "write_capture",
]
