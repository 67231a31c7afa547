import builtins

import pytest

from nerfaug.segment.sam import SamSegmenter


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="never downloaded"):
        SamSegmenter(tmp_path / "sam_vit_b.pth")


def test_missing_package_is_a_clear_error(tmp_path, monkeypatch):
    ckpt = tmp_path / "sam_vit_b.pth"
    ckpt.write_bytes(b"not really weights")
    real_import = builtins.__import__

    def no_sam(name, *a, **k):
        if name.startswith("segment_anything"):
            raise ImportError("No module named 'segment_anything'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_sam)
    with pytest.raises(ImportError, match="pip install segment-anything"):
        SamSegmenter(ckpt)


def test_bad_model_type():
    with pytest.raises(ValueError, match="model_type"):
        SamSegmenter("x.pth", model_type="vit_xl")
