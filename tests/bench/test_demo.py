"""`nerfaug demo --quick` end to end: every stage real (lab, NeRF, erase, augment, policies, rollouts, report)."""

import json

import pytest

from nerfaug.bench.demo import DemoConfig, run_demo


def test_quick_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    s = run_demo(DemoConfig(out=out, quick=True, threads=2))
    assert set(s["results"]) == {"default/original", "default/novel", "nerfaug/original", "nerfaug/novel"}
    for r in s["results"].values():
        assert r["trials"] == 2 and 0 <= r["successes"] <= 2
        lo, hi = r["ci95"]
        assert 0 <= lo <= r["success_rate"] <= hi <= 1
    for f in ("report.html", "report.md", "strip.png", "success.svg", "results.json", "timings.json"):
        assert (out / f).is_file(), f
    html = (out / "report.html").read_text()
    assert "NeRF-Aug" in html and "strip.png" in html
    timings = json.loads((out / "timings.json").read_text())
    assert "erase original" in timings and "augment (render + composite)" in timings
    done = s["policy_steps_done"]  # the 30 s cap may stop a 60-step policy short on a slow machine: the report says so
    assert set(done) == {"Default", "NeRF-Aug"} and all(1 <= n <= 60 for n in done.values()), done
    assert ("Stopped by the time budget" in (out / "report.md").read_text()) == any(n < 60 for n in done.values())
    # A rerun resumes from the cached stages instead of recomputing them.
    s2 = run_demo(DemoConfig(out=out, quick=True, threads=2))
    assert s2["results"] == s["results"]
    again = json.loads((out / "timings.json").read_text())
    assert again["train Default policy"]["cached"]
    assert again["augment (render + composite)"] == {**timings["augment (render + composite)"], "cached": True}
    # Another --trials evaluates again (the trial count is in each evaluation's file name); the policies stay cached.
    s3 = run_demo(DemoConfig(out=out, quick=True, threads=2, trials=1))
    assert all(r["trials"] == 1 for r in s3["results"].values())
    assert json.loads((out / "timings.json").read_text())["train NeRF-Aug policy"]["cached"]


def test_demo_bad_input():
    with pytest.raises(ValueError, match="unknown task"):
        DemoConfig(task="juggle")
    with pytest.raises(ValueError, match="must differ"):
        DemoConfig(task="lift_up_high", novel="orange_juice")
    with pytest.raises(ValueError, match="--nerf-steps must be >= 1"):
        DemoConfig(nerf_steps=0)
    with pytest.raises(ValueError, match="--train-workers and --nerf-seconds >= 0"):
        DemoConfig(nerf_seconds=-1.0)


def test_a_demo_folder_from_before_its_settings_resumes_only_with_the_legacy_options(tmp_path):
    (tmp_path / "timings.json").write_text('{"record demos": {"seconds": 1.0, "cached": false}}')
    with pytest.raises(ValueError, match="erase_gripper_mjcf.*use another --out"):
        run_demo(DemoConfig(out=tmp_path))
    assert not (tmp_path / "settings.json").exists()  # refused before anything was written
    legacy = DemoConfig(out=tmp_path, erase_gripper_mjcf=False, redraw_fingers=False, square_to_pads=False)
    from nerfaug.bench import demo, lab

    lab.check_settings(tmp_path, {k: getattr(legacy, k) for k in demo.PRODUCT_FIELDS}, {}, demo.LEGACY, "demo",
                       legacy_if_unwritten=True)  # what that run made: accepted and written down
    assert json.loads((tmp_path / "settings.json").read_text())["erase_gripper_mjcf"] is False
    with pytest.raises(ValueError, match="redraw_fingers"):
        run_demo(DemoConfig(out=tmp_path, erase_gripper_mjcf=False, square_to_pads=False))
