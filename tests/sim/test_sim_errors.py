"""Bad input fails early with a message that says what to change."""

from pathlib import Path

import pytest

from nerfaug.sim.assets import AssetError
from nerfaug.sim.objects import get_object, mesh_object
from nerfaug.sim.record import RecordConfig


def test_unknown_task_and_object():
    with pytest.raises(ValueError, match="unknown task 'stack_blocks'; choose one of: remove_object"):
        RecordConfig(out=Path("x"), task="stack_blocks")
    with pytest.raises(ValueError, match="unknown object 'banana'; choose one of"):
        RecordConfig(out=Path("x"), object="banana")
    with pytest.raises(ValueError, match="--workers must be >= 0"):
        RecordConfig(out=Path("x"), workers=-1)


def _cube_obj(path: Path, half: float) -> Path:
    v = [(x, y, z) for x in (-half, half) for y in (-half, half) for z in (-half, half)]
    f = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    path.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v) + "".join(f"f {' '.join(map(str, q))}\n" for q in f))
    return path


def test_user_mesh_scale_and_load_errors(tmp_path):
    cube = _cube_obj(tmp_path / "cube.obj", 25.0)  # a 5 cm cube written in millimetres
    assert abs(mesh_object(cube, 0.001).height - 0.05) < 1e-6
    with pytest.raises(AssetError, match="would be 50 m across.*millimetres need 0.001"):
        mesh_object(cube, 1.0)
    with pytest.raises(AssetError, match="scale -1.0 is absurd"):
        mesh_object(cube, -1.0)
    bad = tmp_path / "broken.obj"
    bad.write_text("this is not a mesh\nf 1 2 3\n")
    with pytest.raises(AssetError, match="could not load mesh"):
        mesh_object(bad, 1.0)
    with pytest.raises(AssetError, match="does not exist"):
        get_object(str(tmp_path / "missing.obj"))


def test_recording_seeds_must_not_reach_evaluation_seeds():
    with pytest.raises(ValueError, match="overlap the evaluation seeds.*choose --seed between 0 and"):
        RecordConfig(out=Path("x"), episodes=10, seed=999_995)


def test_capture_config_errors():
    from nerfaug.sim.capture import CaptureConfig

    with pytest.raises(ValueError, match="--views"):
        CaptureConfig(out=Path("x"), views=2)
    with pytest.raises(ValueError, match="unknown object"):
        CaptureConfig(out=Path("x"), object="nope")
    with pytest.raises(ValueError, match="or both 0"):  # one ring given, the other framed: ambiguous
        CaptureConfig(out=Path("x"), distance_near=0.2)
    with pytest.raises(ValueError, match="--distance-near"):
        CaptureConfig(out=Path("x"), distance_near=0.3, distance_far=0.2)


def test_gripper_mjcf_of_a_static_only_dataset_renders_its_static_camera(tmp_path):
    import numpy as np

    from nerfaug.data.episodes import CameraSpec, DatasetMeta, DatasetWriter, Episode
    from nerfaug.geometry.camera import intrinsics_from_fovy
    from nerfaug.segment.gripper_render import GripperMJCF, GripperRenderer
    from nerfaug.sim.commands import write_gripper_mjcf
    from nerfaug.sim.gripper import home_pose
    from nerfaug.sim.scene import T_WORLD_STATIC_CAM

    intr = intrinsics_from_fovy(16, 16, 60.0)
    meta = DatasetMeta(task="lift_up_high", object_name="orange_juice", fps=10.0, support_z=0.0,
                       cameras=[CameraSpec("static", intr, "static", T_world_cam=T_WORLD_STATIC_CAM)])
    DatasetWriter(tmp_path / "demos", meta).add(Episode(frames={"static": np.zeros((2, 16, 16, 3), np.uint8)},
                                                        T_world_gripper=np.tile(np.eye(4), (2, 1, 1)),
                                                        gripper_opening=np.zeros(2, np.float32),
                                                        actions=np.zeros((2, 7), np.float32)))
    xml = write_gripper_mjcf(tmp_path / "demos", tmp_path / "gripper.xml")
    r = GripperRenderer(GripperMJCF(xml), "static", intr, T_WORLD_STATIC_CAM, mount="static")
    mask, _, _ = r.render(home_pose(0.0)[None], np.array([0.085]), colour=False, depth=False, whole=True)
    assert mask.any()
    r.close()
