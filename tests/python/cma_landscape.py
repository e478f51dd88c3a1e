"""Probes whether the simulated rig's landscape is solvable the paper's way: pycma, population
13, 10 generations, one trial per candidate, on a ground-truth reward (rotation while held minus
the fraction of the trial spent dropped). Development aid for tuning the simulator; the real
loop scores trials from the camera (softspin score). Usage:
  .venv/bin/python tests/python/cma_landscape.py OBJECT [full|sd] [RUNS]"""

import json
import subprocess
import sys

import cma

BENCH = "target/release/softspin-record-bench"
LO = [-20.0] * 6 + [0.0, -40.0]
HI = [20.0] * 6 + [0.5, 40.0]
INITIAL = [float(v) for v in __import__("os").environ.get("INIT", "-12,0,12,0,0,0,0.25,0").split(",")]


def to_action(u, space):
    v = [lo + ui * (hi - lo) for ui, lo, hi in zip(u, LO, HI)]
    g = v[7] if space == "full" else 0.0
    return {"servo_deltas_deg": v[:6], "catch_delay_secs": v[6], "grasp_offset_mm": g}


def evaluate(obj, actions, seed):
    lines = "\n".join(json.dumps(a) for a in actions) + "\n"
    out = subprocess.run([BENCH, "ground-truth", obj, str(seed)], input=lines, capture_output=True,
                         text=True, check=True).stdout
    return [json.loads(line) for line in out.splitlines()]


def run(obj, space, run_seed):
    dim = 8 if space == "full" else 7
    x0 = [(x - lo) / (hi - lo) for x, lo, hi in zip(INITIAL, LO, HI)][:dim]
    es = cma.CMAEvolutionStrategy(x0, float(__import__("os").environ.get("SIGMA0", "0.2")), {"popsize": 13, "bounds": [0, 1], "seed": run_seed,
                                            "verbose": -9})
    best = (-1e9, None)
    first_success = None
    for gen in range(10):
        xs = es.ask()
        acts = [to_action(list(x) + [0.5] * (8 - dim), space) for x in xs]
        res = evaluate(obj, acts, 100000 * run_seed + 13 * gen)
        for k, (a, r) in enumerate(zip(acts, res)):
            if r["success"] and first_success is None:
                first_success = 13 * gen + k + 1
            if r["reward"] > best[0]:
                best = (r["reward"], a)
        es.tell(xs, [-r["reward"] for r in res])
    mean_act = to_action(list(es.mean) + [0.5] * (8 - dim), space)
    wins_best = sum(r["success"] for r in evaluate(obj, [best[1]] * 10, 7_000_000))
    wins_mean = sum(r["success"] for r in evaluate(obj, [mean_act] * 10, 7_000_000))
    return wins_best, wins_mean, first_success, best[1]


if __name__ == "__main__":
    obj = sys.argv[1]
    space = sys.argv[2] if len(sys.argv) > 2 else "full"
    runs = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    for s in range(1, runs + 1):
        wb, wm, fs, a = run(obj, space, s)
        print(f"{obj} {space} run {s}: best-reward action {wb}/10, final mean {wm}/10, "
              f"first success at trial {fs}, g={a['grasp_offset_mm']:.1f}")
