"""Episode dataset: round trips, atomic/resumable writes, meta handling, in-memory validation, export."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import nerfaug.data.episodes as episodes_mod
from nerfaug.data import (
    CameraSpec,
    DatasetError,
    DatasetMeta,
    DatasetReader,
    DatasetWriter,
    export_robomimic,
    validate_episode,
)
from nerfaug.geometry.camera import Intrinsics


def assert_same_episode(a, b):
    assert set(a.frames) == set(b.frames)
    for cam in a.frames:
        assert a.frames[cam].dtype == b.frames[cam].dtype == np.uint8
        assert np.array_equal(a.frames[cam], b.frames[cam])
    for key in ("T_world_gripper", "gripper_opening", "actions", "T_world_obj0"):
        x, y = getattr(a, key), getattr(b, key)
        assert (x is None) == (y is None)
        if x is not None:
            assert np.array_equal(x, y), key  # bit-exact
    assert b.actions.dtype == np.float32
    assert (a.success, a.seed) == (b.success, b.seed)
    assert set(a.extras) == set(b.extras)
    for k in a.extras:
        assert a.extras[k].dtype == b.extras[k].dtype and np.array_equal(a.extras[k], b.extras[k])


def snapshot(root: Path) -> dict:
    return {p.name: (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns) for p in sorted(root.iterdir())}


def test_round_trip_bit_exact(dataset, meta):
    root, eps = dataset
    r = DatasetReader(root)
    assert r.meta == meta and len(r) == 3 and r.indices == [0, 1, 2]
    for i, ep in enumerate(eps):
        got = r.load(i)
        assert_same_episode(ep, got)
        assert r.length(i) == ep.num_steps
    with r.frames(0, "wrist") as f:
        assert isinstance(f, h5py.Dataset) and f.shape == eps[0].frames["wrist"].shape
        assert np.array_equal(f[1:3], eps[0].frames["wrist"][1:3])
    assert r.meta.extra == {"provenance": {"source": "test", "tuple": [1, 2]}}  # JSON-normalised


def test_layout_is_robomimic_like(dataset):
    root, eps = dataset
    with h5py.File(root / "episode_000000.hdf5", "r") as f:
        assert f.attrs["schema_version"] == 1 and f.attrs["nerfaug_format"] == "episode"
        g = f["data/demo_0"]
        assert g.attrs["num_samples"] == 5 and "seed" in g.attrs and "success" in g.attrs
        img = g["obs/wrist_image"]
        assert img.dtype == np.uint8 and img.chunks == (1, 12, 20, 3) and img.compression == "gzip"
        assert img.compression_opts == 1  # the fast level (episode_file.GZIP_LEVEL)
        assert set(g["obs"]) == {"wrist_image", "front_image", "T_world_gripper", "gripper_opening"}
        assert set(g["extras"]) == {"contact", "obj_mask"} and "T_world_obj0" in g and "actions" in g
    meta = json.loads((root / "meta.json").read_text())
    assert meta["schema_version"] == 1 and meta["cameras"][1]["model"] == "OPENCV"
    assert meta["cameras"][0]["T_world_cam"] is None and len(meta["cameras"][0]["T_gripper_cam"]) == 4


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(T=st.integers(1, 6), A=st.integers(1, 8), seed=st.one_of(st.none(), st.integers(0, 2**31)),
       success=st.booleans(), no_obj=st.booleans())
def test_round_trip_property(meta, make_episode, T, A, seed, success, no_obj):
    ep = make_episode(meta, T, seed=3, A=A)
    ep.seed, ep.success = seed, success
    if no_obj:
        ep.T_world_obj0, ep.extras = None, {}
    with tempfile.TemporaryDirectory() as d:
        i = DatasetWriter(d, meta).add(ep, index=7)
        assert i == 7
        assert_same_episode(ep, DatasetReader(d).load(7))


def test_reading_never_modifies(dataset):
    root, _ = dataset
    before = snapshot(root)
    r = DatasetReader(root)
    for i in r.indices:
        r.load(i), r.length(i)
    with r.frames(1, "front") as f:
        f[0]
    r.hash()
    export_robomimic(r, root.parent / "one.hdf5")
    assert snapshot(root) == before


def test_hash_is_content_hash(dataset, meta, make_episode):
    root, _ = dataset
    h = DatasetReader(root).hash()
    assert h == DatasetReader(root).hash() and len(h) == 64
    DatasetWriter(root, meta).add(make_episode(meta, 2, seed=9))
    assert DatasetReader(root).hash() != h


def test_exception_mid_add_leaves_valid_dataset_and_resumes(dataset, meta, make_episode, monkeypatch):
    root, _ = dataset
    real = episodes_mod.write_episode_file

    def boom(path, ep, m):
        with h5py.File(path, "w") as f:  # a partial file under the temp name...
            f.create_dataset("data/demo_0/actions", data=ep.actions)
        raise RuntimeError("disk on fire")  # ...then the process is interrupted

    monkeypatch.setattr(episodes_mod, "write_episode_file", boom)
    with pytest.raises(RuntimeError, match="disk on fire"):
        DatasetWriter(root, meta).add(make_episode(meta, 4, seed=5))
    assert sorted(p.name for p in root.iterdir()) == [f"episode_00000{i}.hdf5" for i in range(3)] + ["meta.json"]
    assert DatasetReader(root).indices == [0, 1, 2]
    monkeypatch.setattr(episodes_mod, "write_episode_file", real)
    w = DatasetWriter(root, meta)  # rerun: resumes
    assert w.indices == [0, 1, 2] and w.add(make_episode(meta, 4, seed=5)) == 3
    assert DatasetReader(root).load(3).num_steps == 4


def test_killed_process_leaves_valid_dataset_and_resumes(dataset, meta, make_episode):
    """A real hard kill (os._exit) mid-write: the temp file stays behind, readers ignore it, a rerun cleans it."""
    root, _ = dataset
    script = textwrap.dedent(f"""
        import os, sys, numpy as np
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        import conftest, nerfaug.data.episode_file as ef
        from nerfaug.data import DatasetWriter
        real = ef.write_demo
        def dying(g, ep, meta):
            real(g, ep, meta); g.file.flush(); os._exit(3)
        ef.write_demo = dying
        meta = conftest.build_meta()
        DatasetWriter({str(root)!r}, meta).add(conftest.build_episode(meta, 6, seed=4))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 3, proc.stderr
    leftovers = [p.name for p in root.iterdir() if p.name.endswith(".tmp")]
    assert len(leftovers) == 1 and leftovers[0].startswith(".episode_000003.hdf5.")
    r = DatasetReader(root)
    assert r.indices == [0, 1, 2] and all(r.load(i) for i in r.indices)
    w = DatasetWriter(root, meta)  # the dead process's temp file is cleaned up
    assert not [p for p in root.iterdir() if p.name.endswith(".tmp")]
    assert w.add(make_episode(meta, 6, seed=4)) == 3


