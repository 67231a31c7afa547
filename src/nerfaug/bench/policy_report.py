"""The policy benchmark's tables and report: Table 1 cells with Wilson intervals, the time tables, the augment
benchmark's fidelity tables, markdown + HTML + JSON (`nerfaug bench policy`, see `bench.policy_bench`)."""

from __future__ import annotations

import html
import json
from pathlib import Path

from nerfaug.bench import lab, report
from nerfaug.workers import n_workers

METHODS = ("default", "nerfaug", "paste2d", "colour", "oracle")
PER_NOVEL = ("nerfaug", "paste2d", "oracle")  # one policy per novel object; the others one per task


def label(method: str, cfg) -> str:
    """Table 1 row name (cfg: a PolicyBenchConfig); it says what each policy was trained on."""
    mix = "original + {}, mixed" if cfg.mix else "{} only"
    return {"default": "Default (original demos)", "nerfaug": f"NeRF-Aug ({mix.format('augmented')})",
            "paste2d": f"2D paste ({mix.format('pasted')})",
            "colour": f"Colour jitter {cfg.color_jitter:g} (original demos)",
            "oracle": f"Oracle ({mix.format('novel-object demos')})"}[method]


# ---------------------------------------------------------------------------------------------- tables
def cell_text(r: dict | None) -> str:
    if not r:
        return "-"
    lo, hi = r["ci95"]
    each = r.get("per_training_seed", [])
    seeds = f" ({', '.join(map(str, each))})" if len(each) > 1 else ""  # successes of each training seed's policy
    return f"{r['successes']}/{r['trials']} = {r['success_rate']:.0%} [{lo:.0%}, {hi:.0%}]{seeds}"


def pooled(parts: list[dict]) -> dict | None:
    """Several policies' trials on one object as one binomial sample (a row's training seeds; the per-novel rows'
    original column)."""
    from nerfaug.policy.evaluate import wilson_interval

    if not parts:
        return None
    k, n = sum(p["successes"] for p in parts), sum(p["trials"] for p in parts)
    return {"successes": k, "trials": n, "success_rate": k / n, "ci95": list(wilson_interval(k, n)),
            "pooled_over": len(parts)}


def cells(t: dict, method: str) -> dict[str, dict | None]:
    """Table 1 cells of one row: {object: summary} over the original and each novel object."""
    ev = t["evals"]
    if method not in PER_NOVEL:
        return {o: ev.get(method, {}).get(o) for o in [t["original"], *t["novel"]]}
    own = {o: ev.get(f"{method}/{o}", {}).get(o) for o in t["novel"]}
    orig = [ev[k][t["original"]] for k in ev if k.startswith(method + "/") and t["original"] in ev[k]]
    return {t["original"]: pooled(orig), **own}


def table1(t: dict, rows: tuple[str, ...], labels: dict) -> tuple[list[str], list[list]]:
    header = ["method", f"original: {t['original']}", *(f"novel: {o}" for o in t["novel"])]
    return header, [[labels[m], *(cell_text(c) for c in cells(t, m).values())] for m in METHODS if m in rows]


def _s(timings: dict, key: str) -> str:
    """Seconds of a stage as first computed; '*' = cached in this run (the figure is from the run that made it)."""
    r = timings.get(key)
    return "-" if r is None else f"{r['seconds']:.1f}{'*' if r.get('cached') else ''}"


def _steps(task: dict, obj: str) -> str:
    """' (N steps)' of an object NeRF, where the result records it (runs before the fiftieth stop do not)."""
    n = task.get("nerf_steps", {}).get(obj)
    return "" if n is None else f" ({n} steps)"


def _sum(timings: dict, name: str) -> str:
    """Seconds of the stage `name` and of its `name seedK` policies (--policy-seeds), summed."""
    return _fmt([r for k, r in timings.items() if k == name or k.startswith(name + " seed")])


def _fmt(rs: list[dict]) -> str:
    return f"{sum(r['seconds'] for r in rs):.1f}{'*' if all(r.get('cached') for r in rs) else ''}" if rs else "-"


def _own(timings: dict, prefix: str) -> list[dict]:
    """The rows named `prefix...` of jobs timed within a pool (their own seconds, not the pool's wall clock)."""
    return [r for k, r in timings.items() if k.startswith(prefix) and "within" in r]


POOLS = (": train policies", ": evaluations")  # a pool's stage: its jobs are timed `within` it


