"""Can ``balance`` be won within BenchMARL's 100-step episodes? A scripted check over "train" contexts.

Every agent pushes straight up at full force (continuous action ``(0, 1)``, the force of the
discrete "up" action) from a centred start (``line_x = goal_x = package_offset = 0``), over a
grid of the "train" ranges of the features that set how fast the package can rise: the goal
height, the agents' force scale (one value for all), the package mass and the drag. Each
episode runs up to ``--horizon`` steps; the table gives the step at which the package reached
its goal, or at which the line or package touched the floor.

    python benchmarks/balance_reach.py            # writes benchmarks/results/balance_reach.json
    python benchmarks/balance_reach.py --markdown
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

import cmarl_envs
from cmarl_envs.core.cache import write_text_atomic

#: the grid: each feature's "train" ends and default (balance's docstring, Context)
GRID = {
    "goal_y": (0.0, 0.5, 1.0),
    "agent_force_scale": (0.7, 1.0, 1.3),
    "package_mass": (3.0, 5.0, 7.0),
    "drag": (0.2, 0.25, 0.3),
}
OUT = Path(__file__).parent / "results" / "balance_reach.json"


def straight_up(context: dict[str, float], horizon: int, n_agents: int = 4) -> dict[str, object]:
    """One episode of the straight-up push in ``context``; its end step and outcome."""
    env = cmarl_envs.make(
        "balance", n_agents=n_agents, continuous_actions=True, max_cycles=horizon, permute_agents=False
    )
    ctx = dict(context, agent_force_scale=[context["agent_force_scale"]] * n_agents)
    env.reset(seed=0, options={"context": {"goal_x": 0.0, "line_x": 0.0, "package_offset": 0.0, **ctx}})
    up = np.array([0.0, 1.0], np.float32)
    while env.agents:
        env.step({a: up for a in env.agents})
    m = env.metrics()
    outcome = "success" if m["success"] else "fell" if m["fell"] else "timeout"
    env.close()
    return {**context, "steps": int(m["length"]), "outcome": outcome}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--horizon", type=int, default=400, help="episode length cap (default 400)")
    parser.add_argument("--markdown", action="store_true", help="print the table as markdown")
    args = parser.parse_args()
    rows = [straight_up(dict(zip(GRID, values)), args.horizon) for values in itertools.product(*GRID.values())]
    wins = [r for r in rows if r["outcome"] == "success"]
    summary = {
        "contexts": len(rows),
        "successes": len(wins),
        "successes_within_100": sum(r["steps"] <= 100 for r in wins),
        "fastest": min((r["steps"] for r in wins), default=None),
    }
    write_text_atomic(
        OUT, json.dumps({"horizon": args.horizon, "grid": GRID, "summary": summary, "rows": rows}, indent=1)
    )
    print(json.dumps(summary))
    if args.markdown:
        print("| goal_y | force scale | package mass | drag | outcome | step |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            cells = [r[k] for k in (*GRID, "outcome", "steps")]
            print("| " + " | ".join(str(c) for c in cells) + " |")


if __name__ == "__main__":
    main()