def test_leftover_temp_file_is_ignored(dataset):
    root, _ = dataset
    (root / ".episode_000003.hdf5.99999999-abcd.tmp").write_bytes(b"\x89HDF partial")
    r = DatasetReader(root)
    assert r.indices == [0, 1, 2] and len(r) == 3


def test_meta_mismatch_and_overwrite(dataset, meta, make_episode):
    root, _ = dataset
    other = DatasetMeta(meta.task, meta.object_name, 15.0, meta.support_z, meta.cameras)
    with pytest.raises(DatasetError, match=r"differs in \['fps', 'extra.provenance'\].*overwrite=True"):
        DatasetWriter(root, other)
    nested = DatasetMeta(meta.task, meta.object_name, meta.fps, meta.support_z, meta.cameras,
                         extra={"provenance": {"source": "test", "tuple": (1, 3), "new": 1}})
    with pytest.raises(DatasetError, match=r"differs in \['extra.provenance.tuple', 'extra.provenance.new'\]"):
        DatasetWriter(root, nested)
    assert DatasetReader(root).meta == meta and len(DatasetReader(root)) == 3  # untouched
    (root / "notes.txt").write_text("mine")
    w = DatasetWriter(root, other, overwrite=True)
    assert len(w) == 0 and DatasetReader(root).meta == other and (root / "notes.txt").exists()
    assert w.add(make_episode(other, 2)) == 0


