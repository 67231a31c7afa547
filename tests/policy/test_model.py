import numpy as np
import pytest
import torch

from nerfaug.policy import ActionNormalizer, BCPolicy, PolicyConfig, PolicySpec
from nerfaug.policy.model import snap

SMALL = dict(image_size=32, encoder_channels=(8, 16), keypoints=8, d_model=32, heads=4, layers=1, head_hidden=32,
             chunk=3, history=2)


def _policy(cameras, tasks=("task",), conditioning="auto", **kw):
    torch.manual_seed(0)
    spec = PolicySpec(list(cameras), 7, ActionNormalizer(np.zeros(7), np.ones(7)), list(tasks))
    return BCPolicy(PolicyConfig(**{**SMALL, "task_conditioning": conditioning, **kw}), spec)


def _batch(B, n_cam, n_task=1, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randint(0, 256, (B, 2, n_cam, 3, 32, 32), generator=g, dtype=torch.uint8),
            "actions": torch.randn(B, 2, 3, 7, generator=g), "mask": torch.ones(B, 2, 3, dtype=torch.bool),
            "task": torch.randint(0, n_task, (B,), generator=g)}


@pytest.mark.parametrize("cameras", [("wrist",), ("wrist", "front")])
@pytest.mark.parametrize("tasks,conditioning", [(("task",), "none"), (("a", "b"), "auto"), (("a",), "film")])
def test_shapes(cameras, tasks, conditioning):
    policy = _policy(cameras, tasks, conditioning)
    assert policy.film == (conditioning != "none")
    batch = _batch(4, len(cameras), len(tasks))
    assert policy.predict(batch["obs"], batch["task"]).shape == (4, 2, 3, 7)
    loss, metrics = policy(batch)
    assert loss.ndim == 0 and torch.isfinite(loss) and set(metrics) >= {"loss", "l1_next_action"}
    loss.backward()
    grads = [p.grad for p in policy.encoders.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    policy.reset()
    obs = {c: np.full((48, 48, 3), 100, np.uint8) for c in cameras}  # resized to image_size inside
    for _ in range(3):
        a = policy.select_action(obs, task=tasks[-1])
        assert a.shape == (7,) and a.dtype == np.float32 and np.isfinite(a).all()


def test_task_conditioning_changes_the_prediction():
    policy = _policy(("wrist",), ("a", "b")).eval()
    obs = _batch(1, 1)["obs"]
    pa, pb = (policy.predict(obs, torch.tensor([t])) for t in (0, 1))
    assert not torch.allclose(pa, pb)
    with pytest.raises(ValueError, match="pass task="):
        policy.select_action({"wrist": np.zeros((32, 32, 3), np.uint8)})
    with pytest.raises(ValueError, match="unknown"):
        policy.select_action({"wrist": np.zeros((32, 32, 3), np.uint8)}, task="c")


def test_attention_is_causal_over_history():
    policy = _policy(("wrist", "front")).eval()
    obs = _batch(2, 2)["obs"]
    changed = obs.clone()
    changed[:, 1] = 255 - changed[:, 1]  # a different newest observation
    p0, p1 = policy.predict(obs), policy.predict(changed)
    torch.testing.assert_close(p0[:, 0], p1[:, 0])  # step 0 cannot see step 1
    assert not torch.allclose(p0[:, 1], p1[:, 1])


def test_masked_targets_do_not_count():
    policy = _policy(("wrist",)).eval()
    batch = _batch(3, 1)
    batch["mask"][:, :, 2] = False
    loss, _ = policy(batch)
    batch["actions"][:, :, 2] = 1e6  # only masked targets change
    loss_changed, _ = policy(batch)
    assert loss_changed == loss
    batch["mask"][0, 0, 2] = True
    assert policy(batch)[0] > 1e6


def test_bad_inputs():
    policy = _policy(("wrist", "front"))
    with pytest.raises(ValueError, match=r"lacks cameras \['front'\]"):
        policy.select_action({"wrist": np.zeros((32, 32, 3), np.uint8)})
    with pytest.raises(ValueError, match="expected"):
        policy.predict(torch.zeros(1, 2, 1, 3, 32, 32, dtype=torch.uint8))
    with pytest.raises(ValueError, match="uint8"):
        policy.select_action({"wrist": np.zeros((32, 32, 3)), "front": np.zeros((32, 32, 3))})
    with pytest.raises(ValueError, match="heads"):
        PolicyConfig(d_model=30, heads=4)
    with pytest.raises(ValueError, match="multiple of 8"):
        PolicyConfig(image_size=36)
    with pytest.raises(ValueError, match="exec_horizon"):
        PolicyConfig(chunk=2, exec_horizon=3)


def _proprio_policy(kind):
    torch.manual_seed(0)
    n = {"height": 2, "position": 4}[kind]
    spec = PolicySpec(["wrist"], 7, ActionNormalizer(np.zeros(7), np.ones(7)), ["task"],
                      ActionNormalizer(np.full(n, 0.1), np.full(n, 0.05)))
    return BCPolicy(PolicyConfig(**SMALL, proprio=kind), spec).eval()


@pytest.mark.parametrize("kind,seen", [("height", [2, 3]), ("position", [0, 1, 2, 3])])
def test_proprio_sees_only_its_gripper_columns(kind, seen):
    policy = _proprio_policy(kind)
    obs = _batch(1, 1)["obs"]
    grip = torch.tensor([[[0.1, 0.2, 0.3, 0.04]] * 2])
    base = policy.predict(obs, gripper=grip)
    for col in range(4):
        moved = grip.clone()
        moved[..., col] += 0.05
        assert (not torch.allclose(base, policy.predict(obs, gripper=moved))) == (col in seen), col
    with pytest.raises(ValueError, match=r"needs the gripper state \[B=1, h=2, 4\], got None"):
        policy.predict(obs)


def test_proprio_select_action_reads_the_gripper_state_from_obs():
    policy = _proprio_policy("height")
    img = np.full((32, 32, 3), 100, np.uint8)
    T = np.eye(4)
    acts = []
    for z in (0.1, 0.4):
        T[2, 3] = z
        policy.reset()
        acts.append(policy.select_action({"wrist": img, "T_world_gripper": T, "gripper_opening": 0.08}))
    assert acts[0].shape == (7,) and not np.allclose(acts[0], acts[1])
    with pytest.raises(ValueError, match=r"obs lacks \['T_world_gripper', 'gripper_opening'\]"):
        policy.select_action({"wrist": img})
    spec = PolicySpec(["wrist"], 7, ActionNormalizer(np.zeros(7), np.ones(7)))
    with pytest.raises(ValueError, match="needs spec.proprio_normalizer over 2 gripper-state columns, got None"):
        BCPolicy(PolicyConfig(**SMALL, proprio="height"), spec)


def test_obs_skip_adds_the_steps_camera_tokens_to_the_head_input():
    policy = _policy(("wrist", "front"), obs_skip=True).eval()
    seen = {}
    policy.trunk.register_forward_hook(lambda m, args, kwargs, out: seen.update(x=args[0], out=out), with_kwargs=True)
    obs = _batch(2, 2)["obs"]
    pred = policy.predict(obs)
    n, d = policy.tokens_per_step, SMALL["d_model"]
    tokens, out = seen["x"].reshape(2, 2, n, d), seen["out"].reshape(2, 2, n, d)
    ref = policy.head(out[:, :, -1] + tokens[:, :, 0] + tokens[:, :, 1]).reshape(pred.shape)
    torch.testing.assert_close(pred, ref)
    changed = obs.clone()
    changed[:, 1] = 255 - changed[:, 1]
    torch.testing.assert_close(policy.predict(changed)[:, 0], pred[:, 0])  # still causal over history
    plain = _policy(("wrist", "front"), obs_skip=False).eval()
    assert not torch.allclose(plain.predict(obs), pred)  # the same weights without the skip differ


def test_binary_action_dims_snap_only_those_dims_and_bad_indices_are_refused():
    obs = {"wrist": np.full((32, 32, 3), 90, np.uint8)}
    free, snapped = _policy(("wrist",)).eval(), _policy(("wrist",), binary_action_dims=(6,)).eval()  # same weights
    for _ in range(3):
        a, b = free.select_action(obs), snapped.select_action(obs)
        assert b[6] == float(a[6] >= 0.5) and b[6] in (0.0, 1.0)
        np.testing.assert_array_equal(a[:6], b[:6])
    assert PolicyConfig.from_dict(PolicyConfig(binary_action_dims=(6,)).to_dict()).binary_action_dims == (6,)
    with pytest.raises(ValueError, match="binary_action_dims.*below the data's action dimension 7"):
        _policy(("wrist",), binary_action_dims=(7,))
    for bad in [(-1,), (6, 6)]:
        with pytest.raises(ValueError, match="PolicyConfig.binary_action_dims"):
            PolicyConfig(binary_action_dims=bad)


def test_snap_close_raises_a_closing_command_to_1_and_leaves_an_opening_one():
    a = np.array([0.3, 0.7, 0.49, 0.5, 0.2], np.float32)
    np.testing.assert_array_equal(snap(a.copy(), (1, 2, 3, 4), "both"), np.float32([0.3, 1.0, 0.0, 1.0, 0.0]))
    np.testing.assert_array_equal(snap(a.copy(), (1, 2, 3, 4), "close"), np.float32([0.3, 1.0, 0.49, 1.0, 0.2]))
    np.testing.assert_array_equal(snap(a.copy(), (), "close"), a)
    with pytest.raises(ValueError, match="PolicyConfig.binary_snap.*'both' or 'close'"):
        PolicyConfig(binary_snap="open")
