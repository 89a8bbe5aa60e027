#!/usr/bin/env python3
"""Copy the small summary files of a RAIL training run into results/learning/NAME.

    results/learning/collect.py RUN_DIR NAME "the rail train command" "a rail eval command" ...

Copies config.json, every eval*.json and windows.jsonl (the per-1000-step diagnostics) and
writes commands.txt and train_episodes.json (per training episode: end step, steps,
human ticks, success, from metrics.jsonl). Then run summarize.py for the table.
"""
import json
import pathlib
import shutil
import sys


def main():
    run, name, commands = sys.argv[1], sys.argv[2], sys.argv[3:]
    run = pathlib.Path(run)
    out = pathlib.Path(__file__).parent / name
    out.mkdir(parents=True, exist_ok=True)
    for f in ["config.json", "windows.jsonl"] + sorted(p.name for p in run.glob("eval*.json")):
        if (run / f).exists():
            shutil.copy(run / f, out / f)
    episodes = []
    for line in (run / "metrics.jsonl").read_text().splitlines():
        d = json.loads(line)
        episodes.append({
            "end_step": d["counters"]["env_steps"],
            "steps": d["episode_steps"],
            "human_ticks": d["episode_takeover_ticks"],
            "safe_success": d["episode_success"],
            "safety_violations_so_far": d["counters"]["safety_violations"],
        })
    (out / "train_episodes.json").write_text(json.dumps(episodes, indent=1) + "\n")
    (out / "commands.txt").write_text("".join(c + "\n" for c in commands))
    print(f"written {out}")


if __name__ == "__main__":
    main()