def test_equal_meta_rebuilt_resumes(dataset, meta):
    root, _ = dataset
    from_json = DatasetMeta.from_dict(json.loads((root / "meta.json").read_text()))
    assert from_json == meta and DatasetWriter(root, from_json).indices == [0, 1, 2]


def test_add_existing_index_and_bad_index(dataset, meta, make_episode):
    root, _ = dataset
    w = DatasetWriter(root, meta)
    with pytest.raises(DatasetError, match="episode 1 already exists"):
        w.add(make_episode(meta, 2), index=1)
    with pytest.raises(DatasetError, match="index"):
        w.add(make_episode(meta, 2), index=-1)
    assert w.add(make_episode(meta, 2), index=10) == 10 and w.add(make_episode(meta, 2)) == 11


def test_episode_files_without_meta_refused(tmp_path, meta):
    (tmp_path / "episode_000000.hdf5").write_bytes(b"x")
    with pytest.raises(DatasetError, match="no meta.json"):
        DatasetWriter(tmp_path, meta)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda ep: ep.frames.pop("front"), r"frames.*cameras \['wrist'\].*\['front', 'wrist'\]"),
        (lambda ep: ep.frames.update(side=ep.frames["front"]), r"exactly the dataset's cameras"),
        (lambda ep: ep.frames.update(wrist=ep.frames["wrist"][:, :11]), r"frames\[wrist\].*\(4, 11, 20, 3\).*\[T, 12, 20, 3\]"),
        (lambda ep: ep.frames.update(wrist=ep.frames["wrist"].astype(np.float32)), r"frames\[wrist\].*float32.*uint8"),
        (lambda ep: setattr(ep, "actions", ep.actions.astype(np.float64)), r"'actions'.*float64.*float32"),
        (lambda ep: setattr(ep, "actions", ep.actions[:3]), r"lengths.*actions=3"),
        (lambda ep: setattr(ep, "gripper_opening", ep.gripper_opening[:, None]), r"gripper_opening.*rank 1"),
        (lambda ep: ep.T_world_gripper.__setitem__((2, 0, 3), np.nan), r"T_world_gripper.*frame 2.*NaN"),
        (lambda ep: ep.T_world_gripper.__setitem__((1, 0, 0), 1.5), r"T_world_gripper.*frame 1.*not rigid"),
        (lambda ep: ep.actions.__setitem__((3, 0), np.inf), r"actions.*inf.*frame 3"),
        (lambda ep: setattr(ep, "T_world_obj0", np.eye(4) * 2), r"T_world_obj0"),
        (lambda ep: ep.extras.update(x=np.zeros(3)), r"lengths.*extras/x=3"),
        (lambda ep: ep.extras.update({"a/b": np.zeros(4)}), r"extras.*'a/b'"),
        (lambda ep: setattr(ep, "seed", "7"), r"seed"),
        (lambda ep: setattr(ep, "actions", np.zeros((0, 7), np.float32)), r"lengths"),
    ],
)
def test_validate_episode_errors(meta, make_episode, mutate, match):
    ep = make_episode(meta, 4)
    validate_episode(ep, meta, "ep")
    mutate(ep)
    with pytest.raises(DatasetError, match=match):
        validate_episode(ep, meta, "ep")