def time_tables(res: dict) -> dict[str, tuple[list[str], list[list]]]:
    tm, t3, t2 = res["timings"], [], []
    for t in (t for t in res["tasks"] if "error" not in t):
        n, o0 = t["task"], t["original"]
        cells = _own(tm, f"{n}: evaluate ")
        evals = [_fmt(cells)] if cells else []
        if f"{n}: evaluations" in tm:  # cells evaluated before pools: timed only as their task's own pool
            evals.append(f"{_s(tm, f'{n}: evaluations')} (its pool's wall)")
        data = [r for k, r in tm.items() if k.startswith(f"{n}: ") and "within" not in r and not k.endswith(POOLS)]
        nerf = {o: _s(tm, f"NeRF {o}") + _steps(t, o) for o in [o0, *t["novel"]]}
        t3.append([n, t["episodes"], _s(tm, f"{n}: record demos"), nerf[o0], _s(tm, f"{n}: erase"),
                   _sum(tm, f"{n}: train default"), _sum(tm, f"{n}: train colour"),
                   _fmt(_own(tm, f"{n}: train ")), " + ".join(evals) or "-", _fmt(data)])
        for o in t["novel"]:
            t2.append([n, o, _s(tm, f"capture {o}"), nerf[o], _s(tm, f"{n}: augment {o}"),
                       _s(tm, f"{n}: paste2d {o}"), _s(tm, f"{n}: record oracle {o}"),
                       *(_sum(tm, f"{n}: train {m}/{o}") for m in PER_NOVEL)])
    total = sum(r["seconds"] for r in tm.values() if "within" not in r)
    pools = []
    for k, r in tm.items():
        if k.endswith(POOLS) and "within" not in r:
            jobs = [j for j in tm.values() if j.get("within") == k]
            workers = n_workers(res["config"].get("train_workers" if k.endswith(POOLS[0]) else "eval_workers", 1),
                                len(jobs))
            busy = sum(j["seconds"] for j in jobs) / max(r["seconds"], 1e-9) / workers
            pools.append([k, _fmt([r]), _fmt(jobs), f"{busy:.0%}" if jobs else "-"])  # "-": jobs timed before pools
    return {
        "Time per task, the layout of the paper's Table 3 (seconds on this machine; * = cached this run)": (
            ["task", "demos", "record demos", "NeRF original", "erase", "train Default", "train Colour",
             "train all its policies (each one's s, summed)", "its evaluations (each cell's s, summed)",
             "its data stages (wall)"], t3),
        "Time per novel object, the layout of the paper's Table 2 (seconds; * = cached this run)": (
            ["task", "novel", "capture", "NeRF", "augment (render + composite)", "2D paste", "Oracle demos",
             "train NeRF-Aug", "train 2D paste", "train Oracle"], t2),
        "Pools: the policies and evaluations of the tasks named, run together (seconds; busy = the jobs' own seconds "
        "over the pool's wall clock times its processes)": (["pool", "wall", "jobs' own seconds", "busy"], pools),
        f"All stages: {total:.0f} s as first computed; this run {res['wall_s_this_run']:.0f} s wall": (
            ["stage", "seconds", ""], [[k, v["seconds"], lab.stage_flags(v)] for k, v in tm.items()]),
    }


def fidelity_tables(path: Path | None) -> dict | None:
    """The tables of `nerfaug bench augment` (fidelity vs ground truth, its Table 2/3 timings) from its JSON."""
    if path is None:
        return None
    try:
        from nerfaug.bench.augment_bench import _tables

        return {f"augment bench: {k}": [h, r] for k, (h, r) in _tables(json.loads(Path(path).read_text())).items()}
    except Exception as e:  # noqa: BLE001 - a JSON of another version must not sink the policy report
        return {f"augment bench: could not read {path} ({type(e).__name__}: {e})": [["-"], []]}


NOTES = """Cells: successes/trials = rate [95% Wilson interval]; every policy of a task ran the same evaluation seeds
1,000,000.. (recording seeds are below 1,000,000). NeRF-Aug, 2D paste and Oracle are one policy per novel object;
their original-object cell pools the trials of those policies. {mix} Default and Colour saw the original demos only
({n} episodes). Policies: {steps} steps{budget}, {px} px input from {cams}. {seeds} The 2D paste puts the nearest capture
photo's cut-out into the box of the original's mask over the original frame (augment.baseline2d). {fingers}"""


def _notes(res: dict) -> str:
    c = res["config"]
    mix = ("Those three trained on the original demos plus as many of their own (up to 2x the episodes)." if c["mix"]
           else "Those three trained on their own demos only.")
    budget = f" or {c['policy_budget_s']:g} s per {c['policy_steps']} steps" if c["policy_budget_s"] else ""
    steps = _with_overrides(str(c["policy_steps"]), c.get("task_policy_steps", ()))
    cams = _with_overrides("+".join(c["cameras"]), c.get("task_cameras", ()))
    fingers = lab.how_made(c)
    k = c.get("policy_seeds", 1)
    seeds = (f"Every row is {k} policies (training seeds 0-{k - 1}); a cell pools their trials, the successes of each "
             "in brackets, and the train columns below sum them." if k > 1 else
             "Every row is one policy (training seed 0): the interval covers the trials, not the spread over "
             "training seeds (--policy-seeds).")
    snap = {"both": " The lab's gripper command was snapped to 0 or 1 at 0.5 in every evaluation (--gripper-snap both).",
            "close": " The lab's gripper command was raised to 1 where >= 0.5 in every evaluation, an opening one left "
                     "as regressed (--gripper-snap close)."}.get(c.get("gripper_snap", "off"), "")
    return NOTES.format(mix=mix, n=c["episodes"], steps=steps, budget=budget, cams=cams, px=c["image_size"],
                        fingers=fingers, seeds=seeds).replace("\n", " ") + snap


