"""atomic_write: the old state or the new one, never half; no temporaries left behind."""

import json

import pytest

from nerfaug.data.atomic import atomic_write, write_bytes_atomic, write_json_atomic


def test_failure_leaves_the_old_file_and_no_temporary(tmp_path):
    write_json_atomic(tmp_path / "x.json", {"v": 1})

    def bad(tmp):
        tmp.write_text("half")
        raise KeyboardInterrupt  # Ctrl-C mid-write

    with pytest.raises(KeyboardInterrupt):
        atomic_write(tmp_path / "x.json", bad)
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]
    assert json.loads((tmp_path / "x.json").read_text()) == {"v": 1}


def test_directories_replace_directories(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "old.txt").write_text("old")

    def make(tmp):
        tmp.mkdir()
        (tmp / "new.txt").write_text("new")

    atomic_write(tmp_path / "d", make, fsync=True)
    assert [p.name for p in (tmp_path / "d").iterdir()] == ["new.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["d"]


def test_bytes_mode_and_nan_policy(tmp_path):
    p = write_bytes_atomic(tmp_path / "sub" / "a.bin", b"\x00\x01", fsync=True, mode=0o644)
    assert p.read_bytes() == b"\x00\x01" and (p.stat().st_mode & 0o777) == 0o644
    with pytest.raises(ValueError):
        write_json_atomic(tmp_path / "n.json", {"x": float("nan")}, allow_nan=False)
    assert not (tmp_path / "n.json").exists() and len(list(tmp_path.iterdir())) == 1