def test_add_validates_before_writing(tmp_path, meta, make_episode):
    ep = make_episode(meta, 4)
    ep.actions = ep.actions.astype(np.float64)
    w = DatasetWriter(tmp_path, meta)
    with pytest.raises(DatasetError, match=r"episode_000000.hdf5 \(episode 0, being added\).*actions"):
        w.add(ep)
    assert len(w) == 0


def test_camera_spec_validation():
    K = Intrinsics(8, 6, 7.0, 7.0, 4.0, 3.0)
    with pytest.raises(DatasetError, match="T_gripper_cam.*wrist camera needs"):
        CameraSpec("wrist", K, "wrist")
    with pytest.raises(DatasetError, match="T_world_cam.*None for a wrist"):
        CameraSpec("wrist", K, "wrist", T_gripper_cam=np.eye(4), T_world_cam=np.eye(4))
    with pytest.raises(DatasetError, match="mount.*'ceiling'"):
        CameraSpec("c", K, "ceiling", T_world_cam=np.eye(4))  # type: ignore[arg-type]
    with pytest.raises(DatasetError, match="not rigid"):
        CameraSpec("c", K, "static", T_world_cam=np.diag([1.0, 1, 2, 1]))
    with pytest.raises(DatasetError, match="name"):
        CameraSpec("a/b", K, "static", T_world_cam=np.eye(4))
    with pytest.raises(DatasetError, match="fps"):
        DatasetMeta("t", "o", 0.0, 0.0, [CameraSpec("c", K, "static", T_world_cam=np.eye(4))])


def test_export_robomimic(dataset, tmp_path):
    root, eps = dataset
    out = export_robomimic(DatasetReader(root), tmp_path / "out" / "demo.hdf5")
    with h5py.File(out, "r") as f:
        data = f["data"]
        assert sorted(data) == ["demo_0", "demo_1", "demo_2"] and data.attrs["total"] == 12
        env = json.loads(data.attrs["env_args"])
        assert env["env_name"] == "lift" and env["env_kwargs"]["cameras"][0]["name"] == "wrist"
        g = data["demo_1"]
        assert np.array_equal(g["obs/wrist_image"][()], eps[1].frames["wrist"])
        assert np.array_equal(g["obs/robot0_eef_pos"][()], eps[1].T_world_gripper[:, :3, 3])
        assert g["obs/robot0_eef_quat"].shape == (3, 4) and g["actions"].dtype == np.float32
        assert g["dones"][()].tolist() == [0, 0, 1] and g["rewards"][-1] == float(eps[1].success)
    assert not [p for p in out.parent.iterdir() if p.name.endswith(".tmp")]


def test_reader_missing_dir_and_index(tmp_path, dataset):
    with pytest.raises(DatasetError, match="no such directory"):
        DatasetReader(tmp_path / "nope")
    root, _ = dataset
    with pytest.raises(DatasetError, match="episode index.*found 9"):
        DatasetReader(root).load(9)
    with pytest.raises(DatasetError, match="cam.*'top'"):
        with DatasetReader(root).frames(0, "top"):
            pass
    os.remove(root / "meta.json")
    with pytest.raises(DatasetError, match="meta.json.*no such file"):
        DatasetReader(root)


def test_actions_only_matches_load(dataset):
    root, episodes = dataset
    r = DatasetReader(root)
    for i in r.indices:
        np.testing.assert_array_equal(r.actions(i), r.load(i).actions)


def test_gripper_state_only_matches_load_and_names_a_bad_frame(dataset):
    root, _ = dataset
    r = DatasetReader(root)
    for i in r.indices:
        pose, opening = r.gripper_state(i)
        ep = r.load(i)
        np.testing.assert_array_equal(pose, ep.T_world_gripper)
        np.testing.assert_array_equal(opening, ep.gripper_opening)
    with h5py.File(root / "episode_000001.hdf5", "r+") as f:
        f["data/demo_0/obs/gripper_opening"][2] = np.nan
    with pytest.raises(DatasetError, match=r"episode 1.*gripper_opening.*frame 2"):
        DatasetReader(root).gripper_state(1)
