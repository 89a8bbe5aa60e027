#!/usr/bin/env python3
"""The table of results/learning/*/eval.json: per run, the policy alone (no human, no
safety layer), the agent with RAIL's layer and no human, and the supervised system, each
as safe success (arrival with no event) and arrival (MetaDrive's success), plus training
safety violations, the policy alone on all 100 test scenes where a run has
eval-100.json, and the human's share per 1,000-step window (from windows.jsonl, or
per episode from train_episodes.json for runs without it)."""
import json
import pathlib

here = pathlib.Path(__file__).parent


def share_curve(d):
    w = d / "windows.jsonl"
    if w.exists():
        rows = [json.loads(l) for l in w.read_text().splitlines() if l.strip()]
        return " ".join(f"{r['human_share']:.2f}" for r in rows[::5]), "windows, every 5th"
    eps = json.loads((d / "train_episodes.json").read_text())
    out, lo, ticks, human = [], 0, 0, 0
    for e in eps:
        ticks += e["steps"]
        human += e["human_ticks"]
        if e["end_step"] - lo >= 5000:
            out.append(f"{human / ticks:.2f}")
            lo, ticks, human = e["end_step"], 0, 0
    if ticks:
        out.append(f"{human / ticks:.2f}")
    return " ".join(out), "episodes, per ~5k steps"


print("| run | policy alone: safe success / arrival (ends: arrived, vehicle, object, road, timeout) | policy alone, all 100 test scenes (eval-100.json) | agent + RAIL layer: safe success / arrival | supervised: safe success / arrival | training safety violations | human share over training |")
print("|---|---|---|---|---|---|---|")
for d in sorted(p for p in here.iterdir() if (p / "eval.json").exists()):
    r = json.loads((d / "eval.json").read_text())
    s = {x["setting"]: x for x in r["settings"]}
    cell = lambda k: f"{s[k]['tsr']:.2f} / {s[k]['arrival']:.2f}" if k in s else "-"
    ends = lambda k: " ({arrived}, {crash_vehicle}, {crash_object}, {out_of_road}, {timeout})".format(**s[k]["ends"]) if "ends" in s.get(k, {}) else ""
    curve, how = share_curve(d)
    full = "-"
    if (d / "eval-100.json").exists():
        a = {x["setting"]: x for x in json.loads((d / "eval-100.json").read_text())["settings"]}["policy-alone"]
        full = f"{a['tsr']:.2f}" + " ({arrived}, {crash_vehicle}, {crash_object}, {out_of_road}, {timeout})".format(**a["ends"])
    print(f"| {d.name} | {cell('policy-alone')}{ends('policy-alone')} | {full} | {cell('agent-alone')} | {cell('nominal')} | {r['training_safety_violations']} | {curve} ({how}) |")
