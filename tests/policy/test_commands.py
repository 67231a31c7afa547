from pathlib import Path

import pytest
import tyro

from nerfaug.policy.commands import COMMANDS, EvalConfig
from nerfaug.policy.train import TrainConfig


def test_commands_and_flat_flags():
    assert set(COMMANDS) == {"train", "eval"}
    cfg = tyro.cli(TrainConfig, args=["d1", "d2", "-o", "out", "--steps", "5", "--image-size", "32",
                                      "--color-jitter", "0.3", "--device", "cuda"])
    assert cfg.datasets == (Path("d1"), Path("d2")) and cfg.output == Path("out") and cfg.steps == 5
    assert cfg.policy.image_size == 32 and cfg.policy.color_jitter == 0.3 and cfg.device == "cuda"
    ev = tyro.cli(EvalConfig, args=["pol", "--task", "lift_up_high", "--object", "banana", "--trials", "3"])
    assert ev.policy == Path("pol") and ev.trials == 3 and ev.object == "banana"


def test_config_errors_say_how_to_fix():
    with pytest.raises(ValueError, match="TrainConfig.steps"):
        TrainConfig(datasets=(Path("d"),), steps=0)
    with pytest.raises(ValueError, match="one or more dataset"):
        TrainConfig(datasets=())
    with pytest.raises(ValueError, match="EvalConfig.trials"):
        EvalConfig(policy=Path("p"), trials=0)


def test_eval_strip_needs_a_png_and_is_written_as_one(tmp_path):
    import imageio.v3 as iio
    import numpy as np

    from nerfaug.policy.commands import save_trial_strip

    with pytest.raises(ValueError, match="EvalConfig.strip.*png"):
        EvalConfig(policy=Path("p"), strip=Path("trials.gif"))
    frames = [np.full((8, 8, 3), v, np.uint8) for v in range(8)]
    save_trial_strip(tmp_path / "sub" / "trials.png", [({"seed": 3, "success": False, "steps": 5}, frames),
                                                       ({"seed": 2, "success": True, "steps": 3}, frames)])
    img = iio.imread(tmp_path / "sub" / "trials.png")
    assert img.shape == (2 * 16 + 2, 8 * 16 + 7 * 2, 3)  # 2 rows of 8 frames at 2x, 2 px white gaps
    assert img[0, 16 + 2, 0] == 1 and img[16 + 2, 0, 0] == 0 and img[16, 0, 0] == 255


def test_eval_binary_action_dims_flag():
    assert tyro.cli(EvalConfig, args=["pol"]).binary_action_dims is None  # the checkpoint's own
    assert tyro.cli(EvalConfig, args=["pol", "--binary-action-dims", "6"]).binary_action_dims == (6,)
    assert tyro.cli(TrainConfig, args=["d", "--binary-action-dims", "6"]).policy.binary_action_dims == (6,)
    assert tyro.cli(EvalConfig, args=["pol"]).binary_snap is None
    assert tyro.cli(EvalConfig, args=["pol", "--binary-snap", "close"]).binary_snap == "close"
    assert tyro.cli(TrainConfig, args=["d", "--binary-snap", "close"]).policy.binary_snap == "close"
