"""Each way a written dataset can be corrupted on disk gets its own clear DatasetError (file, field, found, expected)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from nerfaug.data import DatasetError, DatasetReader

EP1 = "episode_000001.hdf5"


def _replace(f: h5py.File, key: str, data) -> None:
    del f[key]
    f.create_dataset(key, data=data)


def _h5(fn):
    def corrupt(root: Path) -> None:
        with h5py.File(root / EP1, "r+") as f:
            fn(f, f["data/demo_0"])
    return corrupt


def _meta(fn):
    def corrupt(root: Path) -> None:
        d = json.loads((root / "meta.json").read_text())
        fn(d)
        (root / "meta.json").write_text(json.dumps(d))
    return corrupt


def _nan_pose(f, g):
    T = g["obs/T_world_gripper"][()]
    T[2, 1, 3] = np.nan
    _replace(g, "obs/T_world_gripper", T)


def _scaled_pose(f, g):
    T = g["obs/T_world_gripper"][()]
    T[1, :3, :3] *= 1.05
    _replace(g, "obs/T_world_gripper", T)


def _bad_last_row(f, g):
    T = g["obs/T_world_gripper"][()]
    T[0, 3, 0] = 0.5
    _replace(g, "obs/T_world_gripper", T)


def _extra_camera(f, g):
    g.create_dataset("obs/side_image", data=np.zeros((3, 4, 4, 3), np.uint8))


EPISODE_CASES = {
    "actions wrong dtype": (_h5(lambda f, g: _replace(g, "actions", g["actions"][()].astype(np.float64))),
                            r"field 'actions': found dtype float64, expected float32"),
    "image wrong dtype": (_h5(lambda f, g: _replace(g, "obs/wrist_image", g["obs/wrist_image"][()].astype(np.uint16))),
                          r"obs/wrist_image': found dtype uint16, expected uint8"),
    "image wrong shape": (_h5(lambda f, g: _replace(g, "obs/front_image", np.zeros((3, 6, 9, 3), np.uint8))),
                          r"obs/front_image': found shape \(3, 6, 9, 3\), expected \[3, 6, 8, 3\]"),
    "NaN pose": (_h5(_nan_pose), r"'obs/T_world_gripper'|T_world_gripper'.*frame 2 has NaN"),
    "non-rigid pose": (_h5(_scaled_pose), r"T_world_gripper'.*frame 1 is not rigid.*det"),
    "bad last row": (_h5(_bad_last_row), r"T_world_gripper'.*frame 0 last row.*expected \[0, 0, 0, 1\]"),
    "pose wrong shape": (_h5(lambda f, g: _replace(g, "obs/T_world_gripper", np.zeros((3, 3, 4)))),
                         r"T_world_gripper'.*shape \(3, 3, 4\).*\[T, 4, 4\]"),
    "mismatched length": (_h5(lambda f, g: _replace(g, "obs/gripper_opening", np.zeros(2))),
                          r"'lengths': found .*gripper_opening=2.*same number of time steps"),
    "num_samples disagrees": (_h5(lambda f, g: g.attrs.__setitem__("num_samples", 7)),
                              r"'lengths': found num_samples=7, actions=3"),
    "NaN action": (_h5(lambda f, g: _replace(g, "actions", np.full((3, 7), np.nan, np.float32))),
                   r"'actions': found nan at index \(0, 0\) \(frame 0\)"),
    "non-rigid T_world_obj0": (_h5(lambda f, g: _replace(g, "T_world_obj0", np.diag([1.0, 1.0, -1.0, 1.0]))),
                               r"T_world_obj0'.*not rigid"),
    "missing dataset": (_h5(lambda f, g: g.__delitem__("obs/gripper_opening")),
                        r"data/demo_0/obs': found keys .*expected exactly"),
    "unexpected camera": (_h5(_extra_camera), r"obs/side_image.*cameras of meta.json"),
    "file schema version": (_h5(lambda f, g: f.attrs.__setitem__("schema_version", 2)),
                            r"schema_version'\]': found 2, expected 1"),
    "not our format": (_h5(lambda f, g: f.attrs.__setitem__("nerfaug_format", "robomimic")),
                       r"nerfaug_format'\]': found 'robomimic', expected 'episode'"),
    "missing file": (lambda root: (root / EP1).unlink(), r"field 'file': found no such file"),
    "truncated file": (lambda root: (root / EP1).write_bytes((root / EP1).read_bytes()[:800]),
                       r"field 'file': found an unreadable file"),
}


@pytest.mark.parametrize("case", list(EPISODE_CASES))
def test_corrupt_episode_file(dataset, case):
    root, _ = dataset
    corrupt, match = EPISODE_CASES[case]
    r = DatasetReader(root)
    r.load(1)  # valid before
    corrupt(root)
    before = {p.name: p.read_bytes() for p in root.iterdir()}
    with pytest.raises(DatasetError, match=match) as e:
        r.load(1)
    assert f"{EP1} (episode 1)" in str(e.value)  # names the file and the episode
    r.load(0), r.load(2)  # the others still load
    assert {p.name: p.read_bytes() for p in root.iterdir()} == before  # reading never writes


def test_lazy_frames_and_length_validate(dataset):
    root, _ = dataset
    _h5(lambda f, g: _replace(g, "obs/wrist_image", g["obs/wrist_image"][()].astype(np.uint16)))(root)
    r = DatasetReader(root)
    with pytest.raises(DatasetError, match="wrist_image.*uint16"):
        with r.frames(1, "wrist"):
            pass
    assert r.length(1) == 3


META_CASES = {
    "schema version": (_meta(lambda d: d.update(schema_version=2)), r"'schema_version': found 2, expected 1"),
    "no schema version": (_meta(lambda d: d.pop("schema_version")), r"'schema_version': found None"),
    "unknown mount": (_meta(lambda d: d["cameras"][0].update(mount="ceiling")),
                      r"cameras\[0\]: field 'mount': found 'ceiling', expected one of \('wrist', 'static'\)"),
    "unknown model": (_meta(lambda d: d["cameras"][1].update(model="FISHEYE")),
                      r"cameras\[1\]: field 'model': found 'FISHEYE', expected one of \('PINHOLE', 'OPENCV'\)"),
    "pinhole with dist": (_meta(lambda d: d["cameras"][1].update(model="PINHOLE")),
                          r"cameras\[1\]: field 'intrinsics.dist'"),
    "non-rigid mount": (_meta(lambda d: d["cameras"][0]["T_gripper_cam"][0].__setitem__(0, 3.0)),
                        r"cameras\[0\]: CameraSpec 'wrist': field 'T_gripper_cam' is not rigid"),
    "NaN mount": (_meta(lambda d: d["cameras"][1]["T_world_cam"][0].__setitem__(3, float("nan"))),
                  r"T_world_cam' has NaN"),
    "missing mount matrix": (_meta(lambda d: d["cameras"][0].update(T_gripper_cam=None)),
                             r"'T_gripper_cam': found None"),
    "bad intrinsics": (_meta(lambda d: d["cameras"][0]["intrinsics"].update(fx=-1)), r"'intrinsics'.*focal"),
    "NaN cx": (_meta(lambda d: d["cameras"][0]["intrinsics"].update(cx=float("nan"))), r"'intrinsics'.*(cx=nan|finite)"),
    "missing fps": (_meta(lambda d: d.pop("fps")), r"'fps': found nothing"),
    "bad fps": (_meta(lambda d: d.update(fps="fast")), r"'fps': found 'fast', expected a finite number"),
    "not json": (lambda root: (root / "meta.json").write_text("{oops"), r"unreadable JSON"),
}


@pytest.mark.parametrize("case", list(META_CASES))
def test_corrupt_meta(dataset, case):
    root, _ = dataset
    corrupt, match = META_CASES[case]
    corrupt(root)
    with pytest.raises(DatasetError, match=match) as e:
        DatasetReader(root)
    assert "meta.json" in str(e.value)
