"""Errors raised by the data readers and writers.

Every message names where (file, episode, frame), the field, what was found and what was expected, so a
user can fix the input without reading our code.
"""

from __future__ import annotations


class DatasetError(ValueError):
    """A dataset or capture on disk (or about to be written) does not match its schema."""


class CaptureError(DatasetError):
    """A capture (nerfstudio transforms.json + images) is malformed."""


def bad(where: str, field: str, found: object, expected: str, cls: type[DatasetError] = DatasetError) -> DatasetError:
    """Build an error `"<where>: field '<field>': found <found>, expected <expected>"`."""
    return cls(f"{where}: field '{field}': found {found}, expected {expected}")