def _with_overrides(value: str, per_task) -> str:
    return value + (f" ({', '.join(e.replace(':', ': ') for e in per_task)})" if per_task else "")


def _extra_tables(res: dict) -> dict:
    return {**time_tables(res), **(res["fidelity"] or {})}


def _chart(t: dict, rows, labels) -> str:
    series = {labels[m]: [(c["success_rate"], *c["ci95"]) if c else (0.0, 0.0, 0.0) for c in cells(t, m).values()]
              for m in METHODS if m in rows}
    return report.bar_chart_svg([t["original"], *t["novel"]], series, f"{t['task']}: success rate (95% CI)", width=820)


def _task_parts(t: dict, rows: tuple[str, ...], labels: dict) -> tuple[list[str], tuple[str, str]]:
    """One task's markdown paragraphs and HTML section: Table 1, failed stages, bar chart, frame strips."""
    if "error" in t:
        tb = f"<pre>{html.escape(t['traceback'])}</pre>"
        return [f"**{t['task']} failed**: `{t['error']}`"], (f"{t['task']}: failed", tb)
    h, r = t["table1"] = table1(t, rows, labels)  # kept in the JSON too
    errs = "".join(f"\n- {k}: `{v}`" for k, v in t["errors"].items())
    md = [f"## {t['task']}: success (the paper's Table 1 layout)", report.markdown_table(h, r)]
    md += [f"Failed stages:{errs}"] * bool(errs)
    short = lab.short_of(t.get("policy_steps_done", {}), t.get("policy_steps") or 0)  # runs before the 52nd stop: none
    md += [short] * bool(short)
    md += [f"{o}, rows {' | '.join(p['rows'])}: ![strip]({p['png']})" for o, p in t["pictures"].items()]
    inner = report.html_table(h, r) + _chart(t, rows, labels)
    inner += f"<p>Failed stages: {html.escape(errs)}</p>" if errs else ""
    inner += f"<p>{html.escape(short)}</p>" if short else ""
    inner += "".join(f"<p>{html.escape(o)}, rows {' | '.join(p['rows'])}:</p><img src='{p['png']}'>"
                     for o, p in t["pictures"].items())
    return md, (f"{t['task']}: success (Table 1 layout)", inner)


def write_report(res: dict, out: Path) -> None:
    """OUT/policy_bench.json, policy_bench.md and report.html (tables, bar charts, frame strips)."""
    rows, labels = tuple(res["config"]["rows"]), res["labels"]
    md = ["# nerfaug policy benchmark", f"Machine: {res['machine']}. Created {res['created']}.",
          f"Reproduce: `{res['command']}`", _notes(res)]
    sections = [("Run", f"<p>{html.escape(_notes(res))}</p><p>Reproduce: <code>{html.escape(res['command'])}</code>. "
                        f"Machine: {html.escape(res['machine'])}.</p>")]
    for t in res["tasks"]:
        m, sec = _task_parts(t, rows, labels)
        md, sections = md + m, sections + [sec]
    for title, (h, r) in _extra_tables(res).items():
        md += [f"## {title}", report.markdown_table(h, r)]
        sections.append((title, report.html_table(h, r)))
    report.save_json(out / "policy_bench.json", res)
    report.write_atomic(out / "policy_bench.md", "\n\n".join(md) + "\n")
    report.write_atomic(out / "report.html", report.html_page("nerfaug policy benchmark", sections))


def print_summary(res: dict) -> None:
    from rich.console import Console

    rows, labels = tuple(res["config"]["rows"]), res["labels"]
    tabs = {f"{t['task']}: success": table1(t, rows, labels) for t in res["tasks"] if "error" not in t}
    con = report.print_tables({**tabs, **dict(list(time_tables(res).items())[:3])})  # all stages: in the files
    for t in res["tasks"]:
        if "error" in t:
            con.print(f"[red]{t['task']} failed:[/] {t['error']}\n{t['traceback']}")
        for k, v in t.get("errors", {}).items():
            con.print(f"[yellow]{t['task']}: {k} failed:[/] {v}")
    con.print(f"wrote {Path(res['config']['out']) / 'report.html'}")
