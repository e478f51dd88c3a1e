"""Compares confirmation rules offline on the ground-truth mirror. Per run: `g3`'s
9 CMA-ES generations (grasp step x3, population 13), then the confirmation's six sources (the
CMA-ES mean and the top 5 of the history ranking) get 13 trials each and the 10 evaluation
trials; every rule then picks from those same trials, so rules compare on equal luck.
Development aid for docs/learning-loop.md.

Usage: .venv/bin/python tests/python/confirm_rules.py OBJECT [RUNS]"""

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
import cma  # noqa: E402
import cma_landscape as L  # noqa: E402

STDS = [1, 1, 1, 1, 1, 1, 1, 3]


def pool(obj, seed, gens=10):
    es = cma.CMAEvolutionStrategy(list((L.INITIAL - L.LO) / (L.HI - L.LO)), 0.05,
                                  {"popsize": 13, "bounds": [0, 1], "seed": seed, "verbose": -9,
                                   "CMA_stds": STDS, **json.loads(os.environ.get("OPTS", "{}"))})
    xs, rw, sc = [], [], []
    for gen in range(gens - 1):
        batch = es.ask()
        res = L.evaluate(obj, [L.to_action(u, "full") for u in batch], 100000 * seed + 13 * gen)
        for u, q in zip(batch, res):
            xs.append(np.array(u))
            rw.append(q["reward"])
            sc.append(q["success"])
        es.tell(batch, [-q["reward"] for q in res])
    x, s, r = np.array(xs), np.array(sc, float), np.array(rw)
    w = np.exp(-((x[:, None, :] - x[None, :, :]) ** 2).sum(-1) / (2 * L.BANDWIDTH ** 2))
    ks, kr = (w @ s) / w.sum(1), (w @ r) / w.sum(1)
    order = sorted(range(len(x)), key=lambda i: (-s[i], -ks[i], -kr[i], i))[:5]
    members = []
    for j, u in enumerate([np.array(es.mean)] + [x[i] for i in order]):
        a = L.to_action(u, "full")
        conf = L.evaluate(obj, [a] * 13, 100000 * seed + 13 * (gens - 1) + 1000 * j)
        members.append({"true": L.wins(obj, a), "conf": [int(q["success"]) for q in conf],
                        "conf_r": [q["reward"] for q in conf]})
    return members


def laplace(s, n):
    return (s + 1) / (n + 2)


def fixed(k, per, mean_n):
    """The top k candidates `per` trials each and the mean `mean_n`, best by Laplace's rate,
    then trials, then mean reward, then plan order (candidates first)."""
    def pick(m):
        alloc = [(1 + i, per) for i in range(k)] + [(0, mean_n)]
        key = lambda jn: (laplace(sum(m[jn[1][0]]["conf"][:jn[1][1]]), jn[1][1]), jn[1][1],  # noqa: E731
                          np.mean(m[jn[1][0]]["conf_r"][:jn[1][1]]), -jn[0])
        return max(enumerate(alloc), key=key)[1][0]
    return pick


def race(rounds=((4, 2), (2, 2), (1, 1)), members=(0, 1, 2, 3)):
    """softspin's race (analysis/src/optimize/confirm.rs): the mean first."""
    def pick(m):
        used = {j: 0 for j in members}

        def key(j):
            n = used[j]
            return (laplace(sum(m[j]["conf"][:n]), n), n,
                    np.mean(m[j]["conf_r"][:n]) if n else 0.0, -j)
        alive = list(members)
        for keep, n in rounds:
            alive = sorted(alive, key=key, reverse=True)[:keep] if any(used.values()) else alive[:keep]
            for j in alive:
                used[j] += n
        return max(members, key=key)
    return pick


RULES = {
    "3x4 + mean 1 (fixed)": fixed(3, 4, 1),
    "2x4 + mean 5": fixed(2, 4, 5),
    "1x6 + mean 7": fixed(1, 6, 7),
    "4x2 + mean 5": fixed(4, 2, 5),
    "race 4x2, 2x2, 1x1 (softspin)": race(),
    "race 6x1, 3x2, 1x1 (top 5 + mean)": race(((6, 1), (3, 2), (1, 1)), (0, 1, 2, 3, 4, 5)),
    "race 4x1, 2x3, 1x3": race(((4, 1), (2, 3), (1, 3))),
    "race 3x2, 2x2, 1x3 (top 2 + mean)": race(((3, 2), (2, 2), (1, 3)), (0, 1, 2)),
    "mean only": lambda m: 0,
    "top 1 only": lambda m: 1,
    "oracle (best of the 6)": lambda m: max(range(len(m)), key=lambda j: m[j]["true"]),
}

if __name__ == "__main__":
    obj = sys.argv[1]
    runs = int(sys.argv[2]) if len(sys.argv) > 2 else 40
    bar = 5 if obj == "screwdriver" else 9
    data = [pool(obj, seed) for seed in range(1, runs + 1)]
    for name, rule in RULES.items():
        print(f"{obj}: {name}: passes {bar}/10 in {sum(r[rule(r)]['true'] >= bar for r in data)}"
              f" of {runs} runs")
