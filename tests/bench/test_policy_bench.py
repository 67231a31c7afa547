"""`nerfaug bench policy`: config checks, the 2D-paste dataset on a tiny real lab dataset, Table 1 from a real run."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from nerfaug.bench import lab
from nerfaug.bench import policy_bench as pb
from nerfaug.bench import policy_report as pr
from nerfaug.data.episodes import DatasetReader


# ---------------------------------------------------------------------------------------------- config
def test_config_errors_say_what_to_fix():
    with pytest.raises(ValueError, match="unknown task 'juggle'"):
        pb.PolicyBenchConfig(tasks=("juggle",))
    with pytest.raises(ValueError, match="--rows must be distinct names from default nerfaug"):
        pb.PolicyBenchConfig(rows=("default", "nerf"))
    with pytest.raises(ValueError, match="--rows"):
        pb.PolicyBenchConfig(rows=("default", "default"))
    with pytest.raises(ValueError, match="--trials is 0, need >= 1"):
        pb.PolicyBenchConfig(trials=0)
    with pytest.raises(ValueError, match="--policy-seeds is 0, need >= 1"):
        pb.PolicyBenchConfig(policy_seeds=0)
    with pytest.raises(ValueError, match="--train-workers is -1, need >= 0"):
        pb.PolicyBenchConfig(train_workers=-1)
    with pytest.raises(ValueError, match="--color-jitter"):
        pb.PolicyBenchConfig(color_jitter=0.0)
    with pytest.raises(ValueError, match="unknown object 'unobtainium'"):
        pb.PolicyBenchConfig(objects=("lift_up_high:unobtainium",))
    with pytest.raises(ValueError, match="must differ from the original 'orange_juice'"):
        pb.PolicyBenchConfig(tasks=("lift_up_high",), objects=("lift_up_high:orange_juice",))
    with pytest.raises(ValueError, match="does not exist"):
        pb.PolicyBenchConfig(augment_bench_json=Path("/nonexistent/augment_bench.json"))
    with pytest.raises(ValueError, match="--cameras must be distinct names from wrist static"):
        pb.PolicyBenchConfig(cameras=("wrist", "top"))


def test_settings_of_an_older_run_are_checked_field_by_field(tmp_path):
    cfg = pb.PolicyBenchConfig(out=tmp_path)
    old = {k: getattr(cfg, k) for k in pb.PRODUCT_FIELDS if k != "cameras"}  # written before --cameras existed
    (tmp_path / "settings.json").write_text(json.dumps(old))
    pb._check_settings(cfg)  # a missing field is its default: the old products stay usable
    assert json.loads((tmp_path / "settings.json").read_text())["cameras"] == ["wrist"]
    pb._check_settings(cfg)  # tuples compare equal to their JSON lists
    with pytest.raises(ValueError, match="other settings.*cameras"):
        pb._check_settings(pb.PolicyBenchConfig(out=tmp_path, cameras=("wrist", "static")))


def test_per_task_steps_and_cameras():
    c = pb.PolicyBenchConfig(policy_steps=1000, policy_budget_s=60, task_policy_steps=("cook_with_pot:4000",),
                             task_cameras=("serve_on_plate:wrist+static",))
    assert c.steps_for("cook_with_pot") == (4000, 240.0) and c.steps_for("lift_up_high") == (1000, 60.0)
    assert c.cameras_for("serve_on_plate") == ("wrist", "static") and c.cameras_for("cook_with_pot") == ("wrist",)
    assert pb.PolicyBenchConfig(quick=True).steps_for("cook_with_pot")[0] == 60  # --quick drops the overrides
    for flag, entry, why in [("task_policy_steps", "cook_with_pot", "need TASK:VALUE"),
                             ("task_policy_steps", "cook_with_pot:0", "whole number >= 1, got '0'"),
                             ("task_policy_steps", "nope:100", "unknown task 'nope'"),
                             ("task_cameras", "serve_on_plate:wrist+top", "distinct names from wrist static")]:
        with pytest.raises(ValueError, match=re.escape(f"--{flag.replace('_', '-')} '{entry}': ") + f".*{why}"):
            pb.PolicyBenchConfig(**{flag: (entry,)})


def test_a_run_from_before_the_per_task_overrides_had_none(tmp_path):
    cfg = pb.PolicyBenchConfig(out=tmp_path, task_policy_steps=())
    old = {k: getattr(cfg, k) for k in pb.PRODUCT_FIELDS if k not in ("task_policy_steps", "task_cameras")}
    (tmp_path / "settings.json").write_text(json.dumps(old))
    pb._check_settings(cfg)  # its policies trained --policy-steps everywhere: usable as they are
    (tmp_path / "settings.json").write_text(json.dumps(old))
    with pytest.raises(ValueError, match="other settings.*task_policy_steps"):
        pb._check_settings(pb.PolicyBenchConfig(out=tmp_path))  # the default override would mix step counts


@pytest.mark.parametrize("field", ["square_to_pads", "erase_gripper_mjcf"])
def test_a_run_from_before_an_option_resumes_only_without_it(tmp_path, field):
    """square_to_pads: its augmented demos keep the original's yaw; erase_gripper_mjcf: its erase estimated the
    fingers from the demos."""
    cfg = pb.PolicyBenchConfig(out=tmp_path, **{field: False})
    old = {k: getattr(cfg, k) for k in pb.PRODUCT_FIELDS if k != field}
    (tmp_path / "settings.json").write_text(json.dumps(old))
    with pytest.raises(ValueError, match=f"other settings.*{field}.*False, True"):
        pb._check_settings(pb.PolicyBenchConfig(out=tmp_path))
    pb._check_settings(cfg)


def test_a_run_from_before_refine_one_view_refined_every_hold(tmp_path):
    cfg = pb.PolicyBenchConfig(out=tmp_path)
    old = {k: getattr(cfg, k) for k in pb.PRODUCT_FIELDS if k != "refine_one_view"}
    (tmp_path / "settings.json").write_text(json.dumps(old))
    with pytest.raises(ValueError, match="other settings.*refine_one_view.*True, False"):
        pb._check_settings(pb.PolicyBenchConfig(out=tmp_path, refine_one_view=False))
    pb._check_settings(cfg)  # the erase it cached refined them: the default resumes it
    assert "--no-refine-one-view" in lab.how_made({"refine_one_view": False})
    assert "refine" not in lab.how_made(dataclasses.asdict(cfg))


def test_quick_and_object_filters():
    q = pb.PolicyBenchConfig(quick=True)
    assert q.tasks == ("remove_object",) and q.novel_for("remove_object") == ["popcorn"]
    assert (q.episodes, q.trials, q.out) == (2, 2, Path("runs/bench/policy_quick")) and q.fast_erase
    c = pb.PolicyBenchConfig(tasks=("lift_up_high", "remove_object"), objects=("popcorn", "lift_up_high:yellow_book"))
    assert c.novel_for("lift_up_high") == ["popcorn", "yellow_book"] and c.novel_for("remove_object") == ["popcorn"]
    assert pb.PolicyBenchConfig(tasks=("cook_with_pot",)).novel_for("cook_with_pot") == ["butter", "yellow_milk"]


# ---------------------------------------------------------------------------------------------- 2D paste dataset
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny real lab dataset of tests/augment/test_pipeline.py (a module fixture there, not a conftest)."""
    from nerfaug.augment.erase import run_erase
    from nerfaug.augment.erase_config import EraseConfig

    root = tmp_path_factory.mktemp("paste")
    demos = lab.record_demos("lift_up_high", "", 2, 0, root / "demos", size=48)
    cap = lab.capture_object("popcorn", root / "cap", views=24, size=48)
    model = lab.train_model(cap, root / "model", seconds=0.0, steps=40)  # step-bounded: repeatable
    cache = root / "erase"
    run_erase(EraseConfig(workers=1, dataset=demos, out=cache, roi_min=(-0.05, -0.05, 0.0), roi_max=(0.05, 0.05, 0.16),
                          fill="telea"))
    return root, demos, cap, model, cache


def _bytes(root: Path) -> dict:
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_complete_paste_dataset_is_kept_as_made_after_a_move(tiny, tmp_path):
    import shutil

    from nerfaug.augment.baseline2d import write_baseline_dataset
    from nerfaug.sim.tasks import get_task

    root, demos, cap, model, cache = tiny
    d = tmp_path / "lift_up_high"
    shutil.copytree(demos, d / "demos")
    shutil.copytree(cache, d / "erase")
    write_baseline_dataset(demos, cache, cap, model, tmp_path / "elsewhere")
    shutil.copytree(tmp_path / "elsewhere", d / "paste2d" / "popcorn")  # a moved run: its meta names the old paths
    cfg, errors = pb.PolicyBenchConfig(out=tmp_path, rows=("paste2d",), episodes=2), {}
    out = pb._novel_data(cfg, lab.StageClock(tmp_path / "timings.json"), get_task("lift_up_high"), d, "popcorn",
                         {"popcorn": (cap, model)}, errors)
    assert not errors and out == {"paste2d": d / "paste2d" / "popcorn"}


def test_baseline_dataset_keeps_actions_and_pastes_inside_the_original(tiny):
    from nerfaug.augment.baseline2d import write_baseline_dataset
    from nerfaug.augment.erase_cache import EraseCache

    root, demos, cap, model, cache = tiny
    before, cache_before = _bytes(demos), _bytes(cache)
    r = write_baseline_dataset(demos, cache, cap, model, root / "paste")
    assert r["episodes_written"] == 2 and r["frames_pasted"] > 0
    assert _bytes(demos) == before and _bytes(cache) == cache_before  # the inputs are only read
    src, out = DatasetReader(demos), DatasetReader(root / "paste")
    assert out.meta.extra["provenance"]["stage"] == "baseline2d"
    assert out.meta.extra["provenance"]["source_hash"] == src.hash()
    assert out.meta.cameras == src.meta.cameras and out.indices == src.indices
    changed = []
    for i in src.indices:
        a, b, m_orig = src.load(i), out.load(i), EraseCache(cache).load(i)["mask_object"]["wrist"]
        for f in ("actions", "T_world_gripper", "gripper_opening"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        m = b.extras["mask_novel_wrist"]
        np.testing.assert_array_equal(b.frames["wrist"][m == 0], a.frames["wrist"][m == 0])
        for t in np.nonzero(m.reshape(len(m), -1).max(1))[0]:  # the paste stays in the original's box
            ys, xs = np.nonzero(m_orig[t] > 127)
            py, px = np.nonzero(m[t])
            assert ys.min() <= py.min() and py.max() <= ys.max() and xs.min() <= px.min() and px.max() <= xs.max()
        changed.append(np.abs(b.frames["wrist"][m > 127].astype(int) - a.frames["wrist"][m > 127].astype(int)))
    assert np.concatenate(changed).mean() > 5  # where the cut-out was pasted, the frame changed


def test_baseline_dataset_resumes_per_episode(tiny):
    from nerfaug.augment.baseline2d import write_baseline_dataset

    root, demos, cap, model, cache = tiny
    first = write_baseline_dataset(demos, cache, cap, model, root / "resume")
    ref = DatasetReader(first["out"]).load(1).frames["wrist"].copy()
    (Path(first["out"]) / "episode_000001.hdf5").unlink()  # as if the run had died before this episode
    again = write_baseline_dataset(demos, cache, cap, model, root / "resume")
    assert (again["episodes_already_done"], again["episodes_written"]) == (1, 1)
    np.testing.assert_array_equal(DatasetReader(again["out"]).load(1).frames["wrist"], ref)


# ---------------------------------------------------------------------------------------------- tables
def _ev(k: int, n: int) -> dict:
    from nerfaug.policy.evaluate import wilson_interval

    return {"successes": k, "trials": n, "success_rate": k / n, "ci95": list(wilson_interval(k, n))}


def test_table1_pools_the_per_novel_policies_and_keeps_the_method_order():
    t = {"task": "lift_up_high", "original": "orange_juice", "novel": ["popcorn", "yellow_book"], "errors": {},
         "evals": {"nerfaug/yellow_book": {"orange_juice": _ev(7, 20), "yellow_book": _ev(3, 20)},
                   "default": {"orange_juice": _ev(20, 20), "popcorn": _ev(0, 20), "yellow_book": _ev(1, 20)},
                   "nerfaug/popcorn": {"orange_juice": _ev(5, 20), "popcorn": _ev(3, 20)}}}
    cfg = pb.PolicyBenchConfig(tasks=("lift_up_high",))
    labels = {m: pr.label(m, cfg) for m in pr.METHODS}
    header, rows = pr.table1(t, ("oracle", "nerfaug", "default"), labels)
    assert header == ["method", "original: orange_juice", "novel: popcorn", "novel: yellow_book"]
    assert [r[0] for r in rows] == ["Default (original demos)", "NeRF-Aug (original + augmented, mixed)",
                                    "Oracle (original + novel-object demos, mixed)"]
    # 5/20 + 7/20 pooled: Wilson 95% for 12/40 is [0.1807, 0.4543] (centre 0.3175, half-width 0.1368).
    assert rows[1] == ["NeRF-Aug (original + augmented, mixed)", "12/40 = 30% [18%, 45%]",
                       "3/20 = 15% [5%, 36%]", "3/20 = 15% [5%, 36%]"]
    assert rows[2][1:] == ["-", "-", "-"]  # never evaluated: shown as missing, not as 0%


def test_real_tiny_run_report_and_resume(tmp_path):
    cfg = pb.PolicyBenchConfig(out=tmp_path / "pb", tasks=("lift_up_high", "remove_object"),
                               objects=("lift_up_high:yellow_book", "remove_object:popcorn"),
                               rows=("oracle", "default"), episodes=1, trials=1, policy_steps=5, policy_budget_s=0,
                               task_policy_steps=("lift_up_high:7",), task_cameras=("lift_up_high:wrist+static",),
                               threads=2)
    res = pb.run(cfg)
    t, t2 = res["tasks"]
    assert "error" not in t and not t["errors"] and "error" not in t2 and not t2["errors"], (t, t2)
    assert (t["cameras"], t["policy_steps"], t2["cameras"], t2["policy_steps"]) == (["wrist", "static"], 7, ["wrist"], 5)
    assert sorted(t2["policies"]) == ["default", "oracle/popcorn"] and sorted(t2["evals"]["default"]) == [
        "butter", "popcorn"]
    tm, pool = res["timings"], "lift_up_high+remove_object: train policies"  # both tasks' policies in one pool
    assert tm[pool]["seconds"] > 0 and "lift_up_high: train policies" not in tm
    assert [tm[f"{n}: train {k}"]["within"] for n, k in (("lift_up_high", "default"), ("lift_up_high",
            "oracle/yellow_book"), ("remove_object", "default"), ("remove_object", "oracle/popcorn"))] == [pool] * 4
    assert tm["remove_object: evaluate oracle_popcorn on popcorn"]["within"] == "lift_up_high+remove_object: evaluations"
    pools = next(rows for title, (_, rows) in pr.time_tables(res).items() if title.startswith("Pools"))
    assert [r[0] for r in pools] == [pool, "lift_up_high+remove_object: evaluations"]
    for (p,) in t["policies"].values():
        ck = json.loads((Path(p) / "config.json").read_text())
        assert ck["step"] == 7 and ck["spec"]["cameras"] == ["wrist", "static"]
    assert t["policy_steps_done"] == {"default": 7, "oracle/yellow_book": 7}  # no budget: every step made
    header, rows = t["table1"]
    assert [r[0] for r in rows] == [pr.label("default", cfg), pr.label("oracle", cfg)]
    for (key, obj), row, col in [(("default", "orange_juice"), 0, 1), (("default", "yellow_book"), 0, 2),
                                 (("oracle/yellow_book", "yellow_book"), 1, 2)]:
        on_disk = json.loads(next((tmp_path / "pb" / "lift_up_high" / "evals").glob(
            f"{key.replace('/', '_')}__{obj}__n1.json")).read_text())
        assert on_disk["seeds"] == [1_000_000]  # disjoint from the recording seeds
        # Wilson 95% for one trial: 0/1 -> [0, 0.79], 1/1 -> [0.21, 1].
        assert rows[row][col] == ("1/1 = 100% [21%, 100%]" if on_disk["successes"] else "0/1 = 0% [0%, 79%]")
    assert t["pictures"]["yellow_book"]["rows"] == ["original", "oracle"]  # no NeRF-Aug / paste rows were asked for
    for f in ("policy_bench.json", "policy_bench.md", "report.html", t["pictures"]["yellow_book"]["png"]):
        assert (tmp_path / "pb" / f).is_file(), f
    page = (tmp_path / "pb" / "report.html").read_text()
    assert "<svg" in page and "Oracle (original + novel-object demos, mixed)" in page and "Table 3" in page
    again = pb.run(cfg)  # a rerun resumes: every stage cached, the same figures
    assert [a["evals"] for a in again["tasks"]] == [t["evals"], t2["evals"]]
    assert all(v["cached"] for v in again["timings"].values())
    with pytest.raises(ValueError, match="other settings"):
        pb.run(pb.PolicyBenchConfig(out=tmp_path / "pb", tasks=("lift_up_high",), rows=("default",), episodes=2))
    # A second training seed joins the cells: seed 0's policy and evaluations are reused, seed 1's are new.
    ck = tmp_path / "pb" / "lift_up_high" / "policies" / "default" / "config.json"
    c = json.loads(ck.read_text())
    c["provenance"].update(train_seconds=1e4, seconds_trained=1e4)  # as if trained for hours, in the first pool
    ck.write_text(json.dumps(c))
    res2 = pb.run(dataclasses.replace(cfg, tasks=("lift_up_high",), rows=("default",), policy_seeds=2))
    two = res2["tasks"][0]
    # the new pool is timed by what it trained: seed 0's hours count in the pool that trained it, not again here
    assert res2["timings"]["lift_up_high: train policies"]["seconds"] <= res2["wall_s_this_run"]
    first, second = (Path(p) for p in two["policies"]["default"])
    assert first.name == "default" and second.name == "default_seed1"
    assert json.loads((second / "config.json").read_text())["provenance"]["train"]["seed"] == 1
    cell, old = two["evals"]["default"]["orange_juice"], t["evals"]["default"]["orange_juice"]
    assert cell["trials"] == 2 and cell["training_seeds"] == [0, 1] and cell["per_training_seed"][0] == old["successes"]
    assert cell["successes"] == sum(cell["per_training_seed"])
    assert two["table1"][1][0][1].endswith(f"({', '.join(map(str, cell['per_training_seed']))})")


def test_augment_bench_tables_join_the_report_or_say_why_not(tmp_path):
    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    good.write_text(json.dumps({"tasks": [], "config": {"throughput_demos": 30}}))
    bad.write_text("{}")
    assert pr.fidelity_tables(None) is None
    titles = list(pr.fidelity_tables(good))
    assert titles and all(k.startswith("augment bench: ") for k in titles) and any("Fidelity" in k for k in titles)
    (msg,) = pr.fidelity_tables(bad)
    assert msg.startswith(f"augment bench: could not read {bad} (KeyError")


def test_a_dataset_of_an_older_erase_cache_goes_with_its_policy_and_evals(tmp_path):
    from nerfaug.augment import model_info
    from nerfaug.augment.erase_cache import FORMAT, META, VERSION

    d, model = tmp_path / "lift_up_high", tmp_path / "model"
    (d / "erase").mkdir(parents=True)
    (d / "erase" / META).write_text(json.dumps({"format": FORMAT, "version": VERSION, "key": "new", "complete": True}))
    model.mkdir()
    (model / "config.json").write_text("{}")
    (model / "model.safetensors").write_bytes(b"weights")
    mh = model_info.content_hash(model)
    for novel, key, h in (("popcorn", "old", mh), ("yellow_book", "new", mh), ("blue_ketchup", "new", "other")):
        (d / "augmented" / novel).mkdir(parents=True)
        prov = {"erase_cache_key": key, "object_model_hash": h}
        (d / "augmented" / novel / "meta.json").write_text(json.dumps({"extra": {"provenance": prov}}))
        for seeded in (f"nerfaug_{novel}", f"nerfaug_{novel}_seed1"):  # training seeds 0 and 1
            (d / "policies" / seeded).mkdir(parents=True)
            (d / "evals").mkdir(exist_ok=True)
            (d / "evals" / f"{seeded}__{novel}__n20.json").write_text("{}")
    (d / "evals" / "default__popcorn__n20.json").write_text("{}")
    for novel in ("popcorn", "yellow_book", "blue_ketchup"):
        pb._drop_stale(d, "augmented", "nerfaug", novel, model)
    for novel in ("popcorn", "blue_ketchup"):  # another erase cache; another model
        assert not (d / "augmented" / novel).exists() and not list((d / "policies").glob(f"nerfaug_{novel}*"))
    assert sorted(p.name for p in (d / "evals").iterdir()) == ["default__popcorn__n20.json",
                                                               "nerfaug_yellow_book__yellow_book__n20.json",
                                                               "nerfaug_yellow_book_seed1__yellow_book__n20.json"]
    assert (d / "augmented" / "yellow_book" / "meta.json").is_file() and (d / "policies" / "nerfaug_yellow_book").is_dir()


def test_a_resumed_stage_is_timed_with_what_its_earlier_runs_spent(tmp_path):
    clock = lab.StageClock(tmp_path / "timings.json")
    assert lab.policy_state(tmp_path / "no_policy") == (False, 0.0)
    with clock.stage("train default", False, seconds_before=100.0):  # resumed from a checkpoint 100 s in
        pass
    assert 100.0 <= clock.rows["train default"]["seconds"] < 101.0 and not clock.rows["train default"]["cached"]
    with clock.stage("train default", True, seconds_before=5.0):  # finished: the recorded time stands
        pass
    again = lab.StageClock(tmp_path / "timings.json").rows["train default"]
    assert 100.0 <= again["seconds"] < 101.0 and again["cached"]
    with clock.stage("a+b: train policies", True):  # found done, never timed here (its jobs were, elsewhere)
        pass
    assert "a+b: train policies" not in lab.StageClock(tmp_path / "timings.json").rows


def test_jobs_run_alongside_others_show_their_seconds_but_count_once(tmp_path):
    clock = lab.StageClock(tmp_path / "timings.json")
    with clock.stage("t: train policies", False, seconds_before=30.0):
        pass
    clock.record_within("t: train default", 50.0, False, "t: train policies")
    clock.record_within("t: train oracle/x", 40.0, False, "t: train policies")
    clock.record_within("t: train default", 99.0, True, "t: train policies")  # finished before: its figure stands
    rows = lab.StageClock(tmp_path / "timings.json").rows
    assert rows["t: train default"] == {"seconds": 50.0, "cached": True, "within": "t: train policies"}
    assert pr._sum(rows, "t: train default") == "50.0*"  # the per-policy column shows its own seconds
    group = rows["t: train policies"]["seconds"]
    assert 30.0 <= group < 31.0
    res = {"timings": rows, "tasks": [], "wall_s_this_run": 1.0, "config": {"train_workers": 2}}
    (title,) = [k for k in pr.time_tables(res) if k.startswith("All stages")]
    assert title.startswith(f"All stages: {group:.0f} s")


def test_the_pool_takes_seed_by_seed_the_longest_jobs_first_and_keeps_ties_in_order():
    assert pb.pool_order([0, 0, 0, 0, 0], [1500, 6000, 1500, 5000, 6000]) == [1, 4, 3, 0, 2]
    assert pb.pool_order([0, 1, 0, 1], [1500, 6000, 3000, 1500]) == [2, 0, 1, 3]
    assert pb.pool_order([], []) == []


def test_pooled_tasks_show_their_own_seconds_and_the_pool_how_busy_it_kept_the_cores():
    pool, ev = "a+b: train policies", "a+b: evaluations"
    tm = {"a: record demos": {"seconds": 10.0, "cached": False}, "b: record demos": {"seconds": 4.0, "cached": False},
          "a: erase": {"seconds": 6.0, "cached": False},
          pool: {"seconds": 100.0, "cached": False}, ev: {"seconds": 30.0, "cached": True},
          "a: train default": {"seconds": 90.0, "cached": False, "within": pool},
          "b: train default": {"seconds": 60.0, "cached": False, "within": pool},
          "b: train colour": {"seconds": 30.0, "cached": False, "within": pool},
          "a: evaluate default on x": {"seconds": 40.0, "cached": True, "within": ev},
          "b: evaluate default on y": {"seconds": 8.0, "cached": True, "within": ev},
          "a: evaluations": {"seconds": 12.0, "cached": True}}  # a's cells of an earlier run, before pools
    tasks = [{"task": n, "original": "x", "novel": [], "episodes": 2} for n in ("a", "b")]
    res = {"timings": tm, "tasks": tasks, "wall_s_this_run": 1.0, "config": {"train_workers": 2, "eval_workers": 2}}
    tables = pr.time_tables(res)
    (t3,) = [rows for k, (_, rows) in tables.items() if "Table 3" in k]
    # own seconds of a's and b's policies and cells; data stages: a 10 + 6, b 4 (the pools are not theirs)
    assert [r[7:] for r in t3] == [["90.0", "40.0* + 12.0* (its pool's wall)", "16.0"], ["90.0", "8.0*", "4.0"]]
    (pools,) = [rows for k, (_, rows) in tables.items() if k.startswith("Pools")]
    # busy: 180 s of jobs over 100 s x 2 processes = 90%; 48 s over 30 s x 2 = 80%; the old pool's jobs untimed
    assert pools == [[pool, "100.0", "180.0", "90%"], [ev, "30.0*", "48.0*", "80%"], ["a: evaluations", "12.0*", "-", "-"]]
    (title,) = [k for k in tables if k.startswith("All stages")]
    assert title.startswith("All stages: 162 s")  # 10 + 4 + 6 + the pools' 100 + 30 + 12: each job counted once


def test_the_time_tables_show_how_many_steps_each_nerf_made():
    tm = {"NeRF x": {"seconds": 45.1, "cached": False}, "NeRF y": {"seconds": 46.0, "cached": True}}
    tasks = [{"task": "a", "original": "x", "novel": ["y"], "episodes": 2, "nerf_steps": {"x": 440, "y": 512}},
             {"task": "b", "original": "x", "novel": [], "episodes": 2}]  # a result saved before steps were kept
    tables = pr.time_tables({"timings": tm, "tasks": tasks, "wall_s_this_run": 1.0, "config": {}})
    (t3,) = [rows for k, (_, rows) in tables.items() if "Table 3" in k]
    (t2,) = [rows for k, (_, rows) in tables.items() if "Table 2" in k]
    assert [r[3] for r in t3] == ["45.1 (440 steps)", "45.1"] and t2[0][3] == "46.0* (512 steps)"


def test_the_report_names_the_policies_a_time_budget_stopped_short(tmp_path):
    assert lab.policy_steps_done(tmp_path) is None  # no checkpoint there
    t = {"task": "a", "original": "x", "novel": [], "errors": {}, "pictures": {}, "evals": {}, "policy_steps": 3000,
         "policy_steps_done": {"default": 3000, "colour": 2873, "oracle/y seed1": 1999, "paste2d/y": None}}
    md, (_, page) = pr._task_parts(t, ("default",), {"default": "Default"})
    line = "Stopped by the time budget before 3,000 steps: colour at 2,873, oracle/y seed1 at 1,999."
    assert line in md and line in page
    t["policy_steps_done"] = {"default": 3000}
    assert not any("Stopped" in m for m in pr._task_parts(t, ("default",), {"default": "Default"})[0])
    del t["policy_steps_done"]  # a result saved before the fifty-second stop
    assert not any("Stopped" in m for m in pr._task_parts(t, ("default",), {"default": "Default"})[0])


def test_a_stage_can_correct_whether_it_was_cached(tmp_path):
    clock = lab.StageClock(tmp_path / "timings.json")
    with clock.stage("t: erase", False):  # first run: computed
        pass
    with clock.stage("t: erase", True, seconds_before=7.0) as stage:  # looked done, but its inputs changed: reran
        stage["done"] = False
    assert clock.rows["t: erase"]["seconds"] >= 7.0 and not clock.rows["t: erase"]["cached"]
    with clock.stage("t: erase", False) as stage:  # found complete inside: the recorded time stands, cached
        stage["done"] = True
    assert lab.StageClock(tmp_path / "timings.json").rows["t: erase"] == {"seconds": clock.rows["t: erase"]["seconds"],
                                                                           "cached": True}
    assert clock.rows["t: erase"]["seconds"] >= 7.0


def test_gripper_snap_names_the_evaluations_and_reaches_policy_eval(tmp_path, monkeypatch):
    from nerfaug.policy import commands
    from nerfaug.sim.tasks import get_task

    p = {"task": get_task("lift_up_high"), "dir": tmp_path, "novel": ["yellow_book"],
         "policies": {"default": [(0, tmp_path / "pol"), (1, tmp_path / "pol1")]}}
    names = [j[3].name for j in pb._eval_jobs(pb.PolicyBenchConfig(tasks=("lift_up_high",), gripper_snap="close"), p)]
    assert names == ["default__orange_juice__n20_snap-close.json", "default_seed1__orange_juice__n20_snap-close.json",
                     "default__yellow_book__n20_snap-close.json", "default_seed1__yellow_book__n20_snap-close.json"]
    off = [j[3].name for j in pb._eval_jobs(pb.PolicyBenchConfig(tasks=("lift_up_high",)), p)]
    assert off[0] == "default__orange_juice__n20.json"  # the regressed evaluations keep their names
    seen = []
    monkeypatch.setattr(commands, "run_eval", lambda cfg: seen.append(cfg) or {})
    for snap in ("close", "off"):
        lab.evaluate_policy(tmp_path / "pol", "lift_up_high", "orange_juice", 1, tmp_path / f"{snap}.json",
                            gripper_snap=snap)
    assert (seen[0].binary_action_dims, seen[0].binary_snap) == ((6,), "close")
    assert (seen[1].binary_action_dims, seen[1].binary_snap) == (None, None)
    with pytest.raises(ValueError, match="--gripper-snap is 'open', need off, both or close"):
        pb.PolicyBenchConfig(tasks=("lift_up_high",), gripper_snap="open")
